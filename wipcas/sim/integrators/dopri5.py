"""``dopri5``: adaptive Dormand-Prince 5(4) in C, one call per run (issue 18).

The driver (:mod:`wipcas.sim.integrators.dopri5_c`) is compiled once per closed-loop
structure into one library with the CasADi-generated right-hand side ``rhs(t, X, P, n)``
and diagnostics ``diag(t, X, P, n)`` (called through CasADi's standard C API with the
work sizes of ``name_work``).  Per run it takes P, X(0), the output grid and the
*segments* of the run -- the intervals between breakpoints where the right-hand side
jumps (a new held noise sample, the push) -- and returns the states and diagnostics on
the output grid:

* step control as SciPy's ``RK45``: RMS error norm with scale atol + max(|y|, |y_new|)
  rtol over all states (plant and adaptive), SAFETY 0.9, factors clipped to [0.2, 10],
  no growth right after a rejection, SciPy's initial step over [0, t_end];
* every step lands on each breakpoint (the step is clipped as SciPy clips to t_bound),
  where the kick is applied, the held noise changes and the first stage is re-evaluated
  (no FSAL across a jump); the step size carries on;
* the output grid is filled from the 4th-order dense output (Shampine's c6-optimal
  interpolant, SciPy's ``RK45.P``); a grid point on a breakpoint takes the state after
  the kick and the diagnostics with the new noise sample (as rk and cvodes);
* ``diag`` runs only on output points, four rows at a time through its lane-wise twin
  (:mod:`~wipcas.sim.integrators.lanes_c`: the same operations lane by lane, so the same
  numbers);
* a fall (|theta| >= pi/2) is located on the dense output (bisection of the quartic) and
  the run stops at the first grid row with |theta| >= pi/2 (the rows a result keeps are
  those of rk and cvodes); a trial state above the divergence limit or not finite is
  rejected like an infinite error (factor 0.2, as SciPy), and stops the run as diverged
  only when no smaller step is left; a step below 10 ulp of t or more than ``sim.max_steps`` steps in one output
  interval as failed; the wall-clock budget is checked every 32 steps (clock_gettime).

A batch (:func:`run`) hands whole runs to ``workers`` pthreads inside the library (one
ctypes call, the GIL released).  The run is written as a *lane* that stops whenever it needs
the right-hand side; a single run evaluates that with CasADi's rhs, a batch thread with a
share of three or more runs keeps up to four going and evaluates their requests in one call
of the rhs's lane-wise twin.  Each run does the same operations in the same order either way, so it equals its
single run bit for bit (tested on 1, 2 and 4 threads).  Its wall-clock budget counts from
its start, while it shares its thread with up to three other runs.

Without a C compiler the same algorithm runs in Python over the CasADi functions on the
virtual machine (:func:`run_vm`; slower, said once by the compiler module).

The driver is written for an embedded pair (:mod:`~wipcas.sim.integrators.tableaus`): the
functions here take ``tableau`` (DP5 by default), and :mod:`~wipcas.sim.integrators.rk43`
calls them with the adaptive RK4(3) pair, one library per pair and structure.
"""
from __future__ import annotations

import ctypes
import math
import os
import platform
import re
import sys
import time
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from wipcas.model.limits import DIVERGENCE_LIMIT, FALL_ANGLE
from wipcas.sim.closedloop import ClosedLoop, initial_state, pack
from wipcas.sim.integrators import dopri5_c, lanes_c
from wipcas.sim.integrators.tableaus import DP5, Tableau
from wipcas.sim.integrators.common import RawRun, kept_rows, noise_samples
from wipcas.sim.metrics import ANG_TOL, POS_TOL, Reduction
from wipcas.sim.integrators.cvodes import check_max_steps, check_tolerances
from wipcas.sim.outcome import Ending, Stop

NAME = "dopri5"
#: ``run(..., outputs=False)`` gives the metrics' reduction without grid columns
SUMMARIES = True
METRIC_COLUMNS = ("x_e", "y_e", "phi_e", "tau_l", "tau_r")
#: info[] layout of the C driver
(I_STOP, I_K, I_TFALL, I_NSTEP, I_NRHS, I_NREJ, I_FAIL, I_TFAIL, I_MAXTH, I_PEAKL, I_PEAKR,
 I_NONFIN, I_LASTBAD, I_LASTOK, I_XE, I_YE, I_PHIE, I_THETA, I_THPREV, I_NSAT, I_N) = range(21)
_STOPS = (Stop.COMPLETED, Stop.FELL, Stop.DIVERGED, Stop.FAILED, Stop.BUDGET)


@dataclass(frozen=True)
class Options:
    """Options of ``dopri5`` (validated at construction)."""

    NAME = "dopri5"       # (a class attribute: the integrator the messages name)
    rtol: float = 1e-6
    """Relative tolerance (SciPy's RK45 meaning)."""
    atol: float = 1e-8
    """Absolute tolerance, in the states' units."""
    max_steps: int = 100000
    """Most steps in one output interval (a failing run stops, never hangs)."""

    def __post_init__(self):
        check_max_steps(self.max_steps)
        check_tolerances(self.rtol, self.atol, f"{self.NAME} tolerance")

    @classmethod
    def from_sim(cls, sim) -> "Options":
        """The options of a scenario's ``[sim]`` (rtol, atol, max_steps)."""
        return cls(sim.rtol, sim.atol, sim.max_steps)


# --------------------------------------------------------------------------- inputs
@dataclass
class Segments:
    """Breakpoints of one run: segment j ends at ``end[j]`` (``kick[j]`` added to theta_dot
    there) and holds ``noise[j]``; ``noise[n_seg]`` is the sample at t_end."""

    end: np.ndarray
    kick: np.ndarray
    noise: np.ndarray

    @cached_property
    def addresses(self) -> tuple[int, int, int]:
        """The addresses of ``end``, ``noise`` and ``kick`` (for the C run; taken once, as a
        shared entry serves many runs)."""
        return _addr(self.end), _addr(self.noise), _addr(self.kick)


def breakpoints(sc, tgrid: np.ndarray) -> np.ndarray:
    """The noise-sample times ``i / rate_hz`` (i >= 1) before the grid's end, each snapped
    onto the output grid where it falls on it (within 1e-9 of a grid step, relative);
    empty without noise.  Vectorised; equal to the loop ``snap(i / rate)`` for i = 1, 2, ...
    until the first at or after t_end (tests/test_dopri5_fast.py keeps that loop)."""
    if not sc.noise.active:
        return np.empty(0)
    o = sc.sim
    n_out = len(tgrid) - 1
    dt = o.dt_out
    t_end = float(tgrid[-1])
    rate = sc.noise.rate_hz
    i = np.arange(1, int(math.ceil(t_end * rate)) + 2)
    tb = i / rate
    k = np.rint(tb / dt)                    # Python's round(): half to even, as numpy.rint
    ok = ((k >= 0) & (k <= n_out)
          & (np.abs(tb - k * dt) <= 1e-9 * np.maximum(1.0, k) * dt))
    tb = np.where(ok, tgrid[np.clip(k, 0, n_out).astype(np.int64)], tb)
    late = np.flatnonzero(tb >= t_end)
    return tb[:late[0]] if late.size else tb


def segments(sc, tgrid: np.ndarray) -> Segments:
    """The integration segments of scenario ``sc`` on the output grid ``tgrid``: boundaries
    at the noise samples (:func:`breakpoints`) and the push, snapped onto the grid where
    they fall on it."""
    if not sc.noise.active and sc.push is None:     # one segment (what the general path gives)
        return Segments(np.array([float(tgrid[-1])]), np.zeros(1), np.zeros((2, 7)))
    return _segments(sc, tgrid)


def _segments(sc, tgrid: np.ndarray) -> Segments:
    """:func:`segments` by the general path (breakpoints, the push, held noise)."""
    return _held(sc, *_layout(sc, tgrid))


def _layout(sc, tgrid: np.ndarray) -> tuple:
    """The part of :func:`segments` that does not depend on the noise's seed: (end, kick,
    idx, n_samples), where segment j (and, last, the row at t_end) holds noise sample
    ``idx[j]`` of ``n_samples`` (idx None without noise; a slice when it is 0, 1, 2, ...).
    A function of the push, the grid and the noise rate: runs that share them share it
    (:class:`_Inputs`)."""
    o = sc.sim
    dt = o.dt_out
    t_end = float(tgrid[-1])
    parts = [breakpoints(sc, tgrid), [t_end]]
    tp = None
    if sc.push is not None:
        tp = float(tgrid[int(round(sc.push.t / dt))])
        parts.append([tp])
    end = np.unique(np.concatenate(parts))
    kick = np.zeros(len(end))
    if tp is not None:
        kick[int(np.searchsorted(end, tp))] += sc.push.theta_dot
    if not sc.noise.active:
        return end, kick, None, 0
    rate = sc.noise.rate_hz
    n_samples = int(math.floor(o.t_end * rate + 1e-9)) + 2
    starts = np.concatenate([[0.0], end])
    idx = np.minimum(np.floor(starts * rate + 1e-9).astype(np.int64), n_samples - 1)
    if np.array_equal(idx, np.arange(len(idx))):
        # segment j holds sample j (every sample on the grid, no push between two): the
        # samples' first rows as they are, a view instead of a gathered copy (same numbers)
        idx = slice(0, len(idx))
    return end, kick, idx, n_samples


def _held(sc, end, kick, idx, n_samples) -> Segments:
    """The segments of :func:`_layout`'s parts with the run's own noise samples."""
    if idx is None:
        return Segments(end, kick, np.zeros((len(end) + 1, 7)))
    return Segments(end, kick, np.ascontiguousarray(noise_samples(sc, n_samples)[idx]))


# --------------------------------------------------------------------------- the library
_vp = ctypes.c_void_p


class _Run(ctypes.Structure):
    # pointers as addresses (``ndarray.ctypes.data``): the C side reads them as double *
    _fields_ = [("P", _vp), ("X0", _vp), ("n_out", ctypes.c_int), ("tgrid", _vp),
                ("n_seg", ctypes.c_int), ("seg_end", _vp), ("seg_noise", _vp),
                ("seg_kick", _vp), ("rtol", ctypes.c_double), ("atol", ctypes.c_double),
                ("max_wall_s", ctypes.c_double), ("fall_angle", ctypes.c_double),
                ("div_limit", ctypes.c_double), ("max_steps", ctypes.c_longlong),
                ("Xout", _vp), ("Dout", _vp), ("ld", ctypes.c_longlong), ("mcol", _vp),
                ("pos_tol", ctypes.c_double), ("ang_tol", ctypes.c_double),
                ("torque_limit", ctypes.c_double), ("info", _vp)]


def symbols(tableau: Tableau = DP5) -> tuple[str, str, str]:
    """The entry points of the library of the pair ``tableau``: one run, a batch, the sizes."""
    return tuple(f"{tableau.symbol}_{what}" for what in ("run", "batch", "sizes"))



class Engine:
    """The compiled library of one closed loop and one pair (owned by the loop:
    ``ClosedLoop.engine``): ``run(ctypes.byref(s))`` one run, ``batch(arr, n, threads)``."""

    def __init__(self, cl: ClosedLoop, lib, lanes: bool = False, batch_lanes: bool = False,
                 tableau: Tableau = DP5):
        self.cl = cl
        self.lib = lib
        self.tableau = tableau
        self.lanes = lanes              # the rows' diagnostics by diag's lane-wise twin
        self.batch_lanes = batch_lanes  # a batch thread: four runs by rhs's lane-wise twin
        run, batch, sizes_of = (getattr(lib, name) for name in symbols(tableau))
        run.argtypes = [ctypes.POINTER(_Run)]
        run.restype = ctypes.c_int
        batch.argtypes = [ctypes.POINTER(_Run), ctypes.c_int, ctypes.c_int]
        batch.restype = ctypes.c_int
        self.run, self.batch = run, batch
        sizes = (ctypes.c_int * 4)()
        sizes_of(sizes)
        if (sizes[0], sizes[1], sizes[2], sizes[3]) != (cl.nx, cl.n_diag, I_N, ctypes.sizeof(_Run)):
            raise RuntimeError(f"{tableau.name} library sizes {list(sizes)} do not match the closed loop")
        self.mcol = (ctypes.c_int * 5)(*[cl.diag_names.index(c) for c in METRIC_COLUMNS])
        self.mcol_addr = ctypes.addressof(self.mcol)


#: an input read in CasADi's generated C, ``arg[i]? arg[i][j] : 0`` (a NULL input reads as 0)
_INPUT_READ = re.compile(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")


def given_inputs(source: str) -> str:
    """CasADi's C of rhs and diag with every input read direct, ``arg[i][j]``.  The driver
    passes all four inputs (t, X, P, n) on every call (``wip_rhs``, ``wip_diag``), so the
    NULL test of each of the ~290 reads is dead code; but its branches split the functions
    into paths, and on some of them the C compiler kept sin and cos of one angle as two libm
    calls instead of one sincos.  Without them: the same operations in the same order, the
    same numbers bit for bit (tested), a single run 3-5 % faster."""
    return _INPUT_READ.sub(r"arg[\1][\2]", source)


#: CasADi's template bodies of ``casadi_fmin`` and ``casadi_fmax`` (C99): a libm call each
_LIBM_MINMAX = (("  return fmin(x, y);", "  return WIP_FMIN(x, y);"),
                ("  return fmax(x, y);", "  return WIP_FMAX(x, y);"))
#: the definition of one of CasADi's generated functions (its body: ``casadi_f0``, ...)
_CASADI_FUNCTION = re.compile(r"^static int (casadi_f\d+)\(", re.M)
#: (the CasADi function's name, its casadi_fN) from the comment before each definition
_CASADI_NAMED = re.compile(r"^/\* (\w+):.*\*/\nstatic int (casadi_f\d+)\(", re.M)


def tuned(source: str, vmath: bool = False, grouped: dict | None = None) -> str:
    """CasADi's C of rhs and diag as the library compiles it: inputs read direct
    (:func:`given_inputs`), ``casadi_fmin``/``casadi_fmax`` through ``WIP_FMIN``/``WIP_FMAX``
    (glibc's written out on x86-64, inlined instead of a libm call), and each function body
    compiled as ``WIP_CLONES`` (AVX2 and baseline; :data:`dopri5_c.PREAMBLE`).  The same
    IEEE operations in the same order: the same numbers (tested against CasADi's C as
    generated, and at special values against libm's fmin and fmax); a single run about
    5 % faster.  ``vmath``: each function body in the two copies of
    :func:`dopri5_c.vector_copies` instead (the AVX2 one with libmvec's sin, cos, exp, tanh;
    ``grouped``: {CasADi function name: its :func:`lanes_c.grouped_source` body}, the AVX2
    copy's body for it: its calls four values at a time)."""
    source = given_inputs(source)
    for old, new in _LIBM_MINMAX:
        source = source.replace(old, new)
    names = _CASADI_FUNCTION.findall(source)
    # which CasADi function each casadi_fN is: the comment CasADi puts before its definition
    bodies = {fn: (grouped or {}).get(name) for name, fn in _CASADI_NAMED.findall(source)}
    source = _CASADI_FUNCTION.sub(r"static WIP_CLONES int \1(", source)
    if not vmath:
        return source
    return dopri5_c.vector_copies(source, names, {k: v for k, v in bodies.items() if v})


def library_filter(clones: bool = True, tune: bool = True, vmath: bool = False,
                   grouped: dict | None = None):
    """The ``source_filter`` of the library: :func:`dopri5_c.preamble` in front of CasADi's
    C, which is :func:`tuned` unless ``tune`` is False (CasADi's C as generated)."""
    head = dopri5_c.preamble(clones, vmath and tune)
    return lambda source: head + (tuned(source, vmath, grouped) if tune else source)


#: the link option of glibc's libmvec (a library that fails to build or load with it is
#: built again with libm everywhere, :func:`build_engine`)
LIBMVEC_LINK = ("-lmvec",)
#: where glibc's libmvec.so (the link name) lives on x86-64 Linux distributions
_LIBMVEC = ("/usr/lib/x86_64-linux-gnu/libmvec.so", "/lib/x86_64-linux-gnu/libmvec.so",
            "/usr/lib64/libmvec.so", "/lib64/libmvec.so", "/usr/lib/libmvec.so")


def vector_math_available() -> bool:
    """True where the library can link glibc's libmvec and call its AVX2 functions of four
    doubles: Linux on x86-64, glibc 2.22 or later, ``libmvec.so`` installed (with the C
    library's development files)."""
    if not sys.platform.startswith("linux") or platform.machine() not in ("x86_64", "AMD64"):
        return False
    try:
        libc, version = os.confstr("CS_GNU_LIBC_VERSION").split()
        release = tuple(int(v) for v in version.split(".")[:2])
    except (AttributeError, ValueError, OSError):
        return False
    return libc == "glibc" and release >= (2, 22) and any(os.path.exists(p) for p in _LIBMVEC)


def build_engine(cl: ClosedLoop, clones: bool = True, tune: bool = True,
                 lanes: bool = True, vmath: bool | None = None,
                 group: bool = True, tableau: Tableau = DP5) -> Engine | None:
    """Generate, compile (through the compile cache) and load the library; None without
    a compiler (the caller runs :func:`run_vm`).  ``clones=False``: without the AVX2
    clones (of the run and of CasADi's functions); ``tune=False``: CasADi's C as generated
    (:func:`tuned`); ``lanes=False``: without the lane-wise twins of rhs and diag
    (:mod:`~wipcas.sim.integrators.lanes_c`): the grid rows' diagnostics by CasADi's diag
    row by row, and a batch thread one run at a time (also the fallback for a function
    with an operation the twins do not print); ``vmath``: the AVX2 copies of rhs, diag and
    their twins take sin, cos, exp and tanh from glibc's libmvec (default: where
    :func:`vector_math_available`, with clones and tuned C; False: libm everywhere);
    ``group=False``: the scalar rhs and diag call libmvec once per value instead of
    four values per call (:func:`lanes_c.grouped_source`); tests compare them.
    ``tableau``: the embedded pair (:mod:`~wipcas.sim.integrators.tableaus`; DP5, dopri5's)."""
    from wipcas.sim.compiler import compiled_native
    if vmath is None:
        vmath = clones and tune and vector_math_available()
    vmath = bool(vmath and clones and tune)
    rhs, diag = _cse(cl.rhs_noisy), _cse(cl.diag)
    twins = {}
    # diag: the rows lane-major, P shared; rhs: each lane's own arrays (four runs)
    layouts = ((("diag4", diag, {"shared": (2,)}),
                ("rhs4", rhs, {"in_pointers": True, "out_pointers": True})) if lanes else ())
    for key, f, layout in layouts:
        name4 = f.name() + "_lanes"
        try:
            text = lanes_c.source(f, name4, attributes="WIP_CLONES ", **layout)
        except lanes_c.Unsupported:
            continue
        twins[key] = (name4, dopri5_c.vector_copies(text, [name4]) if vmath else text)
    grouped = {}
    for f in ((rhs, diag) if vmath and group else ()):
        try:
            grouped[f.name()] = lanes_c.grouped_source(f)
        except lanes_c.Unsupported:     # its AVX2 copy: one vector call per value
            pass
    extra = dopri5_c.source(rhs.name(), diag.name(), cl.nx, cl.n_diag,
                            twins.get("diag4"), twins.get("rhs4"), tableau)
    lib = compiled_native([rhs, diag], cl.tag + "_" + tableau.symbol.removeprefix("wip_"),
                          extra, symbols(tableau), library_filter(clones, tune, vmath, grouped),
                          LIBMVEC_LINK if vmath else (), quiet=vmath)
    if lib is None and vmath:      # libmvec would not link or load here: libm everywhere
        return build_engine(cl, clones, tune, lanes, vmath=False, tableau=tableau)
    return None if lib is None else Engine(cl, lib, "diag4" in twins, "rhs4" in twins, tableau)


def _cse(f: ca.Function) -> ca.Function:
    """``f`` with CasADi's common subexpression elimination (option ``cse``): a node repeated
    in the graph (the closed loop computes sin and cos of the same angles in the plant and
    in the controller) is evaluated once.  Only identical operations on identical operands
    are merged, so every output is the same number; the C compiler cannot do this itself,
    as it must assume each libm call may set errno."""
    if not f.is_a("SXFunction"):
        return f
    try:
        return ca.Function(f.name(), f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out(),
                           {"cse": True})
    except RuntimeError:                    # a CasADi without the option: the graph as it is
        return f


def engine(cl: ClosedLoop, tableau: Tableau = DP5) -> Engine | None:
    """The compiled engine of the pair ``tableau`` (dopri5's by default) for the loop ``cl``
    (built once and kept by ``cl``), or None without a C compiler."""
    return cl.engine(tableau.name, lambda loop: build_engine(loop, tableau=tableau))


def prepare(cl: ClosedLoop, vm: bool, tableau: Tableau = DP5) -> None:
    """Build (or load) the compiled engine before the runs, unless ``vm``."""
    if not vm:
        engine(cl, tableau)


def _addr(a: np.ndarray) -> int:
    return a.ctypes.data


#: Theta-hat(0) of the parameter vectors seen last, read-only arrays, keyed by the
#: controller's structure and the bytes of its c: Theta-hat(0) is a function of those alone,
#: and a CasADi call (about 40 us from Python); bounded, oldest dropped first
_ADAPTIVE0: dict = {}
_ADAPTIVE0_MAX = 32


def controller_inputs(ctrl) -> tuple[np.ndarray, np.ndarray]:
    """(``ctrl.param_vector()``, ``ctrl.initial_adaptive()``); the second remembered for the
    last few (structure, c) (a read-only array; an unhashable structure is computed afresh)."""
    c = np.ascontiguousarray(ctrl.param_vector(), dtype=float)
    try:
        key = (ctrl.structure, c.tobytes())
        a0 = _ADAPTIVE0.get(key)
    except TypeError:                       # an unhashable structure: no memo
        return c, ctrl.initial_adaptive()
    if a0 is None:
        a0 = np.array(ctrl.initial_adaptive(), dtype=float)
        a0.flags.writeable = False
        _keep(_ADAPTIVE0, key, a0, _ADAPTIVE0_MAX)
    return c, a0


def _keep(table: dict, key, value, limit: int):
    """``table[key] = value`` (returned), dropping the oldest entry when the table holds
    ``limit`` (another thread may be changing it: then the drop is skipped; every entry is
    immutable, so a lost or doubled entry only costs its recomputation)."""
    if len(table) >= limit:
        try:
            table.pop(next(iter(table)), None)
        except (RuntimeError, StopIteration):
            pass
    table[key] = value
    return value


class _Inputs:
    """What runs share, computed once per process (``_SHARED``): the controller's parameter
    vector c and Theta-hat(0) (:func:`controller_inputs`; a Monte Carlo study varies the true vehicle,
    not the controller), the validated tolerances and the output grid of each ``[sim]``, and
    the segments of runs without noise (a function of the push and the grid then), and the
    layout of the segments of runs with noise (:func:`_layout`: the push, the grid and the
    noise rate; each run adds its own samples)."""

    #: entries kept per table (oldest dropped first): a process sees few distinct grids
    MAX = 32

    def __init__(self):
        self._grids = {}
        self._options = {}
        self._segments = {}
        self._layouts = {}

    def P_X0(self, sc):
        """(P, X(0)) of scenario ``sc``, contiguous float arrays."""
        c, a0 = controller_inputs(sc.controller)
        return (np.ascontiguousarray(pack(sc, c), dtype=float),
                np.ascontiguousarray(initial_state(sc, a0), dtype=float))

    def options(self, o) -> Options:
        key = (o.rtol, o.atol, o.max_steps)
        hit = self._options.get(key)
        if hit is None:
            hit = _keep(self._options, key, Options.from_sim(o), self.MAX)
        return hit

    def grid(self, o) -> tuple[int, np.ndarray]:
        """(n_out, t, address of t): the output grid of ``[sim]`` ``o`` (read-only, shared)."""
        key = (o.t_end, o.dt_out)
        hit = self._grids.get(key)
        if hit is None:
            n_out = int(round(o.t_end / o.dt_out))
            t = np.arange(n_out + 1) * o.dt_out
            t.flags.writeable = False
            hit = _keep(self._grids, key, (n_out, t, _addr(t)), self.MAX)
        return hit

    def segments(self, sc, t: np.ndarray) -> Segments:
        if sc.noise.active:                 # noise: every run its own samples, on a shared layout
            hit = self._shared(self._layouts, (sc.push, sc.sim.t_end, sc.sim.dt_out, sc.noise.rate_hz),
                               lambda: _layout(sc, t),
                               lambda h: [a for a in h[:3] if isinstance(a, np.ndarray)])
            return segments(sc, t) if hit is None else _held(sc, *hit)
        hit = self._shared(self._segments, (sc.push, sc.sim.t_end, sc.sim.dt_out),
                           lambda: segments(sc, t), lambda h: (h.end, h.kick, h.noise))
        return segments(sc, t) if hit is None else hit

    def _shared(self, table: dict, key, make, arrays):
        """``table[key]``, made by ``make()`` when missing, with its ``arrays(hit)`` read-only
        (the runs share them: C only reads them); None for a key that cannot be hashed."""
        try:
            hit = table.get(key)
        except TypeError:
            return None
        if hit is None:
            hit = make()
            for a in arrays(hit):
                a.flags.writeable = False
            _keep(table, key, hit, self.MAX)
        return hit


#: the inputs every call shares (grids, options, segments without noise: read-only)
_SHARED = _Inputs()


class _Job:
    """One run's inputs and output buffers, kept alive while C reads and writes them.
    The outputs are one block of rows t, the 7 states and the diagnostics over the grid
    (the C pass writes each column contiguously), so a result's columns are views of it;
    ``outputs=False``: no states or diagnostics are written (the C pass keeps the metrics'
    reduction in ``info``)."""

    def __init__(self, cl: ClosedLoop, sc, eng: Engine, inputs: _Inputs, outputs: bool = True):
        o = sc.sim
        opt = inputs.options(o)
        n_out, grid, grid_addr = inputs.grid(o)
        self.sc = sc
        self.name = eng.tableau.name
        self.P, self.X0 = inputs.P_X0(sc)
        self.seg = inputs.segments(sc, grid)
        self.t = grid
        if outputs:
            self.block = np.empty((8 + cl.n_diag, n_out + 1))
            self.block[0] = grid
            xaddr = _addr(self.block) + 8 * (n_out + 1)
            daddr = xaddr + 7 * 8 * (n_out + 1)
        else:
            self.block = xaddr = daddr = None
        self.info = np.empty(I_N)
        seg = self.seg
        end_addr, noise_addr, kick_addr = seg.addresses
        self.s = _Run(_addr(self.P), _addr(self.X0), n_out, grid_addr, len(seg.end),
                      end_addr, noise_addr, kick_addr,
                      opt.rtol, opt.atol, o.max_wall_s, FALL_ANGLE, DIVERGENCE_LIMIT,
                      opt.max_steps, xaddr, daddr, n_out + 1, eng.mcol_addr, POS_TOL, ANG_TOL,
                      sc.controller.torque_limit, _addr(self.info))

    def raw(self, cl: ClosedLoop, t_start: float) -> RawRun:
        b = self.block
        if b is None:
            return raw_run(cl, self.sc, self.t, None, None, self.info, t_start, self.name)
        b.flags.writeable = False             # written: the result's columns are read-only views
        r = raw_run(cl, self.sc, b[0], b[1:8].T, b[8:].T, self.info, t_start, self.name)
        r.owned = True                        # the block is this run's alone
        return r


def _opt(x: float) -> float | None:
    """A maximum of the C pass (-1: no finite value seen)."""
    return None if x < 0 else float(x)


def reduction(t: np.ndarray, info: np.ndarray, ending: Ending) -> Reduction:
    """The metrics' :class:`~wipcas.sim.metrics.Reduction` of the rows the C pass emitted
    (those a result keeps, :func:`~wipcas.sim.integrators.common.kept_rows`)."""
    keep = kept_rows(ending)
    nonfin, lastbad = int(info[I_NONFIN]), int(info[I_LASTBAD])
    settle_from = (float(t[0] if lastbad < 0 else t[lastbad + 1]) if info[I_LASTOK] else None)
    return Reduction(
        t_last=float(t[keep - 1]), t_bad=float(t[nonfin]) if nonfin >= 0 else None,
        settle_from=settle_from, max_abs_theta=_opt(info[I_MAXTH]),
        peak_tau_l=_opt(info[I_PEAKL]), peak_tau_r=_opt(info[I_PEAKR]),
        final=(float(info[I_XE]), float(info[I_YE]), float(info[I_PHIE]), float(info[I_THETA])),
        n_saturated=int(info[I_NSAT]))


def raw_run(cl, sc, t, X, D, info, t_start, name: str = "dopri5") -> RawRun:
    """The RawRun of one run of the integrator ``name`` (dopri5, rk43) from the engine's
    output arrays (grid ``t``, states ``X``, diagnostics ``D``; None when not written) and
    its ``info`` vector (why and when it stopped, and the metrics' reduction)."""
    if info[I_STOP] < 0:
        raise MemoryError(f"scenario {sc.name!r}: the {name} library could not allocate its "
                          "work memory for the run")
    stop = _STOPS[int(info[I_STOP])]
    k = int(info[I_K])
    message = None
    if stop is Stop.FAILED:
        why = ("the step size fell below 10 ulp of t" if int(info[I_FAIL]) == 1 else
               f"more than sim.max_steps = {sc.sim.max_steps} steps in one output interval")
        message = f"integrator {name} failed at t = {info[I_TFAIL]:.3f} s: {why}"
    t_fall = float(info[I_TFALL]) if stop is Stop.FELL and math.isfinite(info[I_TFALL]) else None
    stats = {"n_steps": int(info[I_NSTEP]), "n_rhs": int(info[I_NRHS]),
             "n_rejected": int(info[I_NREJ]), "max_abs_theta": _opt(info[I_MAXTH]),
             "peak_tau_l": _opt(info[I_PEAKL]), "peak_tau_r": _opt(info[I_PEAKR]),
             "first_nonfinite_row": int(info[I_NONFIN]), "last_unsettled_row": int(info[I_LASTBAD]),
             "theta_last_rows": (float(info[I_THPREV]), float(info[I_THETA]))}
    ending = Ending(stop, k, message)
    return RawRun(t, X, D, cl.diag_names, ending, t_start, t_fall, stats,
                  reduction(t, info, ending))


def run(cl: ClosedLoop, scs: list, vm: bool, workers: int, outputs: bool = True,
        tableau: Tableau = DP5) -> list[RawRun]:
    """Runs of one structure by the pair ``tableau``; ``workers`` threads inside the library
    for a batch; ``outputs=False``: no grid columns (X and D are None), the reduction only."""
    eng = None if vm else engine(cl, tableau)
    if eng is None:
        return [run_vm(cl, sc, tableau) for sc in scs]
    t_start = time.perf_counter()
    inputs = _SHARED
    jobs = [_Job(cl, sc, eng, inputs, outputs) for sc in scs]
    if len(jobs) == 1:
        eng.run(ctypes.byref(jobs[0].s))
    else:
        arr = (_Run * len(jobs))(*[j.s for j in jobs])
        # the copies in arr point at the jobs' buffers: the outputs land there
        eng.batch(arr, len(jobs), max(1, min(workers, len(jobs))))
    return [j.raw(cl, t_start) for j in jobs]


# --------------------------------------------------------------------------- VM twin
def _rms(v, scale):
    return math.sqrt(float(np.sum((v / scale) ** 2)) / v.size)


def run_vm(cl: ClosedLoop, sc, tableau: Tableau = DP5) -> RawRun:
    """The same algorithm as the C driver, in Python over ``cl.rhs_noisy`` and ``cl.diag``
    on CasADi's virtual machine (the fallback without a compiler, and the twin the compiled
    driver is tested against).  Equal to the compiled run up to rounding."""
    t_start = time.perf_counter()
    tab = tableau
    S = tab.stages
    A, C = tab.a, tab.c
    B, E, PD = np.array(tab.b), np.array(tab.e), np.array(tab.dense)
    expo, npow = -1.0 / (tab.error_order + 1), tab.powers
    o = sc.sim
    opt = Options.from_sim(o)
    n_out = int(round(o.t_end / o.dt_out))
    tg = np.arange(n_out + 1) * o.dt_out
    P = pack(sc)
    seg = segments(sc, tg)
    Xo = np.empty((n_out + 1, 7))
    Do = np.empty((n_out + 1, cl.n_diag))
    info = np.zeros(I_N)
    info[I_NONFIN] = info[I_LASTBAD] = -1
    info[I_MAXTH] = info[I_PEAKL] = info[I_PEAKR] = -1
    limit = sc.controller.torque_limit
    info[I_TFALL] = math.nan
    mcol = [cl.diag_names.index(c) for c in METRIC_COLUMNS]
    nrhs = 0

    def rhs(t, y, n):
        nonlocal nrhs
        nrhs += 1
        return np.asarray(cl.rhs_noisy(t, y, P, n)).ravel()

    def emit(k, y, n):
        Xo[k] = y[:7]
        Dk = np.asarray(cl.diag(tg[k], y, P, n)).ravel()
        Do[k] = Dk
        if not (np.all(np.isfinite(y[:7])) and np.all(np.isfinite(Dk))) and info[I_NONFIN] < 0:
            info[I_NONFIN] = k
        if math.isfinite(y[3]):
            info[I_MAXTH] = max(info[I_MAXTH], abs(y[3]))
        for slot, c in ((I_PEAKL, mcol[3]), (I_PEAKR, mcol[4])):
            if math.isfinite(Dk[c]):
                info[slot] = max(info[slot], abs(Dk[c]))
        al, ar = abs(Dk[mcol[3]]), abs(Dk[mcol[4]])
        if (math.isfinite(limit) and not (math.isnan(al) or math.isnan(ar))
                and max(al, ar) >= limit):
            info[I_NSAT] += 1
        info[I_XE], info[I_YE], info[I_PHIE] = Dk[mcol[0]], Dk[mcol[1]], Dk[mcol[2]]
        info[I_THPREV] = info[I_THETA] if k > 0 else y[3]
        info[I_THETA] = y[3]
        ok = (abs(Dk[mcol[0]]) < POS_TOL and abs(Dk[mcol[1]]) < POS_TOL
              and abs(Dk[mcol[2]]) < ANG_TOL and abs(y[3]) < ANG_TOL)
        if not ok:
            info[I_LASTBAD] = k
        info[I_LASTOK] = ok

    def emit_rows(until, strict, state_at):
        """Emit the grid rows from k_next on with tg <= until (< until if ``strict``), the
        state at each from ``state_at(t_k)``; True if the vehicle has fallen at one of them
        (k_next stays on that row)."""
        nonlocal k_next, steps_here
        while k_next <= n_out and (tg[k_next] < until if strict else tg[k_next] <= until):
            yk = state_at(tg[k_next])
            emit(k_next, yk, n)
            steps_here = 0
            if abs(yk[3]) >= FALL_ANGLE:
                return True
            k_next += 1
        return False

    rtol, atol = opt.rtol, opt.atol
    t_end = tg[-1]
    t = 0.0
    y = initial_state(sc).astype(float)
    j = 0
    n = seg.noise[0]
    emit(0, y, n)
    f = rhs(t, y, n)
    scale = atol + np.abs(y) * rtol
    d0, d1 = _rms(y, scale), _rms(f, scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, t_end)
    f1 = rhs(t + h0, y + h0 * f, n)
    d2 = _rms(f1 - f, scale) / h0
    h1 = (max(1e-6, h0 * 1e-3) if d1 <= 1e-15 and d2 <= 1e-15
          else (0.01 / max(d1, d2)) ** (1 / (tab.error_order + 1)))
    h_abs = min(100 * h0, h1, t_end)
    stop, k_next, fell_pending = Stop.COMPLETED, 1, False
    nstep = nrej = steps_here = 0
    deadline = time.perf_counter() + o.max_wall_s
    K = np.empty((S + 1, y.size))
    while j < len(seg.end):
        t_bound = seg.end[j]
        if t >= t_bound:
            y = y.copy()
            y[6] += seg.kick[j]
            j += 1
            n = seg.noise[j]
            if emit_rows(t, False, lambda _tk: y):
                stop = Stop.FELL
                break
            if j < len(seg.end):
                f = rhs(t, y, n)
            continue
        if nstep % 32 == 0 and time.perf_counter() > deadline:
            stop = Stop.BUDGET
            break
        if steps_here >= opt.max_steps:
            stop, info[I_FAIL] = Stop.FAILED, 2
            break
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs = max(h_abs, min_step)
        rejected = accepted = False
        while not accepted:
            if h_abs < min_step:
                stop, info[I_FAIL] = Stop.FAILED, 1
                break
            t_new = min(t + h_abs, t_bound)
            h = t_new - t
            h_abs = abs(h)
            K[0] = f
            for s in range(1, S):
                dy = sum(a * K[q] for q, a in enumerate(A[s]))
                K[s] = rhs(t + C[s] * h, y + h * dy, n)
            y_new = y + h * (B @ K[:S])
            K[S] = rhs(t + h, y_new, n)
            if not (np.all(np.abs(y_new[:7]) <= DIVERGENCE_LIMIT) and np.all(np.isfinite(y_new[7:]))):
                # an infinite error: rejected (as the C driver); diverged when no smaller step is left
                if h_abs * 0.2 < min_step:
                    stop = Stop.DIVERGED
                    break
                h_abs *= 0.2
                rejected = True
                nrej += 1
                continue
            scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
            err = _rms(h * (E @ K), scale)
            if err < 1:
                factor = 10.0 if err == 0 else min(10.0, 0.9 * err ** expo)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                h_abs *= max(0.2, 0.9 * err ** expo)
                rejected = True
                nrej += 1
        if not accepted:
            info[I_TFAIL] = t
            break
        nstep += 1
        steps_here += 1
        Q = K.T @ PD
        if not fell_pending and abs(y[3]) < FALL_ANGLE <= abs(y_new[3]):
            lo, hi = 0.0, 1.0
            for _ in range(60):
                x = 0.5 * (lo + hi)
                th = y[3] + h * sum(Q[3, p] * x ** (p + 1) for p in range(npow))
                lo, hi = (lo, x) if abs(th) >= FALL_ANGLE else (x, hi)
            info[I_TFALL] = t + hi * h
            fell_pending = True
        elif fell_pending and abs(y_new[3]) < FALL_ANGLE:
            fell_pending = False
        if emit_rows(t_new, True, lambda tk: y + h * (Q @ ((tk - t) / h) ** np.arange(1, npow + 1))):
            stop = Stop.FELL
            break
        y, f, t = y_new, K[S].copy(), t_new
        if t < t_bound:
            if emit_rows(t, False, lambda _tk: y):
                stop = Stop.FELL
                break
    if stop is Stop.FELL:
        info[I_K] = k_next
        if not fell_pending:
            info[I_TFALL] = math.nan
    elif stop is Stop.DIVERGED:
        info[I_K], info[I_TFAIL] = k_next, t
    elif stop is Stop.COMPLETED:
        info[I_K] = n_out
    else:
        info[I_K] = k_next - 1
    info[I_STOP] = _STOPS.index(stop)
    info[I_NSTEP], info[I_NRHS], info[I_NREJ] = nstep, nrhs, nrej
    return raw_run(cl, sc, tg, Xo, Do, info, t_start, tab.name)
