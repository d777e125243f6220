"""Lane-wise C of a CasADi SXFunction: the function evaluated at four points at once.

:func:`source` walks the function's instruction list (the same list CasADi's
``CodeGenerator`` prints, one operation per line) and prints each operation on GCC vector
values of four doubles (``__attribute__((vector_size(32)))``, which clang also accepts).
Each lane does exactly the IEEE operation, in exactly the order, of CasADi's scalar C:

* ``+ - * /``, negation, ``2.*x``, ``x*x``, ``1./x`` are the same operations lane by lane
  (the library is compiled with ``-ffp-contract=off``: no fused multiply-add in either);
* ``fabs`` clears the sign bit; comparisons, ``!``, ``&&``, ``||`` and ``c ? x : 0`` give
  1.0, 0.0 or ``x`` through bit masks; CasADi's ``casadi_sign`` is two masks;
* ``fmin`` and ``fmax`` are glibc's on x86-64 written out: ``a < b || b != b ? a : b``
  (``>`` for fmax), which agrees with it bit for bit on every pair of -0, +0, +-1, NaN,
  inf (a test checks it against the libm of the machine); elsewhere libm's, per lane;
* every libm function (sin, exp, tanh, pow, ...) is called per lane with the lane's
  value, so it gives libm's number; sin and cos of one value are computed side by side,
  which gcc turns into one ``sincos`` call per lane, as it does in CasADi's scalar C
  (glibc's sincos gives sin and cos bit for bit: a test checks it).

So lane ``l`` of the result is the scalar function's value at point ``l``, bit for bit
(tested against CasADi's C at seeded random points and at special values), except that a
NaN may carry another sign or payload: for NaN + NaN the hardware returns one operand's,
and which operand comes first in a commutative operation is the compiler's choice.  (A
run never keeps such a value: a trial state that is not finite is rejected.)  The gain is
in the arithmetic: on AVX2 one instruction does four lanes.

Layout: input ``i`` is read lane-major (element ``j`` of lane ``l`` at ``arg[i][4 j + l]``)
unless ``i`` is in ``shared`` (one value per element for all lanes: ``arg[i][j]``);
every output is written lane-major.  Only dense inputs and outputs are supported; an
operation outside :data:`UNARY_LIBM`, :data:`BINARY_LIBM` and the arithmetic set raises
:class:`Unsupported` (the caller then evaluates the scalar function lane by lane).

:func:`grouped_source` prints from the same list the scalar function (one point) whose
sin, cos, exp and tanh go out four values per call of glibc's libmvec: the AVX2 copy of the
dopri5 library's rhs and diag (``dopri5_c.PREAMBLE``).
"""
from __future__ import annotations

import math

import casadi as ca

#: lanes per value (four doubles: one AVX2 register)
LANES = 4


class Unsupported(ValueError):
    """The function has an operation or a sparsity :func:`source` does not print."""


#: operations printed as a libm call per lane (CasADi prints these C names; hypot, log1p,
#: expm1 through casadi_* wrappers that call the C99 function)
UNARY_LIBM = {
    "OP_SIN": "sin", "OP_COS": "cos", "OP_TAN": "tan", "OP_ASIN": "asin", "OP_ACOS": "acos",
    "OP_ATAN": "atan", "OP_SINH": "sinh", "OP_COSH": "cosh", "OP_TANH": "tanh",
    "OP_ASINH": "asinh", "OP_ACOSH": "acosh", "OP_ATANH": "atanh", "OP_EXP": "exp",
    "OP_LOG": "log", "OP_SQRT": "sqrt", "OP_FLOOR": "floor", "OP_CEIL": "ceil",
    "OP_ERF": "erf", "OP_LOG1P": "log1p", "OP_EXPM1": "expm1"}
BINARY_LIBM = {"OP_POW": "pow", "OP_CONSTPOW": "pow", "OP_ATAN2": "atan2", "OP_FMOD": "fmod",
               "OP_COPYSIGN": "copysign", "OP_HYPOT": "hypot", "OP_REMAINDER": "remainder"}
_NONZERO = "(wip_m4) ({%d} != wip_v4_splat(0.))"
#: every other operation printed, as a template of its operands {0} and {1} (C's casadi_sq
#: is x*x, ``2.*x``, ``1./x``; comparisons, !, &&, || give 1.0 or 0.0; ``c ? x : 0``)
TEMPLATES = {
    "OP_ASSIGN": "{0}", "OP_ADD": "{0} + {1}", "OP_SUB": "{0} - {1}", "OP_MUL": "{0} * {1}",
    "OP_DIV": "{0} / {1}", "OP_NEG": "-{0}", "OP_TWICE": "wip_v4_splat(2.) * {0}",
    "OP_SQ": "{0} * {0}", "OP_INV": "wip_v4_splat(1.) / {0}", "OP_FABS": "wip_v4_fabs({0})",
    "OP_SIGN": "wip_v4_sign({0})", "OP_FMIN": "wip_v4_fmin({0}, {1})",
    "OP_FMAX": "wip_v4_fmax({0}, {1})",
    **{op: f"wip_v4_bool((wip_m4) ({{0}} {c} {{1}}))"
       for op, c in (("OP_LT", "<"), ("OP_LE", "<="), ("OP_EQ", "=="), ("OP_NE", "!="))},
    "OP_NOT": "wip_v4_bool((wip_m4) ({0} == wip_v4_splat(0.)))",
    "OP_AND": f"wip_v4_bool({_NONZERO % 0} & {_NONZERO % 1})",
    "OP_OR": f"wip_v4_bool({_NONZERO % 0} | {_NONZERO % 1})",
    "OP_IF_ELSE_ZERO": f"(wip_v4) ({_NONZERO % 0} & (wip_m4) {{1}})",
    **{op: f"wip_v4_{fn}({{0}})" for op, fn in UNARY_LIBM.items()},
    **{op: f"wip_v4_{fn}({{0}}, {{1}})" for op, fn in BINARY_LIBM.items()},
}
_OPS = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}

#: the vector types and helpers (once per C file: guarded)
PRELUDE = r"""
#ifndef WIP_LANES_PRELUDE
#define WIP_LANES_PRELUDE
/* ---- lane-wise helpers (wipcas.sim.integrators.lanes_c) ---- */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi"   /* the helpers are inlined: no vector crosses a call */
#endif
typedef double wip_v4 __attribute__((vector_size(32)));
typedef double wip_v4u __attribute__((vector_size(32), aligned(8)));
typedef long long wip_m4 __attribute__((vector_size(32)));
#define WIP_V4_INLINE static inline __attribute__((always_inline))
WIP_V4_INLINE wip_v4 wip_v4_splat(double a) { wip_v4 v = {a, a, a, a}; return v; }
WIP_V4_INLINE wip_v4 wip_v4_sel(wip_m4 m, wip_v4 a, wip_v4 b) {
  return (wip_v4) ((m & (wip_m4) a) | (~m & (wip_m4) b));
}
WIP_V4_INLINE wip_v4 wip_v4_bool(wip_m4 m) { return (wip_v4) (m & (wip_m4) wip_v4_splat(1.0)); }
WIP_V4_INLINE wip_v4 wip_v4_fabs(wip_v4 x) {
  wip_m4 mag = {0x7fffffffffffffffLL, 0x7fffffffffffffffLL, 0x7fffffffffffffffLL,
                0x7fffffffffffffffLL};
  return (wip_v4) ((wip_m4) x & mag);
}
/* casadi_sign: x < 0 ? -1 : x > 0 ? 1 : x */
WIP_V4_INLINE wip_v4 wip_v4_sign(wip_v4 x) {
  wip_v4 z = wip_v4_splat(0.0);
  return wip_v4_sel((wip_m4) (x < z), wip_v4_splat(-1.0),
                    wip_v4_sel((wip_m4) (x > z), wip_v4_splat(1.0), x));
}
#define WIP_V4_UNARY(f) WIP_V4_INLINE wip_v4 wip_v4_##f(wip_v4 x) { \
  wip_v4 r = {f(x[0]), f(x[1]), f(x[2]), f(x[3])}; return r; }
#define WIP_V4_BINARY(f) WIP_V4_INLINE wip_v4 wip_v4_##f(wip_v4 x, wip_v4 y) { \
  wip_v4 r = {f(x[0], y[0]), f(x[1], y[1]), f(x[2], y[2]), f(x[3], y[3])}; return r; }
#if defined(__x86_64__) && defined(__GLIBC__)
/* glibc's fmin and fmax on x86-64 (minsd/maxsd, a NaN operand gives the other one) */
WIP_V4_INLINE wip_v4 wip_v4_fmin(wip_v4 a, wip_v4 b) {
  return wip_v4_sel((wip_m4) (a < b) | (wip_m4) (b != b), a, b);
}
WIP_V4_INLINE wip_v4 wip_v4_fmax(wip_v4 a, wip_v4 b) {
  return wip_v4_sel((wip_m4) (a > b) | (wip_m4) (b != b), a, b);
}
#else
WIP_V4_BINARY(fmin)
WIP_V4_BINARY(fmax)
#endif
/* sin and cos of each lane side by side: gcc makes each pair one sincos call, as it does in
   CasADi's scalar C (any other compiler: two calls, the same numbers) */
WIP_V4_INLINE void wip_v4_sincos(wip_v4 x, wip_v4 *s, wip_v4 *c) {
  const double x0 = x[0], x1 = x[1], x2 = x[2], x3 = x[3];
  wip_v4 vs = {sin(x0), sin(x1), sin(x2), sin(x3)}, vc = {cos(x0), cos(x1), cos(x2), cos(x3)};
  *s = vs; *c = vc;
}
/* a 4 x 4 block transposed: in[l] holds four consecutive elements of lane l, out[e] the
   four lanes of element e (and back: the transposition is its own inverse); only copies */
#if defined(__clang__)
#define WIP_V4_SHUFFLE(a, b, i, j, k, l) __builtin_shufflevector(a, b, i, j, k, l)
#else
#define WIP_V4_SHUFFLE(a, b, i, j, k, l) __builtin_shuffle(a, b, (wip_m4) {i, j, k, l})
#endif
WIP_V4_INLINE void wip_v4_transpose(const wip_v4 *in, wip_v4 *out) {
  wip_v4 t0 = WIP_V4_SHUFFLE(in[0], in[1], 0, 4, 2, 6), t1 = WIP_V4_SHUFFLE(in[0], in[1], 1, 5, 3, 7);
  wip_v4 t2 = WIP_V4_SHUFFLE(in[2], in[3], 0, 4, 2, 6), t3 = WIP_V4_SHUFFLE(in[2], in[3], 1, 5, 3, 7);
  out[0] = WIP_V4_SHUFFLE(t0, t2, 0, 1, 4, 5);
  out[1] = WIP_V4_SHUFFLE(t1, t3, 0, 1, 4, 5);
  out[2] = WIP_V4_SHUFFLE(t0, t2, 2, 3, 6, 7);
  out[3] = WIP_V4_SHUFFLE(t1, t3, 2, 3, 6, 7);
}
#ifdef WIP_VX
/* the AVX2 copies' libm: glibc's libmvec, four lanes per call (dopri5_c.PREAMBLE) */
WIP_VX_INLINE wip_v4 wip_v4x_sin(wip_v4 x) { return wip_vx_sin4(x); }
WIP_VX_INLINE wip_v4 wip_v4x_cos(wip_v4 x) { return wip_vx_cos4(x); }
WIP_VX_INLINE wip_v4 wip_v4x_exp(wip_v4 x) { return wip_vx_exp4(x); }
WIP_VX_INLINE wip_v4 wip_v4x_tanh(wip_v4 x) { return wip_vx_tanh4(x); }
WIP_VX_INLINE void wip_v4x_sincos(wip_v4 x, wip_v4 *s, wip_v4 *c) {
  *s = wip_vx_sin4(x); *c = wip_vx_cos4(x);
}
#endif
#endif
"""


def _const(c: float) -> str:
    if math.isnan(c):
        return "NAN"
    if math.isinf(c):
        return "INFINITY" if c > 0 else "-INFINITY"
    return repr(float(c))


def _dense(sp: ca.Sparsity) -> bool:
    return sp.nnz() == sp.numel()


def _instructions(f: ca.Function) -> list[str]:
    """The names (``OP_...``) of ``f``'s instructions, in order, for a plain SXFunction with
    dense inputs and outputs; :class:`Unsupported` otherwise."""
    if not f.is_a("SXFunction"):
        raise Unsupported(f"{f.name()} is not an SXFunction")
    if f.has_free():
        raise Unsupported(f"{f.name()} has free variables")
    for i in range(f.n_in()):
        if not _dense(f.sparsity_in(i)):
            raise Unsupported(f"{f.name()} input {f.name_in(i)} is sparse")
    for i in range(f.n_out()):
        if not _dense(f.sparsity_out(i)):
            raise Unsupported(f"{f.name()} output {f.name_out(i)} is sparse")
    return [_OPS.get(f.instruction_id(k), str(f.instruction_id(k)))
            for k in range(f.n_instructions())]


def source(f: ca.Function, name: str, shared: tuple = (), attributes: str = "",
           in_pointers: bool = False, out_pointers: bool = False) -> str:
    """C of ``static void name(const double *const *arg, double *const *res)``: ``f`` at
    four points (module docstring: layout, ``shared`` inputs); ``attributes`` precede the
    definition (e.g. target clones).  ``in_pointers``: input ``i`` of lane ``l`` is the
    array ``arg[4 i + l]`` (a shared one ``arg[4 i]``), read element by element into the
    lanes -- for points that live in four separate arrays, where copying them lane-major
    first would cost a store and a wider reload of each value; ``out_pointers``: output
    ``j`` of lane ``l`` is written to ``res[4 j + l]``.  Raises :class:`Unsupported`."""
    ops = _instructions(f)
    n = len(ops)
    ins = [list(f.instruction_input(k)) for k in range(n)]
    outs = [list(f.instruction_output(k)) for k in range(n)]
    # src[k]: the instruction that wrote instruction k's first operand (sin and cos of one
    # value are one sincos)
    writer: dict[int, int] = {}
    src = []
    for k, op in enumerate(ops):
        src.append(writer.get(ins[k][0], -1) if ins[k] else -1)
        if op != "OP_OUTPUT":
            writer[outs[k][0]] = k
    nwork = 1 + max(writer) if writer else 0
    trig = {(src[k], op) for k, op in enumerate(ops) if op in ("OP_SIN", "OP_COS")}
    paired = {v for v, op in trig if op == "OP_SIN" and (v, "OP_COS") in trig}
    lines = []
    libm = set()
    done_pairs: set[int] = set()
    # by lane pointers: each lane's input arrays transposed lane-major in 4 x 4 blocks up
    # front (in{i}[el]: element el of every lane), the outputs kept lane-major and
    # transposed back at the end: four vector loads (stores) and eight shuffles per 16
    # values instead of 16 scalar loads and inserts (extracts and stores)
    blocked_in = {i: f.nnz_in(i) for i in range(f.n_in())
                  if in_pointers and i not in shared and f.nnz_in(i) >= LANES}
    blocked_out = {j: f.nnz_out(j) for j in range(f.n_out())
                   if out_pointers and f.nnz_out(j) >= LANES}
    for i, m in blocked_in.items():
        lines.append(f"  wip_v4 in{i}[{m}];")
        for b in range(0, m - LANES + 1, LANES):
            rows = ", ".join(f"*(const wip_v4u *) (arg[{LANES * i + l}] + {b})" for l in range(LANES))
            lines.append(f"  {{ const wip_v4 r[4] = {{{rows}}}; wip_v4_transpose(r, in{i} + {b}); }}")
        for el in range(m - m % LANES, m):
            a = ", ".join(f"arg[{LANES * i + l}][{el}]" for l in range(LANES))
            lines.append(f"  in{i}[{el}] = (wip_v4) {{{a}}};")
    for j, m in blocked_out.items():
        lines.append(f"  wip_v4 out{j}[{m}];")
    for k, op in enumerate(ops):
        i, o = ins[k], outs[k]
        if op == "OP_INPUT":
            arg, el = i
            if arg in blocked_in:
                e = f"in{arg}[{el}]"
            elif in_pointers:
                a = [f"arg[{LANES * arg + (0 if arg in shared else l)}][{el}]" for l in range(LANES)]
                e = f"(wip_v4) {{{', '.join(a)}}}"
            elif arg in shared:
                e = f"wip_v4_splat(arg[{arg}][{el}])"
            else:
                e = f"*(const wip_v4u *) (arg[{arg}] + {LANES * el})"
        elif op == "OP_OUTPUT":
            dst, el = o
            if dst in blocked_out:
                lines.append(f"  out{dst}[{el}] = w{i[0]};")
            elif out_pointers:
                lines.extend(f"  res[{LANES * dst + l}][{el}] = w{i[0]}[{l}];" for l in range(LANES))
            else:
                lines.append(f"  *(wip_v4u *) (res[{dst}] + {LANES * el}) = w{i[0]};")
            continue
        elif op == "OP_CONST":
            e = f"wip_v4_splat({_const(f.instruction_constant(k))})"
        elif op in ("OP_SIN", "OP_COS") and src[k] in paired:
            v = src[k]
            if v not in done_pairs:
                lines.append(f"  wip_v4 s{v}, c{v};")
                lines.append(f"  wip_v4_sincos(w{i[0]}, &s{v}, &c{v});")
                done_pairs.add(v)
            e = f"{'s' if op == 'OP_SIN' else 'c'}{v}"
        elif op in TEMPLATES:
            if op in UNARY_LIBM or op in BINARY_LIBM:
                libm.add((UNARY_LIBM.get(op) or BINARY_LIBM[op], 1 if op in UNARY_LIBM else 2))
            e = TEMPLATES[op].format(*(f"w{j}" for j in i[:2]))
        else:
            raise Unsupported(f"{f.name()}: operation {op} at instruction {k}")
        lines.append(f"  w{o[0]} = {e};")
    for j, m in blocked_out.items():
        for b in range(0, m - LANES + 1, LANES):
            lines.append(f"  {{ wip_v4 r[4]; wip_v4_transpose(out{j} + {b}, r); "
                         + " ".join(f"*(wip_v4u *) (res[{LANES * j + l}] + {b}) = r[{l}];"
                                    for l in range(LANES)) + " }")
        for el in range(m - m % LANES, m):
            lines.extend(f"  res[{LANES * j + l}][{el}] = out{j}[{el}][{l}];" for l in range(LANES))
    helpers = "".join(f"#ifndef WIP_V4_HAVE_{fn}\n#define WIP_V4_HAVE_{fn}\n"
                      f"WIP_V4_{'UNARY' if arity == 1 else 'BINARY'}({fn})\n#endif\n"
                      for fn, arity in sorted(libm))
    sig = ", ".join(f"{f.name_in(i)}[{f.nnz_in(i)}]" for i in range(f.n_in()))
    sig_out = ", ".join(f"{f.name_out(i)}[{f.nnz_out(i)}]" for i in range(f.n_out()))
    decl = ", ".join(f"w{j}" for j in range(nwork)) if nwork else ""
    layout = (f"inputs {'by lane pointers' if in_pointers else 'lane-major'} (shared "
              f"{sorted(shared)}), outputs {'by lane pointers' if out_pointers else 'lane-major'}")
    head = (f"/* {name}: {f.name()}:({sig})->({sig_out}) at {LANES} points (wipcas.sim."
            f"integrators.lanes_c); {layout} */\n")
    body = "\n".join(lines)
    return (PRELUDE + helpers + head
            + f"{attributes}static void {name}(const double *const *arg, double *const *res) {{\n"
            + (f"  wip_v4 {decl};\n" if decl else "") + body + "\n}\n")


#: the libm functions :func:`grouped_source` evaluates four values per call (libmvec's
#: AVX2 functions through ``wip_vx_*4``, dopri5_c.PREAMBLE)
GROUPED = {"OP_SIN": "sin", "OP_COS": "cos", "OP_EXP": "exp", "OP_TANH": "tanh"}
#: CasADi's scalar C of every other operation :func:`grouped_source` prints (``casadi_sq``
#: is x*x, ``casadi_sign`` written out, fmin and fmax through WIP_FMIN/WIP_FMAX)
SCALAR = {
    "OP_ASSIGN": "{0}", "OP_ADD": "{0}+{1}", "OP_SUB": "{0}-{1}", "OP_MUL": "{0}*{1}",
    "OP_DIV": "{0}/{1}", "OP_NEG": "-{0}", "OP_TWICE": "2.*{0}", "OP_SQ": "{0}*{0}",
    "OP_INV": "1./{0}", "OP_FABS": "fabs({0})",
    "OP_SIGN": "({0}<0 ? -1 : {0}>0 ? 1 : {0})", "OP_FMIN": "WIP_FMIN({0},{1})",
    "OP_FMAX": "WIP_FMAX({0},{1})", "OP_LT": "{0}<{1}", "OP_LE": "{0}<={1}",
    "OP_EQ": "{0}=={1}", "OP_NE": "{0}!={1}", "OP_NOT": "!{0}", "OP_AND": "{0}&&{1}",
    "OP_OR": "{0}||{1}", "OP_IF_ELSE_ZERO": "{0}?{1}:0", "OP_POW": "pow({0},{1})",
    "OP_CONSTPOW": "pow({0},{1})", "OP_SQRT": "sqrt({0})"}
#: operations with one operand (the rest of SCALAR has two)
_ARITY1 = {"OP_ASSIGN", "OP_NEG", "OP_TWICE", "OP_SQ", "OP_INV", "OP_FABS", "OP_SIGN",
           "OP_NOT", "OP_SQRT", "OP_OUTPUT", *GROUPED}


def grouped_source(f: ca.Function) -> str:
    """The body (``{`` to ``}``) of CasADi's scalar C function of ``f`` -- the same
    signature and arguments (``arg``, ``res``; inputs read direct, as
    :func:`~wipcas.sim.integrators.dopri5.given_inputs` has them) -- with its sin, cos,
    exp and tanh four values per call: each operation is printed as CasADi's C prints it
    (one value per instruction, SSA), in CasADi's order, except that a call of one of
    :data:`GROUPED` waits until no other operation can go on; then the calls that are ready
    go out in fours, one vector call each (``wip_vx_sin4``, ...; unused lanes repeat a
    value).  libmvec gives each lane its own value's result, so every output is the number
    the function gives with one call per value.  For the AVX2 copy of the dopri5 library
    (``WIP_VX``).  Raises :class:`Unsupported` for another operation or sparse data."""
    ops = _instructions(f)
    n = len(ops)
    writer: dict[int, int] = {}
    deps: list[list[int]] = []          # deps[k]: the instructions whose values k reads
    for k, op in enumerate(ops):
        i = list(f.instruction_input(k))
        if op in ("OP_INPUT", "OP_CONST"):
            deps.append([])
        else:
            deps.append([writer[j] for j in i[:1 if op in _ARITY1 else 2]])
        if op != "OP_OUTPUT":
            writer[f.instruction_output(k)[0]] = k
    lines: list[str] = []
    done = [False] * n

    def value(k):
        return f"v{k}"

    def emit(k):
        op = ops[k]
        if op == "OP_INPUT":
            arg, el = f.instruction_input(k)
            lines.append(f"  v{k}=arg[{arg}][{el}];")
        elif op == "OP_OUTPUT":
            dst, el = f.instruction_output(k)
            lines.append(f"  if (res[{dst}]!=0) res[{dst}][{el}]=v{deps[k][0]};")
        elif op == "OP_CONST":
            lines.append(f"  v{k}={_const(f.instruction_constant(k))};")
        elif op in SCALAR:
            lines.append(f"  v{k}=" + SCALAR[op].format(*(value(j) for j in deps[k])) + ";")
        else:
            raise Unsupported(f"{f.name()}: operation {op} at instruction {k}")
        done[k] = True

    pending = list(range(n))
    while pending:
        waiting = []
        for k in pending:               # everything that can go on, in CasADi's order
            if all(done[j] for j in deps[k]) and ops[k] not in GROUPED:
                emit(k)
            else:
                waiting.append(k)
        ready: dict[str, list[int]] = {}
        for k in waiting:
            if ops[k] in GROUPED and all(done[j] for j in deps[k]):
                ready.setdefault(GROUPED[ops[k]], []).append(k)
        if not ready and waiting:
            raise Unsupported(f"{f.name()}: instruction {waiting[0]} never becomes ready")
        for fn, ks in ready.items():
            for g in range(0, len(ks), LANES):
                part = ks[g:g + LANES]
                xs = [value(deps[k][0]) for k in part]
                xs += [xs[-1]] * (LANES - len(xs))
                lines.append(f"  {{ wip_vx4 x={{{', '.join(xs)}}}, r=wip_vx_{fn}4(x); "
                             + " ".join(f"v{k}=r[{l}];" for l, k in enumerate(part)) + " }")
                for k in part:
                    done[k] = True
        pending = [k for k in waiting if not done[k]]
    decl = [f"v{k}" for k in range(n) if ops[k] != "OP_OUTPUT"]
    return ("{\n" + (f"  casadi_real {', '.join(decl)};\n" if decl else "")
            + "\n".join(lines) + "\n  return 0;\n}\n")

