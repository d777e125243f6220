"""claims.evaluate is one function per claim (claims.CLAIMS), in report order."""
from __future__ import annotations

import numpy as np

from wipcas.analysis import claims

KEYS = {"claim_a": ("a",), "claim_b": ("b",), "claim_c": ("c",), "claim_d": ("d", "d_s"),
        "claim_e": ("e",), "claim_fig5": ("fig5",), "claim_fig7": ("fig7",)}


def _columns(t_end=3.0):
    t = np.arange(0.0, t_end + 1e-9, 0.01)
    cols = {k: 0.01 * np.sin(t + i) for i, k in enumerate(
        ("x_e", "y_e", "phi_e", "v", "theta", "theta_dot", "omega", "v_c", "omega_c",
         "fhat_v", "f_v", "ghat_v", "fhat_omega", "f_omega", "ghat_omega", "x", "y"))}
    cols.update(t=t, g_v=1.0 + 0 * t, g_omega=2.0 + 0 * t, x_d=2 * np.cos(t), y_d=2 * np.sin(t))
    return cols


def test_registry_order_and_keys():
    assert [f.__name__ for f in claims.CLAIMS] == list(KEYS)
    assert set(claims.STATEMENTS) == {k for ks in KEYS.values() for k in ks}


def test_evaluate_is_the_concatenation_of_the_claim_functions():
    for info in ({"fell": False}, {"fell": True, "t_fall": 1.5}):
        cols = _columns()
        whole = claims.evaluate(cols, info)
        run = claims._Run(cols, info)
        parts = [claims_ for f in claims.CLAIMS for claims_ in f(run)]
        assert whole == parts
        assert [c.key for c in whole] == [k for ks in KEYS.values() for k in ks]
        for f in claims.CLAIMS:
            assert tuple(c.key for c in f(claims._Run(cols, info))) == KEYS[f.__name__]
