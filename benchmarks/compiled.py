"""CasADi building blocks for the C section of the benchmark harness.

* :func:`closed_loop_ode`      -- the scenario's closed loop with numeric parameters.
* :func:`rk4_step_function`    -- one RK4 step Z -> Z_next, Z = [t, X] (the C loop proxy).
* :func:`codegen`, :func:`gcc` -- CasADi C code generation and the system compiler.

The batch functions that used to live here (``batch_step`` / ``batch_run_function``) had
the bug of issue 8: ``fold``/``mapaccum`` fed the run's parameter input one column per
time step, so ``map(N)`` with a 10 x N parameter matrix ran one vehicle whose parameters
cycled through all N sets.  They are gone: the batch benchmark uses
``wipcas.sim.run.simulate_batch``, which carries P through the accumulator, and checks
sampled batch runs against their single runs.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import casadi as ca

from wipcas.model import exported as model



def closed_loop_ode(scenario, p_true):
    """(t, X, ode) with the true vehicle parameters p_true (SX symbol or numbers)."""
    ctrl = scenario.controller
    t = ca.SX.sym("t")
    X = ca.SX.sym("X", 7 + ctrl.n_adaptive)
    x, a = X[:7], X[7:]
    ref = scenario.trajectory.function()(t)
    tau, a_dot, _ = ctrl.law(t, x, a, ref)
    xdot = model.plant(scenario.vehicle_model)(x, tau, p_true)
    return t, X, ca.vertcat(xdot, a_dot)


def rk4_step_function(name, t, X, ode, h, params=(), opts=None):
    """Classical RK4 (the scheme of CasADi's ``rk`` plugin) as Z -> Z_next, Z = [t, X]."""
    f = ca.Function("f", [t, X, *params], [ode])
    Z = ca.SX.sym("Z", 1 + X.numel())
    tz, Xz = Z[0], Z[1:]
    k1 = f(tz, Xz, *params)
    k2 = f(tz + h / 2, Xz + h / 2 * k1, *params)
    k3 = f(tz + h / 2, Xz + h / 2 * k2, *params)
    k4 = f(tz + h, Xz + h * k3, *params)
    Zn = ca.vertcat(tz + h, Xz + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    return ca.Function(name, [Z, *params], [Zn], opts or {})


def codegen(f: ca.Function, outdir: Path) -> Path:
    outdir.mkdir(parents=True, exist_ok=True)
    name = f.name()
    cg = ca.CodeGenerator(f"{name}.c", {"casadi_int": "int", "with_header": True})
    cg.add(f)
    cg.generate(str(outdir) + "/")
    return outdir / f"{name}.c"


def gcc(sources, out: Path, defines=(), includes=(), flags=("-O2",)):
    cmd = ["gcc", *flags, *[f"-D{d}" for d in defines], *[f"-I{i}" for i in includes],
           *[str(s) for s in sources], "-lm", "-o", str(out)]
    out.parent.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"gcc failed ({' '.join(cmd)}):\n{r.stderr[-2000:]}")
    return out
