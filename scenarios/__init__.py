"""The scenario files of wipcas, installed as the package ``wipcas_scenarios``.

``wipcas sim --config paper`` (a name, not a path) runs ``paper.toml`` from here;
``wipcas scenarios`` lists them and ``wipcas scenarios --copy NAME --out FILE``
copies one out to edit.  See README, "Scenario files".
"""
