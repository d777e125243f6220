"""The discrete loop's plant step is casadi.simpleRK's RK4 (the continuous loop's), and
the firmware step is defined once."""
from __future__ import annotations

import casadi as ca
import numpy as np

from wipcas.cgen import config as fw_config
from wipcas.model.params import Params
from wipcas.sim import discrete


def _hand_rk4(f, x, u, p, h):
    k1 = np.asarray(f(x, u, p)).ravel()
    k2 = np.asarray(f(x + h / 2 * k1, u, p)).ravel()
    k3 = np.asarray(f(x + h / 2 * k2, u, p)).ravel()
    k4 = np.asarray(f(x + h * k3, u, p)).ravel()
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_plant_step_is_simple_rk():
    f = discrete._load_plant(None)
    step = discrete.plant_step_function()
    q = ca.MX.sym("q", 12)
    xs = ca.MX.sym("xs", 7)
    rk = ca.simpleRK(ca.Function("f", [xs, q], [f(xs, q[:2], q[2:])]), 1, 4)
    rng = np.random.default_rng(7)
    p = Params.paper().as_vector()
    for _ in range(5):
        x, u = rng.normal(size=7) * 0.3, rng.normal(size=2) * 5
        got = np.asarray(step(x, u, p, discrete.DT)).ravel()
        assert np.array_equal(got, np.asarray(rk(x, np.r_[u, p], discrete.DT)).ravel())
        ref = _hand_rk4(f, x, u, p, discrete.DT)              # the classical formula
        assert np.allclose(got, ref, rtol=0, atol=1e-14)


def test_firmware_step_defined_once():
    assert discrete.DT == 1e-3 and fw_config.DT_DEFAULT is discrete.DT
