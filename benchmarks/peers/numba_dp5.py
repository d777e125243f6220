"""The numba peer: the paper closed loop as a careful user would write it in numba.

The right-hand side and the diagnostics are *generated* from wipcas's CasADi closed loop
(``ClosedLoop.rhs_noisy`` and ``ClosedLoop.diag``, SX) into straight-line Python by
:mod:`benchmarks.peers.sx_python`, so the peer computes exactly the same closed loop (the
paper's corrected controller on the derived plant), nothing retyped.  Around it, in
``@njit``: a Dormand-Prince 5(4) with SciPy ``RK45``'s step control (initial step rule,
RMS error norm with atol + max(|y|, |y_new|) rtol, safety 0.9, factors in [0.2, 10], no
growth after a rejection), its 4th-order dense output evaluated on the 10 ms grid, the 33
diagnostic columns on the grid, a fall check on the grid rows, the metric summaries
(max |theta|, peak torques, last row outside the settle band), and a ``prange`` batch over
parameter vectors.  What the peer leaves out (it needs none of it for the benchmark
scenario): noise and push breakpoints, divergence and budget checks, the fall-time
bisection.

The generated module is written into ``benchmarks/build/peers/`` and compiled by numba
with ``cache=True`` (the first call in a fresh build compiles; :func:`load` reports that
time).
"""
from __future__ import annotations

import hashlib
import importlib.util
import sys
import time
from pathlib import Path

from benchmarks.peers.sx_python import python_source

BUILD = Path(__file__).resolve().parent.parent / "build" / "peers"

TEMPLATE = '''
# ----------------------------------------------------------------- DP5 (SciPy RK45 control)
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
E1, E3, E4, E5, E6, E7 = (-71 / 57600, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525,
                          1 / 40)
PD = np.array([
    [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0, 0, 0, 0],
    [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])
NX = {nx}
ND = {nd}
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0

rhs = njit(cache=True, fastmath=False)(rhs_py)
diag = njit(cache=True, fastmath=False)(diag_py)


@njit(cache=True)
def dp5_run(P, X0, t_grid, rtol, atol, fall, i_theta, i_tl, i_tr, i_x, pos_tol, ang_tol,
            Xout, Dout, info):
    """One run on the grid t_grid; Xout (n, 7), Dout (n, ND); info = [k_last, n_steps,
    n_rhs, n_rej, fell, max|theta|, peak tau_l, peak tau_r, last unsettled row]."""
    n = X0.size
    z = np.zeros(7)
    K = np.empty((7, n))
    y = X0.copy()
    yn = np.empty(n)
    tmp = np.empty(n)
    d = np.empty(ND)
    t = t_grid[0]
    tb = t_grid[-1]
    rhs(t, y, P, z, K[0])
    nrhs = 1
    # SciPy's select_initial_step (order 4), over [t0, t_bound]
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + abs(y[i]) * rtol
        d0 += (y[i] / sc) ** 2
        d1 += (K[0, i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, tb - t)
    for i in range(n):
        tmp[i] = y[i] + h0 * K[0, i]
    rhs(t + h0, tmp, P, z, K[1])
    nrhs += 1
    d2 = 0.0
    for i in range(n):
        sc = atol + abs(y[i]) * rtol
        d2 += ((K[1, i] - K[0, i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1 / 5)
    h_abs = min(100 * h0, h1, tb - t)
    # output row 0
    k_out = 0
    maxth = 0.0
    pl = 0.0
    pr = 0.0
    lastbad = -1
    nsteps = 0
    nrej = 0
    fell = 0
    ng = t_grid.size
    while True:
        # emit the grid rows up to t (row 0 at the start)
        if k_out == 0:
            for i in range(7):
                Xout[0, i] = y[i]
            diag(t, y, P, z, d)
            for j in range(ND):
                Dout[0, j] = d[j]
            k_out = 1
            th = abs(y[i_theta])
            maxth = max(maxth, th)
            pl = max(pl, abs(d[i_tl]))
            pr = max(pr, abs(d[i_tr]))
            if not (abs(d[i_x]) < pos_tol and abs(d[i_x + 1]) < pos_tol
                    and abs(d[i_x + 2]) < ang_tol and th < ang_tol):
                lastbad = 0
            if th >= fall:
                fell = 1
                break
        if t >= tb:
            break
        # one accepted step (SciPy RK45._step_impl)
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        rejected = False
        while True:
            h = h_abs
            t_new = t + h
            if t_new - tb > 0:
                t_new = tb
            h = t_new - t
            h_abs = abs(h)
            for i in range(n):
                tmp[i] = y[i] + h * (A21 * K[0, i])
            rhs(t + h / 5, tmp, P, z, K[1])
            for i in range(n):
                tmp[i] = y[i] + h * (A31 * K[0, i] + A32 * K[1, i])
            rhs(t + 3 * h / 10, tmp, P, z, K[2])
            for i in range(n):
                tmp[i] = y[i] + h * (A41 * K[0, i] + A42 * K[1, i] + A43 * K[2, i])
            rhs(t + 4 * h / 5, tmp, P, z, K[3])
            for i in range(n):
                tmp[i] = y[i] + h * (A51 * K[0, i] + A52 * K[1, i] + A53 * K[2, i]
                                     + A54 * K[3, i])
            rhs(t + 8 * h / 9, tmp, P, z, K[4])
            for i in range(n):
                tmp[i] = y[i] + h * (A61 * K[0, i] + A62 * K[1, i] + A63 * K[2, i]
                                     + A64 * K[3, i] + A65 * K[4, i])
            rhs(t + h, tmp, P, z, K[5])
            for i in range(n):
                yn[i] = y[i] + h * (B1 * K[0, i] + B3 * K[2, i] + B4 * K[3, i]
                                    + B5 * K[4, i] + B6 * K[5, i])
            rhs(t + h, yn, P, z, K[6])
            nrhs += 6
            err = 0.0
            for i in range(n):
                e = h * (E1 * K[0, i] + E3 * K[2, i] + E4 * K[3, i] + E5 * K[4, i]
                         + E6 * K[5, i] + E7 * K[6, i])
                sc = atol + max(abs(y[i]), abs(yn[i])) * rtol
                err += (e / sc) ** 2
            err = math.sqrt(err / n)
            if err < 1:
                if err == 0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * err ** (-1 / 5))
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * err ** (-1 / 5))
            rejected = True
            nrej += 1
        nsteps += 1
        # dense output (SciPy RK45: Q = K.T @ P) on the grid rows in (t, t_new]
        while k_out < ng and t_grid[k_out] <= t_new:
            x = (t_grid[k_out] - t) / h
            x2 = x * x
            x3 = x2 * x
            x4 = x3 * x
            if t_grid[k_out] == t_new:
                for i in range(n):
                    tmp[i] = yn[i]
            else:
                for i in range(n):
                    q1 = 0.0
                    q2 = 0.0
                    q3 = 0.0
                    q4 = 0.0
                    for s in range(7):
                        q1 += K[s, i] * PD[s, 0]
                        q2 += K[s, i] * PD[s, 1]
                        q3 += K[s, i] * PD[s, 2]
                        q4 += K[s, i] * PD[s, 3]
                    tmp[i] = y[i] + h * (q1 * x + q2 * x2 + q3 * x3 + q4 * x4)
            for i in range(7):
                Xout[k_out, i] = tmp[i]
            diag(t_grid[k_out], tmp, P, z, d)
            for j in range(ND):
                Dout[k_out, j] = d[j]
            th = abs(tmp[i_theta])
            maxth = max(maxth, th)
            pl = max(pl, abs(d[i_tl]))
            pr = max(pr, abs(d[i_tr]))
            if not (abs(d[i_x]) < pos_tol and abs(d[i_x + 1]) < pos_tol
                    and abs(d[i_x + 2]) < ang_tol and th < ang_tol):
                lastbad = k_out
            k_out += 1
            if th >= fall:
                fell = 1
                break
        if fell:
            break
        t = t_new
        for i in range(n):
            y[i] = yn[i]
            K[0, i] = K[6, i]
    info[0] = k_out - 1
    info[1] = nsteps
    info[2] = nrhs
    info[3] = nrej
    info[4] = fell
    info[5] = maxth
    info[6] = pl
    info[7] = pr
    info[8] = lastbad


@njit(cache=True, parallel=True)
def dp5_batch(Ps, X0, t_grid, rtol, atol, fall, i_theta, i_tl, i_tr, i_x, pos_tol, ang_tol,
              Xout, Dout, info):
    """Runs over the rows of Ps (one parameter vector each) on numba's thread pool."""
    for r in prange(Ps.shape[0]):
        dp5_run(Ps[r], X0, t_grid, rtol, atol, fall, i_theta, i_tl, i_tr, i_x, pos_tol,
                ang_tol, Xout[r], Dout[r], info[r])
'''


def module_source(cl) -> str:
    """The peer's module for one wipcas ClosedLoop (its rhs and diag generated from SX)."""
    head = ('"""Generated by benchmarks/peers/numba_dp5.py from the CasADi closed loop '
            f'{cl.tag} (rhs_noisy, diag); do not edit."""\n'
            "import math\n\nimport numpy as np\nfrom numba import njit, prange\n\n\n")
    return (head + python_source(cl.rhs_noisy, "rhs_py") + "\n\n"
            + python_source(cl.diag, "diag_py") + TEMPLATE.replace("{nx}", str(cl.nx))
            .replace("{nd}", str(cl.n_diag)))


class Peer:
    """The loaded numba peer of a closed loop: ``run`` (one run) and ``batch`` (prange)."""

    def __init__(self, cl, build: Path = BUILD):
        src = module_source(cl)
        digest = hashlib.sha256(src.encode()).hexdigest()[:12]
        build.mkdir(parents=True, exist_ok=True)
        path = build / f"wip_numba_peer_{digest}.py"
        if not path.is_file() or path.read_text() != src:
            path.write_text(src)
        spec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod          # numba's cache pickles refer to the module by name
        spec.loader.exec_module(mod)
        self.mod, self.path, self.cl = mod, path, cl
        names = cl.diag_names
        self.idx = (3, names.index("tau_l"), names.index("tau_r"), names.index("x_e"))
        if names[self.idx[3] + 1: self.idx[3] + 3] != ["y_e", "phi_e"]:
            raise RuntimeError("diag columns x_e, y_e, phi_e are not consecutive")
        self.compile_s = None

    def _args(self, P, X0, t_grid, rtol, atol, Xout, Dout, info):
        from wipcas.model.limits import FALL_ANGLE
        from wipcas.sim.metrics import ANG_TOL, POS_TOL
        return (P, X0, t_grid, rtol, atol, FALL_ANGLE, *self.idx, POS_TOL, ANG_TOL,
                Xout, Dout, info)

    def run(self, P, X0, t_grid, rtol=1e-6, atol=1e-8):
        """(X (n, 7), D (n, n_diag), info) of one run; the first call compiles (or loads
        numba's cache) and records ``compile_s``."""
        import numpy as np
        n = t_grid.size
        X, D, info = np.empty((n, 7)), np.empty((n, self.cl.n_diag)), np.zeros(9)
        t0 = time.perf_counter()
        self.mod.dp5_run(*self._args(P, X0, t_grid, rtol, atol, X, D, info))
        if self.compile_s is None:
            self.compile_s = time.perf_counter() - t0
        return X, D, info

    def batch(self, Ps, X0, t_grid, rtol=1e-6, atol=1e-8):
        import numpy as np
        N, n = Ps.shape[0], t_grid.size
        X, D = np.empty((N, n, 7)), np.empty((N, n, self.cl.n_diag))
        info = np.zeros((N, 9))
        self.mod.dp5_batch(*self._args(Ps, X0, t_grid, rtol, atol, X, D, info))
        return X, D, info
