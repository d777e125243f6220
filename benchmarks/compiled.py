"""CasADi building blocks for the benchmark harness (nothing in wipcas/ is changed).

* :func:`segment_integrator`   -- the integrator of ``ClosedLoop.segment_integrator`` with
  extra options (jit, cvodes method) and the *intended* rk step (see note below).
* :func:`run_segmented`        -- the segment loop of ``wipcas.closedloop.simulate``
  (0.5 s segments on the dt_out grid), without the diagnostics.
* :func:`batch_step`           -- one RK4 step Z -> Z_next, Z = [t, X], of a closed loop
  whose *true* parameters p enter as a symbolic input (for parameter batches).
* :func:`codegen`              -- CasADi C code generation of a Function into a directory.

Note on ``rk``: in CasADi 3.8 ``number_of_finite_elements`` of the fixed-step
integrators is the number of steps over the *whole* output grid (at least one per
output interval).  ``ClosedLoop.segment_integrator`` passes dt_out/rk_step (= 10)
for a 50-point grid, so wipcas's ``rk`` mode actually steps at dt_out = 10 ms, not
rk_step = 1 ms.  ``segment_integrator(..., rk_step=...)`` here passes
``n_out * dt_out/rk_step`` (the harness verifies both against an explicit RK4).
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from wipcas import model

JIT_OPTS = {"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}}


def segment_integrator(cl, n_out, dt_out, plugin="cvodes", rtol=1e-6, atol=1e-8,
                       rk_step=1e-3, extra=None):
    tau_ = ca.SX.sym("tau")
    t0 = ca.SX.sym("t0")
    X = ca.SX.sym("X", 7 + cl.n_a)
    dae = {"x": X, "p": t0, "t": tau_, "ode": cl.rhs(t0 + tau_, X)}
    grid = [dt_out * (k + 1) for k in range(n_out)]
    opts = dict(extra or {})
    if plugin == "cvodes":
        opts.update({"abstol": atol, "reltol": rtol, "max_num_steps": 100000})
    else:
        opts["number_of_finite_elements"] = int(round(n_out * dt_out / rk_step))
    return ca.integrator("F", plugin, dae, 0.0, grid, opts)


def run_segmented(make_F, X0, t_end, dt_out, segment_s=0.5):
    """simulate()'s loop: returns X on the grid 0..t_end (n+1, nx)."""
    n_total = int(round(t_end / dt_out))
    per_seg = max(1, int(round(segment_s / dt_out)))
    cache = {}
    X = np.asarray(X0, float)
    Xs = [X]
    k = 0
    while k < n_total:
        n = min(per_seg, n_total - k)
        F = cache.get(n) or cache.setdefault(n, make_F(n))
        out = np.array(F(x0=X, p=k * dt_out)["xf"]).T
        Xs.extend(out)
        X = out[-1]
        k += n
    return np.array(Xs)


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


def batch_step(scenario, h, jit=False):
    """RK4 step (Z, p_true) -> Z_next with p_true[10] symbolic."""
    P = ca.SX.sym("p_true", 10)
    t, X, ode = closed_loop_ode(scenario, P)
    return rk4_step_function("wip_batch_step", t, X, ode, h, (P,), JIT_OPTS if jit else None)


def batch_run_function(step, t_end, h, out_every_s):
    """One run: Z0, p -> Z on a coarse grid (every out_every_s), built with fold/mapaccum."""
    per = int(round(out_every_s / h))
    n_out = int(round(t_end / out_every_s))
    if abs(per * h - out_every_s) > 1e-12 or abs(n_out * out_every_s - t_end) > 1e-9:
        raise ValueError("out_every_s must be a multiple of h and divide t_end")
    return step.fold(per).mapaccum("wip_batch_run", n_out)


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
