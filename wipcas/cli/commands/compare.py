"""``wipcas compare --config FILE --out DIR``: printed, corrected and lqr on one scenario
(and the scenario's own variant when it is another registered family, e.g. a plug-in).

Writes comparison.md, comparison.json and comparison.png (theta and the tracking errors
of each).  With a ``[montecarlo]`` section in the scenario, each variant also runs
that study and the table gets its success rate.  Exit status 0 when the comparison ran,
whatever the outcomes (they are its results); 2 on a configuration or usage error.
"""
from __future__ import annotations

from wipcas.cli.commands._study import add_backend_arguments

NAME = "compare"
HELP = ("printed, corrected, lqr (and the scenario's own variant) on one scenario: "
        "comparison.md, .json and a figure")
ORDER = 25


def add_arguments(p) -> None:
    """The options of ``wipcas compare``: ``--config``, ``--out`` and the study backend options."""
    p.add_argument("--config", required=True,
                   help="scenario TOML file, or the name of a shipped one (`wipcas scenarios`)")
    p.add_argument("--out", required=True,
                   help="directory to write (replaced atomically when complete)")
    add_backend_arguments(p)


def run(args) -> int:
    """Run printed, corrected and lqr on the scenario (and its ``[montecarlo]`` study, if
    any) and write comparison.md/.json/.png into ``--out``. Returns 0."""
    import json

    from wipcas.analysis import compare
    from wipcas.control import registry
    from wipcas.sim.run import simulate
    from wipcas.io.config import load_scenario
    from wipcas.plots.figures import DPI
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.io.rundir import _json_safe, check_out_dir, staged_dir

    import dataclasses

    import wipcas.cgen.sil  # noqa: F401  (implementation = "firmware": registers the C writer)
    from wipcas.io.config import ConfigError
    from wipcas.sim.scenario import Implementation

    scenario = load_scenario(args.config)
    if scenario.implementation is Implementation.QEMU:
        raise ConfigError(f"{args.config}: [controller] implementation = \"qemu\" runs one short "
                          "scenario under QEMU (wipcas sim); wipcas compare takes \"model\" or \"firmware\"")
    check_out_dir(args.out)            # before the runs, not after them
    # implementation = "firmware": the families with firmware support (corrected) run as the
    # firmware, the others on the model (comparison.json says which ran how)
    fw = scenario.implementation is Implementation.FIRMWARE
    scenarios = compare.variant_scenarios(
        dataclasses.replace(scenario, implementation=Implementation.MODEL) if fw else scenario)
    if fw:
        for v, sc in list(scenarios.items()):
            if sc.controller.family.firmware is not None:
                scenarios[v] = dataclasses.replace(sc, implementation=Implementation.FIRMWARE,
                                                   precision=scenario.precision)
    results = {}
    for v, sc in scenarios.items():
        results[v] = simulate(sc)
        raise_if_interrupted()
    rows = {v: compare.row(r) for v, r in results.items()}
    for v, sc in scenarios.items():
        rows[v]["implementation"] = (f"firmware ({sc.precision.value})"
                                     if sc.implementation is Implementation.FIRMWARE else "model")
    mc = _montecarlo(scenarios, args) if getattr(scenario, "montecarlo", None) else None
    if mc:
        for v, s in mc.items():
            rows[v]["mc"] = {k: s[k] for k in ("n", "n_settled", "success_rate", "success_ci95")}
    text = compare.comparison_markdown(scenario, rows, mc)
    doc = {"scenario": scenario.name, "runs": rows,
           "gains": {v: registry.gains_dict(sc.controller.gains) for v, sc in scenarios.items()}}
    with staged_dir(args.out) as d:
        (d / "comparison.md").write_text(text, encoding="utf-8")
        (d / "comparison.json").write_text(
            json.dumps(_json_safe(doc), indent=2, allow_nan=False) + "\n", encoding="utf-8")
        compare.comparison_figure(results, scenario.name).savefig(d / "comparison.png", dpi=DPI)
    print(text)
    print(f"wrote {args.out}: comparison.md, comparison.json, comparison.png")
    return 0


def _montecarlo(scenarios: dict, args) -> dict:
    """summary of the scenario's [montecarlo] study for each variant (same seed)."""
    from wipcas.studies.backends import make_backend
    from wipcas.base.interrupt import raise_if_interrupted
    from wipcas.studies.stats import summarise
    from wipcas.studies.montecarlo import run_study, study_spec

    backend = make_backend(args.workers, args.scheduler, args.dask_timeout)
    out = {}
    try:
        for v, sc in scenarios.items():
            spec = study_spec(sc)
            rows, wall = run_study(sc, spec, backend, quiet=args.quiet)
            raise_if_interrupted()
            out[v] = summarise(rows, wall, backend.name)
    finally:
        backend.close()
    return out
