"""Cross-check of the derived plant against an independent rigid-body engine (MuJoCo).

``python -m wipcas.analysis.validate`` (``make validate``, part of ``make test``) builds an MJCF
model of a *physically consistent* vehicle (:class:`RigidVehicle`), maps it exactly
onto the lumped parameters of the derivation (:meth:`RigidVehicle.params`), and
integrates MuJoCo next to ``wip_plant`` (cvodes, tight tolerances) from the same
initial states under the same wheel torques.  It prints the maximum deviations in
theta, v, omega, x, y and phi for each case and fails above :data:`THRESHOLDS`.

The MuJoCo model
    * chassis: one body with a free joint, origin on the axle midpoint, centre of
      mass on the axle, principal inertia (I_c_yaw, I_c_pitch, I_c_yaw);
    * bob: a child body fixed at distance l above the axle, mass m_p and an
      isotropic inertia of its own, I_bob;
    * wheels: two bodies with hinges about the axle (y), mass m_w, inertia
      (I_d, J_w, I_d); their collision geometry is a *sphere* of radius r, the
      point contact of the rolling model (a cylinder touches the plane at its two
      rim edges, which scrub when the vehicle yaws).  condim 3, mu = 3, elliptic
      cones, semi-implicit Euler at 1e-4 s.
    * wheel actuation (the paper's B-bar, actuation "wheel"): a torque about the
      axle applied to each wheel body through ``xfrc_applied``, with no reaction
      on the chassis.

Mapping onto ``Params`` (what each lumped inertia includes)::

    J_c   = I_c_pitch + I_bob                       (the bob's own inertia included)
    J_v   = I_c_yaw + I_bob + 2 I_d                 (chassis and bob yaw inertia and
                                                     the wheels' diametral inertia)
    J_phi = J_v + (m_w + J_w / r^2) d^2 / 2

For the model's T_c = J_c theta'^2/2 + J_v phi'^2/2 to be exact, the chassis' roll
and yaw inertias must be equal (else the yaw inertia would depend on theta).

The residual is MuJoCo's own time discretisation: every case is also run at half
the step, and the deviation shrinks (first order), see ``main``.

This module imports ``mujoco`` and is not imported by the rest of wipcas.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field

import casadi as ca
import mujoco
import numpy as np

from wipcas.model.exported import STATE_NAMES
from wipcas.model import exported as model
from wipcas.model.params import Params

#: compared quantities, in the order of the table
QUANTITIES = ("theta", "v", "omega", "x", "y", "phi")
_IDX = {"x": 0, "y": 1, "phi": 2, "theta": 3, "v": 4, "omega": 5, "theta_dot": 6}

#: Pass thresholds on the max deviation of the derived plant from MuJoCo at
#: dt = 1e-4 s (rad, m/s, rad/s, m, m, rad).  The measured residuals are at most
#: 2.2e-3 (omega, spinning in place) and halve when MuJoCo's step is halved, i.e.
#: they are MuJoCo's first-order time discretisation; the thresholds are ~2.3x the
#: worst measured value and far below the deviations of a wrong model (the printed
#: model's factor 2 in g_omega and missing gyroscopic terms move omega by 0.5-8
#: rad/s; leaving the wheels' diametral inertia out of J_phi moves it by 6.7e-2).
THRESHOLDS = {"theta": 5e-3, "v": 5e-3, "omega": 5e-3, "x": 5e-3, "y": 5e-3, "phi": 5e-3}
#: Contact time constant of the wheel-floor contact (solref), in MuJoCo time steps.
#: MuJoCo's contacts are soft; with its default (0.02 s, impedance 0.9-0.95) the
#: wheels creep and sink enough to leave a residual of 1e-2 that does not shrink
#: with the step.  Tied to the step (20 dt = 2 ms at 1e-4 s, solimp 0.99), the
#: contact stiffens as the step shrinks and the whole residual is discretisation.
CONTACT_STEPS = 20
#: Halving the step must reduce the largest relative deviation by at least this factor.
MIN_SHRINK = 1.5
#: Height of the IMU site above the axle in the MuJoCo model (m); wip_imu's h.
IMU_HEIGHT = 0.6
#: sensor quantities compared with wip_imu / wip_encoders, in the order of the sensor table
SENSORS = ("gyro", "accel", "enc_wheel", "enc_body")


@dataclass(frozen=True)
class RigidVehicle:
    """A physically consistent vehicle made of rigid bodies (SI units)."""

    m_p: float = 3.0
    """Mass of the bob, kg."""
    I_bob: float = 0.012
    """The bob's own (isotropic) inertia about its centre, kg*m^2 (solid sphere of 0.1 m)."""
    m_c: float = 5.0
    """Mass of the chassis, centre of mass on the axle, kg."""
    I_c_pitch: float = 0.5
    """Chassis inertia about the axle, kg*m^2."""
    I_c_yaw: float = 0.4
    """Chassis inertia about its vertical (and, equal, its roll) axis, kg*m^2."""
    m_w: float = 1.0
    """Mass of each wheel, kg."""
    J_w: float = 0.125
    """Wheel inertia about the axle, kg*m^2 (uniform disc, m_w r^2 / 2)."""
    I_d: float = 0.0625
    """Wheel inertia about a diameter, kg*m^2 (thin uniform disc, m_w r^2 / 4)."""
    r: float = 0.5
    """Wheel radius, m."""
    l: float = 1.0
    """Axle to bob centre, m."""
    d: float = 1.0
    """Track width (distance between the wheels), m."""
    g: float = 9.81
    """Gravity, m/s^2."""

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RigidVehicle.{name} = {value!r}: must be a finite number > 0")
        if self.J_w > 2 * self.I_d or self.J_w > self.m_w * self.r**2:
            raise ValueError(f"RigidVehicle: wheel inertia (J_w = {self.J_w}, I_d = {self.I_d}) "
                             "violates J_w <= 2 I_d and J_w <= m_w r^2")
        if self.I_c_pitch > 2 * self.I_c_yaw:
            raise ValueError(f"RigidVehicle: chassis inertia violates I_c_pitch <= 2 I_c_yaw")

    @property
    def J_c(self) -> float:
        """Pitch inertia about the axle of everything but the bob's point mass, kg*m^2:
        the chassis' pitch inertia plus the bob's own inertia (Params.J_c)."""
        return self.I_c_pitch + self.I_bob

    @property
    def J_v(self) -> float:
        """Yaw inertia J_v of (8), kg*m^2: the chassis' and the bob's own yaw inertia plus the
        two wheels' diametral inertia 2 I_d."""
        return self.I_c_yaw + self.I_bob + 2 * self.I_d

    def params(self) -> Params:
        """The lumped parameters of the derivation, mapped exactly (module docstring)."""
        J_phi = self.J_v + (self.m_w + self.J_w / self.r**2) * self.d**2 / 2
        return Params(m_p=self.m_p, m_c=self.m_c, m_w=self.m_w, J_w=self.J_w, J_phi=J_phi,
                      J_c=self.J_c, r=self.r, l=self.l, d=self.d, g=self.g)

    def mjcf(self, timestep: float = 1e-4, actuation: str = "wheel",
             imu_height: float = IMU_HEIGHT) -> str:
        """MJCF text.  ``actuation`` "wheel": torques through xfrc_applied on the wheels;
        "body": hinge motors between chassis and wheels (reaction on the chassis).
        Sensors (:data:`SENSORS`, they do not act on the dynamics): ``gyro`` and
        ``accelerometer`` on the site ``imu`` of the chassis, ``imu_height`` above the axle
        with the chassis' axes (the body frame b of wip_imu); ``jointvel`` of each hinge (the
        wheel relative to the chassis: a body-mounted motor's encoder); ``gyro`` on a site
        at each wheel centre (its y component is the wheel's absolute spin: a wheel-mounted
        motor's encoder)."""
        if actuation not in ("wheel", "body"):
            raise ValueError(f"actuation = {actuation!r}: must be 'wheel' or 'body'")
        if not (math.isfinite(imu_height) and 0 <= imu_height <= 10):
            raise ValueError(f"imu_height = {imu_height!r}: must be in [0, 10] m")
        h = self.d / 2
        tc = CONTACT_STEPS * timestep
        wheel = lambda side, y: f"""
      <body name="wheel_{side}" pos="0 {y:.17g} 0">
        <joint name="hinge_{side}" type="hinge" axis="0 1 0" damping="0" armature="0"/>
        <inertial pos="0 0 0" mass="{self.m_w:.17g}" diaginertia="{self.I_d:.17g} {self.J_w:.17g} {self.I_d:.17g}"/>
        <geom type="sphere" size="{self.r:.17g}" condim="3" friction="3 0 0" solref="{tc:.17g} 1" solimp="0.99 0.99 0.001"/>
        <site name="wheel_site_{side}" pos="0 0 0"/>
      </body>"""
        motors = ("" if actuation == "wheel" else """
  <actuator>
    <motor name="tau_l" joint="hinge_l" gear="1"/>
    <motor name="tau_r" joint="hinge_r" gear="1"/>
  </actuator>""")
        return f"""<mujoco model="wip">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep:.17g}" gravity="0 0 {-self.g:.17g}" integrator="Euler" cone="elliptic"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" condim="3" friction="3 0 0" solref="{tc:.17g} 1" solimp="0.99 0.99 0.001"/>
    <body name="chassis" pos="0 0 {self.r:.17g}">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{self.m_c:.17g}" diaginertia="{self.I_c_yaw:.17g} {self.I_c_pitch:.17g} {self.I_c_yaw:.17g}"/>
      <geom type="box" size="0.05 {h:.17g} 0.05" contype="0" conaffinity="0"/>
      <site name="imu" pos="0 0 {imu_height:.17g}"/>
      <body name="bob" pos="0 0 {self.l:.17g}">
        <inertial pos="0 0 0" mass="{self.m_p:.17g}" diaginertia="{self.I_bob:.17g} {self.I_bob:.17g} {self.I_bob:.17g}"/>
        <geom type="sphere" size="0.1" contype="0" conaffinity="0"/>
      </body>{wheel("l", h)}{wheel("r", -h)}
    </body>
  </worldbody>{motors}
  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accel" site="imu"/>
    <jointvel name="hinge_rate_l" joint="hinge_l"/>
    <jointvel name="hinge_rate_r" joint="hinge_r"/>
    <gyro name="wheel_gyro_l" site="wheel_site_l"/>
    <gyro name="wheel_gyro_r" site="wheel_site_r"/>
  </sensor>
</mujoco>"""


@dataclass(frozen=True)
class Torque:
    """tau_i(t) = const_i + amp_i sin(2 pi freq_i t), N*m, for i = l, r."""

    const: tuple[float, float] = (0.0, 0.0)
    amp: tuple[float, float] = (0.0, 0.0)
    freq: tuple[float, float] = (1.0, 1.0)

    def __call__(self, t, sin=math.sin):
        return [c + a * sin(2 * math.pi * f * t) for c, a, f in zip(self.const, self.amp, self.freq)]


@dataclass(frozen=True)
class Case:
    """One cross-check case: an initial state ``x0``, a run of ``t_end`` seconds under the
    torques ``torque``, with wheel- or body-mounted motors (``actuation``)."""

    name: str
    x0: tuple
    """Initial state [x, y, phi, theta, v, omega, theta_dot]."""
    t_end: float
    torque: Torque = field(default_factory=Torque)
    actuation: str = "wheel"


CASES = (
    Case("falling from a tilt", (0, 0, 0, 0.1, 0, 0, 0), 1.0),
    Case("moving forward", (0, 0, 0, 0.02, 1.0, 0, 0), 1.0),
    Case("turning", (0, 0, 0, 0.05, 1.0, 0.8, 0), 1.0, Torque(const=(-0.2, 0.4))),
    Case("spinning in place", (0, 0, 0.3, 0.1, 0, 3.0, 0), 1.0),
    Case("swinging below the axle", (0, 0, 0, math.pi - 0.6, 0.5, 1.0, 0), 2.0),
    Case("constant torques", (0, 0, 0, 0, 0, 0, 0), 1.0, Torque(const=(0.5, 1.0))),
    Case("sinusoidal torques", (0, 0, 0, math.pi, 0, 0, 0), 2.0,
         Torque(amp=(2.0, 3.0), freq=(1.0, 1.5))),
)


# --------------------------------------------------------------------------- MuJoCo side
def _quat(phi, theta):
    """Quaternion of R = Rz(phi) Ry(theta)."""
    qz = np.array([math.cos(phi / 2), 0, 0, math.sin(phi / 2)])
    qy = np.array([math.cos(theta / 2), 0, math.sin(theta / 2), 0])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, qz, qy)
    return out


def _set_state(m, dat, veh: RigidVehicle, x0):
    X, Y, phi, th, v, w, thd = (float(c) for c in x0)
    t_hat = np.array([math.cos(phi), math.sin(phi), 0.0])
    n_hat = np.array([-math.sin(phi), math.cos(phi), 0.0])
    q = _quat(phi, th)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    R = R.reshape(3, 3)
    dat.qpos[:7] = [X, Y, veh.r, *q]
    dat.qvel[:3] = v * t_hat
    dat.qvel[3:6] = R.T @ (w * np.array([0, 0, 1.0]) + thd * n_hat)   # local angular velocity
    # rolling: absolute spin rates (Section 2.3); the hinge rate is relative to the chassis
    spin_l = v / veh.r - w * veh.d / (2 * veh.r)
    spin_r = v / veh.r + w * veh.d / (2 * veh.r)
    dat.qvel[m.joint("hinge_l").dofadr[0]] = spin_l - thd
    dat.qvel[m.joint("hinge_r").dofadr[0]] = spin_r - thd
    mujoco.mj_forward(m, dat)


def _observe(dat, chassis):
    R = dat.xmat[chassis].reshape(3, 3)
    n_hat = R[:, 1]                                     # the axle (no roll)
    phi = math.atan2(-n_hat[0], n_hat[1])
    t_hat = np.array([math.cos(phi), math.sin(phi), 0.0])
    z_b = R[:, 2]
    theta = math.atan2(z_b @ t_hat, z_b[2])
    w_world = R @ dat.qvel[3:6]
    return [dat.qpos[0], dat.qpos[1], phi, theta, dat.qvel[:3] @ t_hat, w_world[2], w_world @ n_hat]


def _apply_torques(m, dat, case: Case, chassis, wheels) -> None:
    """The case's wheel torques at dat.time: xfrc_applied about the axle (wheel actuation)
    or the hinge motors' ctrl (body actuation)."""
    tau = case.torque(dat.time)
    if case.actuation == "wheel":
        axle = dat.xmat[chassis].reshape(3, 3)[:, 1]
        for b, tq in zip(wheels, tau):
            dat.xfrc_applied[b, 3:6] = tq * axle
    else:
        dat.ctrl[:] = tau


def _read_sensors(m, dat) -> list[float]:
    """[gyro (3), accel (3), wheel-mounted encoders (2), body-mounted encoders (2)] of the
    MuJoCo sensors (mjcf): the wheel gyros' y component is the wheel's absolute spin about
    the axle, the hinge rate its spin relative to the chassis."""
    s = lambda name: np.array(dat.sensor(name).data)  # noqa: E731
    return [*s("gyro"), *s("accel"), s("wheel_gyro_l")[1], s("wheel_gyro_r")[1],
            *s("hinge_rate_l"), *s("hinge_rate_r")]


def run_mujoco(veh: RigidVehicle, case: Case, dt: float, dt_out: float = 1e-3,
               sensors: bool = False, imu_height: float = IMU_HEIGHT):
    """(t, states N x 7) of MuJoCo on the output grid; phi and theta unwrapped.  With
    ``sensors``, also the readings N x 10 (:func:`_read_sensors`) at each output time:
    the torques of that time are applied and ``mj_forward`` evaluates the accelerations."""
    m = mujoco.MjModel.from_xml_string(veh.mjcf(dt, case.actuation, imu_height))
    dat = mujoco.MjData(m)
    _set_state(m, dat, veh, case.x0)
    chassis = m.body("chassis").id
    wheels = (m.body("wheel_l").id, m.body("wheel_r").id)
    n_out = int(round(case.t_end / dt_out))
    per = int(round(dt_out / dt))
    ts, xs, ss = [0.0], [_observe(dat, chassis)], []

    def sense():
        _apply_torques(m, dat, case, chassis, wheels)
        mujoco.mj_forward(m, dat)
        ss.append(_read_sensors(m, dat))

    if sensors:
        sense()
    for k in range(n_out):
        for _ in range(per):
            mujoco.mj_step1(m, dat)
            _apply_torques(m, dat, case, chassis, wheels)
            mujoco.mj_step2(m, dat)
        mujoco.mj_kinematics(m, dat)
        ts.append((k + 1) * dt_out)
        xs.append(_observe(dat, chassis))
        if sensors:
            sense()
    xs = np.array(xs)
    xs[:, 2] = np.unwrap(xs[:, 2])
    xs[:, 3] = np.unwrap(xs[:, 3])
    if sensors:
        return np.array(ts), xs, np.array(ss)
    return np.array(ts), xs


# --------------------------------------------------------------------------- derived side
def plant_function(variant: str, actuation: str) -> ca.Function:
    """wip_plant[_printed] for wheel actuation; wip_plant_body (derived only) for body."""
    return model.plant(variant) if actuation == "wheel" else model.plant(variant, actuation)


def run_model(params: Params, case: Case, t_grid, variant: str = "derived"):
    """wip_plant (or wip_plant_printed) from case.x0 under case.torque, cvodes with
    rtol = atol = 1e-11, on ``t_grid``."""
    f = plant_function(variant, case.actuation)
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", 7)
    u = ca.vertcat(*case.torque(t, sin=ca.sin))
    dae = {"x": x, "t": t, "ode": f(x, u, ca.DM(params.as_vector()))}
    F = ca.integrator("F", "cvodes", dae, 0.0, list(t_grid[1:]),
                      {"abstol": 1e-11, "reltol": 1e-11, "max_num_steps": 10**6})
    out = np.array(F(x0=np.array(case.x0, dtype=float))["xf"]).T
    return np.vstack([np.array(case.x0, dtype=float), out])


def model_sensors(params: Params, case: Case, t_grid, states, imu_height: float = IMU_HEIGHT):
    """wip_imu and wip_encoders[_body] along a derived trajectory: N x 10 in the order of
    :func:`_read_sensors`; xdot from wip_plant (the case's actuation) under the case's torques."""
    p = ca.DM(params.as_vector())
    f = plant_function("derived", case.actuation)
    imu, enc_w, enc_b = model.imu(), model.encoders("wheel"), model.encoders("body")
    out = []
    for t, x in zip(t_grid, states):
        xdot = f(x, case.torque(float(t)), p)
        g, a = imu(x, xdot, p, imu_height)
        out.append(np.concatenate([g.full().ravel(), a.full().ravel(), enc_w(x, p).full().ravel(),
                                   enc_b(x, p).full().ravel()]))
    return np.array(out)


#: The accelerometer is compared from this time on (s): MuJoCo starts the wheels exactly
#: touching the floor, and its soft contact takes a few contact time constants to carry the
#: weight (the accelerometer reads free fall at t = 0, 10.2 m/s^2 one step later).
ACCEL_SETTLE = 0.02
#: Cases whose accelerometer is compared.  In the others MuJoCo drops one loaded wheel's
#: sphere-plane contact for single steps (seen at 48 N of normal force in "constant
#: torques"): the states and the gyro barely notice, but the specific force carries
#: 1-4 m/s^2 spikes that do not shrink with the step (a contact margin to keep the contact
#: breaks the state agreement instead).  docs/sensors.md gives the numbers.
ACCEL_CASES = ("falling from a tilt", "moving forward", "sinusoidal torques")

_SENSOR_COLS = {"gyro": slice(0, 3), "accel": slice(3, 6), "enc_wheel": slice(6, 8),
                "enc_body": slice(8, 10)}
#: Pass thresholds on the max deviation of the derived sensors from MuJoCo's at dt = 1e-4 s
#: (rad/s, m/s^2, rad/s, rad/s); see docs/sensors.md for the measured values.
SENSOR_THRESHOLDS = {"gyro": 5e-3, "accel": 5e-2, "enc_wheel": 1e-2, "enc_body": 1e-2}


def sensor_deviations(a, b, t=None) -> dict[str, float]:
    """Max |a - b| per sensor group over the run (all components); the accelerometer's from
    t >= ACCEL_SETTLE when the output times ``t`` are given."""
    keep = slice(None) if t is None else np.asarray(t) >= ACCEL_SETTLE
    out = {q: float(np.max(np.abs(a[:, c] - b[:, c]))) for q, c in _SENSOR_COLS.items()}
    c = _SENSOR_COLS["accel"]
    out["accel"] = float(np.max(np.abs(a[keep, c] - b[keep, c])))
    return out


def _sensor_relative(dev, case_name) -> float:
    qs = [q for q in SENSORS if q != "accel" or case_name in ACCEL_CASES]
    return max(dev[q] / SENSOR_THRESHOLDS[q] for q in qs)


def deviations(a, b) -> dict[str, float]:
    """Largest absolute difference per quantity of :data:`QUANTITIES` between two state
    histories ``a`` and ``b`` (rows: samples, columns: the state order)."""
    return {q: float(np.max(np.abs(a[:, _IDX[q]] - b[:, _IDX[q]]))) for q in QUANTITIES}


def _relative(dev) -> float:
    return max(dev[q] / THRESHOLDS[q] for q in QUANTITIES)


def available_cases() -> tuple[Case, ...]:
    """CASES, plus each of them under body-mounted actuation when the model has it."""
    if not hasattr(model, "Actuation"):
        return CASES
    body = tuple(Case(c.name, c.x0, c.t_end, c.torque, "body") for c in CASES
                 if c.torque != Torque())
    return CASES + body


def validate(veh: RigidVehicle | None = None, dt: float = 1e-4, cases=None):
    """Rows of the table: one dict per case (deviations of derived and printed, at dt
    and dt/2 for the derived)."""
    veh = veh or RigidVehicle()
    p = veh.params()
    rows = []
    for case in cases or available_cases():
        t, mj, s1 = run_mujoco(veh, case, dt, sensors=True)
        _, mj2, s2 = run_mujoco(veh, case, dt / 2, sensors=True)
        der = run_model(p, case, t)
        sen = model_sensors(p, case, t, der)
        # the printed matrices exist for the paper's wheel actuation only
        pri = run_model(p, case, t, "printed") if case.actuation == "wheel" else None
        rows.append({"case": case.name, "actuation": case.actuation, "t_end": case.t_end,
                     "derived": deviations(der, mj), "derived_half_dt": deviations(der, mj2),
                     "sensors": sensor_deviations(sen, s1, t),
                     "sensors_half_dt": sensor_deviations(sen, s2, t),
                     "printed": None if pri is None else deviations(pri, mj)})
    return rows


def check(rows) -> list[str]:
    """Failures (empty when the validation passes)."""
    fails = []
    for r in rows:
        label = f"{r['case']} ({r['actuation']})"
        for q in QUANTITIES:
            if not r["derived"][q] <= THRESHOLDS[q]:
                fails.append(f"{label}: max |d{q}| = {r['derived'][q]:.3g} > {THRESHOLDS[q]:g}")
        shrink = _relative(r["derived"]) / max(_relative(r["derived_half_dt"]), 1e-300)
        if shrink < MIN_SHRINK:
            fails.append(f"{label}: halving MuJoCo's step shrank the deviation only "
                         f"{shrink:.2f}x (< {MIN_SHRINK}): not a discretisation residual")
        if "sensors" not in r:
            continue
        for q in SENSORS:
            if q == "accel" and r["case"] not in ACCEL_CASES:
                continue
            if not r["sensors"][q] <= SENSOR_THRESHOLDS[q]:
                fails.append(f"{label}: sensors: max |d{q}| = {r['sensors'][q]:.3g} > "
                             f"{SENSOR_THRESHOLDS[q]:g}")
        shrink = (_sensor_relative(r["sensors"], r["case"])
                  / max(_sensor_relative(r["sensors_half_dt"], r["case"]), 1e-300))
        if shrink < MIN_SHRINK:
            fails.append(f"{label}: sensors: halving MuJoCo's step shrank the deviation only "
                         f"{shrink:.2f}x (< {MIN_SHRINK}): not a discretisation residual")
    turning = [r for r in rows if r["printed"] is not None
               and r["case"] in ("turning", "spinning in place")]
    for r in turning:
        if not r["printed"]["omega"] > 10 * r["derived"]["omega"] + 0.05:
            fails.append(f"{r['case']}: the printed model is not visibly wrong "
                         f"(omega {r['printed']['omega']:.3g} vs derived {r['derived']['omega']:.3g})")
    return fails


def table(rows, dt: float) -> str:
    """The Markdown table of deviations of :func:`validate`'s ``rows`` at MuJoCo step ``dt``
    (derived plant at dt and dt/2, with the shrink factor, and the printed model)."""
    head = ("| case | act. | T s | model | " + " | ".join(f"max Δ{q}" for q in QUANTITIES)
            + " | shrink at dt/2 |")
    lines = [head, "|---|---|---|---|" + "---|" * len(QUANTITIES) + "---|"]
    for r in rows:
        shrink = _relative(r["derived"]) / max(_relative(r["derived_half_dt"]), 1e-300)
        for mdl, label, extra in (("derived", f"derived, dt={dt:g}", f"{shrink:.2f}x"),
                                  ("derived_half_dt", f"derived, dt={dt / 2:g}", ""),
                                  ("printed", f"printed, dt={dt:g}", "")):
            if r[mdl] is None:
                continue
            lines.append(f"| {r['case']} | {r['actuation']} | {r['t_end']:g} | {label} | "
                         + " | ".join(f"{r[mdl][q]:.1e}" for q in QUANTITIES) + f" | {extra} |")
    lines.append("")
    lines.append("thresholds (derived, dt = %g): " % dt
                 + ", ".join(f"{q} {THRESHOLDS[q]:g}" for q in QUANTITIES)
                 + f"; halving dt must shrink the worst relative deviation >= {MIN_SHRINK}x")
    return "\n".join(lines)


def sensor_table(rows, dt: float) -> str:
    """MuJoCo's gyro, accelerometer and encoders against wip_imu / wip_encoders[_body]."""
    lines = [f"| case | act. | MuJoCo dt | " + " | ".join(f"max Δ{q}" for q in SENSORS)
             + " | shrink at dt/2 |", "|---|---|---|" + "---|" * len(SENSORS) + "---|"]
    for r in rows:
        shrink = (_sensor_relative(r["sensors"], r["case"])
                  / max(_sensor_relative(r["sensors_half_dt"], r["case"]), 1e-300))
        for key, d, extra in (("sensors", dt, f"{shrink:.2f}x"), ("sensors_half_dt", dt / 2, "")):
            cells = [f"{r[key][q]:.1e}" + ("" if q != "accel" or r["case"] in ACCEL_CASES
                                           else " (not checked)") for q in SENSORS]
            lines.append(f"| {r['case']} | {r['actuation']} | {d:g} | " + " | ".join(cells)
                         + f" | {extra} |")
    lines.append("")
    lines.append(f"IMU at h = {IMU_HEIGHT:g} m; thresholds (dt = {dt:g}): "
                 + ", ".join(f"{q} {SENSOR_THRESHOLDS[q]:g}" for q in SENSORS)
                 + f"; accel from t >= {ACCEL_SETTLE:g} s; enc_wheel: wheel-site gyro y vs "
                 "wip_encoders, enc_body: hinge jointvel vs wip_encoders_body")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m wipcas.analysis.validate [--dt S]`` (``make validate``): run every case,
    print the table of deviations; returns 0, or 1 when a check fails (2: bad ``--dt``)."""
    ap = argparse.ArgumentParser(prog="python -m wipcas.analysis.validate", description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-4, help="MuJoCo time step, s (default 1e-4)")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.dt) and 0 < args.dt <= 1e-3):
        print(f"wipcas.analysis.validate: --dt = {args.dt}: must be in (0, 1e-3] s", file=sys.stderr)
        return 2
    veh = RigidVehicle()
    t0 = time.perf_counter()
    rows = validate(veh, args.dt)
    p = veh.params()
    print(f"MuJoCo {mujoco.__version__} against wip_plant (cvodes, tol 1e-11); vehicle "
          + ", ".join(f"{k} = {v:.6g}" for k, v in p.as_dict().items()))
    print(table(rows, args.dt))
    print()
    print(f"Sensors: MuJoCo gyro, accelerometer (site 'imu'), wheel gyros and hinge jointvel "
          f"against wip_imu, wip_encoders, wip_encoders_body along the derived trajectories")
    print(sensor_table(rows, args.dt))
    fails = check(rows)
    print(f"({time.perf_counter() - t0:.1f} s)")
    if fails:
        print("VALIDATION FAILED:\n  " + "\n  ".join(fails))
        return 1
    print("validation passed")
    return 0



# --------------------------------------------------------------------------- identification logs
def identification_log(veh: RigidVehicle, scenario, spec, dt: float = 1e-4, noise=None,
                       seed: int = 0):
    """A log of ``veh`` in MuJoCo under an identification experiment (issue 19): every
    ``spec.dt`` the scenario's controller step (:func:`wipcas.sim.discrete.
    controller_step_function`, wheel actuation) on the observed state plus the multisine of
    :mod:`wipcas.analysis.experiment`, held while MuJoCo integrates at ``dt``.  Returns
    the log's columns {t, tau_l, tau_r, states} with Gaussian noise ``noise[state]`` (std)
    added from ``numpy.random.default_rng(seed)``."""
    from wipcas.analysis.experiment import multisine
    from wipcas.sim.closedloop import initial_state
    from wipcas.sim.discrete import controller_step_function
    ctrl = scenario.controller
    Fc = controller_step_function(ctrl.structure)
    c = ctrl.param_vector()
    m = mujoco.MjModel.from_xml_string(veh.mjcf(dt, "wheel"))
    dat = mujoco.MjData(m)
    X0 = initial_state(scenario)
    _set_state(m, dat, veh, X0[:7])
    chassis = m.body("chassis").id
    wheels = (m.body("wheel_l").id, m.body("wheel_r").id)
    N = spec.n_samples
    t = np.arange(N) * spec.dt
    exc = multisine(spec, t)
    ref = np.asarray(scenario.trajectory.function().map(N)(t.reshape(1, -1)))
    per = int(round(spec.dt / dt))
    a = X0[7:]
    xs, taus = [], []
    for k in range(N):
        mujoco.mj_kinematics(m, dat)
        x = np.array(_observe(dat, chassis))
        if xs:                                       # unwrap phi against the previous sample
            x[2] = xs[-1][2] + (x[2] - xs[-1][2] + math.pi) % (2 * math.pi) - math.pi
        tau, a = Fc(x, ref[:, k], a, spec.dt, c)
        tau = np.clip(np.asarray(tau).ravel() + exc[k], -ctrl.torque_limit, ctrl.torque_limit)
        a = np.asarray(a).ravel()
        xs.append(x)
        taus.append(tau)
        for _ in range(per):
            mujoco.mj_step1(m, dat)
            axle = dat.xmat[chassis].reshape(3, 3)[:, 1]
            for b, tq in zip(wheels, tau):
                dat.xfrc_applied[b, 3:6] = tq * axle
            mujoco.mj_step2(m, dat)
    xs, taus = np.array(xs), np.array(taus)
    rng = np.random.default_rng(seed)
    out = {"t": t, "tau_l": taus[:, 0], "tau_r": taus[:, 1]}
    for i, n in enumerate(STATE_NAMES):
        s = float((noise or {}).get(n, 0.0))
        out[n] = xs[:, i] + (rng.normal(0.0, s, N) if s > 0 else 0.0)
    return out


# --------------------------------------------------------------------------- identification cases
#: noise std added to the MuJoCo identification logs (SI units: rad, rad/s, m/s, rad/s); the
#: logs have exactly these measured columns
ID_NOISE = {"theta": 0.002, "theta_dot": 0.01, "v": 0.01, "omega": 0.01}
#: the identification criterion of issue 19: |estimate / truth - 1| below this
ID_TOLERANCE = 0.03

#: a small consistent rigid vehicle: r 0.1 m, l 0.25 m, 2 kg in all (a fifth of the paper's
#: size, a seventh of its mass)
SMALL_VEHICLE = RigidVehicle(m_p=0.8, I_bob=0.0005, m_c=0.8, I_c_pitch=0.01, I_c_yaw=0.008,
                             m_w=0.2, J_w=0.001, I_d=0.0005, r=0.1, l=0.25, d=0.3)


@dataclass(frozen=True)
class IdCase:
    """One MuJoCo identification log of ``make validate``: ``vehicle`` balanced by the
    experiment's lqr controller (designed for the guess) along a circle of ``radius`` m at
    ``omega`` rad/s, the multisine of :mod:`wipcas.analysis.experiment` added; the guess is
    the truth (``vehicle.params()``) times ``guess_factors``, and ``free`` is fitted."""

    name: str
    vehicle: RigidVehicle
    radius: float
    """Circle radius of the reference, m."""
    omega: float
    """Yaw rate of the reference, rad/s."""
    free: tuple = ("l", "J_c", "J_phi")
    guess_factors: tuple = (("l", 0.8), ("J_c", 1.2), ("J_phi", 1.2))
    seed: int = 3
    """Seed of the added sensor noise."""

    def truth(self) -> Params:
        """The rigid vehicle's exact lumped parameters (:meth:`RigidVehicle.params`)."""
        return self.vehicle.params()

    def guess(self) -> Params:
        """The starting guess of the fit: the truth with ``guess_factors`` applied."""
        t = self.truth()
        return t.replace(**{k: getattr(t, k) * f for k, f in self.guess_factors})


#: the two vehicles of different size whose logs ``make validate`` writes and identifies
#: (the small one needs a slower reference: v_d = 1 m/s from rest tilts it past the limit)
ID_CASES = (IdCase("rigid_default", RigidVehicle(), radius=2.0, omega=0.5),
            IdCase("rigid_small", SMALL_VEHICLE, radius=1.0, omega=0.2))


def id_experiment(case: IdCase, duration_s: float):
    """(experiment scenario, ExperimentSpec) of ``case``: what a user would run, designed
    on the *guess* (the truth is only in MuJoCo): the lqr controller for the guess, the
    default multisine with amplitudes made safe on the guess (:func:`wipcas.analysis.
    experiment.safe_amplitudes`)."""
    from wipcas.analysis import experiment as ex
    from wipcas.control.trajectory import Trajectory
    from wipcas.design import tune
    from wipcas.sim.scenario import Scenario
    guess = case.guess()
    sc = Scenario.paper("corrected", vehicle=guess, gains="defaults", actuation="wheel",
                        trajectory=Trajectory("circle", {"radius": case.radius,
                                                         "omega": case.omega}))
    esc = ex.experiment_scenario(sc)
    spec = ex.default_spec(guess, tune.linearise(guess).omega0, duration_s=duration_s)
    spec, _ = ex.safe_amplitudes(esc, spec, guess)
    return esc, spec


def id_rows(case: IdCase, table) -> list[dict]:
    """Per free parameter of ``case``: truth, estimate, interval, error and the verdict,
    from ``table`` (:meth:`wipcas.analysis.identify.Identified.table`)."""
    truth = case.truth()
    rows = []
    for row in table:
        t = getattr(truth, row["name"])
        err = abs(row["value"] / t - 1.0)
        inside = bool(row["reported"] and row["lo"] <= t <= row["hi"])
        rows.append({"case": case.name, "name": row["name"], "truth": t, "value": row["value"],
                     "lo": row["lo"], "hi": row["hi"], "error": err, "inside": inside,
                     "reported": row["reported"],
                     "ok": bool(row["reported"] and inside and err <= ID_TOLERANCE)})
    return rows


def id_check(rows) -> list[str]:
    """Failures of the identification rows (empty when each parameter is reported, within
    :data:`ID_TOLERANCE` of the truth and inside its 95 % interval)."""
    fails = []
    for r in rows:
        if not r["reported"]:
            fails.append(f"{r['case']}: {r['name']} reported as not identifiable")
            continue
        if not r["error"] <= ID_TOLERANCE:
            fails.append(f"{r['case']}: {r['name']} = {r['value']:.6g} is {100 * r['error']:.2f} % "
                         f"from the truth {r['truth']:.6g} (> {100 * ID_TOLERANCE:g} %)")
        if not r["inside"]:
            fails.append(f"{r['case']}: the truth {r['name']} = {r['truth']:.6g} is outside the "
                         f"95 % interval {r['lo']:.6g} .. {r['hi']:.6g}")
    return fails


def id_table(rows) -> str:
    """Markdown table: vehicle, parameter, truth, estimate, 95 % interval, |error| %, inside."""
    lines = ["| vehicle | parameter | truth | estimate | 95 % interval | abs. error % | inside |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        est = f"{r['value']:.6g}" if r["reported"] else "not identifiable"
        lines.append(f"| {r['case']} | {r['name']} | {r['truth']:.6g} | {est} | "
                     f"{r['lo']:.6g} .. {r['hi']:.6g} | {100 * r['error']:.2f} | "
                     f"{'yes' if r['inside'] else 'NO'} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
