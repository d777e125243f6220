"""The lane-wise C of a CasADi function (:mod:`wipcas.sim.integrators.lanes_c`) against
CasADi's own C of the same function as generated, compiled into the same library: bit for
bit (a NaN: any NaN), at
seeded random points of the closed loop's rhs and diag, and at special values (-0, +0,
NaN, inf, huge) for every operation the emitter prints; glibc's sincos against its sin
and cos; what it refuses."""
from __future__ import annotations

import ctypes
import ctypes.util

import casadi as ca
import numpy as np
import pytest

from wipcas.sim.closedloop import closed_loop, pack, structure_of
from wipcas.sim.compiler import compiled_native
from wipcas.sim.integrators import dopri5, lanes_c
from wipcas.sim.scenario import Noise, Scenario, SimOptions

L = lanes_c.LANES


def _library(f: ca.Function, shared=(), pointers=False):
    """One library with CasADi's C of ``f`` and its lane-wise twin (``pointers``: each
    lane's inputs and outputs in their own arrays); ``probe_one`` and ``probe_four`` call
    them (None without a C compiler)."""
    name = f.name()
    extra = lanes_c.source(f, "probe_lanes", shared=shared, in_pointers=pointers,
                           out_pointers=pointers) + f"""
__attribute__((visibility("default"))) void probe_four(const double **arg, double **res) {{
  probe_lanes(arg, res);
}}
__attribute__((visibility("default"))) int probe_one(const double **arg, double **res) {{
  casadi_int iw[{f.sz_iw() + 1}]; double w[{f.sz_w() + 1}];
  return {name}(arg, res, iw, w, 0);
}}
"""
    return compiled_native([f], "lanes_probe", extra, ["probe_four", "probe_one"])


def _ptrs(arrays):
    return (ctypes.c_void_p * len(arrays))(*[a.ctypes.data for a in arrays])


def _check(f, lib, points, shared=(), pointers=False):
    """points[l][i]: input i of lane l; every lane of the twin = CasADi's C at that point."""
    if pointers:
        ins = [np.ascontiguousarray(points[0 if i in shared else l][i], dtype=float)
               for i in range(f.n_in()) for l in range(L)]
        lane_outs = [np.full(f.nnz_out(j), 7.0) for j in range(f.n_out()) for l in range(L)]
        lib.probe_four(_ptrs(ins), _ptrs(lane_outs))
        outs = [np.stack(lane_outs[L * j:L * (j + 1)], axis=1).ravel() for j in range(f.n_out())]
    else:
        ins = []
        for i in range(f.n_in()):
            if i in shared:
                ins.append(np.ascontiguousarray(points[0][i], dtype=float))
            else:
                ins.append(np.ascontiguousarray(np.stack([points[l][i] for l in range(L)],
                                                         axis=1).ravel()))
        outs = [np.full(f.nnz_out(j) * L, 7.0) for j in range(f.n_out())]
        lib.probe_four(_ptrs(ins), _ptrs(outs))
    for l in range(L):
        one = [np.full(f.nnz_out(j), 7.0) for j in range(f.n_out())]
        lib.probe_one(_ptrs([np.ascontiguousarray(points[l][i] if i not in shared
                                                  else points[0][i], dtype=float)
                             for i in range(f.n_in())]), _ptrs(one))
        for j in range(f.n_out()):
            got = outs[j].reshape(-1, L)[:, l]
            # the same bits, except that a NaN is any NaN: the sign and payload of NaN + NaN
            # follow the order in which the compiler puts a commutative operation's operands
            same = (got.view(np.int64) == one[j].view(np.int64)) | (np.isnan(got) & np.isnan(one[j]))
            assert same.all(), (f.name(), l, j, np.nonzero(~same), got[~same], one[j][~same])


@pytest.mark.parametrize("which, pointers", [("rhs", True), ("rhs", False), ("diag", False)])
def test_closed_loop_functions_four_points_at_once_equal_casadis_c(which, pointers):
    """rhs and diag of the paper loop (every adaptive weight, noise, t) at 40 x 4 seeded
    random points, lane-major with P shared (the rows' diagnostics) or each lane's own
    arrays (the batch's right-hand side; P differs per lane): each lane gives CasADi's C
    bit for bit."""
    sc = Scenario.paper("corrected", sim=SimOptions(t_end=1.0, integrator="dopri5"),
                        noise=Noise(theta=0.003, seed=1))
    cl = closed_loop(structure_of(sc))
    f = dopri5._cse(cl.rhs_noisy if which == "rhs" else cl.diag)
    shared = () if pointers else (2,)
    lib = _library(f, shared=shared, pointers=pointers)
    if lib is None:
        pytest.skip("no C compiler")
    rng = np.random.default_rng(18)
    P = pack(sc)
    for trial in range(40):
        scale = (0.1, 1.0, 5.0)[trial % 3]
        pts = [[rng.uniform(0, 20, 1), rng.normal(0, scale, cl.nx),
                P if shared else P * rng.uniform(0.8, 1.2, P.size), rng.normal(0, 0.01, 7)]
               for _ in range(L)]
        if trial % 5 == 0:                   # signed zeros in some lanes' states and noise
            pts[1][1][:9] = 0.0
            pts[2][1][:9] = -0.0
            pts[3][3][:] = -0.0
        _check(f, lib, pts, shared=shared, pointers=pointers)


def _every_operation():
    x, y, z = ca.SX.sym("x"), ca.SX.sym("y"), ca.SX.sym("z")
    outs = [x + y, x - y, x * y, x / y, -x, 2 * x, x * x, 1 / x, ca.fabs(x), ca.sign(x),
            ca.fmin(x, y), ca.fmax(x, y), x < y, x <= y, x == y, x != y, ca.logic_not(x),
            ca.logic_and(x, y), ca.logic_or(x, y), ca.if_else(x < y, z, 0),
            ca.sin(x), ca.cos(x), ca.sin(y),      # sin and cos of x pair; sin(y) alone
            ca.tan(x), ca.asin(x), ca.acos(x), ca.atan(x), ca.sinh(x), ca.cosh(x),
            ca.tanh(x), ca.asinh(x), ca.acosh(x), ca.atanh(x), ca.exp(x), ca.log(x),
            ca.sqrt(x), ca.floor(x), ca.ceil(x), ca.erf(x), ca.log1p(x), ca.expm1(x),
            x ** y, x ** 2.5, ca.atan2(x, y), ca.fmod(x, y), ca.copysign(x, y),
            ca.hypot(x, y), ca.remainder(x, y), 3.25 * z]
    return ca.Function("every_op", [x, ca.vertcat(y, z)], [ca.vertcat(*outs)])


@pytest.mark.parametrize("pointers", [False, True])
def test_every_printed_operation_at_special_values_equals_casadis_c(pointers):
    """Every operation the emitter prints, at pairs of -0, +0, +-1, +-0.5, NaN, +-inf,
    1e300, a subnormal and ordinary numbers (so also glibc's fmin and fmax written out
    against the machine's libm, and the masks of the comparisons and of if_else)."""
    f = _every_operation()
    ops = {lanes_c._OPS[f.instruction_id(k)] for k in range(f.n_instructions())}
    assert {"OP_FMIN", "OP_FMAX", "OP_SIGN", "OP_IF_ELSE_ZERO", "OP_POW", "OP_CONSTPOW",
            "OP_NOT", "OP_AND", "OP_OR", "OP_TWICE", "OP_INV", "OP_SQ"} <= ops
    lib = _library(f, pointers=pointers)
    if lib is None:
        pytest.skip("no C compiler")
    special = [0.0, -0.0, 1.0, -1.0, 0.5, -0.5, np.nan, -np.nan, np.inf, -np.inf, 1e300,
               5e-324, 2.75, -3.5, 100.0, 7e-3]
    rng = np.random.default_rng(7)
    pairs = [(a, b) for a in special for b in special]
    rng.shuffle(pairs)
    for i in range(0, len(pairs), L):
        chunk = pairs[i:i + L]
        chunk += chunk[:L - len(chunk)]
        pts = [[np.array([a]), np.array([b, rng.choice(special)])] for a, b in chunk]
        _check(f, lib, pts, pointers=pointers)


def test_glibc_sincos_gives_its_sin_and_cos():
    """The twin calls sincos where CasADi's C calls sin and cos of one value (gcc pairs
    them there too): glibc's sincos gives the same bits, at 200,000 seeded angles up to
    1e6 rad."""
    name = ctypes.util.find_library("m")
    libm = ctypes.CDLL(name) if name else None
    if libm is None or not hasattr(libm, "sincos"):
        pytest.skip("no glibc libm")
    libm.sin.restype = libm.cos.restype = ctypes.c_double
    libm.sin.argtypes = libm.cos.argtypes = [ctypes.c_double]
    libm.sincos.argtypes = [ctypes.c_double, ctypes.POINTER(ctypes.c_double),
                            ctypes.POINTER(ctypes.c_double)]
    rng = np.random.default_rng(3)
    s, c = ctypes.c_double(), ctypes.c_double()
    for x in np.concatenate([rng.uniform(-10, 10, 100_000), rng.uniform(-1e6, 1e6, 100_000)]):
        libm.sincos(float(x), ctypes.byref(s), ctypes.byref(c))
        assert (s.value, c.value) == (libm.sin(float(x)), libm.cos(float(x)))


def test_what_the_emitter_refuses():
    """A sparse output, an MX function and an unprinted operation raise Unsupported (the
    engine then evaluates diag row by row)."""
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("sparse", [x], [ca.SX(ca.Sparsity.diag(2)) * x[0]])
    with pytest.raises(lanes_c.Unsupported, match="sparse"):
        lanes_c.source(sparse, "s")
    m = ca.MX.sym("m")
    with pytest.raises(lanes_c.Unsupported, match="SXFunction"):
        lanes_c.source(ca.Function("mx", [m], [2 * m]), "m")
    y = ca.SX.sym("y")
    odd = ca.Function("odd", [y], [ca.erfinv(y)])
    with pytest.raises(lanes_c.Unsupported, match="OP_ERFINV"):
        lanes_c.source(odd, "o")
