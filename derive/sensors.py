"""Derived sensors: an IMU on the pendulum axis and the wheel encoders (issue 16).

Not in Yue et al. (2015), whose controller is fed the exact state; these are the
measurements a real WIP has.  Everything follows from ``kinematics`` (Section 2.3):

Body frame b
    Rotate the ground frame XOY by phi about e_z, then by theta about the axle
    (the lateral unit vector n, to the vehicle's left):  R_b = R_z(phi) R_y(theta).
    y_b = n, z_b lies along the pendulum axis (e_z at theta = 0), x_b forward
    (the heading t at theta = 0).  theta > 0 tilts forward, as in ``kinematics``:
    R_b (0, 0, l) is the pendulum's offset p_pend - p_axle (checked in :func:`records`).

Gyro
    The body's angular velocity in b, the vee of the skew matrix R_b^T R_b'
    (rad/s).  Cross-checked against phi' e_z + theta' n projected on b.

Accelerometer (specific force)
    f = R_b^T (a_P - g_vec) with g_vec = (0, 0, -g), a_P the inertial acceleration
    of the mount point P = p_axle + h z_b, on the pendulum axis at height h above
    the axle (m/s^2).  At rest upright f = (0, 0, +g).  a_P is the second time
    derivative of P, its rates and accelerations written in z = [v, omega, theta']
    and z' = [v', omega', theta''] under the constraint (2) (q' = S(q) z and its
    derivative).  Cross-checked against the rigid-body transport
    a_P = a_axle + alpha x r + w x (w x r).

``wip_imu(x, xdot, p, h)`` takes z' from ``xdot[4:7]`` (the output of a
``wip_plant*``), so it does not depend on the actuation: the forces enter only
through xdot.

Encoders
    An encoder measures the angle through which its motor turns, which is the
    angle through which the motor torque does work (``euler_lagrange.motor_rates``):
    the wheel's spin about n for a wheel-mounted motor (``actuation = "wheel"``,
    the paper's), the wheel relative to the pitching body theta_i' - theta' for a
    body-mounted one (``actuation = "body"``).  Positive when rolling forward;
    order [left, right].  ``wip_wheel_rates`` is the wheel-mounted case.
"""
from __future__ import annotations

import sympy as sp

from . import euler_lagrange as el
from . import kinematics as kin
from . import symbols as s

#: height of the IMU above the axle, on the pendulum axis (m); an argument of wip_imu
h = sp.Symbol("h", real=True)

#: z' in the order of xdot[4:7]
ZDOT = (s.vdot, s.omegadot, s.thetadd)


def _rot_z(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def _rot_y(a):
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


#: R_b: columns x_b, y_b, z_b in the ground frame (functions of t)
R_b = _rot_z(s.phi_f) * _rot_y(s.theta_f)
#: the IMU's mount point: on the pendulum axis, h above the axle midpoint
p_imu = kin.p_axle + h * R_b[:, 2]
#: gravity vector in the ground frame
g_vec = sp.Matrix([0, 0, -s.g])


def _vee(W):
    return sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])


def _qdd_of_body():
    """q'' in z, z': the time derivative of q' = S(q) z (``kinematics.qd_of_body``, v_lat = 0)."""
    V, Om = sp.Function("V", real=True)(s.t), sp.Function("Om", real=True)(s.t)
    to_f = {s.v: V, s.omega: Om, s.phi: s.phi_f, s.v_lat: 0}
    back = [(V.diff(s.t), s.vdot), (Om.diff(s.t), s.omegadot), (s.phi_f.diff(s.t), Om),
            (V, s.v), (Om, s.omega), (s.phi_f, s.phi)]
    out = {}
    for qd, dd in ((s.xd, s.xdd), (s.yd, s.ydd), (s.phid, s.phidd)):
        e = kin.qd_of_body[qd].subs(to_f, simultaneous=True).diff(s.t)
        for a, b in back:
            e = e.subs(a, b)
        out[dd] = e
    return out


def in_z(expr):
    """An expression in (q, q', q'') written in (q, z, z') under the constraint (2)."""
    qd_z = {k: v.subs(s.v_lat, 0) for k, v in kin.qd_of_body.items()}
    e = sp.sympify(expr).subs(_qdd_of_body(), simultaneous=True)
    return e.subs(qd_z, simultaneous=True)


def _plain(expr):
    return s.to_plain(expr)


def _tidy_vec(v):
    return v.applyfunc(lambda e: sp.simplify(s.tidy(e)))


def gyro():
    """Angular velocity of the body in b, [w_x, w_y, w_z] (rad/s), in x."""
    W = _plain(R_b.T * R_b.diff(s.t))
    return _tidy_vec(in_z(_vee(W)))


def accel():
    """Specific force of the IMU in b, [f_x, f_y, f_z] (m/s^2), in x, z' and h."""
    a = _plain(p_imu.diff(s.t, 2))
    R = _plain(R_b)
    return _tidy_vec(in_z(R.T * (a - g_vec)))


def encoders(actuation):
    """[left, right] rates the encoders measure (rad/s), in x (constraint applied)."""
    return el.motor_rates(actuation).applyfunc(lambda e: sp.simplify(in_z(e)))


# ------------------------------------------------------------------ cross-checks
def _cross(a, b):
    return sp.Matrix([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _zero(vec):
    return all(sp.simplify(s.tidy(e)) == 0 for e in vec)


def gyro_defect():
    """gyro() minus (phi' e_z + theta' n) projected on b; zero iff the frame is the kinematics'."""
    w = in_z(_plain(kin.e_z * s.phi_f.diff(s.t) + kin.n_hat * s.theta_f.diff(s.t)))
    return gyro() - _plain(R_b).T * w


def accel_defect():
    """accel() minus the rigid-body transport a_axle + alpha x r + w x (w x r) from the axle."""
    R = _plain(R_b)
    w = in_z(_plain(kin.e_z * s.phi_f.diff(s.t) + kin.n_hat * s.theta_f.diff(s.t)))
    alpha = in_z(_plain((kin.e_z * s.phi_f.diff(s.t) + kin.n_hat * s.theta_f.diff(s.t)).diff(s.t)))
    rvec = h * R[:, 2]
    a_axle = in_z(_plain(kin.p_axle.diff(s.t, 2)))
    a_p = a_axle + _cross(alpha, rvec) + _cross(w, _cross(w, rvec))
    return accel() - R.T * (a_p - g_vec)


def records(Record):
    """Design records of the sensors (each cross-check must vanish, else derive/ stops)."""
    from .record import DESIGN
    frame = _plain(R_b)
    if not (_zero(frame[:, 1] - _plain(kin.n_hat))
            and _zero(frame * sp.Matrix([0, 0, s.l]) - _plain(kin.p_pend - kin.p_axle))):
        raise ArithmeticError("R_b is not the frame of kinematics (y_b = n, z_b along the pendulum)")
    if not _zero(gyro_defect()):
        raise ArithmeticError(f"gyro != (phi' e_z + theta' n) in b: {gyro_defect()}")
    if not _zero(accel_defect()):
        raise ArithmeticError(f"accel != rigid-body transport from the axle: {accel_defect()}")
    rest = {s.v: 0, s.omega: 0, s.thetad: 0, s.vdot: 0, s.omegadot: 0, s.thetadd: 0, s.theta: 0}
    f0 = accel().subs(rest)
    if list(f0) != [0, 0, s.g]:
        raise ArithmeticError(f"specific force at rest upright is {list(f0)}, not (0, 0, g)")
    enc = {a: encoders(a) for a in el.ACTUATIONS}
    rel = (enc["wheel"] - enc["body"]).applyfunc(sp.simplify)
    if list(rel) != [s.thetad, s.thetad]:
        raise ArithmeticError(f"wheel - body encoder rates = {list(rel)}, not theta' each")
    out = [Record(
        "IMU (gyro, specific force), wip_imu", "(not in the paper), Section 2.3 kinematics",
        "(the paper's controller measures the exact state)",
        f"gyro = {sp.sstr(list(gyro()))}; accel = {sp.sstr(list(accel()))}",
        DESIGN,
        "Body frame b = R_z(phi) R_y(theta) of the ground frame: y_b = n (the axle, to the left), "
        "z_b along the pendulum axis, theta > 0 forward; R_b (0, 0, l) = p_pend - p_axle.  gyro = vee(R_b^T R_b'), "
        "equal to phi' e_z + theta' n projected on b.  accel = R_b^T (a_P + (0, 0, g)), the specific "
        "force of the point P h above the axle on the pendulum axis, with q', q'' written in z = "
        "[v, omega, theta'] and z' = [vdot, omegadot, thetaddot] (q' = S(q) z and its derivative); "
        "equal to the rigid-body transport a_axle + alpha x r + w x (w x r); (0, 0, g) at rest upright.  "
        "wip_imu(x, xdot, p, h) takes z' from xdot[4:7] (the output of wip_plant or wip_plant_body), "
        "so it does not depend on the actuation; xdot[0:4] are not used."),
        Record(
        "encoders, wip_encoders and wip_encoders_body", "(not in the paper), Section 2.3 rolling",
        "(the paper's controller measures the exact state)",
        f"wheel: {sp.sstr(list(enc['wheel']))}; body: {sp.sstr(list(enc['body']))}",
        DESIGN,
        "An encoder measures the angle through which its motor does work (euler_lagrange.motor_rates): "
        "the wheel's spin about the axle n for wheel-mounted motors (wip_encoders, equal to "
        "wip_wheel_rates), the spin relative to the pitching body theta_i' - theta' for body-mounted ones "
        "(wip_encoders_body).  [left, right], positive rolling forward; wheel - body = theta' for each.")]
    return out
