"""The integrator registry (issue 15, item 4): one module per driver, each with a frozen
``Options`` dataclass validated at construction (``Options.from_sim(sim)``), ``prepare(loop,
vm)`` (build and compile before the budget's clock starts) and ``run(loop, scenarios, vm,
workers) -> list[RawRun]``.  ``[sim] integrator`` names an entry of :data:`REGISTRY`.

* ``rk`` -- fixed-step classical RK4, compiled chunks (:mod:`.rk`);
* ``cvodes`` -- SUNDIALS CVODES, Adams or BDF (:mod:`.cvodes`);
* ``dopri5`` -- adaptive Dormand-Prince 5(4) in C, one call per run (:mod:`.dopri5`);
* ``rk43`` -- adaptive classical RK4 with a 3rd-order embedded estimate, the same C driver
  with another pair (:mod:`.rk43`): fewer evaluations where every step ends on a breakpoint.
"""
from __future__ import annotations

from wipcas.base.options import Option
from wipcas.sim.integrators import cvodes, dopri5, rk, rk43


class IntegratorKind(Option):
    """The integrators of ``[sim] integrator`` (the registry's names): ``dopri5``
    (Dormand-Prince 5(4) in C; the default of ``SimOptions``), ``rk`` (fixed-step RK4,
    compiled), ``cvodes`` (SUNDIALS) and ``rk43`` (adaptive RK4(3) in C)."""
    RK = "rk"           # fixed-step classical RK4 (casadi.simpleRK), compiled
    CVODES = "cvodes"   # variable-step Adams/BDF (SUNDIALS CVODES)
    DOPRI5 = "dopri5"   # adaptive Dormand-Prince 5(4) in C (SciPy RK45's control), dense output
    RK43 = "rk43"       # adaptive classical RK4 with an embedded 3rd-order estimate, in C


#: name -> driver module
REGISTRY = {IntegratorKind.RK: rk, IntegratorKind.CVODES: cvodes, IntegratorKind.DOPRI5: dopri5,
            IntegratorKind.RK43: rk43}


def driver(kind):
    """The driver module of an integrator name or IntegratorKind."""
    return REGISTRY[IntegratorKind.parse(kind, "sim.integrator")]


def options(sim):
    """The validated options of ``sim.integrator`` for a SimOptions (ValueError naming the
    field otherwise)."""
    return driver(sim.integrator).Options.from_sim(sim)
