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
    ``[controller] implementation = "firmware"``: the generated C in the sampled-data loop
    (:func:`wipcas.sim.sampled.simulate_sampled`; ``vm`` does not apply); ``"qemu"``: its
    Cortex-M4F build under QEMU in that loop (``wipcas.cgen.hil``); ``[sensors]`` /
    ``[motors]`` (issue 16): the sampled-data loop with sensors, estimator and motors."""
    if not isinstance(scenario, Scenario):
        hint = (" (load a TOML file with wipcas.load_scenario(path) first)"
                if isinstance(scenario, (str, bytes)) or hasattr(scenario, "__fspath__") else "")
        raise TypeError(f"simulate(scenario={scenario!r}): expected a wipcas.Scenario, "
                        f"got {type(scenario).__name__}{hint}")
    if scenario.implementation.is_firmware or scenario.sampled:    # firmware, qemu, issue 16
        from wipcas.sim.sampled import simulate_sampled
        return simulate_sampled(scenario)
    return run([scenario], vm=vm, workers=1)[0]


def simulate_batch(scenarios, workers: int = 1, *, vm: bool = False,
                   summaries: bool = False) -> list:
    """Run scenarios of one structure and the same time grid together (CasADi thread map
    over ``workers`` threads for the fixed-step integrator, whole runs on ``workers``
    threads inside the library for dopri5).  Each result equals the scenario's single run.
    Firmware scenarios (``implementation = "firmware"``) run one by one in the sampled-data
    loop; the results keep the order of ``scenarios``.

    ``summaries=True``: a :class:`~wipcas.sim.result.RunSummary` per run instead of a
    SimResult -- how it ended and its metrics, no columns.  With dopri5 the C pass then
    writes no grid columns and reduces the rows for the metrics itself (the metrics equal
    ``compute_metrics`` of the full result); what a Monte Carlo study uses."""
    from wipcas.sim.result import RunSummary
    scenarios = list(scenarios)
    fw = [getattr(sc, "implementation", Implementation.MODEL).is_firmware
          or getattr(sc, "sampled", False) for sc in scenarios]
    if not any(fw):
        return run(scenarios, vm=vm, workers=workers, summaries=summaries)
    from wipcas.sim.sampled import simulate_sampled

    def one(sc):
        r = simulate_sampled(sc)
        return RunSummary.of(r) if summaries else r
    rest = iter(run([sc for sc, f in zip(scenarios, fw) if not f], vm=vm, workers=workers,
                    summaries=summaries))
    return [one(sc) if f else next(rest) for sc, f in zip(scenarios, fw)]
