"""The C that software-in-the-loop compiles (issue 17): what `wipcas codegen` writes, plus
the host driver ``c/wip_sil.c`` and
``c/wip_sil_plant.c``.

:func:`firmware_kit` writes the generated steps (:func:`wipcas.cgen.firmware.write_firmware`,
both precisions, and ``wip_controller_dims.h``) and the firmware API ``wip_firmware.c/.h``
for a scenario into a temporary directory -- the files of ``wipcas codegen`` except
``wip_config_<name>.c``, whose values :mod:`wipcas.sim.sampled` passes to ``wip_init`` at
run time instead (so one library serves every run of a study, and a configuration the
firmware refuses reaches the firmware) -- and returns them as a
:class:`wipcas.sim.sampled.FirmwareKit` (picklable: a study sends it to its workers, which
compile it through the cache of :mod:`wipcas.sim.compiler`).

Importing this module registers :func:`firmware_kit` with :mod:`wipcas.sim.sampled`
(``set_kit_writer``): the simulation layer cannot import the C writers (they sit above it),
so the command line, ``import wipcas`` users of ``wipcas.simulate`` and the studies get the
kit through that one hook.

The C files depend on the controller structure, the reference (its keys are constants of
``wip_reference``) and the true actuation (``wip_plant_step``), not on the vehicle: the kit is
written for a normalised scenario (name ``sil``, true vehicle = the controller's nominal) so
that its text -- and the cache key of the library -- is the same for every run of a study.
"""
from __future__ import annotations

import tempfile
from dataclasses import replace
from functools import lru_cache
from importlib import resources
from pathlib import Path

from wipcas.cgen.firmware import FIRMWARE_API, write_firmware
from wipcas.sim import sampled
from wipcas.sim.scenario import Initial, Noise, Scenario

__all__ = ["DRIVER", "firmware_kit", "kit_scenario"]

#: the host driver of the loop (package data, next to the firmware API)
DRIVER = ("wip_sil.c", "wip_sil_plant.c")
#: the command named in the generated files' headers
COMMAND = "wipcas sim (implementation = firmware)"


def kit_scenario(scenario: Scenario) -> Scenario:
    """The scenario the kit is written for: what the C depends on, nothing else."""
    return replace(scenario, name="sil", vehicle=scenario.controller.nominal, initial=Initial(),
                   noise=Noise(), push=None, montecarlo=None)


@lru_cache(maxsize=16)
def _kit(sc: Scenario) -> sampled.FirmwareKit:
    with tempfile.TemporaryDirectory(prefix="wipcas-sil-") as tmp:
        out = Path(tmp)
        paths = write_firmware(out, sc, command=COMMAND)
        files = {p.name: p.read_text(encoding="ascii") for p in paths}
    api = resources.files(__package__).joinpath("c")
    for name in (*FIRMWARE_API, *DRIVER):
        files[name] = api.joinpath(name).read_text(encoding="ascii")
    return sampled.FirmwareKit(tuple(sorted(files.items())))


def firmware_kit(scenario: Scenario) -> sampled.FirmwareKit:
    """The C sources of ``scenario``'s firmware and the SIL driver (memoised per process)."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"firmware_kit(scenario={scenario!r}): expected a Scenario")
    return _kit(kit_scenario(scenario))


sampled.set_kit_writer(firmware_kit)
