"""wipcas.cgen.c_precision: CasADi C -> genuine single precision.

Toy CasADi functions are generated, converted, compiled with strict warnings,
loaded through ctypes and compared with the double-precision CasADi evaluation.
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from wipcas.cgen.c_precision import (CODEGEN_OPTIONS_DOUBLE, CODEGEN_OPTIONS_FLOAT,
                                     LIBM_FLOAT_SYMBOLS, SinglePrecisionError, codegen_options,
                                     double_math_calls, float_literal, generate_c,
                                     iter_double_literals, to_single_precision, undefined_symbols)

STRICT = [
    "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic",
    "-Wdouble-promotion", "-Wfloat-conversion", "-Wno-unused-parameter",
    # keep GCC from turning casadi_clear/copy loops into memset/memcpy (libc)
    "-fno-tree-loop-distribute-patterns",
]
ARM = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16", "-O2"]
GCC = shutil.which("gcc")
NM = shutil.which("nm")
ARM_GCC = shutil.which("arm-none-eabi-gcc")
ARM_NM = shutil.which("arm-none-eabi-nm")
ARM_OBJDUMP = shutil.which("arm-none-eabi-objdump")
DT = 0.01


# ---------------------------------------------------------------- toy functions
def toy_function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    y = ca.vertcat(
        ca.sin(x[0]) * ca.cos(x[1]) + ca.exp(-p[0] * x[2]),
        ca.sqrt(x[0] ** 2 + 1.5) / (1 + ca.tanh(p[1] * x[1]) ** 2),
        ca.fmax(x[0], x[1]) + ca.power(ca.fabs(x[2]) + 0.1, 1.7),
        ca.atan2(x[1], x[0] + 3) + ca.log(1 + x[2] ** 2) + ca.floor(p[1]) + ca.fmin(p[0], 1),
        x[0] ** 3 + 2 * x[1] - x[2] / (p[0] + 0.25),
    )
    return ca.Function("toy", [x, p], [y])


def rk4_function() -> ca.Function:
    """One RK4 step of a damped, forced pendulum (MX: uses casadi_copy/clear aux)."""
    x = ca.MX.sym("x", 2)
    u = ca.MX.sym("u")

    def ode(x, u):
        return ca.vertcat(x[1], -19.62 * ca.sin(x[0]) - 0.1 * x[1] + u * ca.cos(x[0]))

    k1 = ode(x, u)
    k2 = ode(x + DT / 2 * k1, u)
    k3 = ode(x + DT / 2 * k2, u)
    k4 = ode(x + DT * k3, u)
    xn = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("pend_rk4", [x, u], [xn, ca.jacobian(xn, x)])


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cprec")
    funcs = [toy_function(), rk4_function()]
    raw = ca.CodeGenerator("raw_float", dict(CODEGEN_OPTIONS_FLOAT))
    for f in funcs:
        raw.add(f)
    raw.generate(str(d) + "/")
    c_sp, h_sp = generate_c(funcs, "toy_sp", d, precision="single")
    c_dp, _ = generate_c(funcs, "toy_dp", d, precision="double")
    return {
        "dir": d,
        "funcs": funcs,
        "raw": (d / "raw_float.c").read_text(),
        "sp": c_sp.read_text(),
        "sp_path": c_sp,
        "dp_path": c_dp,
    }


# ---------------------------------------------------------------- unit tests
def test_options():
    assert codegen_options("single")["casadi_real"] == "float"
    assert codegen_options("double")["casadi_real"] == "double"
    assert CODEGEN_OPTIONS_FLOAT["casadi_int"] == CODEGEN_OPTIONS_DOUBLE["casadi_int"] == "int"
    assert codegen_options("single", with_header=False)["with_header"] is False
    with pytest.raises(ValueError):
        codegen_options("half")
    for prec in ("single", "double"):  # CasADi accepts them all
        ca.CodeGenerator("x", codegen_options(prec))


@pytest.mark.parametrize(
    "value, text",
    [
        (1.0, "1.0000000e+00f"),
        (0.1, "1.0000000e-01f"),
        (1.5, "1.5000000e+00f"),
        (-9.81, "-9.8100004e+00f"),
        (0.0, "0.0000000e+00f"),
        (1.1754943508222875e-38, "1.1754944e-38f"),
    ],
)
def test_float_literal(value, text):
    assert float_literal(value) == text
    assert np.float32(float(text[:-1])) == np.float32(value)


def test_float_literal_exact_roundtrip():
    rng = np.random.default_rng(1)
    for v in np.concatenate([rng.standard_normal(200) * 10.0 ** rng.integers(-30, 30, 200)]):
        assert np.float32(float(float_literal(float(v))[:-1])) == np.float32(v)


@pytest.mark.parametrize("value", [1e39, -3.5e38, 1e-300, 1e-40])
def test_float_literal_out_of_range(value):
    with pytest.raises(SinglePrecisionError):
        float_literal(value)


HEAD = "#define casadi_real float\n#include <math.h>\n"


def test_tokenwise_rewrite():
    src = HEAD + (
        "/* sin(x) 1.5 stays in comments */\n"
        'static const char* s = "cos(1.0)";\n'
        "casadi_real casadi_sin_like(casadi_real x) { return x; }\n"
        "casadi_real f(casadi_real sinx, casadi_real a_sin) {\n"
        "  casadi_real asinh_v = asinh(sinx) + sinh (a_sin) + casadi_sin_like(2.);\n"
        "  return sqrt(asinh_v)*1e-3 + .5 + 3 + fmax(sinx, 0) + atan2(a_sin, 1.0000000000000001e-01)\n"
        "         + 2.5f;\n"
        "}\n"
    )
    out = to_single_precision(src)
    assert "/* sin(x) 1.5 stays in comments */" in out
    assert '"cos(1.0)"' in out
    assert "casadi_sin_like(2.0000000e+00f)" in out
    assert "casadi_real f(casadi_real sinx, casadi_real a_sin)" in out
    assert "asinhf(sinx) + sinhf (a_sin)" in out
    assert "sqrtf(asinh_v)*1.0000000e-03f + 5.0000000e-01f + 3 + fmaxf(sinx, 0)" in out
    assert "atan2f(a_sin, 1.0000000e-01f)" in out
    assert "2.5f" in out
    assert double_math_calls(out) == []
    assert list(iter_double_literals(out)) == []
    assert to_single_precision(out) == out  # idempotent


@pytest.mark.parametrize(
    "body, match",
    [
        ("a = j0(b);", "unknown function 'j0'"),
        ("a = bessel(b);", "unknown function 'bessel'"),
        ("a = sinl(b);", "long double"),
        ("a = (double) b;", "double"),
        ("a = 1.0L;", "long double"),
        ("a = 1e300;", "overflows"),
        ("p = &sin;", "without a call"),
    ],
)
def test_rejects(body, match):
    src = HEAD + "void g(casadi_real a, casadi_real b) {\n  " + body + "\n}\n"
    with pytest.raises(SinglePrecisionError, match=match):
        to_single_precision(src)


def test_extra_functions_allowed():
    src = HEAD + "void g(casadi_real a, casadi_real b) { a = my_ext(b); }\n"
    with pytest.raises(SinglePrecisionError):
        to_single_precision(src)
    assert "my_ext(b)" in to_single_precision(src, extra_functions=["my_ext"])


def test_rejects_double_file():
    cg = ca.CodeGenerator("d", dict(CODEGEN_OPTIONS_DOUBLE))
    cg.add(toy_function())
    src = cg.dump()
    with pytest.raises(SinglePrecisionError, match="casadi_real"):
        to_single_precision(src)


# ---------------------------------------------------------------- generated code
def test_raw_casadi_float_is_not_single(generated):
    """Why the module exists: casadi_real=float alone still calls double libm."""
    calls = {name for _, name in double_math_calls(generated["raw"])}
    assert {"sin", "cos", "exp", "sqrt", "tanh", "pow", "fmax"} <= calls
    assert list(iter_double_literals(generated["raw"]))


def test_converted_source_is_single(generated):
    sp = generated["sp"]
    assert double_math_calls(sp) == []
    assert list(iter_double_literals(sp)) == []
    for fn in ("sinf(", "cosf(", "expf(", "sqrtf(", "tanhf(", "powf(", "fmaxf(", "atan2f("):
        assert fn in sp
    assert to_single_precision(sp) == sp


def _compile(cc, src, obj, extra):
    subprocess.run([cc, *STRICT, *extra, "-c", str(src), "-o", str(obj)],
                   check=True, capture_output=True, text=True)


@pytest.fixture(scope="module")
def host_lib(generated):
    if GCC is None or NM is None:
        pytest.skip("host gcc/nm not available")
    d = generated["dir"]
    obj = d / "toy_sp.o"
    try:
        _compile(GCC, generated["sp_path"], obj, ["-O2", "-fPIC"])
    except subprocess.CalledProcessError as exc:  # pragma: no cover - diagnostic
        pytest.fail(f"strict compile failed:\n{exc.stderr}")
    so = d / "libtoy_sp.so"
    subprocess.run([GCC, "-shared", "-o", str(so), str(obj), "-lm"], check=True)
    return obj, ctypes.CDLL(str(so))


def test_host_object_needs_only_float_libm(host_lib):
    obj, _ = host_lib
    und = undefined_symbols(obj)
    assert und, "expected libm references"
    assert und <= LIBM_FLOAT_SYMBOLS, und - LIBM_FLOAT_SYMBOLS
    assert {"sinf", "cosf"} & und or "sincosf" in und


def test_double_object_compiles_strict(generated):
    if GCC is None:
        pytest.skip("host gcc not available")
    _compile(GCC, generated["dp_path"], generated["dir"] / "toy_dp.o", ["-O2"])


def _call(lib, f: ca.Function, inputs):
    cfun = getattr(lib, f.name())
    cfun.restype = ctypes.c_int
    FP = ctypes.POINTER(ctypes.c_float)
    args = [np.ascontiguousarray(a, dtype=np.float32) for a in inputs]
    outs = [np.zeros(f.nnz_out(k), dtype=np.float32) for k in range(f.n_out())]
    sz_arg, sz_res, sz_iw, sz_w = f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()
    arg = (FP * sz_arg)(*[a.ctypes.data_as(FP) for a in args])
    res = (FP * sz_res)(*[o.ctypes.data_as(FP) for o in outs])
    iw = (ctypes.c_int * max(sz_iw, 1))()
    w = (ctypes.c_float * max(sz_w, 1))()
    assert cfun(arg, res, iw, w, 0) == 0
    return outs


def test_float_matches_double_casadi(generated, host_lib):
    _, lib = host_lib
    rng = np.random.default_rng(0)
    toy, rk4 = generated["funcs"]
    for _ in range(50):
        x = rng.uniform(-2, 2, 3).astype(np.float32)
        p = rng.uniform(0.5, 2.5, 2).astype(np.float32)
        (y,) = _call(lib, toy, [x, p])
        ref = np.asarray(toy(x.astype(float), p.astype(float))).ravel()
        np.testing.assert_allclose(y, ref, rtol=1e-5, atol=1e-6)
        xs = rng.uniform(-3, 3, 2).astype(np.float32)
        u = rng.uniform(-2, 2, 1).astype(np.float32)
        xn, jac = _call(lib, rk4, [xs, u])
        ref_xn, ref_jac = rk4(xs.astype(float), u.astype(float))
        np.testing.assert_allclose(xn, np.asarray(ref_xn).ravel(), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(jac, np.asarray(ref_jac).ravel(order="F"), rtol=1e-5, atol=1e-6)


@pytest.mark.skipif(ARM_GCC is None or ARM_NM is None or ARM_OBJDUMP is None,
                    reason="arm-none-eabi toolchain not available")
def test_cortex_m4f_object(generated):
    d = generated["dir"]
    obj = d / "toy_sp_m4.o"
    try:
        _compile(ARM_GCC, generated["sp_path"], obj, ARM)
    except subprocess.CalledProcessError as exc:  # pragma: no cover - diagnostic
        pytest.fail(f"arm compile failed:\n{exc.stderr}")
    und = undefined_symbols(obj, ARM_NM)
    assert {"sinf", "cosf"} <= und
    assert not {"sin", "cos"} & und
    assert not [s for s in und if s.startswith("__aeabi_")], und
    assert und <= LIBM_FLOAT_SYMBOLS, und - LIBM_FLOAT_SYMBOLS
    dis = subprocess.run([ARM_OBJDUMP, "-d", str(obj)], check=True, capture_output=True,
                         text=True).stdout
    assert ".f64" not in dis
