"""Entry points of the continuous closed loop: :func:`simulate` (one scenario) and
:func:`simulate_batch` (scenarios of one structure and one time grid).  The graph is
:mod:`wipcas.sim.closedloop`, the drivers :mod:`wipcas.sim.integration`."""
from __future__ import annotations

from wipcas.sim.integration import run
from wipcas.sim.result import SimResult
from wipcas.sim.scenario import Implementation, Scenario


def simulate(scenario: Scenario, *, vm: bool = False) -> SimResult:
    """Run the scenario; never raises for a fall, a divergence or an integrator failure.
    A SIGINT raises KeyboardInterrupt (never a result).

    ``vm=True`` runs CasADi's virtual machine instead of the compiled code (to check it).
    ``[controller] implementation = "firmware"``, or ``[sensors]`` / ``[motors]`` (issue 16):
    the sampled-data loop (:func:`wipcas.sim.sampled.simulate_sampled`; ``vm`` does not
    apply)."""
    if not isinstance(scenario, Scenario):
        hint = (" (load a TOML file with wipcas.load_scenario(path) first)"
                if isinstance(scenario, (str, bytes)) or hasattr(scenario, "__fspath__") else "")
        raise TypeError(f"simulate(scenario={scenario!r}): expected a wipcas.Scenario, "
                        f"got {type(scenario).__name__}{hint}")
    if scenario.implementation is Implementation.FIRMWARE or scenario.sampled:
        from wipcas.sim.sampled import simulate_sampled
        return simulate_sampled(scenario)
    return run([scenario], vm=vm, workers=1)[0]


def simulate_batch(scenarios, workers: int = 1, *, vm: bool = False) -> list[SimResult]:
    """Run scenarios of one structure and the same time grid together (CasADi thread map
    over ``workers`` threads for the fixed-step integrator).  Each result equals the
    scenario's single run.  Firmware scenarios (``implementation = "firmware"``) run one by
    one in the sampled-data loop; the results keep the order of ``scenarios``."""
    scenarios = list(scenarios)
    fw = [getattr(sc, "implementation", None) is Implementation.FIRMWARE
          or getattr(sc, "sampled", False) for sc in scenarios]
    if not any(fw):
        return run(scenarios, vm=vm, workers=workers)
    from wipcas.sim.sampled import simulate_sampled
    rest = iter(run([sc for sc, f in zip(scenarios, fw) if not f], vm=vm, workers=workers))
    return [simulate_sampled(sc) if f else next(rest) for sc, f in zip(scenarios, fw)]
