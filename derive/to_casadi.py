"""SymPy -> CasADi SX translation (deterministic, with common-subexpression elimination).

Only the operations the WIP model needs are supported; anything else raises,
so a new construct can never be translated silently wrong.
"""
import casadi as ca
import sympy as sp

_UNARY = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.exp: ca.exp,
          sp.tanh: ca.tanh, sp.Abs: ca.fabs, sp.sqrt: ca.sqrt}


def _ipow(b, n):
    """b**n for integer n by repeated squaring (CasADi turns b**2 into sq(b))."""
    if n < 0:
        return 1 / _ipow(b, -n)
    if n == 0:
        return ca.SX(1)
    if n == 1:
        return b
    half = _ipow(b, n // 2)
    sq = half**2
    return sq * b if n % 2 else sq


def _conv(e, env):
    if e in env:
        return env[e]
    if e.is_Symbol:
        raise KeyError(f"symbol {e} has no CasADi counterpart")
    if e.is_Number:
        return ca.SX(float(e))
    if e.is_Add:
        terms = [_conv(a, env) for a in e.args]
        out = terms[0]
        for a in terms[1:]:
            out = out + a
        return out
    if e.is_Mul:
        factors = [_conv(a, env) for a in e.args]
        out = factors[0]
        for a in factors[1:]:
            out = out * a
        return out
    if e.is_Pow:
        b, x = e.args
        if x.is_Integer:
            return _ipow(_conv(b, env), int(x))
        if x == sp.Rational(1, 2):
            return ca.sqrt(_conv(b, env))
        if x == -sp.Rational(1, 2):
            return 1 / ca.sqrt(_conv(b, env))
        return ca.power(_conv(b, env), _conv(x, env))
    fn = _UNARY.get(type(e))
    if fn is not None:
        return fn(_conv(e.args[0], env))
    raise NotImplementedError(f"cannot translate {type(e).__name__}: {e}")


def to_casadi(exprs, symbol_map):
    """Translate a list of SymPy expressions; symbol_map maps SymPy symbols to SX."""
    replacements, reduced = sp.cse(list(exprs), order="canonical")
    env = dict(symbol_map)
    for sym, sub in replacements:
        env[sym] = _conv(sub, env)
    return [_conv(e, env) for e in reduced]
