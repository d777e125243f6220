"""Package layout that pyproject.toml cannot express: generated/ and scenarios/ are
installed as the packages ``wipcas_generated`` and ``wipcas_scenarios``.

``make derive`` writes generated/ and nothing else; there is one copy in the
repository.  An editable install (``make setup``) maps both names onto the
directories, a wheel carries them as package data (wipcas.model.exported and
wipcas.io.config read them with importlib.resources).  Everything else is in
pyproject.toml.
"""
from setuptools import find_packages, setup

MAPPED = {"wipcas_generated": "generated", "wipcas_scenarios": "scenarios"}

setup(
    packages=find_packages(include=["wipcas", "wipcas.*", "derive", "derive.*"]) + list(MAPPED),
    package_dir=MAPPED,
    package_data={
        "wipcas.cgen": ["c/*.c", "c/*.h", "FIRMWARE.md"],   # FIRMWARE.md: the firmware guide
        "wipcas_generated": ["*.casadi", "*.json", "*.md", "c/*.c", "c/*.h"],
        "wipcas_scenarios": ["*.toml", "*/*.toml"],
    },
)
