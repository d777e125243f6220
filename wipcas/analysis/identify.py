"""Identify a vehicle's parameters from a logged run (issue 19): ``wipcas identify``.

The model is the derived plant ``wip_plant(x, u, p)`` (:func:`wipcas.model.exported.plant`)
integrated between log samples with the logged torques held (zero-order hold), by
``substeps`` classical RK4 steps per sample interval, all inside one CasADi graph.

Raw sensor columns (logs with ``gyro_*``, ``accel_*``, ``enc_*``, ``duty_*``): the outputs
are ``wip_imu(x, xdot, p, h)`` at every sample (xdot from the model under the sample's input;
h, the IMU height, is an entry of the parameter vector, not a constant; optional constant gyro
biases added), and the encoder angles, two more states integrating ``wip_encoders``, fitted
against the counts times 2 pi / cpr with the quantisation noise (2 pi / cpr) / sqrt(12) as
their floor.  A duty-driven log's torque is :func:`wipcas.model.motors.torque` of the held
duty and the encoder rate at every RK4 stage (back-EMF), with the logged battery voltage.

Unknowns::

    q       the free parameters on a log scale, p_i = guess_i * exp(q_i) (so q = 0 is the
            guess, a step of q is a relative change, and a parameter stays positive);
    X0_s    the initial state of each shooting segment (the states the outputs depend on).

Multiple shooting with free segment starts: the log is cut into segments of
``segment_s`` seconds; each is simulated from its own initial state (a decision variable),
so an unstable, closed-loop-stabilised vehicle never has to be simulated open loop for
longer than one segment.  A log shorter than one segment is single shooting.  The
estimate minimises the sum of squared residuals, each logged column weighted by its
noise level, with IPOPT (``print_level`` 0, fixed ``max_iter``; deterministic).

Identifiability first
    The Fisher information of the free parameters, F = Jq^T (I - Jx Jx^+) Jq -- the
    output sensitivities Jq = dr/dq with the segment starts Jx = dr/dX0 eliminated
    (a Schur complement; r are the weighted residuals, so F is the information per unit
    noise variance) -- is computed with CasADi's exact Jacobians at the guess (segment
    starts fitted first).  Its eigen-decomposition gives the singular values (sqrt of
    the eigenvalues) and directions in log-parameter space; a direction whose standard
    deviation 1/sqrt(lambda) exceeds :data:`REL_STD_LIMIT` is *unidentifiable* from this
    log: the fit is constrained not to move along it, and a parameter with a weight of
    more than :data:`DIRECTION_WEIGHT` in it is not reported.

Uncertainty
    At the optimum the noise variance of every column is re-estimated from its residuals
    (degrees of freedom corrected), the information recomputed, and the covariance of q
    is its inverse (restricted to the identifiable directions).  The 95 % interval of p_i is
    guess_i exp(q_i +- 1.96 sd_i) and its standard error p_i sd_i (delta method).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import lru_cache

import casadi as ca
import numpy as np

from wipcas.base.interrupt import raise_if_interrupted
from wipcas.model import exported
from wipcas.model import motors as mot
from wipcas.model.exported import STATE_NAMES, Actuation, PlantVariant
from wipcas.model.motors import MOTOR_PARAM_NAMES, MotorParams
from wipcas.model.params import PARAM_NAMES, Params

#: a direction of log-parameter space with a standard deviation above this (10 % relative)
#: is not identifiable from the log
REL_STD_LIMIT = 0.1
#: a parameter whose component in an unidentifiable direction exceeds this is not reported
DIRECTION_WEIGHT = 0.1
#: the fitted parameters stay within guess / BOUND_FACTOR .. guess * BOUND_FACTOR (gyro
#: biases: within +-BIAS_BOUND)
BOUND_FACTOR = 5.0
#: 97.5 % quantile of the standard normal distribution (95 % two-sided interval)
Z95 = 1.959963984540054
#: measured columns a log must include: theta, and at least one of v / theta_dot
REQUIRED_ONE_OF = ("v", "theta_dot")
#: raw IMU columns: wip_imu's gyro (rad/s) and specific force (m/s^2), body frame b
IMU_COLUMNS = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
#: raw encoder columns: cumulative counts of each wheel relative to its motor's stator
ENCODER_COLUMNS = ("enc_l", "enc_r")
#: every measured output a log may have, in the order of Log.columns
OUTPUT_NAMES = STATE_NAMES + IMU_COLUMNS + ENCODER_COLUMNS
#: a log with raw sensor columns must see the tilt (one of these) ...
TILT_ONE_OF = ("theta", "accel_x", "accel_z")
#: ... and a rate or speed (one of these)
RATE_ONE_OF = ("v", "theta_dot", "gyro_y", "enc_l", "enc_r")
#: the fit's parameter vector: the vehicle (PARAM_NAMES), the IMU height h (m), the gyro
#: biases (BIAS_NAMES, rad/s), and the motor parameters (MOTOR_PARAM_NAMES; only with a
#: duty-driven log)
IMU_HEIGHT_INDEX = len(PARAM_NAMES)
#: constant gyro biases that may be free (added to wip_imu's gyro), rad/s
BIAS_NAMES = ("gyro_bias_x", "gyro_bias_y", "gyro_bias_z")
BIAS_INDEX = IMU_HEIGHT_INDEX + 1
#: a bias is fitted additively in this unit, rad/s (b = b_guess + BIAS_SCALE q), so the
#: identifiability limit REL_STD_LIMIT on q is a standard deviation of 1e-3 rad/s
BIAS_SCALE = 0.01
#: a fitted gyro bias stays within +-BIAS_BOUND, rad/s
BIAS_BOUND = 1.0
#: the states every segment start includes (the dynamics of these never depend on x, y, phi)
CORE_STATES = ("theta", "v", "omega", "theta_dot")
#: weight of the (tiny) pull of each segment start towards the log's value (a flat direction
#: of an unmeasured state that nothing depends on stays well defined)
START_PRIOR = 1e-6


#: what drives a logged run: the wheel torques (tau_l, tau_r) or the motor duty cycles
#: (duty_l, duty_r, optionally v_bat: the torque comes from the motor model)
TORQUE, DUTY = "torque", "duty"


@dataclass(frozen=True)
class Log:
    """A logged run: times ``t`` (N,) in s; the wheel torques ``tau`` (N, 2) in N*m applied
    over [t_k, t_k+1), or (``tau`` None) the motor duty cycles ``duty`` (N, 2) in [-1, 1]
    held over [t_k, t_k+1) with the battery voltage ``v_bat`` (N,) in V (None: the motor
    parameters' V_bat); and ``measured`` {output name (OUTPUT_NAMES): (N,) values}: states
    in SI units, gyro_* in rad/s, accel_* in m/s^2, enc_* in counts.  Built by
    :func:`wipcas.io.logs.read_log` (which validates it) or directly."""

    t: np.ndarray
    tau: np.ndarray | None
    measured: dict
    source: str = "<log>"
    duty: np.ndarray | None = None
    v_bat: np.ndarray | None = None

    def __post_init__(self):
        if (self.tau is None) == (self.duty is None):
            raise ValueError(f"{self.source}: a log gives either the torques (tau_l, tau_r) or "
                             "the duty cycles (duty_l, duty_r), not both or neither")
        if self.v_bat is not None and self.duty is None:
            raise ValueError(f"{self.source}: v_bat is used with duty_l, duty_r only (the "
                             "torques tau_l, tau_r need no battery voltage)")

    @property
    def drive(self) -> str:
        """``torque`` or ``duty``: what the log gives as the input."""
        return TORQUE if self.tau is not None else DUTY

    @property
    def columns(self) -> tuple[str, ...]:
        """The measured columns, in OUTPUT_NAMES order."""
        return tuple(n for n in OUTPUT_NAMES if n in self.measured)

    @property
    def raw(self) -> bool:
        """True if the log has raw sensor columns or duty inputs (fitted through the sensor
        and motor models)."""
        return self.drive == DUTY or any(c in self.measured for c in IMU_COLUMNS + ENCODER_COLUMNS)

    @property
    def duration(self) -> float:
        """Length of the log, s (last minus first sample time)."""
        return float(self.t[-1] - self.t[0])


#: motor constants that may be free (duty-driven logs; V_bat is logged or given)
FREE_MOTOR_NAMES = tuple(k for k in MOTOR_PARAM_NAMES if k not in ("V_bat", "i_max", "w_c"))
#: every name ``[identify] free`` may list
FREE_NAMES = PARAM_NAMES + BIAS_NAMES + FREE_MOTOR_NAMES


@dataclass(frozen=True)
class IdentifySpec:
    """What is fitted: the ``free`` parameters (PARAM_NAMES order) starting from ``guess``
    (the other fields of ``guess`` are the user's measured values and stay fixed)."""

    guess: Params
    free: tuple[str, ...]
    variant: PlantVariant = PlantVariant.DERIVED
    actuation: Actuation = Actuation.WHEEL
    segment_s: float = 1.0
    """Length of one shooting segment, s (> 0)."""
    substeps: int = 2
    """RK4 steps per log sample interval (>= 1)."""
    max_iter: int = 100
    """IPOPT iteration limit of each fit (>= 1)."""
    imu_height: float | None = None
    """Height of the IMU above the axle on the pendulum axis, m (wip_imu's h); required by
    a log with gyro_* / accel_* columns."""
    encoder_cpr: float | None = None
    """Encoder counts per revolution of the wheel relative to its motor's stator (a
    motor-shaft encoder's counts per motor turn times the gear ratio N); required by a log
    with enc_l / enc_r columns."""
    motors: MotorParams | None = None
    """The DC motor of each wheel (:mod:`wipcas.model.motors`); required by a log with
    duty_l / duty_r columns."""

    def __post_init__(self):
        if not isinstance(self.guess, Params):
            raise ValueError(f"identify.guess = {self.guess!r}: expected a Params")
        free = tuple(self.free)
        bad = [k for k in free if k not in FREE_NAMES]
        if bad or not free or len(set(free)) != len(free):
            raise ValueError(f"[identify].free = {list(free)}: must be a non-empty list of distinct "
                             f"parameter names from {list(PARAM_NAMES)}, gyro biases "
                             f"{list(BIAS_NAMES)} or motor constants {list(FREE_MOTOR_NAMES)} "
                             "(with a duty-driven log)")
        if any(k in FREE_MOTOR_NAMES for k in free) and self.motors is None:
            raise ValueError(f"[identify].free = {list(free)}: motor constants are free but no "
                             "motor parameters are given ([identify.motors])")
        object.__setattr__(self, "free", tuple(k for k in FREE_NAMES if k in free))
        if self.motors is not None and not isinstance(self.motors, MotorParams):
            raise ValueError(f"identify.motors = {self.motors!r}: expected a MotorParams")
        for name, lo, hi in (("imu_height", -10.0, 10.0), ("encoder_cpr", 1.0, 1e9)):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not lo <= v <= hi:
                raise ValueError(f"[identify].{name} = {v!r}: must be a finite number in "
                                 f"[{lo:g}, {hi:g}]" + (" (m)" if name == "imu_height" else
                                                         " (counts per wheel revolution)"))
            object.__setattr__(self, name, float(v))
        object.__setattr__(self, "variant", PlantVariant.parse(self.variant, "vehicle.model"))
        object.__setattr__(self, "actuation", Actuation.parse(self.actuation, "vehicle.actuation"))
        if isinstance(self.segment_s, bool) or not isinstance(self.segment_s, (int, float)) \
                or not math.isfinite(self.segment_s) or self.segment_s <= 0:
            raise ValueError(f"[identify].segment_s = {self.segment_s!r}: must be a finite number > 0 (s)")
        for name, lo in (("substeps", 1), ("max_iter", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= 10_000:
                raise ValueError(f"[identify].{name} = {v!r}: must be an integer from {lo} to 10000")


# --------------------------------------------------------------------------- the graph
#: the states of the fit's model: the plant's, then (logs with encoders) the integrated
#: encoder angles, rad (the wheel relative to its stator, since the log's first sample)
ANGLE_NAMES = ("enc_angle_l", "enc_angle_r")


def n_params(drive: str) -> int:
    """Length of the fit's parameter vector: PARAM_NAMES, the IMU height, and with a
    duty-driven log the motor parameters (MOTOR_PARAM_NAMES)."""
    return BIAS_INDEX + len(BIAS_NAMES) + (len(MOTOR_PARAM_NAMES) if drive == DUTY else 0)


def n_inputs(drive: str) -> int:
    """Rows of the input of one sample: [tau_l, tau_r, dt] or [duty_l, duty_r, v_bat, dt]."""
    return 3 if drive == TORQUE else 4


def _rhs(variant, actuation, drive: str, n_ang: int):
    """(x[7 + n_ang], u, P) -> (xdot, tau) as SX expressions' builder: wip_plant under the
    logged torques, or under the motor model's torque at the logged duty and the encoder
    rate (back-EMF, friction), plus the encoder rates when the angles are states."""
    f = exported.plant(variant, actuation)
    enc = exported.encoders(actuation)
    n_p = len(PARAM_NAMES)

    def rhs(x, u, P):
        p = P[:n_p]
        x7 = x[:7]
        if drive == TORQUE:
            tau = u[:2]
        else:
            mp = P[BIAS_INDEX + len(BIAS_NAMES):]
            mp = ca.vertcat(mp[:MOTOR_PARAM_NAMES.index("V_bat")], u[2],
                            mp[MOTOR_PARAM_NAMES.index("V_bat") + 1:])
            rate = enc(x7, p)
            tau = ca.vertcat(mot.torque(u[0], rate[0], mp), mot.torque(u[1], rate[1], mp))
        xd = f(x7, tau, p)
        if n_ang:
            xd = ca.vertcat(xd, enc(x7, p))
        return xd, tau
    return rhs


@lru_cache(maxsize=16)
def interval_function(variant: PlantVariant, actuation: Actuation, substeps: int,
                      drive: str = TORQUE, n_ang: int = 0) -> ca.Function:
    """``wip_id_interval(x[7 + n_ang], u, P) -> x_next``: ``substeps`` RK4 steps of the model
    (:func:`_rhs`) over one sample interval, u = [tau_l, tau_r, dt] or [duty_l, duty_r,
    v_bat, dt] held, P the fit's parameter vector (:func:`n_params`)."""
    rhs = _rhs(variant, actuation, drive, n_ang)
    x = ca.SX.sym("x", 7 + n_ang)
    u = ca.SX.sym("u", n_inputs(drive))
    P = ca.SX.sym("p", n_params(drive))
    h = u[-1] / substeps
    xn = x
    for _ in range(substeps):
        k1 = rhs(xn, u, P)[0]
        k2 = rhs(xn + h / 2 * k1, u, P)[0]
        k3 = rhs(xn + h / 2 * k2, u, P)[0]
        k4 = rhs(xn + h * k3, u, P)[0]
        xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("wip_id_interval", [x, u, P], [xn], ["x", "u", "p"], ["x_next"])


@lru_cache(maxsize=16)
def output_function(variant, actuation, drive: str, n_ang: int, columns: tuple) -> ca.Function:
    """``wip_id_output(x, u, P) -> y[n_col]``: the logged outputs of one sample, in
    ``columns`` order: states, wip_imu(x, xdot, p, h) (xdot from the model under the sample's
    input), encoder angles (rad)."""
    rhs = _rhs(variant, actuation, drive, n_ang)
    x = ca.SX.sym("x", 7 + n_ang)
    u = ca.SX.sym("u", n_inputs(drive))
    P = ca.SX.sym("p", n_params(drive))
    ys = []
    gyro = accel = None
    if any(c in IMU_COLUMNS for c in columns):
        xd = rhs(x, u, P)[0]
        gyro, accel = exported.imu()(x[:7], xd[:7], P[:len(PARAM_NAMES)], P[IMU_HEIGHT_INDEX])
    for c in columns:
        if c in STATE_NAMES:
            ys.append(x[STATE_NAMES.index(c)])
        elif c in IMU_COLUMNS[:3]:
            ys.append(gyro[IMU_COLUMNS.index(c)] + P[BIAS_INDEX + IMU_COLUMNS.index(c)])
        elif c in IMU_COLUMNS[3:]:
            ys.append(accel[IMU_COLUMNS.index(c) - 3])
        else:
            ys.append(x[7 + ENCODER_COLUMNS.index(c)])
    return ca.Function("wip_id_output", [x, u, P], [ca.vertcat(*ys)], ["x", "u", "p"], ["y"])


def start_states(columns) -> tuple[str, ...]:
    """The states of a segment start that are estimated: the core states, plus phi when any
    of x, y, phi is logged, plus x and y when logged (STATE_NAMES order), plus the encoder
    angles when the encoders are logged."""
    cols = set(columns)
    names = set(CORE_STATES)
    if cols & {"x", "y", "phi"}:
        names.add("phi")
    names |= cols & {"x", "y"}
    out = tuple(n for n in STATE_NAMES if n in names)
    return out + (ANGLE_NAMES if cols & set(ENCODER_COLUMNS) else ())


@dataclass
class Problem:
    """The shooting problem of one set of logs (built by :func:`build_problem`)."""

    spec: IdentifySpec
    columns: tuple[str, ...]            # measured columns (OUTPUT_NAMES order)
    starts: tuple[str, ...]             # estimated states of each segment start
    L: int                              # samples per segment
    S: int                              # segments
    U: np.ndarray                       # (n_u, S*L): input of each sample (and dt to the next)
    Y: np.ndarray                       # (n_col, S*L): measurements of the used samples (SI)
    T: np.ndarray                       # (S*L,): their times
    seg_log: list                       # log index of each segment
    sigma0: np.ndarray                  # (n_col,) noise level of each column (differencing)
    seg_y: ca.Function = field(repr=False)      # (X0 nx x S, U, P) -> Y, mapped over the segments
    seg_j: ca.Function = field(repr=False)      # (X0 nx x S, U, P) -> (dy/dx0, dy/dP), mapped
    unused: int = 0                     # samples at the end of logs not in any segment
    drive: str = TORQUE
    sigma_floor: np.ndarray | None = None   # (n_col,) least noise of a column (quantisation)

    @property
    def n_free(self) -> int:
        """Number of parameters being identified."""
        return len(self.spec.free)

    @property
    def n_x(self) -> int:
        """States of the model: 7, plus the two encoder angles with encoders logged."""
        return 7 + (2 if ANGLE_NAMES[0] in self.starts else 0)

    @property
    def n_p(self) -> int:
        """Length of the parameter vector P (:func:`n_params`)."""
        return n_params(self.drive)

    @property
    def n_starts(self) -> int:
        """Number of optimiser starts: the start points times the multiple-shooting segments S."""
        return len(self.starts) * self.S

    def start_guess(self) -> np.ndarray:
        """Segment starts from the log: measured states, encoder angles, and for a raw log
        the states its sensors show (theta from the accelerometer's tilt, theta_dot from
        gyro_y, omega from gyro_z / cos theta, v and omega from the encoders' rates); 0 for
        the others."""
        cols, Y, L = self.columns, self.Y, self.L
        g = self.spec.guess
        seen = {c: Y[cols.index(c)] for c in cols}
        est = dict(seen)
        if "theta" not in est and {"accel_x", "accel_z"} <= set(seen):
            est["theta"] = np.arctan2(-seen["accel_x"], seen["accel_z"])
        if "theta_dot" not in est and "gyro_y" in seen:
            est["theta_dot"] = seen["gyro_y"]
        if "omega" not in est and "gyro_z" in seen:
            est["omega"] = seen["gyro_z"] / np.cos(est.get("theta", 0.0))
        if {"enc_l", "enc_r"} <= set(seen):
            dt = np.gradient(self.T)
            wl, wr = (np.gradient(seen[c]) / dt for c in ("enc_l", "enc_r"))
            if self.spec.actuation is Actuation.BODY:      # relative to the body: add theta'
                wl, wr = wl + est.get("theta_dot", 0.0), wr + est.get("theta_dot", 0.0)
            est.setdefault("v", g.r * (wl + wr) / 2)
            est.setdefault("omega", g.r * (wr - wl) / g.d)
        est["enc_angle_l"] = seen.get("enc_l")
        est["enc_angle_r"] = seen.get("enc_r")
        x0 = np.zeros((len(self.starts), self.S))
        for i, n in enumerate(self.starts):
            if est.get(n) is not None:
                x0[i] = np.broadcast_to(est[n], self.T.shape)[::L]
        return x0.ravel(order="F")

    # ------------------------------------------------------------ symbolic pieces
    def selection(self) -> np.ndarray:
        """(n_p, n_free): the log-scale part, P = Pbase * exp(selection @ q) + additive @ q."""
        sel = np.zeros((self.n_p, self.n_free))
        for j, k in enumerate(self.spec.free):
            if k not in BIAS_NAMES:
                sel[param_index(k), j] = 1.0
        return sel

    def additive(self) -> np.ndarray:
        """(n_p, n_free): the additive part (gyro biases, in units of BIAS_SCALE)."""
        add = np.zeros((self.n_p, self.n_free))
        for j, k in enumerate(self.spec.free):
            if k in BIAS_NAMES:
                add[param_index(k), j] = BIAS_SCALE
        return add

    def embedding(self) -> np.ndarray:
        """(n_x, n_start_states): a segment start in the full state."""
        names = STATE_NAMES + ANGLE_NAMES
        emb = np.zeros((self.n_x, len(self.starts)))
        for i, n in enumerate(self.starts):
            emb[names.index(n), i] = 1.0
        return emb

    def pieces(self, q, xs, pbase, sigma):
        """(r, [Jq_s], [Jx_s]) as CasADi expressions: the weighted residuals (sample by sample,
        segment by segment) and each segment's Jacobian blocks (Gauss-Newton)."""
        ns, nc, L, S = len(self.starts), len(self.columns), self.L, self.S
        nx, n_p = self.n_x, self.n_p
        sel, add = ca.DM(self.selection()), ca.DM(self.additive())
        pm = pbase * ca.exp(ca.mtimes(sel, q))
        p = pm + ca.mtimes(add, q)
        dp_dq = ca.mtimes(ca.diag(pm), sel) + add                # n_p x nf
        X0 = ca.mtimes(ca.DM(self.embedding()), ca.reshape(xs, ns, S))
        Yf = self.seg_y(X0, ca.DM(self.U), p)
        Jx, Jp = self.seg_j(X0, ca.DM(self.U), p)
        w = ca.repmat(1.0 / sigma, L, 1)                          # per row of one segment
        r = ca.vec((Yf - ca.DM(self.Y)) / ca.repmat(sigma, 1, L * S))
        emb = ca.DM(self.embedding())
        Jq_s, Jx_s = [], []
        for s in range(S):
            Jq_s.append(ca.mtimes(Jp[:, n_p * s:n_p * (s + 1)], dp_dq) * ca.repmat(w, 1, self.n_free))
            Jx_s.append(ca.mtimes(Jx[:, nx * s:nx * (s + 1)], emb) * ca.repmat(w, 1, ns))
        return r, Jq_s, Jx_s, Yf

    def fitted(self, q, xs, pbase) -> np.ndarray:
        """(n_col, S*L) model output."""
        qs, xx = ca.MX.sym("q", self.n_free), ca.MX.sym("xs", self.n_starts)
        *_, Yf = self.pieces(qs, xx, ca.DM(pbase), ca.DM(np.ones(len(self.columns))))
        return np.asarray(ca.Function("wip_id_fit", [qs, xx], [Yf])(q, xs))


def param_index(name: str) -> int:
    """Index of a free parameter's name in the fit's parameter vector P."""
    if name in PARAM_NAMES:
        return PARAM_NAMES.index(name)
    if name in BIAS_NAMES:
        return BIAS_INDEX + BIAS_NAMES.index(name)
    return BIAS_INDEX + len(BIAS_NAMES) + MOTOR_PARAM_NAMES.index(name)


def base_vector(spec: IdentifySpec, drive: str) -> np.ndarray:
    """The fit's parameter vector at the guess: the vehicle, the IMU height (0 when no IMU
    is logged: unused), the motor parameters (duty-driven logs)."""
    parts = [spec.guess.as_vector(), [spec.imu_height or 0.0], np.zeros(len(BIAS_NAMES))]
    if drive == DUTY:
        parts.append(spec.motors.as_vector())
    return np.concatenate(parts).astype(float)


def noise_level(y: np.ndarray) -> float:
    """Noise standard deviation of a sampled signal estimated from its second differences
    (white noise of variance s^2 gives differences of variance 6 s^2); a smooth signal's
    own curvature only adds dt^2 y''.  Floored at 1e-9 of the signal's scale."""
    d2 = np.diff(np.asarray(y, dtype=float), 2)
    s = math.sqrt(float(np.mean(d2 * d2)) / 6.0) if d2.size else 0.0
    scale = float(np.max(np.abs(y))) if np.size(y) else 0.0
    return max(s, 1e-9 * max(scale, 1.0))


def check_logs(logs, spec: IdentifySpec | None = None) -> tuple[str, ...]:
    """The measured columns common to all ``logs`` (ValueError if they differ, if the logs
    are driven differently, if they lack what the fit needs -- theta and one of v /
    theta_dot for a measured-state log; a tilt (theta, accel_x, accel_z) and a rate (v,
    theta_dot, gyro_y, enc_*) for a raw one --, or, with ``spec``, if a raw column's
    sensor setting is missing: imu_height, encoder_cpr, motors)."""
    if not logs:
        raise ValueError("identify: no log given")
    cols, drive = logs[0].columns, logs[0].drive
    for lg in logs[1:]:
        if lg.columns != cols:
            raise ValueError(f"{lg.source}: measured columns {list(lg.columns)} differ from "
                             f"{logs[0].source}'s {list(cols)}; all logs of one fit must log the "
                             "same columns")
        if lg.drive != drive or (lg.v_bat is None) != (logs[0].v_bat is None):
            raise ValueError(f"{lg.source}: its inputs differ from {logs[0].source}'s (one log "
                             "gives torques, the other duty cycles, or only one logs v_bat); all "
                             "logs of one fit must log the same inputs")
    if not any(lg.raw for lg in logs):
        if "theta" not in cols or not any(c in cols for c in REQUIRED_ONE_OF):
            raise ValueError(f"{logs[0].source}: measured columns {list(cols)}: must include theta "
                             "and at least one of v, theta_dot")
    elif not any(c in cols for c in TILT_ONE_OF) or not any(c in cols for c in RATE_ONE_OF):
        raise ValueError(f"{logs[0].source}: measured columns {list(cols)}: must include one of "
                         f"{list(TILT_ONE_OF)} (the tilt) and one of {list(RATE_ONE_OF)}")
    if spec is not None:
        src = logs[0].source
        imu = [c for c in cols if c in IMU_COLUMNS]
        if imu and spec.imu_height is None:
            raise ValueError(f"[identify].imu_height is missing: {src} logs {imu}, which are "
                             "fitted through wip_imu at the IMU's height above the axle (m)")
        enc = [c for c in cols if c in ENCODER_COLUMNS]
        if enc and spec.encoder_cpr is None:
            raise ValueError(f"[identify].encoder_cpr is missing: {src} logs {enc} in counts; "
                             "give the counts per wheel revolution (relative to the stator)")
        if drive == DUTY and spec.motors is None:
            raise ValueError(f"[identify.motors] is missing: {src} logs duty_l, duty_r; the "
                             "torque comes from the motor model, which needs "
                             f"{[f.name for f in fields(MotorParams) if f.name != 'L']}")
        for k in spec.free:
            if k in BIAS_NAMES and "gyro_" + k[-1] not in cols:
                raise ValueError(f"[identify].free lists {k}, but {src} has no gyro_{k[-1]} "
                                 "column: a gyro bias is seen only through that gyro")
        if drive == TORQUE and any(k in FREE_MOTOR_NAMES for k in spec.free):
            raise ValueError(f"[identify].free lists motor constants "
                             f"{[k for k in spec.free if k in FREE_MOTOR_NAMES]}, but {src} logs "
                             "the torques: only a duty-driven log (duty_l, duty_r) sees the motors")
    return cols


def _measured(lg: Log, c: str, spec: IdentifySpec) -> np.ndarray:
    """A logged column in the fit's units (encoder counts -> rad)."""
    y = np.asarray(lg.measured[c], dtype=float)
    return y * (2 * math.pi / spec.encoder_cpr) if c in ENCODER_COLUMNS else y


def _inputs(lg: Log, spec: IdentifySpec, k: slice) -> np.ndarray:
    """(n_u, L) inputs of the samples ``k``: torques or duties (and v_bat), and dt to the
    next sample (0 at the segment's last sample, which starts no interval)."""
    t = lg.t[k]
    dt = np.append(np.diff(t), 0.0)[None, :]
    if lg.drive == TORQUE:
        return np.vstack([lg.tau[k].T, dt])
    vb = lg.v_bat[k] if lg.v_bat is not None else np.full(t.size, spec.motors.V_bat)
    return np.vstack([lg.duty[k].T, vb[None, :], dt])


def build_problem(spec: IdentifySpec, logs) -> Problem:
    """Cut the logs into segments and build the segment functions."""
    columns = check_logs(logs, spec)
    drive = logs[0].drive
    starts = start_states(columns)
    dts = np.concatenate([np.diff(lg.t) for lg in logs])
    L = max(2, int(round(spec.segment_s / float(np.median(dts)))) + 1)
    L = min(L, min(lg.t.size for lg in logs))    # a short log: one segment, single shooting
    U, Y, T, seg_log, unused = [], [], [], [], 0
    for j, lg in enumerate(logs):
        n_seg = lg.t.size // L
        unused += lg.t.size - n_seg * L
        meas = {c: _measured(lg, c, spec) for c in columns}
        for s in range(n_seg):
            k = slice(s * L, (s + 1) * L)
            U.append(_inputs(lg, spec, k))
            Y.append(np.vstack([meas[c][k] for c in columns]))
            T.append(lg.t[k])
            seg_log.append(j)
    S = len(seg_log)
    U, Y, T = np.hstack(U), np.hstack(Y), np.concatenate(T)
    # the encoders' noise is their quantisation (uniform over one count: variance q^2 / 12)
    floor = np.array([2 * math.pi / spec.encoder_cpr / math.sqrt(12.0) if c in ENCODER_COLUMNS
                      else 0.0 for c in columns])
    sigma0 = np.array([np.sqrt(np.mean([noise_level(_measured(lg, c, spec)) ** 2 for lg in logs]))
                       for c in columns])
    sigma0 = np.where(floor > 0, floor, sigma0)
    n_ang = 2 if ANGLE_NAMES[0] in starts else 0
    fy, fj = segment_functions(spec.variant, spec.actuation, spec.substeps, L, columns, drive,
                               n_ang)
    return Problem(spec, columns, starts, L, S, U, Y, T, seg_log, sigma0, fy.map(S), fj.map(S),
                   unused, drive, floor)


@lru_cache(maxsize=16)
def compiled_steps(variant, actuation, substeps: int, drive: str = TORQUE, n_ang: int = 0,
                   columns: tuple = ()):
    """(``wip_id_interval``, ``wip_id_sens``, ``wip_id_output``, ``wip_id_output_jac``): the
    interval function (with its reverse derivative, which IPOPT's gradient needs), its
    sensitivity step ``Z = [x, vec(dx/dx0), vec(dx/dP)] -> Z_next`` (forward sensitivities:
    S' = A S + [0 B], A = dx_next/dx, B = dx_next/dP), the output of ``columns`` (with its
    reverse derivative) and its Jacobians (dy/dx, dy/dP), compiled once
    (``wipcas.sim.compiler``; cached on disk) or, without a C compiler, on CasADi's virtual
    machine."""
    from wipcas.sim.compiler import compiled
    F = interval_function(variant, actuation, substeps, drive, n_ang)
    nx, n_p = 7 + n_ang, n_params(drive)
    u, p = ca.SX.sym("u", n_inputs(drive)), ca.SX.sym("p", n_p)
    Z = ca.SX.sym("Z", nx + nx * nx + nx * n_p)
    xn = F(Z[:nx], u, p)
    A, B = ca.jacobian(xn, Z[:nx]), ca.jacobian(xn, p)
    Sx = ca.reshape(Z[nx:nx + nx * nx], nx, nx)
    Sp = ca.reshape(Z[nx + nx * nx:], nx, n_p)
    Zn = ca.vertcat(xn, ca.vec(ca.mtimes(A, Sx)), ca.vec(ca.mtimes(A, Sp) + B))
    H = ca.Function("wip_id_sens", [Z, u, p], [Zn], ["Z", "u", "p"], ["Z_next"], {"cse": True})
    G = output_function(variant, actuation, drive, n_ang, tuple(columns))
    x = ca.SX.sym("x", nx)
    y = G(x, u, p)
    Gj = ca.Function("wip_id_output_jac", [x, u, p], [ca.jacobian(y, x), ca.jacobian(y, p)],
                     ["x", "u", "p"], ["dy_dx", "dy_dp"], {"cse": True})
    tag = f"wip_id_{variant.value}_{actuation.value}_{substeps}_{drive}_{n_ang}"
    if columns:
        tag += "_" + "_".join(columns)
    lib = compiled([F, F.reverse(1), H, G, G.reverse(1), Gj], tag)
    if lib is None:
        return F, H, G, Gj
    return lib[F.name()], lib[H.name()], lib[G.name()], lib[Gj.name()]


@lru_cache(maxsize=16)
def segment_functions(variant, actuation, substeps: int, L: int, columns: tuple,
                      drive: str = TORQUE, n_ang: int = 0):
    """(``wip_id_y``, ``wip_id_j``) of one shooting segment of L samples:
    ``(x0[nx], U[n_u x L], P) -> Y[n_col x L]`` (the model output; U's last column is the
    input at the last sample, which the IMU outputs read, its dt unused) and
    ``-> (dy/dx0, dy/dP)`` (its forward sensitivities, y = vec(Y) sample by sample)."""
    F, H, G, Gj = compiled_steps(variant, actuation, substeps, drive, n_ang, tuple(columns))
    nx, n_p = 7 + n_ang, n_params(drive)
    x0 = ca.MX.sym("x0", nx)
    U = ca.MX.sym("U", n_inputs(drive), L)
    p = ca.MX.sym("p", n_p)
    Ui = U[:, :L - 1]
    X = ca.horzcat(x0, F.mapaccum("wip_id_roll", L - 1)(x0, Ui, p))
    fy = ca.Function("wip_id_y", [x0, U, p], [G.map(L)(X, U, p)], ["x0", "U", "p"], ["Y"])
    Z0 = ca.vertcat(x0, ca.vec(ca.DM.eye(nx)), ca.DM.zeros(nx * n_p))
    Z = ca.horzcat(Z0, H.mapaccum("wip_id_sens_roll", L - 1)(Z0, Ui, p))
    Gx, Gp = Gj.map(L)(Z[:nx, :], U, p)
    Jx, Jp = [], []
    for k in range(L):
        gx, gp = Gx[:, nx * k:nx * (k + 1)], Gp[:, n_p * k:n_p * (k + 1)]
        Jx.append(ca.mtimes(gx, ca.reshape(Z[nx:nx + nx * nx, k], nx, nx)))
        Jp.append(ca.mtimes(gx, ca.reshape(Z[nx + nx * nx:, k], nx, n_p)) + gp)
    fj = ca.Function("wip_id_j", [x0, U, p], [ca.vertcat(*Jx), ca.vertcat(*Jp)],
                     ["x0", "U", "p"], ["dy_dx0", "dy_dp"])
    return fy, fj


# --------------------------------------------------------------------------- information
@dataclass(frozen=True)
class Identifiability:
    """Eigen-analysis of the Fisher information of the free parameters (log scale)."""

    free: tuple[str, ...]
    information: np.ndarray          # (n, n) per the noise variance used
    singular_values: np.ndarray      # sqrt of the eigenvalues, descending
    directions: np.ndarray           # (n, n) columns: unit directions in log-parameter space
    std: np.ndarray                  # 1/sqrt(eigenvalue) of each direction (inf if 0)

    @property
    def unidentifiable(self) -> list[int]:
        """Indices of the directions with std > REL_STD_LIMIT."""
        return [k for k, s in enumerate(self.std) if not s <= REL_STD_LIMIT]

    def null_basis(self) -> np.ndarray:
        """(n, m) the unidentifiable directions."""
        return self.directions[:, self.unidentifiable]

    def not_reported(self) -> tuple[str, ...]:
        """Parameters with a weight > DIRECTION_WEIGHT in an unidentifiable direction."""
        N = self.null_basis()
        return tuple(k for i, k in enumerate(self.free)
                     if N.size and np.max(np.abs(N[i])) > DIRECTION_WEIGHT)

    def describe(self, k: int) -> str:
        """A direction as a product of powers: prod (p_i/guess_i)^{v_i} (largest weights)."""
        v = self.directions[:, k]
        v = v * (1 if v[np.argmax(np.abs(v))] > 0 else -1)
        terms = [f"{name}^{w:+.2f}" for name, w in zip(self.free, v) if abs(w) >= 0.05]
        return " * ".join(terms)


def _jacobians(prob: Problem, q, xs, pbase, sigma):
    """(r, Jq, [Jx_s]) at (q, xs): residuals, their Jacobian in q (N x n_free) and each
    segment's Jacobian in its start (numpy)."""
    qs, xx = ca.MX.sym("q", prob.n_free), ca.MX.sym("xs", prob.n_starts)
    r, Jq_s, Jx_s, _ = prob.pieces(qs, xx, ca.DM(pbase), ca.DM(sigma))
    f = ca.Function("wip_id_jac", [qs, xx], [r, ca.vertcat(*Jq_s), ca.horzcat(*Jx_s)])
    r_, Jq, Jx = (np.asarray(v) for v in f(q, xs))
    ns = len(prob.starts)
    return r_.ravel(), Jq, [Jx[:, s * ns:(s + 1) * ns] for s in range(prob.S)]


def analyse(prob: Problem, Jq: np.ndarray, Jx_s: list) -> Identifiability:
    """Fisher information of q with every segment start eliminated (per segment: the part of
    Jq_s not explained by Jx_s), and its eigen-analysis."""
    n_rows = Jq.shape[0] // prob.S
    F = np.zeros((prob.n_free, prob.n_free))
    for s, Jx in enumerate(Jx_s):
        Jq_s = Jq[s * n_rows:(s + 1) * n_rows]
        Uu, sv, _ = np.linalg.svd(Jx, full_matrices=False)
        keep = sv > (sv[0] * 1e-10 if sv.size and sv[0] > 0 else np.inf)
        Uu = Uu[:, keep]
        P = Jq_s - Uu @ (Uu.T @ Jq_s)
        F += P.T @ P
    F = 0.5 * (F + F.T)
    lam, V = np.linalg.eigh(F)
    order = np.argsort(lam)[::-1]
    lam, V = np.clip(lam[order], 0.0, None), V[:, order]
    std = np.array([1.0 / math.sqrt(v) if v > 0 else math.inf for v in lam])
    return Identifiability(tuple(prob.spec.free), F, np.sqrt(lam), V, std)


# --------------------------------------------------------------------------- fitting
def _solve(prob: Problem, pbase, sigma, q0, xs0, fix_q: bool, null: np.ndarray):
    """IPOPT: min 0.5 |r|^2 + 0.5 START_PRIOR |xs - xs0|^2 over the segment starts and
    (unless ``fix_q``) q, with q orthogonal to ``null``.  The Hessian given to IPOPT is the
    Gauss-Newton one, J^T J (exact first derivatives from the segments' sensitivities)."""
    nq = 0 if fix_q else prob.n_free
    ns = len(prob.starts)
    w = ca.MX.sym("w", nq + prob.n_starts)
    q = w[:nq] if nq else ca.DM(q0)
    xs = w[nq:]
    r, Jq_s, Jx_s, _ = prob.pieces(q, xs, ca.DM(pbase), ca.DM(sigma))
    xs_ref = ca.DM(xs0)
    f = 0.5 * ca.sumsqr(r) + 0.5 * START_PRIOR * ca.sumsqr(xs - xs_ref)
    n_rows = prob.L * len(prob.columns)
    grad_x, blocks = [], []
    grad_q = ca.MX.zeros(nq, 1)
    Hqq = ca.MX.zeros(nq, nq)
    Hqx = []
    for s in range(prob.S):
        rs = r[s * n_rows:(s + 1) * n_rows]
        grad_x.append(ca.mtimes(Jx_s[s].T, rs))
        blocks.append(ca.mtimes(Jx_s[s].T, Jx_s[s]) + START_PRIOR * ca.DM.eye(ns))
        if nq:
            grad_q += ca.mtimes(Jq_s[s].T, rs)
            Hqq += ca.mtimes(Jq_s[s].T, Jq_s[s])
            Hqx.append(ca.mtimes(Jq_s[s].T, Jx_s[s]))
    grad = ca.vertcat(grad_q, ca.vertcat(*grad_x) + START_PRIOR * (xs - xs_ref))
    Hxx = ca.diagcat(*blocks)
    H = ca.blockcat([[Hqq, ca.horzcat(*Hqx)], [ca.horzcat(*Hqx).T, Hxx]]) if nq else Hxx
    g = ca.mtimes(ca.DM(null.T), q) if (nq and null.size) else ca.MX(0, 1)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    pp = ca.MX.sym("p", 0)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": prob.spec.max_iter, "ipopt.tol": 1e-10,
            "ipopt.acceptable_tol": 1e-8, "calc_lam_p": False, "show_eval_warnings": False,
            "calc_lam_x": False, "bound_consistency": False,
            "hess_lag": ca.Function("nlp_hess_l", [w, pp, lam_f, lam_g], [ca.triu(lam_f * H)],
                                    ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])}
    solver = ca.nlpsol("wip_identify", "ipopt", {"x": w, "f": f, "g": g}, opts)
    qb = [BIAS_BOUND / BIAS_SCALE if k in BIAS_NAMES else math.log(BOUND_FACTOR)
          for k in prob.spec.free][:nq]
    lb = np.concatenate([-np.array(qb, dtype=float), np.full(prob.n_starts, -np.inf)])
    x0 = np.concatenate([np.asarray(q0, float)[:nq], xs0])
    ng = g.shape[0]
    sol = solver(x0=x0, lbx=lb, ubx=-lb, lbg=np.zeros(ng), ubg=np.zeros(ng))
    stats = solver.stats()
    wopt = np.asarray(sol["x"]).ravel()
    qopt = wopt[:nq] if nq else np.asarray(q0, float)
    return qopt, wopt[nq:], stats.get("return_status", "?"), int(stats.get("iter_count", -1))


@dataclass
class Identified:
    """The result of :func:`identify`."""

    spec: IdentifySpec
    problem: Problem
    prior: Identifiability           # at the guess, per the differencing noise levels
    posterior: Identifiability       # at the optimum, per the residual noise levels
    q: np.ndarray                    # log-parameters at the optimum
    cov: np.ndarray                  # covariance of q (identifiable directions only)
    params: Params                   # the identified vehicle (unidentified fields: the guess)
    sigma: np.ndarray                # noise std of each column, from the residuals
    rms0: np.ndarray                 # residual RMS of each column at the guess (starts fitted)
    rms: np.ndarray                  # ... at the optimum
    status: str                      # IPOPT's return status
    iterations: int
    fitted: np.ndarray               # (n_col, S*L) model output at the optimum
    not_reported: tuple[str, ...]    # free parameters along an unidentifiable direction
    motors: MotorParams | None = None    # the identified motor (duty-driven logs)
    biases: dict = field(default_factory=dict)   # free gyro biases, rad/s

    def _value(self, k: str, guess: bool) -> float:
        if k in BIAS_NAMES:
            return 0.0 if guess else self.biases[k]
        if k in PARAM_NAMES:
            return getattr(self.spec.guess if guess else self.params, k)
        return getattr(self.spec.motors if guess else self.motors, k)

    @property
    def std_q(self) -> np.ndarray:
        """Standard deviations of the identified parameters: the square roots of the
        covariance's diagonal (negative round-off clipped to 0)."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    def table(self) -> list[dict]:
        """One row per free parameter: name, guess, value, se, lo, hi, rel_sd (sd of q: relative
        for the log-scale parameters, in BIAS_SCALE units for a gyro bias), reported."""
        rows = []
        for i, k in enumerate(self.spec.free):
            g, v = self._value(k, True), self._value(k, False)
            sd = float(self.std_q[i])
            if k in BIAS_NAMES:             # additive: se in rad/s, a symmetric interval
                se = BIAS_SCALE * sd
                lo, hi = v - Z95 * se, v + Z95 * se
            else:                           # log scale: se = p sd, p exp(+-1.96 sd)
                se, lo, hi = v * sd, v * math.exp(-Z95 * sd), v * math.exp(Z95 * sd)
            rows.append({"name": k, "guess": g, "value": v, "se": se, "lo": lo, "hi": hi,
                         "rel_sd": sd, "reported": k not in self.not_reported})
        return rows

    def vary(self) -> dict[str, float]:
        """``[montecarlo] vary`` widths from the intervals: w = exp(1.96 sd) - 1 (the wider
        side of the interval, relative), within [1e-4, 0.95]; parameters that are not
        identified get 0.5 (their guess is all that is known)."""
        out = {}
        for row in self.table():
            if row["name"] not in PARAM_NAMES:         # a motor constant: not a [vehicle] field
                continue
            w = 0.5 if not row["reported"] else math.exp(Z95 * row["rel_sd"]) - 1.0
            out[row["name"]] = float(min(max(w, 1e-4), 0.95))
        return out


def identify(spec: IdentifySpec, logs, progress=None) -> Identified:
    """Fit ``spec``'s free parameters to ``logs`` (see the module docstring).  ``progress``,
    if given, is called with one line at each stage."""
    say = progress or (lambda _msg: None)
    prob = build_problem(spec, logs)
    pbase = base_vector(spec, prob.drive)
    q0 = np.zeros(prob.n_free)
    xs0 = prob.start_guess()
    none = np.zeros((prob.n_free, 0))
    # 1. segment starts at the guess, then the information there
    _, xs_g, st, _ = _solve(prob, pbase, prob.sigma0, q0, xs0, fix_q=True, null=none)
    raise_if_interrupted()
    r0, Jq, Jx = _jacobians(prob, q0, xs_g, pbase, prob.sigma0)
    prior = analyse(prob, Jq, Jx)
    say(f"identifiability at the guess: singular values {_fmt(prior.singular_values)}")
    null = prior.null_basis()
    # 2. the fit, along the identifiable directions only
    q, xs, status, iters = _solve(prob, pbase, prob.sigma0, q0, xs_g, fix_q=False, null=null)
    raise_if_interrupted()
    say(f"IPOPT: {status} after {iters} iterations")
    # 3. noise from the residuals, information at the optimum
    r, _, _ = _jacobians(prob, q, xs, pbase, prob.sigma0)
    n_col = len(prob.columns)
    R = r.reshape(-1, n_col).T                  # r is stacked sample by sample
    n_obs = R.size
    dof = max(n_obs - (prob.n_free - null.shape[1]) - prob.n_starts, 1)
    sigma = np.maximum(prob.sigma0 * np.sqrt(np.mean(R * R, axis=1) * n_obs / dof),
                       prob.sigma_floor)
    _, Jq, Jx = _jacobians(prob, q, xs, pbase, sigma)
    post = analyse(prob, Jq, Jx)
    # covariance within the identifiable subspace of the fit
    B = prior.directions[:, [k for k in range(prob.n_free) if k not in prior.unidentifiable]]
    Fi = B.T @ post.information @ B
    cov = B @ np.linalg.pinv(Fi) @ B.T if B.size else np.zeros((prob.n_free, prob.n_free))
    not_rep = tuple(sorted(set(prior.not_reported()) | set(post.not_reported()),
                           key=spec.free.index))
    vals = spec.guess.as_dict()
    mvals = {f.name: getattr(spec.motors, f.name) for f in fields(MotorParams)} \
        if spec.motors is not None else None
    biases = {}
    for i, k in enumerate(spec.free):
        target = vals if k in PARAM_NAMES else mvals
        if k in BIAS_NAMES:
            biases[k] = float(BIAS_SCALE * q[i]) if k not in not_rep else 0.0
        elif k not in not_rep:
            target[k] = float(pbase[param_index(k)] * math.exp(q[i]))
    fitted = prob.fitted(q, xs, pbase)
    rms0 = np.sqrt(np.mean((r0.reshape(-1, n_col).T * prob.sigma0[:, None]) ** 2, axis=1))
    rms = np.sqrt(np.mean((R * prob.sigma0[:, None]) ** 2, axis=1))
    return Identified(spec, prob, prior, post, q, cov, Params(**vals), sigma, rms0, rms,
                      status, iters, fitted, not_rep,
                      MotorParams(**mvals) if mvals is not None else None, biases)


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


#: what a parameter needs from an experiment (for the unidentifiable report)
ADVICE = {
    "J_phi": "yaw: excite tau_l - tau_r (turning) and log omega (or phi)",
    "d": "yaw: excite tau_l - tau_r and log omega; better, measure the track width d",
    "m_p": "forward motion: log v and excite tau_l + tau_r over a wide band; or weigh the "
           "vehicle (fix m_p or m_c from the total mass)",
    "m_c": "forward motion: log v; or weigh the vehicle (the total mass fixes m_c given m_p)",
    "l": "log v besides theta and excite larger tilt (the nonlinear terms separate m_p and l); "
         "or measure the centre-of-mass height l by balancing the body on an edge",
    "J_c": "excite pitch over a wide band (chirp up to several omega0) and log theta_dot",
    "m_w": "forward motion: log v; or weigh a wheel",
    "J_w": "forward motion with large accelerations: log v; or measure J_w on the bench",
    "r": "measure the wheel radius r",
    "g": "fix g = 9.81 m/s^2 (it is not a property of the vehicle)",
    **{b: f"log gyro_{b[-1]} longer, or measure the bias at rest before the run and subtract it"
       for b in BIAS_NAMES},
}


#: what a motor constant needs (duty-driven logs)
MOTOR_ADVICE = ("excite the duty over a wide range of wheel speeds (the back-EMF k_t N rate and "
                "the friction separate from the torque k_t N i only at speed), or measure the "
                "motor on the bench (R with an ohmmeter, k_t from the no-load speed)")


def advice(ident: Identifiability, columns) -> list[str]:
    """One line per unidentifiable direction: the combination and what would resolve it."""
    lines = []
    for k in ident.unidentifiable:
        v = ident.directions[:, k]
        names = [n for n, w in zip(ident.free, v) if abs(w) > DIRECTION_WEIGHT]
        tips = "; ".join(f"{n}: {ADVICE.get(n, MOTOR_ADVICE)}" for n in names)
        lines.append(f"direction {ident.describe(k)} (sd {ident.std[k]:.3g} in log units) is not "
                     f"identifiable from a log of {list(columns)}: only the orthogonal "
                     f"combinations are. To identify it: {tips}")
    return lines
