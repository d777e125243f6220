"""Properties 1 and 2 of Yue et al. (2015), Section 2.3, checked numerically on the
exported CasADi functions (generated/wip_matrices*.casadi), not on derive/'s SymPy.

Property 1: M-bar is symmetric positive definite for all positive parameters and any theta.
Property 2: N = dM/dt - 2 V_m is skew-symmetric.  Holds for the derived model; the
paper's printed V_m violates it (erratum recorded in derivation_report.json).
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from wipcas.model import exported as model
from wipcas.model.params import Params

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None)

# positive parameters spanning four decades, log-uniform
log_pos = st.floats(-2.0, 2.0).map(lambda e: 10.0**e)
params_st = st.lists(log_pos, min_size=10, max_size=10).map(np.array)
angle = st.floats(-50.0, 50.0)
rate = st.floats(-5.0, 5.0)
states_st = st.tuples(st.floats(-10, 10), st.floats(-10, 10), angle, angle, rate, rate, rate).map(np.array)


@lru_cache(maxsize=None)
def _mats_and_rate(variant):
    """(M, Vm, dM/dt) with dM/dt = dM/dq . q', q' = S(q) z (eq (13)), via CasADi AD of the
    loaded function; plus the Jacobian of M with respect to the whole state."""
    f = model.matrices(variant)
    X, P = ca.MX.sym("x", 7), ca.MX.sym("p", 10)
    M, Vm, _, _ = f(X, P)
    qdot = ca.vertcat(X[4] * ca.cos(X[2]), X[4] * ca.sin(X[2]), X[5], X[6], 0, 0, 0)
    dM = ca.jtimes(ca.vec(M), X, qdot)
    dMdx = ca.jacobian(ca.vec(M), X)
    return ca.Function(f"aux_{variant}", [X, P], [M, Vm, ca.reshape(dM, 3, 3), dMdx])


def _eval(variant, x, p):
    M, Vm, Md, dMdx = _mats_and_rate(variant)(x, p)
    return np.array(M), np.array(Vm), np.array(Md), np.array(dMdx)


# ------------------------------------------------------------------ Property 1
@pytest.mark.parametrize("variant", ["derived", "printed"])
@SETTINGS
@given(p=params_st, x=states_st)
def test_property1_symmetric_positive_definite(variant, p, x):
    M = np.array(model.matrices(variant)(x, p)[0])
    scale = np.max(np.abs(M))
    assert np.max(np.abs(M - M.T)) <= 1e-15 * scale
    np.linalg.cholesky(M)  # raises LinAlgError if not positive definite
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-12 * eig.max(), eig
    # the (v, theta) block's determinant is the paper's Omega(theta) (after (18))
    P = Params.from_vector(p)
    Om = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    assert Om == pytest.approx(P.Omega(x[3]), rel=1e-9)
    # M depends on theta only (omega and yaw block decoupled from v, theta)
    assert M[0, 1] == M[1, 0] == M[1, 2] == M[2, 1] == 0.0


def test_property1_lower_bound_on_smallest_eigenvalue():
    """Omega >= m_v J_c + (m_v - m_p) m_p l^2 > 0: the bound that makes Property 1 hold."""
    rng = np.random.default_rng(11)
    f = model.matrices("derived")
    for _ in range(200):
        p = 10.0 ** rng.uniform(-2, 2, 10)
        x = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1, 3)]
        M = np.array(f(x, p)[0])
        P = Params.from_vector(p)
        Om = M[0, 0] * M[2, 2] - M[0, 2] ** 2
        bound = P.m_v * P.J_c + (P.m_v - P.m_p) * P.m_p * P.l**2
        assert Om >= bound * (1 - 1e-12)


# ------------------------------------------------------------------ Property 2
@SETTINGS
@given(p=params_st, x=states_st)
def test_property2_derived_skew(p, x):
    M, Vm, Md, dMdx = _eval("derived", x, p)
    # M depends on theta only: dM/dt = theta' dM/dtheta
    others = np.delete(dMdx, 3, axis=1)
    assert np.all(others == 0.0)
    # atol only matters for a subnormal theta' (products there keep fewer significant bits)
    np.testing.assert_allclose(Md, x[6] * dMdx[:, 3].reshape(3, 3, order="F"), rtol=1e-13, atol=1e-290)
    N = Md - 2 * Vm
    scale = max(np.max(np.abs(Md)), np.max(np.abs(Vm)), 1e-300)
    assert np.max(np.abs(N + N.T)) <= 1e-12 * scale, N + N.T
    # consequence used for passivity: z^T N z = 0
    z = x[4:]
    assert abs(z @ N @ z) <= 1e-12 * scale * (z @ z)


def test_property2_derived_central_differences():
    """Same check with dM/dtheta from central differences of the loaded function."""
    rng = np.random.default_rng(2)
    f = model.matrices("derived")
    for _ in range(50):
        p = 10.0 ** rng.uniform(-1, 1, 10)
        x = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi), rng.uniform(-2, 2, 3)]
        h = 1e-5
        xp, xm = x.copy(), x.copy()
        xp[3] += h
        xm[3] -= h
        dM = (np.array(f(xp, p)[0]) - np.array(f(xm, p)[0])) / (2 * h)
        Vm = np.array(f(x, p)[1])
        N = x[6] * dM - 2 * Vm
        scale = max(np.max(np.abs(x[6] * dM)), np.max(np.abs(Vm)))
        assert np.max(np.abs(N + N.T)) <= 1e-8 * scale


def _printed_defect(x, p):
    """The defect recorded in the report for the printed V_m:
    (N + N^T)[2,2] = 4 m_p l^2 theta' sin(2 theta), (N + N^T)[2,3] = [3,2] = 2 m_p l^2 omega sin(2 theta)."""
    m_p, l = p[0], p[7]
    th, w, thd = x[3], x[5], x[6]
    D = np.zeros((3, 3))
    D[1, 1] = 4 * m_p * l**2 * thd * np.sin(2 * th)
    D[1, 2] = D[2, 1] = 2 * m_p * l**2 * w * np.sin(2 * th)
    return D


@SETTINGS
@given(p=params_st, x=states_st)
def test_property2_printed_defect_is_the_recorded_one(p, x):
    M, Vm, Md, _ = _eval("printed", x, p)
    N = Md - 2 * Vm
    D = _printed_defect(x, p)
    scale = max(np.max(np.abs(Md)), np.max(np.abs(Vm)), 1e-300)
    np.testing.assert_allclose(N + N.T, D, rtol=0, atol=1e-12 * scale)


def test_property2_printed_fails_at_generic_states():
    rng = np.random.default_rng(3)
    paper = Params.paper().as_vector()
    worst_derived, smallest_printed = 0.0, np.inf
    for k in range(100):
        p = paper if k % 2 == 0 else 10.0 ** rng.uniform(-0.5, 0.5, 10)
        # generic: |sin 2 theta|, |omega|, |theta'| bounded away from 0
        th = rng.choice([-1, 1]) * rng.uniform(0.2, 1.3)
        x = np.r_[rng.uniform(-1, 1, 3), th, rng.uniform(-1, 1),
                  rng.choice([-1, 1]) * rng.uniform(0.3, 2, 2)]
        for variant in ("derived", "printed"):
            M, Vm, Md, _ = _eval(variant, x, p)
            N = Md - 2 * Vm
            rel = np.max(np.abs(N + N.T)) / max(np.max(np.abs(Md)), np.max(np.abs(Vm)))
            if variant == "derived":
                worst_derived = max(worst_derived, rel)
            else:
                smallest_printed = min(smallest_printed, rel)
    print(f"max relative |N+N^T|: derived {worst_derived:.2e}; min over generic states, printed "
          f"{smallest_printed:.2e}")
    assert worst_derived < 1e-13
    assert smallest_printed > 0.1


def test_report_records_property_verdicts():
    recs = {r["item"]: r for r in json.loads((ROOT / "generated" / "derivation_report.json").read_text())}
    assert recs["Property 1 (derived)"]["verdict"] == "agrees"
    assert recs["Property 1 (printed)"]["verdict"] == "agrees"
    assert recs["Property 2 (derived V_m)"]["verdict"] == "agrees"
    assert recs["Property 2 (printed V_m)"]["verdict"] == "differs"
