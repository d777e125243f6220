"""The sampled-data closed loop, with the controller as the model or as the firmware
(docs/core.md, "Two closed loops, one plant"; issue 17; docs/firmware-in-the-loop.md).

At the samples t_k = k * dt (dt = ``FIRMWARE_DT`` = 1 ms), k = 0..n (n = t_end / dt)::

    if t_k == push.t:  x[theta_dot] += push.theta_dot
    ref_k          = reference(t_k)
    y_k            = x(t_k) + noise(t_k)                 # held noise, the continuous loop's stream
    tau_k, status  = implementation.step(t_k, y_k, ref_k) # tau = 0 unless status is WIP_OK
    x(t_k+1)       = plant_step(x(t_k), tau_k, p, dt)     # one classical RK4 step, tau held (ZOH)

The plant step is :func:`wipcas.sim.discrete.plant_step_function` (RK4 of the derived
``wip_plant`` over one sample; its generated C ``wip_plant_step`` in the C loop), the
same step ``simulate_discrete`` and ``embedded/host/wip_sim.c`` use -- not the core's
integrator (issue 18 may replace it; then the C loop stays the checked fast twin).

Implementations (``reset()``, ``reference(t)``, ``step(t, y, ref) -> (tau, status)``):

* :class:`ModelImplementation`: ``wip_controller_step`` (CasADi) and the reference
  ``Trajectory.function()``, torques clipped to the torque limit -- ``simulate_discrete``.
* :class:`FirmwareImplementation`: the C of ``wipcas codegen`` (a :class:`FirmwareKit`)
  compiled ``gcc -std=c99 -O2 -DWIP_SINGLE=1`` (float; ``precision = "double"``: ``=0``)
  into a cached shared library (:func:`wipcas.sim.compiler.compiled_library`) with the host
  driver ``wip_sil.c``; ``wip_init`` once per run (through ``reset``) with the scenario's
  configuration (not validated in Python: the firmware's checks are under test),
  ``wip_step`` each sample, the reference from the generated ``wip_reference[_f32]``.
  :meth:`FirmwareImplementation.run` runs the whole loop in C, one ctypes call (GIL
  released) per run; :func:`run_python` is its slow twin (same numbers, checked in
  tests/test_sil.py).

Budget: ``[sim] max_wall_s`` is checked every ``CLOCK_EVERY`` samples (in the C loop and in
:func:`run_python`): a run over it stops after that sample with ``Stop.BUDGET`` (outcome
``diverged``, as in the continuous loops).

Statuses: every non-OK status is recorded with its time; its sample gets the torque the
firmware wrote (zero).  ``WIP_ERR_NULL``, ``WIP_ERR_NOT_INIT``, ``WIP_ERR_CONFIG`` (and any
status of ``wip_init`` other than WIP_OK) stop the controller: the run ends there as
``Outcome.FIRMWARE_FAULT``.  Every other status rejects one sample only; the run goes on
and the physics ends it (``fell``, ``diverged``, ``completed``/``settled``).
``WIP_ERR_FALLEN`` cannot occur before the loop's own fall test (the same pi/2).

The result is a :class:`SampledResult` (a :class:`~wipcas.sim.result.SimResult`): columns on
the output grid (samples k = j * dt_out / dt): the states, the continuous loop's diagnostic
columns (the model's law at the recorded state and adaptive state), the references the
controller was given, the torques ``tau_l``, ``tau_r`` computed at that sample and the
``status``; a run
that stops between grid points gets one more row at its last sample.  ``metrics`` adds
``implementation``, ``precision``, ``n_saturated``, ``n_status`` and the first statuses.
"""
from __future__ import annotations

import ctypes
import math
import os
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from wipcas.base.errors import UsageError
from wipcas.control import estimator as estimators
from wipcas.control.planner import posture_error
from wipcas.control.trajectory import REF_NAMES
from wipcas.model import exported as model
from wipcas.model import motors as motor_model
from wipcas.model.exported import STATE_NAMES
from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim import actuators, compiler, discrete, sensing
from wipcas.sim.outcome import Stop
from wipcas.sim.result import SimResult
from wipcas.sim.scenario import FIRMWARE_DT, Implementation, Precision, Scenario

__all__ = ["FirmwareKit", "ModelImplementation", "FirmwareImplementation", "SampledResult",
           "RawSensors", "simulate_sampled", "run_python", "set_kit_writer", "kit_for",
           "config_values", "STOPPING", "INPUT_LIMIT", "FLAGS", "set_qemu_factory", "qemu_for",
           "CLOCK_EVERY"]

#: wip_config.input_limit of the loop (= wipcas.cgen.config.INPUT_LIMIT_DEFAULT)
INPUT_LIMIT = 1e6
#: how a user compiles the firmware (issue 17); -DWIP_SINGLE=1|0 is added by precision
FLAGS = ("-std=c99", "-O2")
#: statuses after which wip_step computes nothing any more (wip_sil_stopping in wip_sil.c)
STOPPING = (1, 2, 8)       # WIP_ERR_NULL, WIP_ERR_NOT_INIT, WIP_ERR_CONFIG
#: the stop codes of wip_sil_run
SIL_STOPS = {0: Stop.COMPLETED, 1: Stop.FELL, 2: Stop.DIVERGED, 3: Stop.FIRMWARE_FAULT,
             4: Stop.BUDGET}
#: the loops read the wall clock every CLOCK_EVERY samples (SIL_CLOCK_EVERY in wip_sil.c)
CLOCK_EVERY = 256
#: statuses kept per run in the result (all are counted)
MAX_EVENTS = 1000
_SYMBOLS = ("wip_sil_init", "wip_sil_step", "wip_sil_run", "wip_sil_reference",
            "wip_sil_counters", "wip_sil_precision_bytes", "wip_status_name",
            "wip_config_field_name", "wip_sil_plant", "wip_sil_adaptive", "wip_sil_n_adaptive",
            "wip_sil_has_sensors", "wip_sil_has_motors", "wip_sil_step_sensors",
            "wip_sil_estimate", "wip_sil_estimator_reset", "wip_sil_run_sensors")


# --------------------------------------------------------------------------- the kit
@dataclass(frozen=True)
class FirmwareKit:
    """The C files of the firmware loop: ``(file name, text)`` pairs, as
    ``wipcas.cgen.sil.firmware_kit`` writes them (picklable: studies send it to workers)."""

    files: tuple

    def __post_init__(self):
        names = [n for n, _ in self.files]
        for need in ("wip_firmware.c", "wip_sil.c", "wip_sil_plant.c", "wip_plant_step.c"):
            if need not in names:
                raise ValueError(f"FirmwareKit: {need} is missing (files: {names})")


_kit_writer = None
_sensor_config = None


def set_kit_writer(fn, sensor_config=None) -> None:
    """Register the function scenario -> FirmwareKit (``wipcas.cgen.sil`` does, on import:
    the C writers live above this layer) and scenario -> ``wip_config.sens[]`` values (the
    sensor, estimator and motor fields, whose order the C writers define)."""
    global _kit_writer, _sensor_config
    _kit_writer = fn
    _sensor_config = sensor_config


_qemu_factory = None


def set_qemu_factory(fn) -> None:
    """Register the function scenario -> implementation for ``implementation = "qemu"``
    (``wipcas.cgen.hil`` does, on import)."""
    global _qemu_factory
    _qemu_factory = fn


def qemu_for(scenario: Scenario):
    """The registered QEMU implementation of ``scenario`` (``wipcas.cgen.hil``)."""
    if _qemu_factory is None:
        raise UsageError("controller.implementation = 'qemu': the QEMU driver is not "
                         "registered; import wipcas.cgen.hil (wipcas sim and wipcas.simulate do)")
    return _qemu_factory(scenario)


def kit_for(scenario: Scenario) -> FirmwareKit:
    """The registered writer's kit for ``scenario``."""
    if _kit_writer is None:
        raise UsageError("controller.implementation = 'firmware': no firmware writer is "
                         "registered; import wipcas.cgen.sil (the command line and "
                         "wipcas.simulate do) or pass kit=")
    return _kit_writer(scenario)


def config_values(scenario: Scenario) -> list[float]:
    """The wip_config of a run, in field order: dt, tau_max (``[controller] torque_limit``),
    fall_limit (pi/2), input_limit, c = ``Controller.param_vector()``.  Not range-checked:
    ``wip_init`` does (a refused value ends the run as ``firmware_fault``)."""
    ctrl = scenario.controller
    if not math.isfinite(ctrl.torque_limit):
        raise UsageError(f"scenario {scenario.name!r}: controller.implementation = 'firmware' "
                         "needs a finite [controller] torque_limit (N*m per wheel; the "
                         "firmware saturates to it)")
    sens = []
    if scenario.sensors is not None:
        if _sensor_config is None:
            raise UsageError("controller.implementation = 'firmware' with [sensors]: no "
                             "sensor configuration writer is registered; import wipcas.cgen.sil")
        sens = [float(v) for v in _sensor_config(scenario)]
    return [FIRMWARE_DT, float(ctrl.torque_limit), FALL_ANGLE, INPUT_LIMIT,
            *(float(v) for v in ctrl.param_vector()), *sens]


# --------------------------------------------------------------------------- library
_lib_paths: dict = {}
_local = threading.local()


def _library(kit: FirmwareKit, precision: Precision) -> ctypes.CDLL:
    """This thread's instance of the compiled kit (one copy per thread: the firmware's work
    arrays and the driver's context are file-scope statics)."""
    key = (hash(kit.files), precision)
    path = _lib_paths.get(key)
    if path is None:
        single = 1 if precision is Precision.SINGLE else 0
        try:
            path = compiler.compiled_library(kit.files, f"wip_sil_{precision.value}",
                                             (*FLAGS, f"-DWIP_SINGLE={single}"), _SYMBOLS)
        except compiler.BuildError as err:
            raise UsageError(f"controller.implementation = 'firmware': {err}") from None
        _lib_paths[key] = path
    libs = getattr(_local, "libs", None)
    if libs is None:
        libs = _local.libs = {}
    lib = libs.get(str(path))
    if lib is None:
        tmp = tempfile.mkdtemp(prefix="wipcas-sil-")
        try:                     # a private copy: dlopen of the same path shares the statics
            alias = os.path.join(tmp, path.name)
            shutil.copyfile(path, alias)
            lib = _declare(ctypes.CDLL(alias))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        libs[str(path)] = lib
    return lib


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    D, I, L = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int), \
        ctypes.POINTER(ctypes.c_long)
    lib.wip_sil_init.argtypes = [D, ctypes.c_int, I]
    lib.wip_sil_step.argtypes = [D, D, D]
    lib.wip_sil_reference.argtypes = [ctypes.c_double, D]
    lib.wip_sil_reference.restype = None
    lib.wip_sil_counters.argtypes = [ctypes.POINTER(ctypes.c_ulong)]
    lib.wip_sil_counters.restype = None
    lib.wip_status_name.restype = ctypes.c_char_p
    lib.wip_config_field_name.restype = ctypes.c_char_p
    lib.wip_sil_adaptive.argtypes = [D]
    lib.wip_sil_adaptive.restype = None
    lib.wip_sil_run.argtypes = [ctypes.c_long, ctypes.c_double, ctypes.c_long, D, D,
                                D, ctypes.c_long, ctypes.c_long, ctypes.c_long, ctypes.c_double,
                                ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                D, D, D, D, I, D, D, D, D, I, L, I, ctypes.c_long, L, L]
    LL = ctypes.POINTER(ctypes.c_longlong)
    lib.wip_sil_step_sensors.argtypes = [D, D, LL, ctypes.c_double, D, D]
    lib.wip_sil_estimate.argtypes = [D, D]
    lib.wip_sil_estimate.restype = None
    lib.wip_sil_estimator_reset.argtypes = [D]
    c_l, c_d = ctypes.c_long, ctypes.c_double
    lib.wip_sil_run_sensors.argtypes = [
        c_l, c_d, c_l, D, D, D, c_l, c_d, c_d, c_d, D, D, c_l, c_l, c_l, c_d, c_d, c_d, c_l, c_d,
        c_d, c_d, c_d, D, D, D, D, I, D, D, D, D, D, D, D, D, D, I, D, D, L, I, c_l, L, L]
    return lib


def _ptr(a: np.ndarray, ctype=ctypes.c_double):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


# --------------------------------------------------------------------------- implementations
class ModelImplementation:
    """The CasADi step functions of :mod:`wipcas.sim.discrete` (what the C is generated from)."""

    name = "model"

    def __init__(self, scenario: Scenario):
        ctrl = discrete.firmware_controller(scenario)
        self.F_c, _ = discrete._step_functions(ctrl.structure, scenario.actuation)
        self.F_r = scenario.trajectory.function()
        self.c = ctrl.param_vector()
        self.tau_max = ctrl.torque_limit
        from wipcas.sim.closedloop import initial_state
        X0 = np.asarray(initial_state(scenario), dtype=float)
        self.a0 = X0[7:]
        # issue 16: the estimator (through its kind's interface only) and the inverse motor model
        self.sensors, self.motors = scenario.sensors, scenario.believed_motors
        act = ctrl.actuation                   # what the controller believes
        if self.sensors is not None:
            kind = scenario.estimator.kind
            self.F_est = estimators.function(kind, act)
            self.F_init = estimators.init_function(kind, act)
            self.q = np.asarray(scenario.estimator_params(), dtype=float)
            self.pose0 = X0[:3].copy()         # the odometry frame is the reference's ground frame
            self.cpr = self.sensors.encoder_cpr
        if self.motors is not None:
            self.F_duty = _duty_function()
            self.mp = self.motors.as_vector()
            if self.sensors is None:           # the encoder rate of the measured state
                self.F_enc = model.encoders(act)
                self.p_nom = ctrl.nominal.as_vector()
        self.reset()

    def reset(self) -> int:
        """Back to the initial adaptive state, counters cleared, the estimator uninitialised;
        returns status 0 (OK)."""
        self.a = self.a0.copy()
        self.n_saturated = 0
        self.z = None
        self.counts_prev = None
        self.tau_prev = np.zeros(2)
        self.y_hat = np.full(7, np.nan)
        return 0

    def estimate(self) -> np.ndarray:
        """A copy of the last estimate y_hat (NaN before the first sample)."""
        return self.y_hat.copy()

    def last_torque(self) -> np.ndarray:
        """The torques (N*m) the controller commanded at the last sample (before the motor
        model)."""
        return self.tau_prev.copy()

    def _duty(self, tau: np.ndarray, rate, v_bat: float) -> np.ndarray:
        mp = self.mp.copy()
        mp[4] = v_bat
        return np.asarray(self.F_duty(tau, rate, mp)).ravel()

    def step_sensors(self, t: float, raw: "RawSensors", ref: np.ndarray):
        """One sample from raw sensors (docs/sensors-in-the-loop.md): count differences ->
        the estimator (initialised at the first sample) -> the controller step on y_hat ->
        torques clipped to tau_max -> with [motors] the inverse motor model's duties at the
        encoder rate and the measured V_bat.  Returns (command, status 0)."""
        counts = np.asarray(raw.enc, dtype=np.int64)
        dcount = (np.zeros(2) if self.counts_prev is None
                  else (counts - self.counts_prev).astype(float))
        self.counts_prev = counts.copy()
        meas = np.concatenate([raw.gyro, raw.accel, dcount])
        if self.z is None:
            self.z = np.asarray(self.F_init(meas, self.pose0, self.q)).ravel()
        z, y_hat = self.F_est(self.z, meas, self.tau_prev, self.q)
        self.z, self.y_hat = np.asarray(z).ravel(), np.asarray(y_hat).ravel()
        tau, _ = self.step(t, self.y_hat, ref)
        self.tau_prev = tau
        if self.motors is None:
            return tau, 0
        rate = 2 * math.pi * dcount / (self.cpr * FIRMWARE_DT)
        return self._duty(tau, rate, float(raw.v_bat)), 0

    def step_motor(self, t: float, y: np.ndarray, ref: np.ndarray, v_bat: float):
        """[motors] without [sensors]: the controller step on the measured state y, then the
        inverse motor model at the encoder rate of y (``wip_encoders(y, p_nominal)``) and the
        measured battery voltage ``v_bat``.  Returns (duties, status 0)."""
        tau, _ = self.step(t, y, ref)
        self.tau_prev = tau
        rate = np.asarray(self.F_enc(y, self.p_nom)).ravel()
        return self._duty(tau, rate, float(v_bat)), 0

    def adaptive(self) -> np.ndarray:
        """A copy of the adaptive state a."""
        return self.a.copy()

    def reference(self, t: float) -> np.ndarray:
        """The reference ref[7] at time ``t`` (s)."""
        return np.asarray(self.F_r(t)).ravel()

    def step(self, t: float, y: np.ndarray, ref: np.ndarray):
        """One controller sample at ``t`` from the measurement ``y`` and reference ``ref``:
        (torques clipped to tau_max, status 0); the adaptive state advances by one step."""
        tau, a_next = self.F_c(y, ref, self.a, FIRMWARE_DT, self.c)
        tau = np.asarray(tau).ravel()
        clipped = np.clip(tau, -self.tau_max, self.tau_max)
        self.n_saturated += bool(np.any(clipped != tau))
        self.a = np.asarray(a_next).ravel()
        return clipped, 0

    def counters(self) -> dict:
        """The implementation's counters: {"n_saturated": samples with a clipped torque}."""
        return {"n_saturated": self.n_saturated}


class FirmwareImplementation:
    """The generated firmware through ctypes (see the module docstring)."""

    name = "firmware"

    def __init__(self, scenario: Scenario, kit: FirmwareKit | None = None,
                 precision: Precision | str | None = None):
        self.precision = Precision.parse(scenario.precision if precision is None else precision,
                                         "controller.precision")
        self.kit = kit_for(scenario) if kit is None else kit
        self.values = np.ascontiguousarray(config_values(scenario), dtype=float)
        self.lib = _library(self.kit, self.precision)
        want = 4 if self.precision is Precision.SINGLE else 8
        if self.lib.wip_sil_precision_bytes() != want:
            raise RuntimeError(f"the firmware library has {self.lib.wip_sil_precision_bytes()}-"
                               f"byte reals; precision {self.precision.value} needs {want}")
        self._tau = np.zeros(2)
        self._ref = np.zeros(7)
        self.n_a = int(self.lib.wip_sil_n_adaptive())
        self.has_sensors = bool(self.lib.wip_sil_has_sensors())
        if scenario.motors is not None and scenario.sensors is None:
            raise UsageError(f"scenario {scenario.name!r}: controller.implementation = "
                             "'firmware' with [motors] needs [sensors] (the firmware's duty "
                             "path is wip_step_sensors); use implementation = 'model'")
        if self.has_sensors != (scenario.sensors is not None):
            raise UsageError(f"scenario {scenario.name!r}: the firmware kit was written "
                             + ("with" if self.has_sensors else "without")
                             + " [sensors], the scenario has "
                             + ("none" if scenario.sensors is None else "them"))
        from wipcas.sim.closedloop import initial_state
        self.pose0 = np.ascontiguousarray(np.asarray(initial_state(scenario))[:3], dtype=float)
        self._cmd = np.zeros(2)

    def reset(self) -> int:
        """wip_init with the run's configuration; its status (``self.bad_field`` names the
        field of a WIP_ERR_CONFIG)."""
        bad = ctypes.c_int(-1)
        st = self.lib.wip_sil_init(_ptr(self.values), len(self.values), ctypes.byref(bad))
        self.bad_field = self.lib.wip_config_field_name(bad.value).decode()
        if st == 0 and self.has_sensors:     # the odometry starts at the true initial pose
            st = self.lib.wip_sil_estimator_reset(_ptr(self.pose0))
        return int(st)

    def step_sensors(self, t: float, raw: "RawSensors", ref: np.ndarray):
        """One ``wip_step_sensors`` of the generated C from a raw sample (rounded to the
        firmware's precision; the int64 counters wrapped to its int32 registers): (duties
        with [motors] else torques, status)."""
        g = np.ascontiguousarray(raw.gyro, dtype=float)
        a = np.ascontiguousarray(raw.accel, dtype=float)
        enc = np.ascontiguousarray(raw.enc, dtype=np.int64)
        ref = np.ascontiguousarray(ref, dtype=float)
        st = self.lib.wip_sil_step_sensors(_ptr(g), _ptr(a), _ptr(enc, ctypes.c_longlong),
                                           float(raw.v_bat), _ptr(ref), _ptr(self._cmd))
        return self._cmd.copy(), int(st)

    def estimate(self) -> np.ndarray:
        """The firmware's estimate y_hat[7] (``wip_estimate``; NaN before the first accepted
        sample)."""
        y, tau = np.zeros(7), np.zeros(2)
        self.lib.wip_sil_estimate(_ptr(y), _ptr(tau))
        return y

    def last_torque(self) -> np.ndarray:
        """The torques the firmware's controller commanded at the last sample (0 after a
        refused sample)."""
        y, tau = np.zeros(7), np.zeros(2)
        self.lib.wip_sil_estimate(_ptr(y), _ptr(tau))
        return tau

    def run_sensors(self, loop: "_Loop") -> "_Raw":
        """The sensor loop in C (``wip_sil_run_sensors``, one call); ``reset`` must have
        returned 0.  The twin of :func:`_run_sensor_loop` with this implementation."""
        ss = loop.streams
        n_rows = loop.n // loop.m + 1
        z = lambda w: np.zeros((n_rows, w))                      # noqa: E731
        X, CMD, A, REF = z(7), z(2), z(self.n_a), z(7)
        SENS, YHAT, TAUCMD, TAUM, CUR = z(8), z(7), z(2), z(2), z(2)
        ST = np.zeros(n_rows, dtype=np.intc)
        x_end, cmd_end, ref_end, a_end = np.zeros(7), np.zeros(2), np.zeros(7), np.zeros(self.n_a)
        last, peak = np.zeros(21), ctypes.c_double(0.0)
        st_end, n_ev, k_end = ctypes.c_int(0), ctypes.c_long(0), ctypes.c_long(0)
        ev_k, ev_st = np.zeros(MAX_EVENTS, dtype=np.int_), np.zeros(MAX_EVENTS, dtype=np.intc)
        x0 = np.ascontiguousarray(loop.x0, dtype=float)
        p = np.ascontiguousarray(loop.p, dtype=float)
        mp = None if loop.mp is None else np.ascontiguousarray(loop.mp, dtype=float)
        ge = np.ascontiguousarray(ss.gyro_err, dtype=float)
        ae = np.ascontiguousarray(ss.accel_err, dtype=float)
        stop = self.lib.wip_sil_run_sensors(
            loop.n, FIRMWARE_DT, loop.m, _ptr(x0), _ptr(p), None if mp is None else _ptr(mp),
            loop.delay, float(loop.lag[0]), float(loop.lag[1]), float(loop.h), _ptr(ge), _ptr(ae),
            len(ge), ss.imu_per, ss.enc_per,
            float(ss.gyro_range), float(ss.accel_range), float(ss.cpr), loop.kick_k, loop.kick,
            FALL_ANGLE, DIVERGENCE_LIMIT, loop.max_wall_s, _ptr(X), _ptr(A), _ptr(CMD), _ptr(REF),
            _ptr(ST, ctypes.c_int), _ptr(SENS), _ptr(YHAT), _ptr(TAUCMD), _ptr(TAUM), _ptr(CUR),
            _ptr(x_end), _ptr(cmd_end), _ptr(ref_end), _ptr(a_end), ctypes.byref(st_end),
            _ptr(last), ctypes.byref(peak), _ptr(ev_k, ctypes.c_long), _ptr(ev_st, ctypes.c_int),
            MAX_EVENTS, ctypes.byref(n_ev), ctypes.byref(k_end))
        k = int(k_end.value)
        rows = (k // loop.m + 1 if SIL_STOPS[stop] in (Stop.COMPLETED, Stop.FIRMWARE_FAULT,
                                                        Stop.BUDGET)
                else (k - 1) // loop.m + 1)
        kept = min(int(n_ev.value), MAX_EVENTS)
        extra = {"SENS": SENS[:rows], "YHAT": YHAT[:rows], "TAUCMD": TAUCMD[:rows],
                 "TAUM": TAUM[:rows], "CUR": CUR[:rows],
                 "end": {"SENS": last[:8].copy(), "YHAT": last[8:15].copy(),
                         "TAUCMD": last[15:17].copy(), "TAUM": last[17:19].copy(),
                         "CUR": last[19:21].copy()},
                 "peak_current": float(peak.value)}
        return _Raw(SIL_STOPS[stop], k, X[:rows], A[:rows], CMD[:rows], REF[:rows],
                    ST[:rows].astype(int), (x_end, cmd_end, ref_end, int(st_end.value), a_end),
                    list(zip(ev_k[:kept].tolist(), ev_st[:kept].tolist())), int(n_ev.value),
                    extra)

    def reference(self, t: float) -> np.ndarray:
        """The firmware's reference ref[7] at time ``t`` (s)."""
        self.lib.wip_sil_reference(float(t), _ptr(self._ref))
        return self._ref.copy()

    def adaptive(self) -> np.ndarray:
        """A copy of the firmware's adaptive state a."""
        a = np.zeros(self.n_a)
        self.lib.wip_sil_adaptive(_ptr(a))
        return a

    def step(self, t: float, y: np.ndarray, ref: np.ndarray):
        """One ``wip_step`` of the generated C from ``y`` and ``ref``: (torques, status)."""
        y = np.ascontiguousarray(y, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        st = self.lib.wip_sil_step(_ptr(y), _ptr(ref), _ptr(self._tau))
        return self._tau.copy(), int(st)

    def counters(self) -> dict:
        """The firmware's counters: n_steps, n_saturated, n_rejected, n_adaptive_resets."""
        out = (ctypes.c_ulong * 4)()
        self.lib.wip_sil_counters(out)
        return dict(zip(("n_steps", "n_saturated", "n_rejected", "n_adaptive_resets"),
                        (int(v) for v in out)))

    def status_name(self, st: int) -> str:
        """The name of firmware status code ``st`` (``wip_status_name``)."""
        return self.lib.wip_status_name(int(st)).decode()

    def run(self, loop: "_Loop") -> "_Raw":
        """The whole loop in C (one call, GIL released); ``reset`` must have returned 0."""
        n_rows = loop.n // loop.m + 1
        X, TAU, A = np.zeros((n_rows, 7)), np.zeros((n_rows, 2)), np.zeros((n_rows, self.n_a))
        REF, ST = np.zeros((n_rows, 7)), np.zeros(n_rows, dtype=np.intc)
        x_end, tau_end, ref_end, a_end = np.zeros(7), np.zeros(2), np.zeros(7), np.zeros(self.n_a)
        st_end = ctypes.c_int(0)
        ev_k = np.zeros(MAX_EVENTS, dtype=np.int_)
        ev_st = np.zeros(MAX_EVENTS, dtype=np.intc)
        n_ev, k_end = ctypes.c_long(0), ctypes.c_long(0)
        noise = loop.noise
        x0 = np.ascontiguousarray(loop.x0, dtype=float)
        p = np.ascontiguousarray(loop.p, dtype=float)
        stop = self.lib.wip_sil_run(
            loop.n, FIRMWARE_DT, loop.m, _ptr(x0), _ptr(p),
            None if noise is None else _ptr(noise), 0 if noise is None else len(noise),
            loop.noise_per, loop.kick_k, loop.kick, FALL_ANGLE, DIVERGENCE_LIMIT, loop.max_wall_s,
            _ptr(X), _ptr(A), _ptr(TAU), _ptr(REF), _ptr(ST, ctypes.c_int),
            _ptr(x_end), _ptr(tau_end), _ptr(ref_end), _ptr(a_end), ctypes.byref(st_end),
            _ptr(ev_k, ctypes.c_long), _ptr(ev_st, ctypes.c_int), MAX_EVENTS,
            ctypes.byref(n_ev), ctypes.byref(k_end))
        k = int(k_end.value)
        # samples up to k are recorded, but not the one a fall or a divergence stopped at
        rows = (k // loop.m + 1 if SIL_STOPS[stop] in (Stop.COMPLETED, Stop.FIRMWARE_FAULT,
                                                        Stop.BUDGET)
                else (k - 1) // loop.m + 1)
        kept = min(int(n_ev.value), MAX_EVENTS)
        return _Raw(SIL_STOPS[stop], k, X[:rows], A[:rows], TAU[:rows], REF[:rows],
                    ST[:rows].astype(int), (x_end, tau_end, ref_end, int(st_end.value), a_end),
                    list(zip(ev_k[:kept].tolist(), ev_st[:kept].tolist())), int(n_ev.value))


@lru_cache(maxsize=1)
def _duty_function() -> ca.Function:
    """(tau[2], rate[2], mp[9]) -> duty[2]: ``wip_motor_duty`` per wheel."""
    tau, rate = ca.SX.sym("tau", 2), ca.SX.sym("rate", 2)
    mp = ca.SX.sym("mp", len(motor_model.MOTOR_PARAM_NAMES))
    duty = ca.vertcat(*(motor_model.duty_for(tau[i], rate[i], mp) for i in range(2)))
    return ca.Function("wip_motor_duty2", [tau, rate, mp], [duty])


@dataclass(frozen=True)
class RawSensors:
    """One sample of raw sensors, as the firmware's ``wip_sensors``: gyro[3] (rad/s),
    accel[3] (m/s^2), enc[2] (int64 counters, counts per wheel revolution), v_bat (V)."""

    gyro: np.ndarray
    accel: np.ndarray
    enc: np.ndarray
    v_bat: float


# --------------------------------------------------------------------------- the loop
@dataclass
class _Loop:
    """A run's inputs: n samples, m samples per output interval, x0, p, noise, push."""

    n: int
    m: int
    x0: np.ndarray
    p: np.ndarray
    noise: np.ndarray | None
    noise_per: int
    kick_k: int
    kick: float
    a0: np.ndarray             # the model's initial adaptive state (diagnostics only)
    max_wall_s: float = math.inf   # [sim] max_wall_s: the wall-clock budget of the loop
    streams: sensing.SensorStreams | None = None   # [sensors]: the drawn error streams
    mp: np.ndarray | None = None                   # [motors]: the TRUE motor vector
    delay: int = 0                                 # [motors] delay_samples
    lag: tuple = (0.0, 0.0)                        # [motors] L: motors.lag_coefficients
    h: float = 0.0                                 # [sensors] imu_height
    sensor_loop: bool = False                      # [sensors] or [motors]: the loop of issue 16


@dataclass
class _Raw:
    stop: Stop
    k_end: int
    X: np.ndarray
    A: np.ndarray              # adaptive state each recorded sample's wip_step starts from
    TAU: np.ndarray
    REF: np.ndarray
    ST: np.ndarray
    end: tuple                 # (x, tau, ref, status, a) at k_end
    events: list               # [(k, status)], the first MAX_EVENTS
    n_events: int
    extra: dict = field(default_factory=dict)   # the sensor loop's columns (_SENSOR_COLUMNS)


def _loop(scenario: Scenario) -> _Loop:
    from wipcas.sim.closedloop import initial_state
    from wipcas.sim.integrators.common import noise_samples
    o = scenario.sim
    n = int(round(o.t_end / FIRMWARE_DT))
    m = int(round(o.dt_out / FIRMWARE_DT))
    nz = scenario.noise
    noise, per = None, 1
    if nz.active:
        per = int(round(1.0 / (nz.rate_hz * FIRMWARE_DT)))
        noise = np.ascontiguousarray(noise_samples(scenario, n // per + 1), dtype=float)
    push = scenario.push
    kick_k = -1 if push is None else int(round(push.t / FIRMWARE_DT))
    kick = 0.0 if push is None else float(push.theta_dot)
    X0 = np.asarray(initial_state(scenario), dtype=float)
    lp = _Loop(n, m, X0[:7], scenario.vehicle.as_vector(), noise, per, kick_k, kick, X0[7:],
               float(o.max_wall_s))
    if scenario.sensors is not None or scenario.motors is not None:
        lp.sensor_loop = True
        if scenario.sensors is not None:
            lp.streams = sensing.streams(scenario.sensors, n, FIRMWARE_DT)
            lp.h = scenario.sensors.imu_height
        if scenario.motors is not None:
            lp.mp = scenario.motors.as_vector()
            lp.delay = scenario.delay_samples
            lp.lag = motor_model.lag_coefficients(scenario.motors, FIRMWARE_DT)
    return lp


def _sample_end(events: list, n_ev: int, k: int, st: int, n: int, deadline: float):
    """After sample ``k``'s controller call with status ``st``: (the new event count, the
    stop or None to go on): a stopping status ends the run (firmware fault), the last sample
    ``n`` completes it, and every CLOCK_EVERY samples the wall clock is read against the
    budget (wip_sil.c's loops, in the same order)."""
    if st != 0:                          # the first MAX_EVENTS kept, all counted
        if n_ev < MAX_EVENTS:
            events.append((k, st))
        n_ev += 1
        if st in STOPPING:
            return n_ev, Stop.FIRMWARE_FAULT
    if k == n:
        return n_ev, Stop.COMPLETED
    if k > 0 and k % CLOCK_EVERY == 0 and time.perf_counter() > deadline:
        return n_ev, Stop.BUDGET
    return n_ev, None


def _physics(x) -> Stop:
    """The state after a plant step: diverged (not finite or above DIVERGENCE_LIMIT), fell
    (|theta| >= FALL_ANGLE) or COMPLETED to go on (wip_sil.c's sil_physics)."""
    if not np.all(np.abs(x) <= DIVERGENCE_LIMIT):
        return Stop.DIVERGED
    if abs(x[3]) >= FALL_ANGLE:
        return Stop.FELL
    return Stop.COMPLETED


def run_python(scenario: Scenario, impl, loop: _Loop | None = None) -> _Raw:
    """The loop in Python (any implementation; the twin of ``wip_sil_run``, the wall-clock
    budget included: checked every ``CLOCK_EVERY`` samples).  ``impl.reset()`` must have
    returned 0."""
    lp = _loop(scenario) if loop is None else loop
    if lp.sensor_loop:
        return _run_sensor_loop(scenario, impl, lp)
    deadline = time.perf_counter() + lp.max_wall_s
    _, F_p = discrete._step_functions(discrete.firmware_controller(scenario).structure,
                                      scenario.actuation)
    x = lp.x0.copy()
    Xs, As, TAUs, REFs, STs, events = [], [], [], [], [], []
    n_ev, stop, k = 0, Stop.COMPLETED, 0
    tau, ref, st = np.zeros(2), np.zeros(7), 0
    while True:
        if k == lp.kick_k:
            x[6] += lp.kick
        ref = impl.reference(k * FIRMWARE_DT)
        y = x if lp.noise is None else x + lp.noise[min(k // lp.noise_per, len(lp.noise) - 1)]
        if k % lp.m == 0:
            As.append(impl.adaptive())
        tau, st = impl.step(k * FIRMWARE_DT, y, ref)
        if k % lp.m == 0:
            Xs.append(x.copy()), TAUs.append(tau), REFs.append(ref), STs.append(st)
        n_ev, end = _sample_end(events, n_ev, k, st, lp.n, deadline)
        if end is not None:
            stop = end
            break
        x = np.asarray(F_p(x, tau, lp.p, FIRMWARE_DT)).ravel()
        k += 1
        stop = _physics(x)
        if stop is not Stop.COMPLETED:
            break
    n_a = len(impl.adaptive())
    return _Raw(stop, k, np.array(Xs).reshape(-1, 7), np.array(As).reshape(-1, n_a),
                np.array(TAUs).reshape(-1, 2), np.array(REFs).reshape(-1, 7),
                np.array(STs, dtype=int), (x, tau, ref, st, impl.adaptive()), events, n_ev)


#: the sensor loop's recorded arrays (columns per output row) and their widths
_SENSOR_COLUMNS = {"SENS": 8, "YHAT": 7, "TAUCMD": 2, "TAUM": 2, "CUR": 2}


def _run_sensor_loop(scenario: Scenario, impl, lp: _Loop) -> _Raw:
    """The loop of issue 16 (docs/sensors-in-the-loop.md; notes core16): the plant with
    encoder angles and motors between samples, the sensors sampled at t_k-, the
    implementation's ``step_sensors`` (or ``step_motor`` without [sensors])."""
    deadline = time.perf_counter() + lp.max_wall_s
    with_motors = lp.mp is not None
    F_rates = actuators.rates_function(with_motors, scenario.actuation)
    F_step = actuators.step_function(with_motors, scenario.actuation)
    F_imu = model.imu()
    mp = lp.mp if with_motors else np.zeros(len(motor_model.MOTOR_PARAM_NAMES))
    v_bat = float(mp[4])
    ss = lp.streams
    xa = np.concatenate([lp.x0, [0.0, 0.0]])
    u_applied, cmd_prev = np.zeros(2), np.zeros(2)
    # the duty the plant holds over the sample (u_plant), the motor's instantaneous one at
    # t_k+ (u_inst) and the lagged duty (f): all u_applied without an inductance
    lag_a, lag_b = lp.lag
    lagged = lag_a != 0.0 or lag_b != 0.0
    u_plant, f_duty = np.zeros(2), np.zeros(2)
    gyro, accel, counts = np.zeros(3), np.zeros(3), np.zeros(2, dtype=np.int64)
    rec = {k: [] for k in ("X", "A", "CMD", "REF", "ST") + tuple(_SENSOR_COLUMNS)}
    events, n_ev, stop, k = [], 0, Stop.COMPLETED, 0
    cmd, ref, st = np.zeros(2), np.zeros(7), 0
    peak_i = 0.0
    last = {}
    while True:
        t = k * FIRMWARE_DT
        if k == lp.kick_k:
            xa[6] += lp.kick
        xa_dot, _, cur = F_rates(xa, u_plant, lp.p, mp)            # at t_k-
        peak_i = max(peak_i, float(np.max(np.abs(np.asarray(cur)))))
        ref = impl.reference(t)
        grid = k % lp.m == 0
        if grid:
            rec["A"].append(impl.adaptive())
        if ss is not None:
            if k % ss.imu_per == 0:
                g_true, a_true = F_imu(xa[:7], np.asarray(xa_dot).ravel()[:7], lp.p, lp.h)
                gyro, accel = sensing.imu_reading(ss, k // ss.imu_per, g_true, a_true)
            if k % ss.enc_per == 0:
                counts = sensing.encoder_counts(xa[7:9], ss.cpr)
            cmd, st = impl.step_sensors(t, RawSensors(gyro, accel, counts, v_bat), ref)
        else:
            y = xa[:7] if lp.noise is None else \
                xa[:7] + lp.noise[min(k // lp.noise_per, len(lp.noise) - 1)]
            cmd, st = impl.step_motor(t, y, ref, v_bat)
        cmd = np.asarray(cmd, dtype=float).ravel()
        u_applied = cmd if lp.delay == 0 else cmd_prev
        cmd_prev = cmd
        if lagged:
            u_inst = f_duty
            u_plant, f_duty = motor_model.lagged_duty(u_applied, f_duty, lag_a, lag_b)
        else:
            u_inst = u_plant = u_applied
        _, tau_m, cur_p = F_rates(xa, u_inst, lp.p, mp)             # at t_k+ (what is applied)
        cur_p = np.asarray(cur_p).ravel()
        peak_i = max(peak_i, float(np.max(np.abs(cur_p))))
        if grid or k == lp.n:
            last = {"SENS": np.concatenate([gyro, accel, counts.astype(float)]),
                    "YHAT": (impl.estimate() if ss is not None else np.full(7, np.nan)),
                    "TAUCMD": impl.last_torque(), "TAUM": np.asarray(tau_m).ravel(),
                    "CUR": cur_p}
        if grid:
            rec["X"].append(xa[:7].copy()), rec["CMD"].append(cmd), rec["REF"].append(ref)
            rec["ST"].append(st)
            for key in _SENSOR_COLUMNS:
                rec[key].append(last[key])
        n_ev, end = _sample_end(events, n_ev, k, st, lp.n, deadline)
        if end is not None:
            stop = end
            break
        xa = np.asarray(F_step(xa, u_plant, lp.p, mp, FIRMWARE_DT)).ravel()
        k += 1
        x = xa[:7]
        stop = _physics(x)
        if stop is not Stop.COMPLETED:
            break
    n_a = len(impl.adaptive())
    extra = {key: np.array(rec[key], dtype=float).reshape(-1, w)
             for key, w in _SENSOR_COLUMNS.items()}
    extra["end"] = last
    extra["peak_current"] = peak_i
    return _Raw(stop, k, np.array(rec["X"]).reshape(-1, 7), np.array(rec["A"]).reshape(-1, n_a),
                np.array(rec["CMD"]).reshape(-1, 2), np.array(rec["REF"]).reshape(-1, 7),
                np.array(rec["ST"], dtype=int), (xa[:7].copy(), cmd, ref, st, impl.adaptive()),
                events, n_ev, extra)


# --------------------------------------------------------------------------- fast twin
#: samples per call of the compiled sensor loop (the fall test runs between calls)
FAST_CHUNK = 1000


@lru_cache(maxsize=8)
def _fast_step(structure, actuation, believed, kind, with_sensors: bool, with_motors: bool,
               delay: int) -> ca.Function:
    """One sample of :func:`_run_sensor_loop` with :class:`ModelImplementation`, as one
    CasADi Function (the same Functions composed; the held values in the state S):
    ``(S, P, U) -> (S_next, P, R)`` with S = [xa(9), a, z, gyro(3), accel(3), counts(2),
    counts_prev(2), tau_prev(2), cmd_prev(2), u_plant(2), f_duty(2), started], P the run's
    parameters, U = [ref(7), gyro_err(3), accel_err(3), imu_flag, enc_flag, kick, noise(7)],
    R the recorded values of the sample (``_FAST_R``)."""
    F_c = discrete._step_functions(structure, actuation)[0]
    F_rates = actuators.rates_function(with_motors, actuation)
    F_step = actuators.step_function(with_motors, actuation)
    n_a, n_c = structure.n_adaptive, structure.n_c
    if with_sensors:
        F_est, F_init = estimators.function(kind, believed), estimators.init_function(kind, believed)
        nz, nq = F_est.size1_in(0), F_est.size1_in(3)
    else:
        nz, nq = 0, 0
    nmp = len(motor_model.MOTOR_PARAM_NAMES)
    sizes = dict(xa=9, a=n_a, z=nz, gyro=3, accel=3, counts=2, counts_prev=2, tau_prev=2,
                 cmd_prev=2, u_plant=2, f_duty=2, started=1)
    S = ca.SX.sym("S", sum(sizes.values()))
    v, i = {}, 0
    for name, w in sizes.items():
        v[name], i = S[i:i + w], i + w
    psz = dict(p=10, mp=nmp, mp_nom=nmp, c=n_c, q=nq, h=1, cpr=1, ranges=2, tau_max=1, pose0=3,
               p_nom=10, lag=2)
    P = ca.SX.sym("P", sum(psz.values()))
    pv, i = {}, 0
    for name, w in psz.items():
        pv[name], i = P[i:i + w], i + w
    U = ca.SX.sym("U", 25)
    ref, gerr, aerr = U[0:7], U[7:10], U[10:13]
    imu_flag, enc_flag, kick, noise = U[13], U[14], U[15], U[16:23]
    dt = FIRMWARE_DT
    xa = ca.vertcat(v["xa"][:6], v["xa"][6] + kick, v["xa"][7:])
    xa_dot, _, cur_m = F_rates(xa, v["u_plant"], pv["p"], pv["mp"])
    started = v["started"]
    if with_sensors:
        g_true, a_true = model.imu()(xa[:7], xa_dot[:7], pv["p"], pv["h"])
        gr, ar = pv["ranges"][0], pv["ranges"][1]
        gyro = ca.if_else(imu_flag, ca.fmin(ca.fmax(g_true + gerr, -gr), gr), v["gyro"])
        accel = ca.if_else(imu_flag, ca.fmin(ca.fmax(a_true + aerr, -ar), ar), v["accel"])
        counts = ca.if_else(enc_flag, ca.floor(xa[7:9] * pv["cpr"] / (2 * math.pi)), v["counts"])
        dcount = ca.if_else(started, counts - v["counts_prev"], ca.DM.zeros(2))
        meas = ca.vertcat(gyro, accel, dcount)
        z0 = ca.if_else(started, v["z"], F_init(meas, pv["pose0"], pv["q"]))
        z_next, y = F_est(z0, meas, v["tau_prev"], pv["q"])
        rate = 2 * math.pi * dcount / (pv["cpr"] * dt)
    else:
        gyro, accel, counts, z_next = v["gyro"], v["accel"], v["counts"], v["z"]
        y = xa[:7] + noise
        rate = model.encoders(believed)(y, pv["p_nom"])
    tau_law, a_next = F_c(y, ref, v["a"], dt, pv["c"])
    tau = ca.fmin(ca.fmax(tau_law, -pv["tau_max"]), pv["tau_max"])
    if with_motors:
        mp_nom = ca.vertcat(pv["mp_nom"][:4], pv["mp"][4], pv["mp_nom"][5:])   # measured V_bat
        cmd = ca.vertcat(*(motor_model.duty_for(tau[j], rate[j], mp_nom) for j in range(2)))
    else:
        cmd = tau
    u_applied = v["cmd_prev"] if delay else cmd
    # the electrical lag (motor_model.lagged_duty; none when both coefficients are 0)
    lag_a, lag_b = pv["lag"][0], pv["lag"][1]
    lagged = ca.logic_or(lag_a != 0, lag_b != 0)
    f_mean, f_next = motor_model.lagged_duty(u_applied, v["f_duty"], lag_a, lag_b)
    u_inst = ca.if_else(lagged, v["f_duty"], u_applied)
    u_plant = ca.if_else(lagged, f_mean, u_applied)
    f_duty = ca.if_else(lagged, f_next, v["f_duty"])
    _, tau_m, cur_p = F_rates(xa, u_inst, pv["p"], pv["mp"])
    xa_next = F_step(xa, u_plant, pv["p"], pv["mp"], dt)
    S_next = ca.vertcat(xa_next, a_next, z_next, gyro, accel, counts, counts, tau, cmd,
                        u_plant, f_duty, 1)
    n_sat = ca.logic_or(tau[0] != tau_law[0], tau[1] != tau_law[1])
    R = ca.vertcat(xa[:7], v["a"], cmd, ref, gyro, accel, counts,
                   y if with_sensors else ca.DM.nan(7, 1), tau, tau_m, cur_p, cur_m, n_sat)
    name = f"wip_sensor_loop_{abs(hash((structure, actuation, believed, kind, with_sensors, with_motors, delay))):x}"
    return ca.Function(name, [S, P, U], [S_next, P, R], ["S", "P", "U"],
                       ["S_next", "P_next", "R"], {"cse": True})


@lru_cache(maxsize=8)
def _fast_chunk(step: ca.Function):
    """FAST_CHUNK samples of ``step``: (S0, P, U[25 x C]) -> (S after each, R at each);
    compiled (the compile cache), else the virtual machine."""
    acc = step.mapaccum(step.name() + "_acc", FAST_CHUNK, [0, 1], [0, 1])
    S0 = ca.MX.sym("S0", step.size1_in(0))
    P = ca.MX.sym("P", step.size1_in(1))
    U = ca.MX.sym("U", step.size1_in(2), FAST_CHUNK)
    Ss, _, Rs = acc(S0, P, U)
    f = ca.Function(step.name() + "_chunk", [S0, P, U], [Ss, Rs])
    lib = compiler.compiled([f], f.name())
    return f if lib is None else lib[f.name()]


def _run_fast(scenario: Scenario, impl: "ModelImplementation", lp: _Loop) -> _Raw:
    """:func:`_run_sensor_loop` with :class:`ModelImplementation`, compiled (one call per
    FAST_CHUNK samples; the same numbers to rounding, checked in tests/test_sensor_loop.py)."""
    sc = scenario
    ctrl = discrete.firmware_controller(sc)
    with_s, with_m = sc.sensors is not None, sc.motors is not None
    kind = sc.estimator.kind if with_s else None
    step = _fast_step(ctrl.structure, sc.actuation, ctrl.actuation, kind, with_s, with_m, lp.delay)
    f = _fast_chunk(step)
    n = lp.n
    N = n + 1
    n_chunks = -(-N // FAST_CHUNK)
    U = np.zeros((25, n_chunks * FAST_CHUNK))
    ks = np.arange(N)
    U[0:7, :N] = _refs(sc, N)
    if with_s:
        ss = lp.streams
        U[7:10, :N] = ss.gyro_err[ks // ss.imu_per].T
        U[10:13, :N] = ss.accel_err[ks // ss.imu_per].T
        U[13, :N] = (ks % ss.imu_per == 0)
        U[14, :N] = (ks % ss.enc_per == 0)
    if lp.kick_k >= 0 and lp.kick_k < N:
        U[15, lp.kick_k] = lp.kick
    if lp.noise is not None:
        U[16:23, :N] = lp.noise[np.minimum(ks // lp.noise_per, len(lp.noise) - 1)].T
    nmp = len(motor_model.MOTOR_PARAM_NAMES)
    mp = lp.mp if with_m else np.zeros(nmp)
    mp_nom = sc.believed_motors.as_vector() if with_m else np.zeros(nmp)
    q = np.asarray(sc.estimator_params(), dtype=float) if with_s else np.zeros(0)
    P = np.concatenate([lp.p, mp, mp_nom, ctrl.param_vector(), q, [lp.h],
                        [sc.sensors.encoder_cpr if with_s else 1.0],
                        [sc.sensors.gyro_range, sc.sensors.accel_range] if with_s else [1.0, 1.0],
                        [ctrl.torque_limit], lp.x0[:3], ctrl.nominal.as_vector(), lp.lag])
    nS = step.size1_in(0)
    S = np.zeros(nS)
    S[:7] = lp.x0
    S[9:9 + len(lp.a0)] = impl.a0
    stop, k_end, S_end = Stop.COMPLETED, n, None
    deadline = time.perf_counter() + lp.max_wall_s
    buf, trigger = f.buffer()                 # NumPy buffers (column-major), no DM round trips
    nR = step.size1_out(2)
    S_in, P_in = np.array(S), np.ascontiguousarray(P, dtype=float)
    buf.set_arg(0, memoryview(S_in))
    buf.set_arg(1, memoryview(P_in))
    UT = np.ascontiguousarray(U.T)            # (samples, 25): one chunk is a contiguous block
    RT = np.zeros((n_chunks * FAST_CHUNK, nR))
    Sc_T = np.zeros((FAST_CHUNK, nS))
    buf.set_res(0, memoryview(Sc_T))
    done = 0
    for c in range(n_chunks):
        lo, hi = c * FAST_CHUNK, (c + 1) * FAST_CHUNK
        buf.set_arg(2, memoryview(UT[lo:hi]))
        buf.set_res(1, memoryview(RT[lo:hi]))
        trigger()
        done = hi
        X = Sc_T[:, :7].T
        last = min(FAST_CHUNK, n - lo)             # steps whose result is a sample 1..n
        if last > 0:
            bad_div = ~np.all(np.abs(X[:, :last]) <= DIVERGENCE_LIMIT, axis=0)
            bad_fall = np.abs(X[3, :last]) >= FALL_ANGLE
            bad = np.flatnonzero(bad_div | bad_fall)
            if bad.size:
                j = int(bad[0])
                stop = Stop.DIVERGED if bad_div[j] else Stop.FELL
                k_end, S_end = lo + j + 1, Sc_T[j].copy()
                break
        if stop is Stop.COMPLETED and lo <= n < hi:  # the state after sample n (the Python loop's end)
            S_end = Sc_T[n - lo].copy()
        elif time.perf_counter() > deadline:         # [sim] max_wall_s, checked per chunk
            stop, k_end, S_end = Stop.BUDGET, hi - 1, Sc_T[-1].copy()
            break
        S_in[:] = Sc_T[-1]
    R = RT[:done].T
    n_a = len(impl.a0)
    last_k = k_end if stop in (Stop.COMPLETED, Stop.BUDGET) else k_end - 1
    R = R[:, :last_k + 1]
    grid = R[:, ::lp.m]
    o = np.cumsum([0, 7, n_a, 2, 7, 3, 3, 2, 7, 2, 2, 2, 2, 1])
    col = lambda i, A=grid: A[o[i]:o[i + 1]].T                 # noqa: E731
    extra = {"SENS": np.hstack([col(4), col(5), col(6)]), "YHAT": col(7), "TAUCMD": col(8),
             "TAUM": col(9), "CUR": col(10)}
    allc = np.abs(np.vstack([R[o[10]:o[11]], R[o[11]:o[12]]]))
    extra["peak_current"] = float(np.max(allc)) if allc.size else 0.0
    impl.n_saturated = int(np.sum(R[o[12]]))
    lastR = R[:, -1]
    extra["end"] = {"SENS": np.concatenate([lastR[o[4]:o[7]]]), "YHAT": lastR[o[7]:o[8]],
                    "TAUCMD": lastR[o[8]:o[9]], "TAUM": lastR[o[9]:o[10]], "CUR": lastR[o[10]:o[11]]}
    x_end = lastR[:7] if stop in (Stop.COMPLETED, Stop.BUDGET) else S_end[:7]
    a_end = S_end[9:9 + n_a]
    cmd_end, ref_end = lastR[o[2]:o[3]], lastR[o[3]:o[4]]
    return _Raw(stop, k_end, col(0), col(1), col(2), col(3), np.zeros(grid.shape[1], dtype=int),
                (x_end, cmd_end, ref_end, 0, a_end), [], 0, extra)


def _refs(sc: Scenario, N: int) -> np.ndarray:
    """The reference ref[7] at the N samples k dt (the model implementation's)."""
    return np.asarray(_ref_map(sc.trajectory, N)(np.arange(N)[None, :] * FIRMWARE_DT))


@lru_cache(maxsize=8)
def _ref_map(trajectory, N: int) -> ca.Function:
    t = ca.SX.sym("t")
    return ca.Function("wip_ref_map", [t], [trajectory.function()(t)]).map(N)


# --------------------------------------------------------------------------- result
@dataclass
class SampledResult(SimResult):
    """A :class:`SimResult` of the sampled-data loop with the firmware's record."""

    firmware: dict = field(default_factory=dict)
    """Added to the metrics (``compute_metrics``): ``implementation``, ``precision``,
    ``integrator`` (the sampled loop), ``n_saturated``, ``n_status``, ``firmware_init``,
    ``status_events`` (the first 20, with their times)."""


@lru_cache(maxsize=8)
def _diag_map(structure, n: int) -> ca.Function:
    """``ClosedLoop.diag`` mapped over n points: compiled (the compile cache), else the VM."""
    from wipcas.sim.closedloop import closed_loop
    diag = closed_loop(structure).diag
    lib = compiler.compiled([diag], diag.name() + "_sil")
    return (diag if lib is None else lib[diag.name()]).map(n)


@lru_cache(maxsize=8)
def _posture_map(trajectory, n: int) -> ca.Function:
    """(t[1 x n], y[3 x n]) -> posture errors (19) [x_e, y_e, phi_e] of the measured posture
    y against the double reference (``Trajectory.function()``), over n points."""
    t, y = ca.SX.sym("t"), ca.SX.sym("y", 3)
    ref = trajectory.function()(t)
    e = posture_error(y[0], y[1], y[2], ref[0], ref[1], ref[2])
    return ca.Function("wip_sil_posture", [t, y], [ca.vertcat(*e)]).map(n)


def _noise_rows(K, loop: _Loop, N: int) -> np.ndarray:
    if loop.noise is None:
        return np.zeros((N, 7))
    return loop.noise[np.minimum(np.asarray(K) // loop.noise_per, len(loop.noise) - 1)]


def _errors(sc: Scenario, t, X, K, loop: _Loop, nz=None) -> dict:
    """x_e, y_e, phi_e at the recorded samples, of the measured state (as the continuous
    loop records them; with [sensors] the estimate: ``nz`` = y_hat - x)."""
    N, n_max = len(t), loop.n // loop.m + 2
    Y = X[:, :3] + (_noise_rows(K, loop, N) if nz is None else nz)[:, :3]
    pad = n_max - N
    T = np.concatenate([t, np.repeat(t[:1], pad)])
    Y = np.vstack([Y, np.repeat(Y[:1], pad, axis=0)])
    E = np.array(_posture_map(sc.trajectory, n_max)(T[None, :], Y.T))[:, :N]
    return {"x_e": E[0].copy(), "y_e": E[1].copy(), "phi_e": E[2].copy()}


def _diagnostics(sc: Scenario, t, X, A, K, loop: _Loop, nz=None) -> dict:
    """The continuous loop's diagnostic columns (``ClosedLoop.diag``: references, planner and
    controller signals, estimates, true f and g) at the recorded samples: the model's law
    evaluated at the recorded state, adaptive state and noise (the firmware's adaptive state
    in its precision, as double).  One map over the longest grid (cached), padded."""
    from wipcas.sim.closedloop import closed_loop, pack, structure_of
    st = structure_of(sc)
    cl = closed_loop(st)
    N, n_max = len(t), loop.n // loop.m + 2
    nz = _noise_rows(K, loop, N) if nz is None else nz
    pad = n_max - N
    T = np.concatenate([t, np.repeat(t[:1], pad)])
    XA = np.vstack([np.hstack([X, A]), np.repeat(np.hstack([X, A])[:1], pad, axis=0)])
    NZ = np.vstack([nz, np.repeat(nz[:1], pad, axis=0)])
    P = np.tile(pack(sc)[:, None], n_max)
    D = np.array(_diag_map(st, n_max)(T[None, :], XA.T, P, NZ.T))[:, :N]
    return {name: D[i].copy() for i, name in enumerate(cl.diag_names)}


def _result(sc: Scenario, raw: _Raw, impl, init_status: int, wall: float,
            loop: _Loop, diagnostics: bool = True) -> SampledResult:
    dt = FIRMWARE_DT
    m = loop.m
    t = np.arange(len(raw.X)) * sc.sim.dt_out
    K = list(range(0, len(raw.X) * m, m))
    X, A, TAU, REF, ST = raw.X, raw.A, raw.TAU, raw.REF, raw.ST
    ex = {k: raw.extra[k] for k in _SENSOR_COLUMNS if k in raw.extra}
    end_row = raw.stop is Stop.FELL or (raw.stop in (Stop.FIRMWARE_FAULT, Stop.BUDGET)
                                        and raw.k_end % m != 0)
    if end_row:
        x, tau, ref, st, a = raw.end       # the last sample (for a fall: the fallen state,
        t = np.append(t, raw.k_end * dt)   # the torque held over the last step)
        K.append(raw.k_end)
        X, A, TAU = np.vstack([X, x]), np.vstack([A, a]), np.vstack([TAU, tau])
        REF, ST = np.vstack([REF, ref]), np.append(ST, st)
        last = raw.extra.get("end") or {}
        for k_ in ex:                      # the sensor loop's last recorded values, held
            row = last.get(k_, ex[k_][-1] if len(ex[k_]) else np.full(_SENSOR_COLUMNS[k_], np.nan))
            ex[k_] = np.vstack([ex[k_], np.asarray(row, dtype=float)[None, :]])
    has_est = sc.sensors is not None and "YHAT" in ex
    nz = (ex["YHAT"] - X) if has_est else None       # the controller saw the estimate
    cols = {"t": t}
    for i, name in enumerate(STATE_NAMES):
        cols[name] = X[:, i].copy()
    if len(t):
        if diagnostics:
            cols.update(_diagnostics(sc, t, X, A, K, loop, nz))
        cols.update(_errors(sc, t, X, K, loop, nz))    # one formula in both cases
    for i, name in enumerate(REF_NAMES):      # what the controller was given
        cols[name] = REF[:, i].copy()
    if sc.motors is None:
        cols["tau_l"], cols["tau_r"] = TAU[:, 0].copy(), TAU[:, 1].copy()   # what it applied
    cols["status"] = ST.astype(float)
    sensor_metrics = {}
    if ex:
        cols.update(_sensor_columns(sc, X, TAU, ex))
        sensor_metrics = _sensor_metrics(sc, cols, raw.extra.get("peak_current"))
    name = getattr(impl, "status_name", lambda s: f"status {s}")
    k_end_t = raw.k_end * dt
    fell = raw.stop is Stop.FELL
    t_fall = k_end_t if fell else None
    diverged = raw.stop in (Stop.DIVERGED, Stop.BUDGET)    # as the continuous loop's budget
    if fell:
        message = f"fell at t = {k_end_t:.3f} s (|theta| reached pi/2)"
    elif raw.stop is Stop.BUDGET:
        message = (f"stopped at t = {k_end_t:.3f} s: wall-clock budget sim.max_wall_s = "
                   f"{sc.sim.max_wall_s} s exceeded")
    elif diverged:
        message = (f"diverged at t = {k_end_t:.3f} s (state not finite or above "
                   f"{DIVERGENCE_LIMIT:g})")
    elif raw.stop is Stop.FIRMWARE_FAULT:
        if init_status != 0:
            message = (f"firmware fault at t = 0.000 s: wip_init returned {name(init_status)}"
                       + (f" (field {impl.bad_field})" if getattr(impl, "bad_field", "none")
                          != "none" else ""))
        else:
            message = (f"firmware fault at t = {k_end_t:.3f} s: wip_step returned "
                       f"{name(raw.end[3])}; the controller stopped")
    else:
        message = "completed"
    counters = impl.counters() if init_status == 0 else {"n_saturated": 0}
    fw = {"implementation": sc.implementation.value if impl.name == "firmware" else "model",
          "precision": (impl.precision.value if impl.name == "firmware" else "double"),
          "integrator": f"sampled ({dt * 1e3:g} ms samples, RK4 plant step)",
          "sample_time_s": dt,
          "n_saturated": counters.get("n_saturated", 0),
          "n_status": raw.n_events + (1 if init_status != 0 else 0),
          "firmware_init": name(init_status) if impl.name == "firmware" else None,
          "status_events": [{"t": k * dt, "status": name(s)} for k, s in raw.events[:20]],
          **sensor_metrics}
    return SampledResult(t, cols, fell, t_fall, diverged, message, wall, sc, stop=raw.stop,
                         firmware=fw)


#: the raw sensor columns, in the order of RawSensors
SENSOR_COLUMN_NAMES = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
                       "enc_l", "enc_r")


def _sensor_columns(sc: Scenario, X, CMD, ex: dict) -> dict:
    """The columns of the sensor loop (issue 16): raw sensors, estimate and its error, and
    with [motors] duties, currents, the motors' torques and the commanded torques."""
    cols = {}
    if sc.sensors is not None:
        for i, name in enumerate(SENSOR_COLUMN_NAMES):
            cols[name] = ex["SENS"][:, i].copy()
        for i, name in enumerate(STATE_NAMES):
            cols[f"{name}_hat"] = ex["YHAT"][:, i].copy()
            cols[f"err_{name}"] = ex["YHAT"][:, i] - X[:, i]
    if sc.motors is not None:
        cols["duty_l"], cols["duty_r"] = CMD[:, 0].copy(), CMD[:, 1].copy()
        cols["i_l"], cols["i_r"] = ex["CUR"][:, 0].copy(), ex["CUR"][:, 1].copy()
        cols["tau_l"], cols["tau_r"] = ex["TAUM"][:, 0].copy(), ex["TAUM"][:, 1].copy()
        cols["tau_cmd_l"], cols["tau_cmd_r"] = ex["TAUCMD"][:, 0].copy(), ex["TAUCMD"][:, 1].copy()
    return cols


def _finite_max(a) -> float | None:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


def _sensor_metrics(sc: Scenario, cols: dict, peak_current) -> dict:
    """Peak current (every sample, A), max |theta error| of the estimate and the RMS
    estimate errors (output grid, rows with an estimate)."""
    out = {}
    if sc.motors is not None:
        out["peak_current_A"] = None if peak_current is None else float(peak_current)
    if sc.sensors is not None:
        out["max_abs_err_theta"] = _finite_max(cols["err_theta"])
        rms = {}
        for name in STATE_NAMES:
            e = np.asarray(cols[f"err_{name}"], dtype=float)
            e = e[np.isfinite(e)]
            rms[name] = float(np.sqrt(np.mean(e ** 2))) if e.size else None
        out["rms_estimate_error"] = rms
    return out


def simulate_sampled(scenario: Scenario, implementation=None, *, kit: FirmwareKit | None = None,
                     python_loop: bool = False, diagnostics: bool = True) -> SampledResult:
    """Run ``scenario`` in the sampled-data loop.

    ``implementation``: None (from ``scenario.implementation``: ``firmware`` ->
    :class:`FirmwareImplementation`, else :class:`ModelImplementation`), or an
    implementation object.  ``kit``: the firmware's C (default: :func:`kit_for`).
    ``python_loop``: run the firmware (or, with [sensors]/[motors], the model) through the
    Python loop :func:`run_python` (one call per sample;
    the slow twin) instead of ``wip_sil_run``.  ``diagnostics=False`` records the states,
    references, posture errors, torques and statuses only (what a study's row needs: the
    same metrics, at about a third of the cost).  Never raises for a fall, a divergence or a
    firmware fault (they are the outcome)."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"simulate_sampled(scenario={scenario!r}): expected a Scenario")
    own = implementation is None
    if implementation is None:
        if scenario.implementation is Implementation.QEMU:
            implementation = qemu_for(scenario)
        elif scenario.implementation is Implementation.FIRMWARE:
            implementation = FirmwareImplementation(scenario, kit)
        else:
            implementation = ModelImplementation(scenario)
    impl = implementation
    try:
        res = _simulate(scenario, impl, python_loop, diagnostics)
    finally:
        if own and hasattr(impl, "close"):
            impl.close()                     # QEMU: end the emulator
    if hasattr(impl, "instruction_summary"):
        res.firmware["qemu_instructions_per_step"] = impl.instruction_summary()
    return res


def _simulate(scenario: Scenario, impl, python_loop: bool, diagnostics: bool) -> SampledResult:
    loop = _loop(scenario)
    need = "step_sensors" if loop.streams is not None else "step_motor"
    if loop.sensor_loop and not hasattr(impl, need):
        raise UsageError(f"scenario {scenario.name!r}: controller.implementation = "
                         f"{scenario.implementation.value!r} has no {need} (the sensor loop of "
                         "[sensors]/[motors]); use implementation = 'model' or 'firmware'")
    from wipcas.sim.closedloop import structure_of
    if diagnostics:                                   # built before the clock starts
        _diag_map(structure_of(scenario), loop.n // loop.m + 2)
    _posture_map(scenario.trajectory, loop.n // loop.m + 2)
    t0 = time.perf_counter()     # the wall time excludes code generation, compiling, building
    init = impl.reset()
    if init != 0:
        r0 = impl.reference(0.0)
        a0 = loop.a0      # no firmware state: the model's initial adaptive state, for the diagnostics
        raw = _Raw(Stop.FIRMWARE_FAULT, 0, loop.x0[None, :], a0[None, :], np.zeros((1, 2)),
                   r0[None, :], np.array([init]), (loop.x0, np.zeros(2), r0, init, a0), [], 0)
    elif isinstance(impl, FirmwareImplementation) and not python_loop and loop.sensor_loop:
        raw = impl.run_sensors(loop)
    elif isinstance(impl, FirmwareImplementation) and not python_loop:   # else: QEMU, model
        raw = impl.run(loop)
    elif isinstance(impl, ModelImplementation) and loop.sensor_loop and not python_loop:
        raw = _run_fast(scenario, impl, loop)
    else:
        raw = run_python(scenario, impl, loop)
    return _result(scenario, raw, impl, init, time.perf_counter() - t0, loop, diagnostics)
