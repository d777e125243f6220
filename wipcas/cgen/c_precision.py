"""Single-precision (``float``) post-processing of CasADi-generated C.

Why this module exists
======================
``casadi.CodeGenerator`` (checked against CasADi 3.8.2) has *no* option for
single-precision math.  The relevant options are:

``casadi_real``  ('double')
    Only changes ``#define casadi_real float``.  The body still calls the
    *double* libm (``sin``, ``cos``, ``exp``, ``sqrt``, ``pow``, ``fmax`` inside
    ``casadi_fmax`` ...) and writes every constant as a double literal
    (``1.0000000000000001e-01``, ``1.``, ``(2.*a2)``).  So every ``sin(a0)``
    promotes ``a0`` to double, calls the double routine and converts back:
    on a Cortex-M4F (single-precision FPU only) that is software-emulated
    double arithmetic (``__aeabi_dmul`` ...) plus the large double libm, and
    ``-Wdouble-promotion`` / ``-Wfloat-conversion`` reject the file.
``casadi_int`` ('casadi_int' -> long long int)
    Use ``'int'`` on 32-bit MCUs.
``with_header``
    Also write ``<name>.h`` with prototypes and ``<name>_SZ_ARG/RES/IW/W``.
``infinity`` / ``nan`` / ``real_min``
    Text used for ``casadi_inf`` ('INFINITY'), ``casadi_nan`` ('NAN') and
    ``casadi_real_min``.  ``INFINITY``/``NAN`` are ``float`` constants in C99,
    so they are fine; ``real_min`` is set to a float literal below.
the others
    ``with_mem``, ``with_export`` (default True), ``with_import``, ``main``,
    ``mex``, ``cpp``, ``codegen_scalars``, ``avoid_stack``, ``indent``,
    ``prefix``, ``static_aux``, ``inline_aux``, ``unroll_args``,
    ``force_canonical``, ``max_declarations_per_line``,
    ``max_initializer_elements_per_line``, ``thread_safe``, ``l1_blas``,
    ``with_sfunction``, ``verbose``, ``verbose_runtime``, ``include_math``,
    ``dump_dir_prefix``/``dump_dir_suffix``: none of them changes the arithmetic precision.  (``main=True`` and
    ``verbose_runtime`` pull in stdio/``printf`` and must stay off for the MCU.)

Neither ``gcc -fsingle-precision-constant`` (literals only, GCC-specific,
leaves ``sin`` calls) nor ``#include <tgmath.h>`` (calls only, leaves double
literals, depends on the compiler's type-generic machinery) fixes both, and
both make the object's precision depend on build flags instead of the source.
Hence a source-to-source rewrite whose output is genuinely single precision
under *any* C99 compiler and any flags.

What :func:`to_single_precision` rewrites
=========================================
The source is tokenised (comments, string/char literals, preprocessing
numbers, identifiers, punctuation; comments and strings are copied verbatim).

1. **Math calls.**  An identifier token that names a C99 ``<math.h>`` double
   function (:data:`DOUBLE_TO_FLOAT`) *and is immediately followed by* ``(``
   is replaced by its ``f`` counterpart (``sin`` -> ``sinf``, ``fmax`` ->
   ``fmaxf``, ``pow`` -> ``powf``, ``atan2`` -> ``atan2f`` ...).  Matching is
   on whole tokens, so ``casadi_fabs``, ``sinh_x`` or ``a_sin`` are never
   touched, and ``CASADI_PREFIX(fabs)`` (token pasting, not a call) is left
   alone.  This includes the calls inside CasADi's aux helpers (``fmax`` in
   ``casadi_fmax``, ``log1p`` in ``casadi_log1p`` ...), both in the C99 branch
   and in the dead pre-C99 ``#if`` branch.
2. **Floating literals.**  Every floating constant without a suffix
   (``1.5000000000000000e+00``, ``1.``, ``0.``, ``2.`` in ``(2.*a2)``,
   ``1e-3``) is rounded to the nearest IEEE single and re-printed as
   ``%.7e`` (8 significant digits) when that reproduces the same float, else
   ``%.8e`` (9 digits, always exact), with suffix ``f``:
   ``1.0000000000000000e+00`` -> ``1.0000000e+00f``,
   ``1.0000000000000001e-01`` -> ``1.0000000e-01f``.  The value is exactly
   ``(float)<double literal>``, i.e. what the compiler would have done
   implicitly.  Literals already suffixed ``f``/``F`` are kept.  Integer
   literals (indices, sizes, ``-1``/``1`` in ``casadi_sign``, ``0`` in
   ``arg[0]? arg[0][0] : 0``) are *kept*: int -> float is exact for these and
   never involves double.
3. **Checks, each raising** :class:`SinglePrecisionError` **with line number:**
   a call (outside ``#`` directives) to an identifier that is neither a known
   libm function, nor a function/macro declared in the file, nor in
   ``extra_functions`` (i.e. an unknown math function: the rewrite would
   otherwise silently leave a double call behind; libm calls inside ``#define``
   bodies are renamed like any other); a libm double name used without a call (e.g. as a function
   pointer); any remaining ``double`` keyword (``casadi_to_double``, ``printf``
   helpers ...); ``long double``-suffixed (``L``) or hexadecimal floating
   literals; a finite literal that overflows float, or a non-zero literal that
   becomes 0/subnormal in float; a file not generated with
   ``casadi_real='float'``.

The transformation is a pure function of its input (deterministic, idempotent:
running it on its own output returns the output unchanged).

Use :func:`generate_c` to code-generate and convert in one step, and
:data:`CODEGEN_OPTIONS_FLOAT` / :data:`CODEGEN_OPTIONS_DOUBLE` for the options.
"""
from __future__ import annotations

import re
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

__all__ = [
    "CODEGEN_OPTIONS_DOUBLE",
    "CODEGEN_OPTIONS_FLOAT",
    "DOUBLE_TO_FLOAT",
    "FLOAT_MATH_FUNCTIONS",
    "LIBM_FLOAT_SYMBOLS",
    "SinglePrecisionError",
    "codegen_options",
    "double_math_calls",
    "float_literal",
    "generate_c",
    "to_single_precision",
    "undefined_symbols",
]

# --------------------------------------------------------------------------
# CodeGenerator options
# --------------------------------------------------------------------------
_COMMON_OPTIONS = {
    "casadi_int": "int",       # 32-bit indices on the MCU (default: long long int)
    "with_header": True,        # <name>.h with prototypes and *_SZ_* macros
    "with_export": False,       # no CASADI_SYMBOL_EXPORT/dllexport noise
    "main": False,              # main() would need stdio
    "verbose_runtime": False,   # would need printf
    "mex": False,
    "with_mem": False,
}

#: Options for the double-precision (host/reference) C file.
CODEGEN_OPTIONS_DOUBLE: dict = {**_COMMON_OPTIONS, "casadi_real": "double"}

#: Options for the file fed to :func:`to_single_precision`.  ``real_min`` is
#: given as a float literal (FLT_MIN) because the default is DBL_MIN-like,
#: which underflows in float.
CODEGEN_OPTIONS_FLOAT: dict = {
    **_COMMON_OPTIONS,
    "casadi_real": "float",
    "real_min": "1.17549435e-38f",
}


def codegen_options(precision: str = "single", **overrides) -> dict:
    """CodeGenerator options for ``precision`` in {'single', 'double'}."""
    if precision in ("single", "float"):
        base = CODEGEN_OPTIONS_FLOAT
    elif precision == "double":
        base = CODEGEN_OPTIONS_DOUBLE
    else:
        raise ValueError(f"precision must be 'single' or 'double', not {precision!r}")
    return {**base, **overrides}


# --------------------------------------------------------------------------
# libm tables
# --------------------------------------------------------------------------
_C99_DOUBLE_MATH = """
acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh
exp exp2 expm1 frexp ilogb ldexp log log10 log1p log2 logb modf scalbn scalbln
cbrt fabs hypot pow sqrt erf erfc lgamma tgamma ceil floor nearbyint rint
lrint llrint round lround llround trunc fmod remainder remquo copysign nan
nextafter nexttoward fdim fmax fmin fma
""".split()

#: double libm name -> float libm name
DOUBLE_TO_FLOAT: dict[str, str] = {name: name + "f" for name in _C99_DOUBLE_MATH}

#: the float libm functions (what a converted file may call)
FLOAT_MATH_FUNCTIONS: frozenset[str] = frozenset(DOUBLE_TO_FLOAT.values())

#: symbols an object compiled from a converted file may leave undefined:
#: float libm, plus what compilers synthesise from it (sinf+cosf -> sincosf).
LIBM_FLOAT_SYMBOLS: frozenset[str] = FLOAT_MATH_FUNCTIONS | {"sincosf", "exp10f"}

_LONG_DOUBLE_MATH = frozenset(name + "l" for name in _C99_DOUBLE_MATH)

# identifiers that look like calls but are not
_CALL_KEYWORDS = frozenset(
    "if for while switch return sizeof do else case defined "
    "_Alignof __attribute__ __declspec __typeof__ typeof".split()
)
# tokens after which `name(` is a declaration/definition, not a call
_TYPE_WORDS = frozenset(
    "void char short int long float double signed unsigned const static inline "
    "extern volatile restrict _Bool casadi_real casadi_int CASADI_SYMBOL_EXPORT "
    "real_T int_T size_t".split()
)


class SinglePrecisionError(ValueError):
    """Raised when a file cannot be turned into genuine single precision."""


# --------------------------------------------------------------------------
# Tokeniser
# --------------------------------------------------------------------------
_TOKEN_RE = re.compile(
    r"""
    (?P<comment>/\*.*?\*/|//[^\n]*)
  | (?P<string>"(?:\\.|[^"\\\n])*"|'(?:\\.|[^'\\\n])*')
  | (?P<number>\.?[0-9](?:[eEpP][+-]|[0-9A-Za-z_.])*)      # C99 pp-number
  | (?P<ident>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<newline>\n)
  | (?P<space>[ \t\r\f\v]+|\\\n)
  | (?P<punct>.)
    """,
    re.VERBOSE | re.DOTALL,
)


@dataclass
class _Tok:
    kind: str
    text: str
    line: int
    directive: bool  # inside a preprocessor directive line


def _tokenize(src: str) -> list[_Tok]:
    toks: list[_Tok] = []
    line = 1
    at_line_start = True
    in_directive = False
    pos = 0
    n = len(src)
    while pos < n:
        m = _TOKEN_RE.match(src, pos)
        if m is None:  # pragma: no cover - the regex matches any char
            raise SinglePrecisionError(f"line {line}: cannot tokenise")
        kind = m.lastgroup
        text = m.group()
        if kind == "punct" and text == "/" and src.startswith("/*", pos):
            raise SinglePrecisionError(f"line {line}: unterminated comment")
        if kind == "newline":
            in_directive = False
            at_line_start = True
        elif kind not in ("space", "comment"):
            if at_line_start and kind == "punct" and text == "#":
                in_directive = True
            at_line_start = False
        toks.append(_Tok(kind, text, line, in_directive))
        line += text.count("\n")
        pos = m.end()
    return toks


def _significant(toks: list[_Tok]) -> list[int]:
    return [i for i, t in enumerate(toks) if t.kind not in ("space", "newline", "comment")]


# --------------------------------------------------------------------------
# Literals
# --------------------------------------------------------------------------
_FLOAT_LIT_RE = re.compile(
    r"^(?:(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[0-9]+[eE][+-]?[0-9]+)([fFlL]?)$"
)
_INT_LIT_RE = re.compile(r"^(?:0[xX][0-9A-Fa-f]+|[0-9]+)(?:[uU]?[lL]{0,2}|[lL]{1,2}[uU])$")
_FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_FLT_MIN = 1.1754943508222875e-38


def _to_f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def float_literal(value: float) -> str:
    """C literal (with ``f``) denoting exactly ``(float)value``.

    ``%.7e`` if that round-trips to the same float, else ``%.8e``.
    Raises :class:`SinglePrecisionError` on overflow or flush to zero/subnormal.
    """
    if value != value or value in (float("inf"), float("-inf")):
        raise SinglePrecisionError(f"non-finite literal {value!r}")
    if abs(value) > _FLT_MAX:
        # struct.pack raises OverflowError for these, be explicit
        raise SinglePrecisionError(f"literal {value!r} overflows float (FLT_MAX={_FLT_MAX:.8e})")
    f = _to_f32(value)
    if f in (float("inf"), float("-inf")):  # pragma: no cover - rounding up to inf
        raise SinglePrecisionError(f"literal {value!r} overflows float")
    if value != 0.0 and abs(f) < _FLT_MIN:
        raise SinglePrecisionError(
            f"literal {value!r} is zero or subnormal in float (|x| < FLT_MIN)"
        )
    for digits in (7, 8):
        text = f"{f:.{digits}e}"
        if _to_f32(float(text)) == f:
            return text + "f"
    raise AssertionError("9 significant digits always round-trip a float")  # pragma: no cover


def _convert_number(text: str, line: int) -> str:
    m = _FLOAT_LIT_RE.match(text)
    if m is None:
        if _INT_LIT_RE.match(text):
            return text  # integer literal: exact in float, no double involved
        if text[:2].lower() == "0x" and ("p" in text.lower()):
            raise SinglePrecisionError(f"line {line}: hexadecimal float literal {text!r} not supported")
        raise SinglePrecisionError(f"line {line}: unrecognised numeric literal {text!r}")
    suffix = m.group(1)
    if suffix in ("f", "F"):
        return text
    if suffix in ("l", "L"):
        raise SinglePrecisionError(f"line {line}: long double literal {text!r}")
    try:
        return float_literal(float(text))
    except SinglePrecisionError as exc:
        raise SinglePrecisionError(f"line {line}: {exc}") from None


# --------------------------------------------------------------------------
# Declarations
# --------------------------------------------------------------------------
def _declared_names(toks: list[_Tok], sig: list[int]) -> set[str]:
    """Functions and macros declared/defined in the file."""
    names: set[str] = set()
    for k, i in enumerate(sig):
        t = toks[i]
        if t.kind != "ident":
            continue
        prev = toks[sig[k - 1]].text if k >= 1 else ""
        prev2 = toks[sig[k - 2]].text if k >= 2 else ""
        nxt = toks[sig[k + 1]].text if k + 1 < len(sig) else ""
        if t.directive and prev == "define":
            names.add(t.text)  # #define NAME / #define NAME(args)
        elif nxt == "(" and (prev in _TYPE_WORDS or (prev == "*" and prev2 in _TYPE_WORDS)):
            names.add(t.text)
    return names


# --------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------
def to_single_precision(c_source: str, extra_functions: Iterable[str] = ()) -> str:
    """Rewrite a CasADi ``casadi_real='float'`` C file into genuine single precision.

    ``extra_functions``: names of external functions (e.g. ``add_external``)
    that the file may call without declaring them.  See the module docstring
    for the exact rules.
    """
    toks = _tokenize(c_source)
    sig = _significant(toks)
    declared = _declared_names(toks, sig) | set(extra_functions)
    _check_float_real(toks, sig)          # the input must be a float file
    out = [t.text for t in toks]
    for k, i in enumerate(sig):
        t = toks[i]
        if t.kind == "number":
            out[i] = _convert_directive_number(t) if t.directive else _convert_number(t.text, t.line)
        elif t.kind == "ident":
            out[i] = _convert_ident(toks, sig, k, declared, c_source)
    return "".join(out)


def _check_float_real(toks: list[_Tok], sig: list[int]) -> None:
    """SinglePrecisionError unless the file has ``#define casadi_real float`` (on one line)."""
    has_float_real = False
    for k, i in enumerate(sig[:-2]):
        if (
            toks[i].directive
            and toks[i].text == "define"
            and toks[sig[k + 1]].text == "casadi_real"
        ):
            if toks[sig[k + 2]].text != "float" or toks[sig[k + 2]].line != toks[i].line:
                raise SinglePrecisionError(
                    f"line {toks[i].line}: casadi_real is not float; generate with "
                    "casadi_real='float' (see CODEGEN_OPTIONS_FLOAT)"
                )
            has_float_real = True
    if not has_float_real:
        raise SinglePrecisionError(
            "no '#define casadi_real float' found: not a CasADi file generated with "
            "casadi_real='float'"
        )


def _convert_ident(toks: list[_Tok], sig: list[int], k: int, declared: set[str],
                   c_source: str) -> str:
    """The single-precision text of identifier ``toks[sig[k]]``: a double libm call
    becomes its float twin; ``double``, an unknown call or a libm name used without a call
    is a SinglePrecisionError; anything else is unchanged."""
    t = toks[sig[k]]
    name = t.text
    prev = toks[sig[k - 1]].text if k >= 1 else ""
    nxt = toks[sig[k + 1]].text if k + 1 < len(sig) else ""
    if name == "double":
        raise SinglePrecisionError(
            f"line {t.line}: 'double' in the generated code "
            f"({_line_text(c_source, t.line).strip()!r}): the file is not pure float "
            "(printing/main helpers are not supported)"
        )
    is_call = nxt == "(" and prev not in (".", "->")
    if name in DOUBLE_TO_FLOAT:
        return _convert_libm_name(t, is_call, prev, declared)
    if is_call and not t.directive:
        _check_call(t, declared, c_source)
    return name


def _convert_libm_name(t: _Tok, is_call: bool, prev: str, declared: set[str]) -> str:
    """A double libm name (``sin``, ``pow`` ...): its float twin when called."""
    name = t.text
    if is_call:
        if name in declared:
            raise SinglePrecisionError(
                f"line {t.line}: the file declares its own {name!r}"
            )
        return DOUBLE_TO_FLOAT[name]
    if not t.directive and prev not in (".", "->"):
        raise SinglePrecisionError(
            f"line {t.line}: libm function {name!r} used without a call "
            "(function pointer?): cannot convert safely"
        )
    return name


def _check_call(t: _Tok, declared: set[str], c_source: str) -> None:
    """A call outside directives must be to a float libm function, a C keyword that
    looks like a call, or a function the file declares (or ``extra_functions``)."""
    name = t.text
    if name in FLOAT_MATH_FUNCTIONS or name in _CALL_KEYWORDS or name in declared:
        return
    if name in _LONG_DOUBLE_MATH:
        raise SinglePrecisionError(f"line {t.line}: long double math function {name!r}")
    raise SinglePrecisionError(
        f"line {t.line}: call to unknown function {name!r} "
        f"({_line_text(c_source, t.line).strip()!r}); not a known C99 libm "
        "function and not declared in the file.  Add it to DOUBLE_TO_FLOAT if "
        "it is a math function, or pass it in extra_functions if it is an "
        "external float function."
    )


def _convert_directive_number(t: _Tok) -> str:
    # numbers in directives: #if __STDC_VERSION__ < 199901L stays; floating
    # literals in #define bodies (e.g. casadi_real_min) are converted.
    if _FLOAT_LIT_RE.match(t.text):
        return _convert_number(t.text, t.line)
    return t.text


def _line_text(src: str, line: int) -> str:
    lines = src.splitlines()
    return lines[line - 1] if 0 < line <= len(lines) else ""


def double_math_calls(c_source: str) -> list[tuple[int, str]]:
    """(line, name) of every call to a double libm function (comments/strings ignored)."""
    toks = _tokenize(c_source)
    sig = _significant(toks)
    found = []
    for k, i in enumerate(sig[:-1]):
        t = toks[i]
        prev = toks[sig[k - 1]].text if k else ""
        if (
            t.kind == "ident"
            and t.text in DOUBLE_TO_FLOAT
            and toks[sig[k + 1]].text == "("
            and prev not in (".", "->")
        ):
            found.append((t.line, t.text))
    return found


def iter_double_literals(c_source: str) -> Iterator[tuple[int, str]]:
    """(line, text) of every unsuffixed floating literal outside comments/strings."""
    for t in _tokenize(c_source):
        if t.kind == "number":
            m = _FLOAT_LIT_RE.match(t.text)
            if m and m.group(1) not in ("f", "F"):
                yield t.line, t.text


def generate_c(
    functions,
    name: str,
    outdir: str | Path,
    precision: str = "single",
    extra_functions: Iterable[str] = (),
    **options,
) -> tuple[Path, Path]:
    """Code-generate CasADi ``functions`` into ``outdir/<name>.c`` and ``.h``.

    For ``precision='single'`` the C file is passed through
    :func:`to_single_precision`.  Returns (c_path, h_path).
    """
    import casadi as ca

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    if isinstance(functions, ca.Function):
        functions = [functions]
    for f in functions:
        _require_dense(f)
    cg = ca.CodeGenerator(name, codegen_options(precision, **options))
    for f in functions:
        cg.add(f)
    prefix = str(outdir) + "/"
    cg.generate(prefix)
    c_path = outdir / f"{name}.c"
    h_path = outdir / f"{name}.h"
    if precision in ("single", "float"):
        c_path.write_text(to_single_precision(c_path.read_text(), extra_functions))
    return c_path, h_path


def _require_dense(f) -> None:
    """Refuse a Function with a sparse input or output: its generated C reads and writes
    only the structural nonzeros, packed, while every caller of wipcas's C (the firmware,
    the SIL drivers, a user's code) indexes the vectors densely."""
    for kind, n, nnz, numel, name in (
            [("input", i, f.nnz_in(i), f.numel_in(i), f.name_in(i)) for i in range(f.n_in())]
            + [("output", i, f.nnz_out(i), f.numel_out(i), f.name_out(i))
               for i in range(f.n_out())]):
        if nnz != numel:
            raise ValueError(f"{f.name()}: {kind} {n} ({name!r}) is sparse ({nnz} of {numel} "
                             "entries structural); generate C only from dense Functions "
                             "(casadi.densify)")


def undefined_symbols(obj: str | Path, nm: str = "nm") -> set[str]:
    """Undefined symbols of an object file (``nm -u``)."""
    res = subprocess.run([nm, "-u", str(obj)], check=True, capture_output=True, text=True)
    syms = set()
    for line in res.stdout.splitlines():
        parts = line.split()
        if parts:
            syms.add(parts[-1].split("@")[0])
    return syms
