"""General fuzzy logic system of Yue et al. (2015), Section 4.2, eqs (28)-(31).

Inputs ``x_1 .. x_n``; input ``i`` has ``p_i`` Gaussian fuzzy sets

    mu_i^l(x_i) = exp(-((x_i - c_i^l) / sigma_i^l)^2),      l = 1 .. p_i,

the rule base (28) has ``prod_i p_i`` rules, and with singleton fuzzifier,
product inference and centre-average defuzzifier the output is (29)

    f(x | theta) = sum_rules theta_r prod_i mu_i^{l_i}(x_i) / sum_rules prod_i mu_i^{l_i}(x_i)
                 = theta^T xi(x)                                             (30)

with the fuzzy basis functions xi(x) of (31).  Rules are ordered
lexicographically over ``(l_1, ..., l_n)`` with ``l_1`` varying slowest, so
``xi = kron(xi_1, ..., xi_n)``.

Numerics.  The denominator of (29)/(31) factorises,
``sum_rules prod_i mu_i^{l_i} = prod_i (sum_l mu_i^l)``, hence
``xi_{l_1..l_n} = prod_i (mu_i^{l_i} / sum_l mu_i^l)``: a product of per-input
normalised memberships.  Each factor is evaluated as a max-shifted softmax of
the exponents ``a_l = -((x_i - c_l)/sigma_l)^2``, i.e.
``exp(a_l - max_k a_k) / sum_k exp(a_k - max_k a_k)``; the largest term is
exactly 1, so the denominator is >= 1 and there is never a 0/0 even when
every membership underflows (|x_i| ~ 1e6).  For still larger |x_i| the
squares would overflow (a_l = -inf, and -inf - (-inf) = NaN), so each input is
first clamped to an interval ``[lo_i, hi_i]`` outside of which the softmax is
*saturated*: every non-dominant exponent gap is below -800, so its weight is
exactly 0.0 in double precision (exp(-746) already underflows) and the clamp
does not change the computed basis.  The interval is found at construction
from the exact quadratic exponent gaps (for sets so nearly identical that they
would only separate more than 1e150 widths away it is capped there; the split
between such sets is round-off in any evaluation of (31)).  Every input that
is not NaN (including +-inf) thus gives a finite, non-negative basis summing
to 1; a NaN input gives NaN.  Systems whose neighbouring centres are more than
1e150 widths apart cannot be evaluated safely and are rejected.

Everything is CasADi SX, so :meth:`FuzzySystem.basis_function` and
:meth:`FuzzySystem.output_function` can be code-generated to C.
"""
from __future__ import annotations

import math
import numbers
import sys
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

import casadi as ca
import numpy as np

from wipcas.base.validation import is_real as _is_real

__all__ = [
    "SECTION6_LABELS",
    "SECTION6_CENTRES",
    "SECTION6_WIDTH",
    "FuzzySystem",
]

#: Linguistic labels of the Section 6 fuzzy sets.
SECTION6_LABELS: tuple[str, ...] = ("NM", "NS", "Z", "PS", "PM")
#: Centres of the Section 6 fuzzy sets (NM, NS, Z, PS, PM), rad.
SECTION6_CENTRES: tuple[float, ...] = (
    -math.pi / 6.0, -math.pi / 12.0, 0.0, math.pi / 12.0, math.pi / 6.0,
)
#: Width sigma of every Section 6 fuzzy set, rad.
SECTION6_WIDTH: float = math.pi / 24.0

# Exponent gap beyond which a membership ratio is exactly 0.0 in double
# precision (exp(-745.2) is the smallest subnormal; 800 leaves a margin).
_SATURATION_GAP = 800.0
# Largest |x - c| / sigma kept in an exponent: its square (1e300) is still finite.
_Z_MAX = 1e150


def _as_float_rows(name: str, value: Any) -> tuple[tuple[float, ...], ...]:
    allowed = ("a non-empty sequence (one entry per input) of non-empty sequences "
               "of finite real numbers")
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ValueError(f"{name} = {value!r}; allowed: {allowed}")
    if len(value) == 0:
        raise ValueError(f"{name} = {value!r} has no inputs; allowed: {allowed} "
                         "(at least one input)")
    rows = []
    for i, row in enumerate(value):
        if isinstance(row, (str, bytes)) or not isinstance(row, (Sequence, np.ndarray)):
            raise ValueError(f"{name}[{i}] = {row!r}; allowed: a non-empty sequence "
                             "of finite real numbers (one per fuzzy set)")
        if len(row) == 0:
            raise ValueError(f"{name}[{i}] = {row!r} has no fuzzy sets; allowed: at "
                             "least one fuzzy set per input")
        out = []
        for j, v in enumerate(row):
            if not _is_real(v):
                raise ValueError(f"{name}[{i}][{j}] = {v!r} (type {type(v).__name__}); "
                                 "allowed: a finite real number (bool is not accepted)")
            f = float(v)
            if not math.isfinite(f):
                raise ValueError(f"{name}[{i}][{j}] = {v!r} is not finite; allowed: "
                                 "a finite real number")
            out.append(f)
        rows.append(tuple(out))
    return tuple(rows)


def _upper_saturation(c: Sequence[float], s: Sequence[float]) -> float:
    """Smallest practical ``hi`` such that for every x >= hi the softmax of
    ``a_l = -((x - c_l)/s_l)^2`` is saturated (all gaps to the dominant set <= -800).

    The dominant set as x -> +inf is the widest one, ties broken by the larger
    centre.  In units xi = (x - c_w)/s_w the gap to set l is
    h(xi) = xi^2 - (delta + rho xi)^2, delta = (c_w - c_l)/s_l, rho = s_w/s_l >= 1,
    a quadratic (or, for rho = 1, linear) that decreases beyond its largest
    root of h = -800.  Sets identical to the dominant one tie forever and are skipped.
    """
    w = max(range(len(c)), key=lambda l: (s[l], c[l]))
    cw, sw = c[w], s[w]
    xi_max = -math.inf
    for l in range(len(c)):
        if c[l] == cw and s[l] == sw:
            continue
        delta = (cw - c[l]) / s[l]
        rho = sw / s[l]
        # h(xi) + T = A xi^2 + B xi + C <= 0
        A = 1.0 - rho * rho
        B = -2.0 * delta * rho
        C = _SATURATION_GAP - delta * delta
        if A == 0.0:
            if B >= 0.0:  # defensive: ratio of unequal widths rounded to 1
                return math.inf
            root = -C / B  # equal widths: B < 0 because c_l < c_w
        else:  # A < 0: downward parabola
            disc = B * B - 4.0 * A * C
            if disc < 0.0:
                continue  # gap below -T everywhere
            root = (-B - math.sqrt(disc)) / (2.0 * A)
        if not math.isfinite(root):
            return math.inf  # overflow: capped by _clamp_interval
        xi_max = max(xi_max, root)
    hi = max(c)
    if xi_max > -math.inf:
        hi = max(hi, cw + sw * xi_max)
    return hi


def _clamp_interval(c: Sequence[float], s: Sequence[float]) -> tuple[float, float] | None:
    """Clamp interval [lo, hi] for one input, or None if it cannot be made safe.

    Normally [lo, hi] is the saturation interval of :func:`_upper_saturation`
    (clamping then changes nothing).  For sets so nearly identical that they
    would only separate beyond ``_Z_MAX`` widths from every centre, the interval
    is capped there: the basis stays finite, and the split between those nearly
    identical sets is round-off either way.  Inside [lo, hi] at least one
    ``|x - c_l| / s_l`` must stay below ``_Z_MAX`` so that the largest exponent
    -z^2 is finite (no -inf - (-inf)); None if the sets leave a gap.
    """
    far = sys.float_info.max / 4.0
    hi = min(_upper_saturation(c, s), max(cl + _Z_MAX * sl for cl, sl in zip(c, s)), far)
    lo = max(-_upper_saturation([-v for v in c], s),
             min(cl - _Z_MAX * sl for cl, sl in zip(c, s)), -far)
    covered = lo
    for left, right in sorted((cl - _Z_MAX * sl, cl + _Z_MAX * sl) for cl, sl in zip(c, s)):
        if left > covered:
            return None
        covered = max(covered, right)
        if covered >= hi:
            return (lo, hi)
    return (lo, hi) if covered >= hi else None


def _as_column(name: str, value: Any, n: int, what: str) -> Any:
    """Convert ``value`` to an n x 1 CasADi column (SX/MX/DM)."""
    allowed = (f"a vector of length {n} ({what}): SX/MX/DM, numpy array or list "
               "of real numbers / scalar CasADi expressions")
    if isinstance(value, (ca.SX, ca.MX, ca.DM)):
        if not (value.is_vector() or value.is_empty()) or value.numel() != n:
            raise ValueError(f"{name} has shape {value.shape}; allowed: {allowed}")
        return ca.reshape(value, n, 1)
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf" or value.size != n or \
                sum(d != 1 for d in value.shape) > 1:
            raise ValueError(f"{name} = {value!r} (shape {value.shape}, dtype "
                             f"{value.dtype}); allowed: {allowed}")
        return ca.DM(value.astype(float).reshape(n, 1))
    if _is_real(value):
        if n != 1:
            raise ValueError(f"{name} = {value!r} is a scalar; allowed: {allowed}")
        return ca.DM(float(value))
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise ValueError(f"{name} = {value!r} has length {len(value)}; allowed: {allowed}")
        items = []
        for j, v in enumerate(value):
            if isinstance(v, (ca.SX, ca.MX, ca.DM)) and v.is_scalar():
                items.append(v)
            elif _is_real(v):
                items.append(float(v))
            else:
                raise ValueError(f"{name}[{j}] = {v!r} (type {type(v).__name__}); "
                                 f"allowed: {allowed}")
        if all(isinstance(v, float) for v in items):
            return ca.DM(items)
        if any(isinstance(v, ca.MX) for v in items):
            return ca.vertcat(*[ca.MX(v) if isinstance(v, float) else v for v in items])
        return ca.vertcat(*[ca.SX(v) if isinstance(v, float) else v for v in items])
    raise ValueError(f"{name} = {value!r} (type {type(value).__name__}); allowed: {allowed}")


@dataclass(frozen=True)
class FuzzySystem:
    """Fuzzy logic system (29)-(31) with Gaussian memberships.

    ``centres[i][l]`` and ``widths[i][l]`` are c_i^l and sigma_i^l of the l-th
    fuzzy set of input i.  Validated on construction: at least one input, at
    least one set per input, matching shapes, all values finite, widths > 0.
    """

    centres: tuple[tuple[float, ...], ...]
    widths: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        centres = _as_float_rows("centres", self.centres)
        widths = _as_float_rows("widths", self.widths)
        if len(widths) != len(centres):
            raise ValueError(
                f"widths has {len(widths)} inputs but centres has {len(centres)}; "
                "allowed: one row of widths per input"
            )
        for i, (c, s) in enumerate(zip(centres, widths)):
            if len(c) != len(s):
                raise ValueError(
                    f"widths[{i}] = {s!r} has {len(s)} entries but centres[{i}] has "
                    f"{len(c)}; allowed: one width per fuzzy set"
                )
            for j, v in enumerate(s):
                if not v > 0.0:
                    raise ValueError(f"widths[{i}][{j}] = {v!r}; allowed: a finite "
                                     "real number > 0")
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "widths", widths)

        bounds = []
        for i, (c, s) in enumerate(zip(centres, widths)):
            b = _clamp_interval(c, s)
            if b is None:
                raise ValueError(
                    f"centres[{i}] = {c!r}, widths[{i}] = {s!r}: neighbouring centres "
                    f"are more than {_Z_MAX:g} widths apart, so between them every "
                    "membership exponent overflows in double precision; allowed: "
                    f"gaps between centres of less than {_Z_MAX:g} widths"
                )
            lo, hi = b
            bounds.append((lo, hi))
        object.__setattr__(self, "_bounds", tuple(bounds))

    def __reduce__(self):  # rebuild from the fields; cached CasADi functions are not pickled
        return (FuzzySystem, (self.centres, self.widths))

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def section6(cls, n_inputs: int) -> "FuzzySystem":
        """Section 6 sets for each of ``n_inputs`` inputs: NM, NS, Z, PS, PM with
        centres -pi/6, -pi/12, 0, pi/12, pi/6 and width pi/24 (5**n_inputs rules)."""
        if isinstance(n_inputs, (bool, np.bool_)) or not isinstance(n_inputs, numbers.Integral) \
                or n_inputs < 1:
            raise ValueError(f"n_inputs = {n_inputs!r}; allowed: an integer >= 1")
        n = int(n_inputs)
        return cls(
            centres=tuple(SECTION6_CENTRES for _ in range(n)),
            widths=tuple(tuple(SECTION6_WIDTH for _ in SECTION6_CENTRES) for _ in range(n)),
        )

    # -- sizes -------------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        """Number of inputs n."""
        return len(self.centres)

    @property
    def set_counts(self) -> tuple[int, ...]:
        """(p_1, ..., p_n), the number of fuzzy sets of each input."""
        return tuple(len(c) for c in self.centres)

    @property
    def n_rules(self) -> int:
        """Number of rules prod_i p_i (length of xi and theta)."""
        return math.prod(self.set_counts)

    @property
    def clamp_bounds(self) -> tuple[tuple[float, float], ...]:
        """Per input (lo, hi): inputs are clamped to this interval before
        evaluation; outside it the basis is saturated (constant in double
        precision), so clamping does not change the result."""
        return self._bounds  # type: ignore[attr-defined]

    # -- symbolic core -----------------------------------------------------------------
    def _input_factor(self, i: int, xi: ca.SX) -> ca.SX:
        """mu_i^l(x_i) / sum_k mu_i^k(x_i), l = 1..p_i, as a max-shifted softmax."""
        lo, hi = self._bounds[i]  # type: ignore[attr-defined]
        # NaN fails (x <= inf) and is passed through; +-inf is clamped.
        xc = ca.if_else(xi <= ca.inf, ca.fmin(ca.fmax(xi, lo), hi), xi)
        a = [-((xc - c) / s) ** 2 for c, s in zip(self.centres[i], self.widths[i])]
        m = a[0]
        for ak in a[1:]:
            m = ca.fmax(m, ak)
        e = ca.vertcat(*[ca.exp(ak - m) for ak in a])
        return e / ca.sum1(e)

    @cached_property
    def _basis_fn(self) -> ca.Function:
        x = ca.SX.sym("x", self.n_inputs)
        xi = self._input_factor(0, x[0])
        for i in range(1, self.n_inputs):
            xi = ca.kron(xi, self._input_factor(i, x[i]))
        return ca.Function("fuzzy_basis", [x], [ca.densify(xi)], ["x"], ["xi"])

    @cached_property
    def _output_fn(self) -> ca.Function:
        theta = ca.SX.sym("theta", self.n_rules)
        x = ca.SX.sym("x", self.n_inputs)
        y = ca.dot(theta, self._basis_fn(x))
        return ca.Function("fuzzy_output", [theta, x], [y], ["theta", "x"], ["f"])

    def basis_function(self) -> ca.Function:
        """``casadi.Function('fuzzy_basis', [x], [xi], ['x'], ['xi'])``, eq (31);
        x is n_inputs x 1, xi is n_rules x 1."""
        return self._basis_fn

    def output_function(self) -> ca.Function:
        """``casadi.Function('fuzzy_output', [theta, x], [f], ['theta', 'x'], ['f'])``,
        f = theta^T xi(x), eq (30)."""
        return self._output_fn

    # -- evaluation --------------------------------------------------------------------
    def basis(self, x: Any) -> Any:
        """Fuzzy basis vector xi(x) of eq (31), an ``n_rules x 1`` CasADi column.

        ``x`` (length ``n_inputs``) may be SX/MX/DM, a numpy array or a list; the
        result is SX/MX for symbolic input and DM for numbers.  Rule order is
        lexicographic over (l_1, ..., l_n), l_1 slowest.
        """
        return self._basis_fn(_as_column("x", x, self.n_inputs, "one value per input"))

    def output(self, theta: Any, x: Any) -> Any:
        """f(x | theta) = theta^T xi(x), eqs (29)/(30); a 1x1 CasADi expression.

        ``theta`` has length ``n_rules`` (one consequent centre per rule, in the
        rule order of :meth:`basis`).
        """
        th = _as_column("theta", theta, self.n_rules, "one parameter per rule")
        xx = _as_column("x", x, self.n_inputs, "one value per input")
        return self._output_fn(th, xx)
