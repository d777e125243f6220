"""Nonholonomic reduction with S(q), eqs (2)-(6) and (13) of Yue et al. (2015).

The constraint (2) is  A(q) q' = 0  with  A = [-sin(phi), cos(phi), 0, 0]
(no lateral velocity of the axle midpoint).  S(q) of (13) spans its null space,
q' = S(q) z with z = [v, omega, theta'], and S^T A^T = 0 removes the
multiplier of (1).  Projecting (12) with S^T gives (6):

    M(q) z' + V_m(q, z) z + G(q) = B tau.

**How the lateral velocity is handled.**  The constraint is applied *after*
differentiation (Lagrange-d'Alembert): (12) is formed from the full
Lagrangian, then q' = S z, q'' = S' z + S z' are substituted and S^T is
applied.  Substituting v_lat = 0 into L *before* differentiating (the form
(11) prints) is not valid for a nonholonomic constraint; ``reduce_before``
does it anyway so the report can show which terms it loses.

V_m is split into the Christoffel part of M (M depends on theta only) and a
skew-symmetric part W(z) that comes from the constraint (the gyroscopic
coupling between the pendulum's forward offset and the yaw rate).  Both keep
Property 2.
"""
from functools import lru_cache

import sympy as sp

from . import energies as en
from . import euler_lagrange as el
from . import symbols as s

# (13)
S = sp.Matrix([
    [sp.cos(s.phi), 0, 0],
    [sp.sin(s.phi), 0, 0],
    [0, 1, 0],
    [0, 0, 1],
])
A = sp.Matrix([[-sp.sin(s.phi), sp.cos(s.phi), 0, 0]])


def _S_dot():
    return S.diff(s.phi) * s.omega


def _reduced_substitution():
    qd_z = S * s.z
    qdd_z = _S_dot() * s.z + S * s.zd
    rep = dict(zip(s.qd, qd_z))
    rep.update(dict(zip(s.qdd, qdd_z)))
    return rep


def _project(E):
    """S^T E with q' = S z, q'' = S' z + S z' and J_v written through J_phi."""
    R = S.T * E.subs(_reduced_substitution(), simultaneous=True)
    R = R.subs(s.J_v, s.J_v_of_J_phi)
    return R.applyfunc(s.tidy)


@lru_cache(maxsize=None)
def _lhs_after():
    return _project(el.euler_lagrange(en.L))


@lru_cache(maxsize=None)
def _lhs_before():
    return _project(el.euler_lagrange(en.lagrangian_constrained_in_qd()))


def _forces(actuation):
    return _project(el.generalised_forces(actuation))


@lru_cache(maxsize=None)
def reduce_after(actuation="wheel"):
    """Reduced equations S^T((12) - Q) = 0: constraint applied after differentiation."""
    return (_lhs_after() - _forces(actuation)).applyfunc(s.tidy)


@lru_cache(maxsize=None)
def reduce_before(actuation="wheel"):
    """The same with v_lat = 0 substituted in L first (the form of (11))."""
    return (_lhs_before() - _forces(actuation)).applyfunc(s.tidy)


def _nice(e):
    return sp.factor(sp.trigsimp(s.tidy(e)))


def split(R):
    """Split reduced equations R(z', z, tau) = 0 into (M, n(z), G, B) with
    R = M z' + n(z) + G - B tau."""
    M = R.jacobian(s.zd).applyfunc(_nice)
    B = (-R.jacobian(s.tau)).applyfunc(_nice)
    zero = {**{zi: 0 for zi in s.zd}, **{zi: 0 for zi in s.z}, s.tau_l: 0, s.tau_r: 0}
    G = R.subs(zero).applyfunc(_nice)
    n = (R - M * s.zd - G + B * s.tau).applyfunc(s.tidy)
    return M, n, G, B


def christoffel_V(M):
    """V[i,j] = sum_k c_ijk z_k, c_ijk = (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)/2.

    z = [v, omega, theta'] are quasi-velocities of (s, phi, theta); M depends on
    theta only, so only the derivatives along theta are non-zero."""
    coords = [None, s.phi, s.theta]  # s (arc length) never appears in M
    def dM(i, j, kk):
        c = coords[kk]
        return sp.S(0) if c is None else sp.diff(M[i, j], c)
    V = sp.zeros(3, 3)
    for i in range(3):
        for j in range(3):
            V[i, j] = sp.factor(sum(
                sp.Rational(1, 2) * (dM(i, j, kk) + dM(i, kk, j) - dM(j, kk, i)) * s.z[kk]
                for kk in range(3)))
    return V


def skew_part(rest):
    """A skew-symmetric W(z), linear in z, with W z = rest (rest quadratic in z).

    Solved by matching coefficients; free parameters are set to zero."""
    coeffs = sp.symbols("w0:9")
    W = sp.zeros(3, 3)
    pairs = [(0, 1), (0, 2), (1, 2)]
    idx = 0
    for (i, j) in pairs:
        entry = sum(coeffs[idx + kk] * s.z[kk] for kk in range(3))
        W[i, j] = entry
        W[j, i] = -entry
        idx += 3
    eqs = []
    for i in range(3):
        poly = sp.Poly(sp.expand(W[i, :].dot(s.z) - rest[i]), *s.z)
        eqs.extend(poly.coeffs())
    sol = sp.solve(eqs, coeffs, dict=True)
    if not sol:
        raise ArithmeticError("quadratic terms are not of the form W(z) z with W skew")
    sol = sol[0]
    free = {c: 0 for c in coeffs if c not in sol}
    return W.subs(sol).subs(free).applyfunc(sp.factor)


@lru_cache(maxsize=None)
def reduced_matrices(actuation="wheel"):
    """(M, V_m, G, B, V_christoffel, W) of the reduced dynamics (6), derived for
    ``actuation`` in ``euler_lagrange.ACTUATIONS`` (only B depends on it)."""
    M, n, G, B = split(reduce_after(actuation))
    Vc = christoffel_V(M)
    W = skew_part((n - Vc * s.z).applyfunc(s.tidy))
    V = (Vc + W).applyfunc(sp.factor)
    residual = (V * s.z - n).applyfunc(s.tidy)
    if residual != sp.zeros(3, 1):
        raise ArithmeticError(f"V_m z does not reproduce the reduced equations: {residual}")
    return M, V, G, B, Vc, W
