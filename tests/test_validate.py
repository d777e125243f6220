"""The MuJoCo cross-check (wipcas.analysis.validate): the parameter mapping is exact, a wrong
mapping is caught, and the printed model is caught once the vehicle turns.
(The full table runs as `make validate`, part of `make test`.)"""
import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from wipcas.model import exported as model  # noqa: E402
from wipcas.analysis import validate as V  # noqa: E402

VEH = V.RigidVehicle()
SPIN = next(c for c in V.CASES if c.name == "spinning in place")


def _energies(veh, x0):
    m = mujoco.MjModel.from_xml_string(veh.mjcf())
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    V._set_state(m, d, veh, x0)
    mujoco.mj_energyPos(m, d)
    mujoco.mj_energyVel(m, d)
    return d.energy.copy()


@pytest.mark.parametrize("x0", [(0.0, 0.0, 0.3, 0.4, 1.0, 0.7, 0.5),
                                (1.0, 2.0, 1.0, 2.5, -0.5, 2.0, -1.0)])
def test_kinetic_energy_of_mujoco_model_equals_derived_energy(x0):
    """The MJCF vehicle and Params mapping give the same T for any rolling state
    (exact: no integration involved), and U up to a constant."""
    p = VEH.params().as_vector()
    U_mj, T_mj = _energies(VEH, x0)
    T, U = (float(v) for v in model.energy()(np.array(x0), p))
    assert T_mj == pytest.approx(T, rel=1e-12)
    U0_mj, _ = _energies(VEH, (0, 0, 0, 0, 0, 0, 0))
    assert U_mj - U0_mj == pytest.approx(U, rel=1e-12, abs=1e-12)


def test_state_round_trip_through_mujoco():
    x0 = (0.5, -1.0, 2.0, 0.3, 0.8, -1.2, 0.4)
    m = mujoco.MjModel.from_xml_string(VEH.mjcf())
    d = mujoco.MjData(m)
    V._set_state(m, d, VEH, x0)
    assert np.allclose(V._observe(d, m.body("chassis").id), x0, atol=1e-12)


def test_leaving_wheel_diametral_inertia_out_of_J_phi_is_caught():
    """J_phi without 2 I_d: the spinning case then fails the omega threshold."""
    p_bad = dataclasses.replace(VEH.params(), J_phi=VEH.params().J_phi - 2 * VEH.I_d)
    t, mj = V.run_mujoco(VEH, SPIN, 1e-4)
    good = V.deviations(V.run_model(VEH.params(), SPIN, t), mj)
    bad = V.deviations(V.run_model(p_bad, SPIN, t), mj)
    assert good["omega"] < V.THRESHOLDS["omega"] < bad["omega"]


def test_printed_model_fails_and_derived_passes_when_turning():
    rows = V.validate(VEH, cases=[SPIN])
    assert V.check(rows) == []
    assert rows[0]["printed"]["omega"] > 100 * rows[0]["derived"]["omega"]
    # a printed-model row in place of the derived one must fail the check
    fake = [{**rows[0], "derived": rows[0]["printed"]}]
    assert any("omega" in f for f in V.check(fake))


def test_inconsistent_rigid_vehicle_is_rejected():
    with pytest.raises(ValueError, match="J_w"):
        V.RigidVehicle(J_w=1.5)
    with pytest.raises(ValueError, match="I_c_pitch"):
        V.RigidVehicle(I_c_pitch=1.0, I_c_yaw=0.1)
    with pytest.raises(ValueError, match="m_p"):
        V.RigidVehicle(m_p=-1.0)


@pytest.mark.skipif(not hasattr(model, "Actuation"), reason="no body-mounted model generated")
def test_body_mounted_motors_match_wip_plant_body_and_not_the_wheel_model():
    """Hinge motors (stator on the chassis) against wip_plant_body; the paper's wheel
    model misses the reaction -(tau_l + tau_r) on the pendulum and fails."""
    const = next(c for c in V.CASES if c.name == "constant torques")
    body = V.Case(const.name, const.x0, const.t_end, const.torque, "body")
    t, mj = V.run_mujoco(VEH, body, 1e-4)
    good = V.deviations(V.run_model(VEH.params(), body, t), mj)
    wrong = V.deviations(V.run_model(VEH.params(), const, t), mj)   # wheel-mode model
    assert max(good.values()) < V.THRESHOLDS["theta"]
    assert wrong["theta"] > 10 * V.THRESHOLDS["theta"]
