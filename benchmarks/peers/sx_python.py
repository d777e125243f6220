"""CasADi SX Function -> straight-line Python source (for numba), by walking its algorithm.

The peer must compute exactly wipcas's closed loop, so nothing is retyped from the paper:
each instruction of the SX algorithm (``Function.instruction_id/input/output/constant``)
becomes one assignment to a local ``w<i>`` (CasADi's work-vector slot), inputs are read
from the argument arrays by nonzero index and outputs written into ``out``.  The operations
are CasADi's C semantics for finite arguments (``sign``, ``if_else_zero``, ``fmin``/``fmax``).
"""
from __future__ import annotations

import math

import casadi as ca

_BIN = {ca.OP_ADD: "({a} + {b})", ca.OP_SUB: "({a} - {b})", ca.OP_MUL: "({a} * {b})",
        ca.OP_DIV: "({a} / {b})", ca.OP_POW: "({a} ** {b})", ca.OP_CONSTPOW: "({a} ** {b})",
        ca.OP_FMIN: "min({a}, {b})", ca.OP_FMAX: "max({a}, {b})",
        ca.OP_LT: "(1.0 if {a} < {b} else 0.0)", ca.OP_LE: "(1.0 if {a} <= {b} else 0.0)",
        ca.OP_EQ: "(1.0 if {a} == {b} else 0.0)", ca.OP_NE: "(1.0 if {a} != {b} else 0.0)",
        ca.OP_AND: "(1.0 if ({a} != 0.0 and {b} != 0.0) else 0.0)",
        ca.OP_OR: "(1.0 if ({a} != 0.0 or {b} != 0.0) else 0.0)",
        ca.OP_IF_ELSE_ZERO: "({b} if {a} != 0.0 else 0.0)",
        ca.OP_ATAN2: "math.atan2({a}, {b})", ca.OP_COPYSIGN: "math.copysign({a}, {b})",
        ca.OP_HYPOT: "math.hypot({a}, {b})", ca.OP_FMOD: "math.fmod({a}, {b})"}
_UN = {ca.OP_NEG: "(-{a})", ca.OP_SQ: "({a} * {a})", ca.OP_TWICE: "(2.0 * {a})",
       ca.OP_INV: "(1.0 / {a})", ca.OP_ASSIGN: "{a}", ca.OP_FABS: "abs({a})",
       ca.OP_SIGN: "(-1.0 if {a} < 0.0 else (1.0 if {a} > 0.0 else {a}))",
       ca.OP_NOT: "(1.0 if {a} == 0.0 else 0.0)",
       ca.OP_EXP: "math.exp({a})", ca.OP_LOG: "math.log({a})", ca.OP_SQRT: "math.sqrt({a})",
       ca.OP_SIN: "math.sin({a})", ca.OP_COS: "math.cos({a})", ca.OP_TAN: "math.tan({a})",
       ca.OP_ASIN: "math.asin({a})", ca.OP_ACOS: "math.acos({a})", ca.OP_ATAN: "math.atan({a})",
       ca.OP_SINH: "math.sinh({a})", ca.OP_COSH: "math.cosh({a})", ca.OP_TANH: "math.tanh({a})",
       ca.OP_FLOOR: "math.floor({a})", ca.OP_CEIL: "math.ceil({a})", ca.OP_ERF: "math.erf({a})"}


def _const(v: float) -> str:
    if math.isnan(v):
        return "math.nan"
    if math.isinf(v):
        return "math.inf" if v > 0 else "(-math.inf)"
    return repr(v)


def python_source(f: ca.Function, name: str) -> str:
    """``def name(arg0, ..., argk, out):`` computing output 0 of the SX Function ``f``
    (dense vector inputs and output) into ``out``."""
    if not f.is_a("SXFunction"):
        raise TypeError(f"{f.name()}: an SX Function is needed (got {f.class_name()})")
    if f.n_out() != 1:
        raise ValueError(f"{f.name()}: one output expected, got {f.n_out()}")
    args = [f"a{i}" for i in range(f.n_in())]
    lines = [f"def {name}({', '.join(args)}, out):",
             f'    """Generated from CasADi Function {f.name()} ({f.n_instructions()} '
             'instructions) by benchmarks/peers/sx_python.py."""']
    scalar = {i for i in range(f.n_in()) if f.nnz_in(i) == 1 and f.size1_in(i) == 1}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        i, o = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            src = f"a{i[0]}" if i[0] in scalar else f"a{i[0]}[{i[1]}]"
            lines.append(f"    w{o[0]} = {src}")
        elif op == ca.OP_OUTPUT:
            lines.append(f"    out[{o[1]}] = w{i[0]}")
        elif op == ca.OP_CONST:
            lines.append(f"    w{o[0]} = {_const(float(f.instruction_constant(k)))}")
        elif op in _BIN:
            lines.append(f"    w{o[0]} = " + _BIN[op].format(a=f"w{i[0]}", b=f"w{i[1]}"))
        elif op in _UN:
            lines.append(f"    w{o[0]} = " + _UN[op].format(a=f"w{i[0]}"))
        else:
            raise NotImplementedError(f"{f.name()}: CasADi operation {op} at instruction {k}")
    return "\n".join(lines) + "\n"
