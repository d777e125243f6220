"""actuation = "wheel" | "body": the exported body-mounted-motor model (wip_*_body) and
how wipcas.model.exported selects it.  The energy balance of both is in test_passivity.py."""
from __future__ import annotations

import numpy as np
import pytest

from wipcas.model import exported as model
from wipcas.model.params import Params

PAPER = Params.paper().as_vector()


def _sub(actuation, x, p):
    f = model.subsystems("derived", actuation)
    return dict(zip(f.name_out(), (float(v) for v in f(x, p))))


def test_actuation_option_parses_and_rejects():
    assert model.Actuation.parse("body", "actuation") is model.Actuation.BODY
    with pytest.raises(ValueError, match=r"actuation = 'hub'.*\['wheel', 'body'\]"):
        model.plant("derived", "hub")


def test_printed_model_has_no_body_actuation():
    with pytest.raises(ValueError, match="actuation = .body. with vehicle.model = .printed."):
        model.plant("printed", "body")
    assert model.plant("printed", "wheel").name() == "wip_plant_printed"


@pytest.mark.parametrize("kind", ["plant", "matrices", "subsystems"])
def test_loaders_pick_the_actuation(kind):
    load = getattr(model, kind)
    assert load().name() == f"wip_{kind}"
    assert load("derived", "wheel").name() == f"wip_{kind}"
    assert load("derived", model.Actuation.BODY).name() == f"wip_{kind}_body"


def test_body_B_bar_is_the_wheel_B_bar_plus_the_chassis_reaction():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = 10.0 ** rng.uniform(-1, 1, 10)
        x = rng.uniform(-2, 2, 7)
        Bw = np.array(model.matrices("derived", "wheel")(x, p)[3])
        Bb = np.array(model.matrices("derived", "body")(x, p)[3])
        np.testing.assert_allclose(Bb - Bw, [[0, 0], [0, 0], [-1, -1]], atol=1e-14)
        for k in range(3):   # M, V_m, G do not depend on the actuation
            np.testing.assert_array_equal(np.array(model.matrices("derived", "wheel")(x, p)[k]),
                                          np.array(model.matrices("derived", "body")(x, p)[k]))


def test_body_gains_at_rest_paper_vehicle():
    """At theta = 0: g_theta grows by (m_v r + m_p l)/(m_p l), g_v by (J_theta + m_p l r)/J_theta;
    the f's and g_omega are unchanged; g_theta keeps its (negative) sign."""
    m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g = PAPER
    m_v, J_t = m_p + m_c + 2 * m_w + 2 * J_w / r**2, J_c + m_p * l**2
    x = np.zeros(7)
    w, b = _sub("wheel", x, PAPER), _sub("body", x, PAPER)
    assert b["g_theta"] / w["g_theta"] == pytest.approx((m_v * r + m_p * l) / (m_p * l), rel=1e-12)
    assert b["g_v"] / w["g_v"] == pytest.approx((J_t + m_p * l * r) / J_t, rel=1e-12)
    assert b["g_theta"] < w["g_theta"] < 0
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = rng.uniform(-2, 2, 7)
        w, b = _sub("wheel", x, PAPER), _sub("body", x, PAPER)
        for k in ("f_omega", "g_omega", "f_v", "f_theta"):
            assert b[k] == pytest.approx(w[k], rel=1e-13, abs=1e-13), k


def test_body_g_theta_keeps_its_sign_through_horizontal():
    """Wheel mode: g_theta = -m_p l cos(theta)/(Omega r) changes sign at theta = pi/2.
    Body mode (m_v r > m_p l on the paper vehicle): it stays negative for every theta."""
    th = np.linspace(-np.pi, np.pi, 721)
    gw = np.array([_sub("wheel", np.r_[0, 0, 0, t, 0, 0, 0], PAPER)["g_theta"] for t in th])
    gb = np.array([_sub("body", np.r_[0, 0, 0, t, 0, 0, 0], PAPER)["g_theta"] for t in th])
    assert gw.max() > 0 > gw.min()
    assert gb.max() < 0
