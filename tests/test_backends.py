"""Three back-ends of the same model agree: the SymPy expressions of derive/ (evaluated
with mpmath at 40 digits, so they serve as the exact reference), the CasADi functions
in generated/*.casadi, and the generated C in generated/c/*.c compiled with strict
flags and called through ctypes.

(``casadi.external`` cannot load these objects: they are generated with
``casadi_int = int`` for the MCU, while the CasADi runtime reads sparsity patterns
as ``long long``.  ctypes with the generated prototypes is used instead.)
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp

from derive import energies as en
from derive import kinematics as kin
from derive import printed as pr
from derive import reduction as red
from derive import subsystems as sub
from derive import symbols as s
from wipcas.model import exported as model

ROOT = Path(__file__).resolve().parent.parent
CDIR = ROOT / "generated" / "c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wno-unused-parameter", "-O2", "-shared", "-fPIC"]
NAMES = ["wip_plant", "wip_plant_printed", "wip_plant_body", "wip_matrices", "wip_matrices_printed",
         "wip_matrices_body", "wip_subsystems", "wip_subsystems_printed", "wip_subsystems_body",
         "wip_energy", "wip_wheel_rates"]
REL = 1e-12
N_POINTS = 60
DPS = 40


# ------------------------------------------------------------------ SymPy reference
KEYS = ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")


def _xdot(d):
    """State derivative from subsystem terms, (13)-(18)."""
    tv, tw = s.tau_l + s.tau_r, s.tau_r - s.tau_l   # (14), (15)
    return sp.Matrix([s.v * sp.cos(s.phi), s.v * sp.sin(s.phi), s.omega, s.thetad,
                      d["f_v"] + d["g_v"] * tv, d["f_omega"] + d["g_omega"] * tw,
                      d["f_theta"] + d["g_theta"] * tv])


@lru_cache(maxsize=None)
def _sympy_outputs(name):
    """SymPy matrices, one per output in the order of the Function.  For the printed
    plant/subsystems these are the printed M, V_m, G, B, solved at 40 digits in _eval_sympy."""
    if name.removesuffix("_body") in ("wip_matrices", "wip_plant", "wip_subsystems"):
        actuation = "body" if name.endswith("_body") else "wheel"
        M, V, G, B, _, _ = red.reduced_matrices(actuation)
        base = name.removesuffix("_body")
        if base == "wip_matrices":
            return [M, V, G, B]
        der = sub.derived_subsystems(actuation)
        return [_xdot(der)] if base == "wip_plant" else [sp.Matrix([der[k]]) for k in KEYS]
    if name in ("wip_matrices_printed", "wip_plant_printed", "wip_subsystems_printed"):
        return [pr.M, pr.V, pr.G, pr.B]
    if name == "wip_energy":
        # T of (7)-(9) straight from the body velocities, q' = S(q) z, unsimplified
        body = {s.xd: s.v * sp.cos(s.phi), s.yd: s.v * sp.sin(s.phi), s.phid: s.omega}
        T = en.T.subs(body, simultaneous=True).subs(s.J_v, s.J_v_of_J_phi)
        return [sp.Matrix([T]), sp.Matrix([en.U])]
    if name == "wip_wheel_rates":
        body = {s.xd: s.v * sp.cos(s.phi), s.yd: s.v * sp.sin(s.phi), s.phid: s.omega}
        return [sp.Matrix([kin.theta_l_dot, kin.theta_r_dot]).subs(body, simultaneous=True)]
    raise KeyError(name)


@lru_cache(maxsize=None)
def _sympy_function(name):
    args = [*s.X, *s.tau, *s.P]
    return sp.lambdify(args, _sympy_outputs(name), modules="mpmath")


def _eval_sympy(name, x, u, p):
    """Reference values at 40 digits, as float arrays (one per output)."""
    with mpmath.workdps(DPS):
        vals = _sympy_function(name)(*[mpmath.mpf(float(v)) for v in (*x, *u, *p)])
        vals = [mpmath.matrix(v) if not isinstance(v, mpmath.matrix) else v for v in vals]
        if name in ("wip_plant_printed", "wip_subsystems_printed"):
            # solve the printed (6) at 40 digits: z' = M^-1 (B tau - V z - G)
            M, V, G, B = vals
            z = mpmath.matrix([mpmath.mpf(float(v)) for v in x[4:]])
            tau = mpmath.matrix([mpmath.mpf(float(v)) for v in u])
            zd = mpmath.lu_solve(M, B * tau - V * z - G)
            if name == "wip_plant_printed":
                v, w, thd, phi = z[0], z[1], z[2], mpmath.mpf(float(x[2]))
                vals = [mpmath.matrix([v * mpmath.cos(phi), v * mpmath.sin(phi), w, thd,
                                       zd[0], zd[1], zd[2]])]
            else:
                # affine in tau: f at tau = 0, g from unit inputs tau_v, tau_omega
                def solve(tl, tr):
                    return mpmath.lu_solve(M, B * mpmath.matrix([tl, tr]) - V * z - G)
                f0 = solve(0, 0)
                gv = (solve(mpmath.mpf(1) / 2, mpmath.mpf(1) / 2) - f0)
                gw = (solve(-mpmath.mpf(1) / 2, mpmath.mpf(1) / 2) - f0)
                vals = [mpmath.matrix([[f0[1]]]), mpmath.matrix([[gw[1]]]),
                        mpmath.matrix([[f0[0]]]), mpmath.matrix([[gv[0]]]),
                        mpmath.matrix([[f0[2]]]), mpmath.matrix([[gv[2]]])]
        return [np.array(v.tolist(), dtype=float) for v in vals]


# ------------------------------------------------------------------ sample points
def _points(n=N_POINTS, seed=1234):
    """Seeded points; p positive over two decades, J_phi >= the wheels' share (J_v >= 0)
    for half of them, the paper set for the first."""
    rng = np.random.default_rng(seed)
    pts = []
    for k in range(n):
        if k == 0:
            p = np.array([3, 5, 1, 1.5, 1.5, 0.625, 0.5, 1, 1, 9.81])
        else:
            p = 10.0 ** rng.uniform(-1, 1, 10)
            if k % 2:
                p[4] = 10.0 ** rng.uniform(-1, 1) + 0.5 * (p[2] + p[3] / p[6] ** 2) * p[8] ** 2
        x = np.r_[rng.uniform(-5, 5, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3, 3)]
        u = rng.uniform(-10, 10, 2)
        pts.append((x, u, p))
    return pts


def _args(f, x, u, p):
    return [{"x": x, "u": u, "p": p}[n] for n in f.name_in()]


def _eval_casadi(name, x, u, p):
    f = model.load(name)
    return [np.array(o, dtype=float) for o in f(*_args(f, x, u, p))] if f.n_out() > 1 else \
        [np.array(f(*_args(f, x, u, p)), dtype=float)]


def _rel(a, b):
    """max |a - b| over the entries of one output, relative to that output's largest entry."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


# ------------------------------------------------------------------ SymPy vs CasADi
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_casadi_matches_sympy(name):
    worst = 0.0
    for x, u, p in _points():
        ref = _eval_sympy(name, x, u, p)
        got = _eval_casadi(name, x, u, p)
        assert len(ref) == len(got)
        for r, g in zip(ref, got):
            worst = max(worst, _rel(g, r))
    print(f"{name}: max relative |CasADi - SymPy| = {worst:.2e}")
    assert worst <= REL


@pytest.mark.parametrize("variant, actuation", [("derived", "wheel"), ("printed", "wheel"),
                                                ("derived", "body")])
def test_plant_equals_solved_matrices(variant, actuation):
    """wip_plant = [S(q) z; M^-1 (B tau - V_m z - G)] from wip_matrices (numerically)."""
    plant, mats = model.plant(variant, actuation), model.matrices(variant, actuation)
    worst = 0.0
    for x, u, p in _points(40, seed=99):
        M, V, G, B = (np.array(o) for o in mats(x, p))
        z = x[4:]
        zdot = np.linalg.solve(M, B @ u - V @ z - G.ravel())
        want = np.r_[z[0] * np.cos(x[2]), z[0] * np.sin(x[2]), z[1], z[2], zdot]
        got = np.array(plant(x, u, p)).ravel()
        worst = max(worst, _rel(got, want))
    print(f"{variant}, {actuation}: max relative |plant - solve(matrices)| = {worst:.2e}")
    assert worst <= 1e-10


def test_printed_subsystems_against_printed_closed_forms():
    """wip_subsystems_printed solves the printed matrices; (16)-(18) as printed agree with it
    except f_omega, whose printed sign is not that of the printed V_m (report: f_omega is
    'Not consistent with the paper's own printed M-bar, V_m, G-bar, B-bar')."""
    keys = KEYS
    f = sp.lambdify([*s.X, *s.P], [getattr(pr, k) for k in keys], modules="mpmath")
    assert keys[0] == "f_omega"
    fs = model.subsystems("printed")
    for x, u, p in _points(30, seed=5):
        with mpmath.workdps(DPS):
            ref = dict(zip(keys, (float(v) for v in f(*[mpmath.mpf(float(v)) for v in (*x, *p)]))))
        got = dict(zip(keys, (float(v) for v in fs(x, p))))
        for k in keys[1:]:
            assert got[k] == pytest.approx(ref[k], rel=REL), k
        assert got["f_omega"] == pytest.approx(-ref["f_omega"], rel=REL)


# ------------------------------------------------------------------ generated C
HAVE_GCC = shutil.which("gcc") is not None


@pytest.fixture(scope="module")
def c_build(tmp_path_factory):
    """Compile every generated C file; strict flags first, and, only if they fail, again
    with -Wno-unused-parameter so the numerical comparison still runs."""
    if not HAVE_GCC:
        pytest.skip("gcc not available")
    out = tmp_path_factory.mktemp("wipc")
    strict, libs = {}, {}
    for name in NAMES:
        so = out / f"{name}.so"
        res = subprocess.run(["gcc", *STRICT, "-o", str(so), str(CDIR / f"{name}.c"), "-lm"],
                             capture_output=True, text=True)
        strict[name] = res
        if res.returncode != 0:
            so = out / f"{name}_relaxed.so"
            res2 = subprocess.run(["gcc", *STRICT, "-Wno-unused-parameter", "-o", str(so),
                                   str(CDIR / f"{name}.c"), "-lm"], capture_output=True, text=True)
            if res2.returncode != 0:
                libs[name] = None
                continue
        libs[name] = ctypes.CDLL(str(so))
    return {"strict": strict, "libs": libs, "dir": out}


@pytest.mark.slow
@pytest.mark.skipif(not HAVE_GCC, reason="gcc not available")
@pytest.mark.parametrize("name", NAMES)
def test_c_compiles_with_strict_flags(c_build, name):
    res = c_build["strict"][name]
    assert res.returncode == 0, (
        f"gcc {' '.join(STRICT)} {name}.c failed:\n{res.stderr[:3000]}")
    assert res.stderr.strip() == ""


@pytest.mark.skipif(not HAVE_GCC, reason="gcc not available")
@pytest.mark.parametrize("name", NAMES)
def test_c_header_compiles_with_strict_flags(tmp_path, name):
    src = tmp_path / "use.c"
    src.write_text(f'#include "{name}.h"\nint main(void) {{ return {name}_SZ_ARG > 0 ? 0 : 1; }}\n')
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror",
                          "-fsyntax-only", "-I", str(CDIR), str(src)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


class _CFunction:
    """Call a CasADi-generated C function (casadi_int = int, casadi_real = double)."""

    def __init__(self, lib, name):
        self.name = name
        g = lambda suffix: getattr(lib, f"{name}{suffix}")  # noqa: E731
        for fn, rt in (("_n_in", ctypes.c_int), ("_n_out", ctypes.c_int),
                       ("_casadi_int_size", ctypes.c_int), ("_casadi_real_size", ctypes.c_int)):
            g(fn).restype = rt
        assert g("_casadi_int_size")() == ctypes.sizeof(ctypes.c_int)
        assert g("_casadi_real_size")() == ctypes.sizeof(ctypes.c_double)
        g("_sparsity_in").restype = ctypes.POINTER(ctypes.c_int)
        g("_sparsity_out").restype = ctypes.POINTER(ctypes.c_int)
        g("_name_in").restype = ctypes.c_char_p
        g("_name_out").restype = ctypes.c_char_p
        self.n_in, self.n_out = g("_n_in")(), g("_n_out")()
        self.names_in = [g("_name_in")(i).decode() for i in range(self.n_in)]
        self.names_out = [g("_name_out")(i).decode() for i in range(self.n_out)]
        self.sp_in = [self._sparsity(g("_sparsity_in")(i)) for i in range(self.n_in)]
        self.sp_out = [self._sparsity(g("_sparsity_out")(i)) for i in range(self.n_out)]
        sz = [ctypes.c_int() for _ in range(4)]
        assert g("_work")(*[ctypes.byref(v) for v in sz]) == 0
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (v.value for v in sz)
        self.fn = g("")
        self.fn.restype = ctypes.c_int

    @staticmethod
    def _sparsity(ptr):
        nrow, ncol = ptr[0], ptr[1]
        # CasADi's compressed form: [nrow, ncol, 1] for dense, else [nrow, ncol, colind, row]
        # (colind[0] is always 0, so a 1 there is unambiguous)
        if ptr[2] == 1:
            rows = [i for j in range(ncol) for i in range(nrow)]
            cols = [j for j in range(ncol) for i in range(nrow)]
        else:
            colind = [ptr[2 + j] for j in range(ncol + 1)]
            rows = [ptr[3 + ncol + k] for k in range(colind[-1])]
            cols = [j for j in range(ncol) for _ in range(colind[j], colind[j + 1])]
        return nrow, ncol, rows, cols

    def __call__(self, *inputs):
        DoubleP = ctypes.POINTER(ctypes.c_double)
        bufs = [np.ascontiguousarray(np.asarray(a, float).ravel(order="F")) for a in inputs]
        for b, (nr, nc, rows, _) in zip(bufs, self.sp_in):
            assert b.size == len(rows)
        outs = [np.zeros(len(rows)) for (_, _, rows, _) in self.sp_out]
        arg = (DoubleP * max(self.sz_arg, 1))(*[b.ctypes.data_as(DoubleP) for b in bufs])
        res = (DoubleP * max(self.sz_res, 1))(*[o.ctypes.data_as(DoubleP) for o in outs])
        iw = (ctypes.c_int * max(self.sz_iw, 1))()
        w = (ctypes.c_double * max(self.sz_w, 1))()
        assert self.fn(arg, res, iw, w, 0) == 0
        dense = []
        for o, (nr, nc, rows, cols) in zip(outs, self.sp_out):
            D = np.zeros((nr, nc))
            D[rows, cols] = o
            dense.append(D)
        return dense


@pytest.mark.skipif(not HAVE_GCC, reason="gcc not available")
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow)   # ~10-25 s each
                                  if n in ("wip_plant", "wip_plant_body", "wip_subsystems",
                                           "wip_subsystems_body") else n for n in NAMES])
def test_c_matches_casadi_and_sympy(c_build, name):
    lib = c_build["libs"][name]
    assert lib is not None, f"{name}.c does not compile even with -Wno-unused-parameter"
    cf = _CFunction(lib, name)
    f = model.load(name)
    assert cf.names_in == f.name_in() and cf.names_out == f.name_out()
    for i, (nr, nc, rows, _) in enumerate(cf.sp_in):
        assert (nr, nc) == f.size_in(i) and len(rows) == f.nnz_in(i)
    for i, (nr, nc, rows, _) in enumerate(cf.sp_out):
        assert (nr, nc) == f.size_out(i) and len(rows) == f.nnz_out(i)
    worst_cas, worst_sym = 0.0, 0.0
    for x, u, p in _points():
        got = cf(*_args(f, x, u, p))
        cas = _eval_casadi(name, x, u, p)
        ref = _eval_sympy(name, x, u, p)
        for g, c, r in zip(got, cas, ref):
            worst_cas = max(worst_cas, _rel(g, c))
            worst_sym = max(worst_sym, _rel(g, r))
    print(f"{name}: max relative |C - CasADi| = {worst_cas:.2e}, |C - SymPy| = {worst_sym:.2e}")
    assert worst_cas <= REL
    assert worst_sym <= REL

