"""Identify a vehicle's parameters from a logged run (issue 19): ``wipcas identify``.

The model is the derived plant ``wip_plant(x, u, p)`` (:func:`wipcas.model.exported.plant`)
integrated between log samples with the logged torques held (zero-order hold), by
``substeps`` classical RK4 steps per sample interval, all inside one CasADi graph.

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
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from wipcas.base.interrupt import raise_if_interrupted
from wipcas.model import exported
from wipcas.model.exported import STATE_NAMES, Actuation, PlantVariant
from wipcas.model.params import PARAM_NAMES, Params

#: a direction of log-parameter space with a standard deviation above this (10 % relative)
#: is not identifiable from the log
REL_STD_LIMIT = 0.1
#: a parameter whose component in an unidentifiable direction exceeds this is not reported
DIRECTION_WEIGHT = 0.1
#: the fitted parameters stay within guess / BOUND_FACTOR .. guess * BOUND_FACTOR
BOUND_FACTOR = 5.0
#: 97.5 % quantile of the standard normal distribution (95 % two-sided interval)
Z95 = 1.959963984540054
#: measured columns a log must include: theta, and at least one of v / theta_dot
REQUIRED_ONE_OF = ("v", "theta_dot")
#: the states every segment start includes (the dynamics of these never depend on x, y, phi)
CORE_STATES = ("theta", "v", "omega", "theta_dot")
#: weight of the (tiny) pull of each segment start towards the log's value (a flat direction
#: of an unmeasured state that nothing depends on stays well defined)
START_PRIOR = 1e-6


@dataclass(frozen=True)
class Log:
    """A logged run: times ``t`` (N,) in s, torques ``tau`` (N, 2) in N*m applied over
    [t_k, t_k+1), and ``measured`` {state name: (N,) values in SI units}.  Built by
    :func:`wipcas.io.logs.read_log` (which validates it) or directly."""

    t: np.ndarray
    tau: np.ndarray
    measured: dict
    source: str = "<log>"

    @property
    def columns(self) -> tuple[str, ...]:
        """The measured state columns, in STATE_NAMES order."""
        return tuple(n for n in STATE_NAMES if n in self.measured)

    @property
    def duration(self) -> float:
        """Length of the log, s (last minus first sample time)."""
        return float(self.t[-1] - self.t[0])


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

    def __post_init__(self):
        if not isinstance(self.guess, Params):
            raise ValueError(f"identify.guess = {self.guess!r}: expected a Params")
        free = tuple(self.free)
        bad = [k for k in free if k not in PARAM_NAMES]
        if bad or not free or len(set(free)) != len(free):
            raise ValueError(f"[identify].free = {list(free)}: must be a non-empty list of distinct "
                             f"parameter names from {list(PARAM_NAMES)}")
        object.__setattr__(self, "free", tuple(k for k in PARAM_NAMES if k in free))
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
@lru_cache(maxsize=8)
def interval_function(variant: PlantVariant, actuation: Actuation, substeps: int) -> ca.Function:
    """``wip_id_interval(x[7], u[3], p[10]) -> x_next[7]``: ``substeps`` RK4 steps of
    wip_plant over one sample interval, u = [tau_l, tau_r, dt] held."""
    f = exported.plant(variant, actuation)
    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 3)
    p = ca.SX.sym("p", len(PARAM_NAMES))
    h = u[2] / substeps
    xn = x
    for _ in range(substeps):
        k1 = f(xn, u[:2], p)
        k2 = f(xn + h / 2 * k1, u[:2], p)
        k3 = f(xn + h / 2 * k2, u[:2], p)
        k4 = f(xn + h * k3, u[:2], p)
        xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("wip_id_interval", [x, u, p], [xn], ["x", "u", "p"], ["x_next"])


def start_states(columns) -> tuple[str, ...]:
    """The states of a segment start that are estimated: the core states, plus phi when any
    of x, y, phi is logged, plus x and y when logged (STATE_NAMES order)."""
    cols = set(columns)
    names = set(CORE_STATES)
    if cols & {"x", "y", "phi"}:
        names.add("phi")
    names |= cols & {"x", "y"}
    return tuple(n for n in STATE_NAMES if n in names)


@dataclass
class Problem:
    """The shooting problem of one set of logs (built by :func:`build_problem`)."""

    spec: IdentifySpec
    columns: tuple[str, ...]            # measured columns (STATE_NAMES order)
    starts: tuple[str, ...]             # estimated states of each segment start
    L: int                              # samples per segment
    S: int                              # segments
    U: np.ndarray                       # (3, S*(L-1)): tau_l, tau_r, dt of each interval
    Y: np.ndarray                       # (n_col, S*L): measurements of the used samples
    T: np.ndarray                       # (S*L,): their times
    seg_log: list                       # log index of each segment
    sigma0: np.ndarray                  # (n_col,) noise level of each column (differencing)
    seg_y: ca.Function = field(repr=False)      # (X0 7xS, U, p) -> Y, mapped over the segments
    seg_j: ca.Function = field(repr=False)      # (X0 7xS, U, p) -> (dy/dx0, dy/dp), mapped
    unused: int = 0                     # samples at the end of logs not in any segment

    @property
    def n_free(self) -> int:
        """Number of parameters being identified."""
        return len(self.spec.free)

    @property
    def n_starts(self) -> int:
        """Number of optimiser starts: the start points times the multiple-shooting segments S."""
        return len(self.starts) * self.S

    def start_guess(self) -> np.ndarray:
        """Segment starts from the log (measured states) or 0 (the others), segment by segment."""
        x0 = np.zeros((len(self.starts), self.S))
        for i, n in enumerate(self.starts):
            if n in self.columns:
                x0[i] = self.Y[self.columns.index(n), ::self.L]
        return x0.ravel(order="F")

    # ------------------------------------------------------------ symbolic pieces
    def selection(self) -> np.ndarray:
        """(10, n_free): p = pbase * exp(selection @ q)."""
        sel = np.zeros((len(PARAM_NAMES), self.n_free))
        for j, k in enumerate(self.spec.free):
            sel[PARAM_NAMES.index(k), j] = 1.0
        return sel

    def embedding(self) -> np.ndarray:
        """(7, n_start_states): a segment start in the full state."""
        emb = np.zeros((7, len(self.starts)))
        for i, n in enumerate(self.starts):
            emb[STATE_NAMES.index(n), i] = 1.0
        return emb

    def pieces(self, q, xs, pbase, sigma):
        """(r, [Jq_s], [Jx_s]) as CasADi expressions: the weighted residuals (sample by sample,
        segment by segment) and each segment's Jacobian blocks (Gauss-Newton)."""
        ns, nc, L, S = len(self.starts), len(self.columns), self.L, self.S
        sel = ca.DM(self.selection())
        p = pbase * ca.exp(ca.mtimes(sel, q))
        dp_dq = ca.mtimes(ca.diag(p), sel)                       # 10 x nf
        X0 = ca.mtimes(ca.DM(self.embedding()), ca.reshape(xs, ns, S))
        Yf = self.seg_y(X0, ca.DM(self.U), p)
        Jx, Jp = self.seg_j(X0, ca.DM(self.U), p)
        w = ca.repmat(1.0 / sigma, L, 1)                          # per row of one segment
        r = ca.vec((Yf - ca.DM(self.Y)) / ca.repmat(sigma, 1, L * S))
        emb = ca.DM(self.embedding())
        Jq_s, Jx_s = [], []
        for s in range(S):
            Jq_s.append(ca.mtimes(Jp[:, 10 * s:10 * (s + 1)], dp_dq) * ca.repmat(w, 1, self.n_free))
            Jx_s.append(ca.mtimes(Jx[:, 7 * s:7 * (s + 1)], emb) * ca.repmat(w, 1, ns))
        return r, Jq_s, Jx_s, Yf

    def fitted(self, q, xs, pbase) -> np.ndarray:
        """(n_col, S*L) model output."""
        qs, xx = ca.MX.sym("q", self.n_free), ca.MX.sym("xs", self.n_starts)
        *_, Yf = self.pieces(qs, xx, ca.DM(pbase), ca.DM(np.ones(len(self.columns))))
        return np.asarray(ca.Function("wip_id_fit", [qs, xx], [Yf])(q, xs))


def noise_level(y: np.ndarray) -> float:
    """Noise standard deviation of a sampled signal estimated from its second differences
    (white noise of variance s^2 gives differences of variance 6 s^2); a smooth signal's
    own curvature only adds dt^2 y''.  Floored at 1e-9 of the signal's scale."""
    d2 = np.diff(np.asarray(y, dtype=float), 2)
    s = math.sqrt(float(np.mean(d2 * d2)) / 6.0) if d2.size else 0.0
    scale = float(np.max(np.abs(y))) if np.size(y) else 0.0
    return max(s, 1e-9 * max(scale, 1.0))


def check_logs(logs) -> tuple[str, ...]:
    """The measured columns common to all ``logs`` (ValueError if they differ or lack theta
    and one of v / theta_dot)."""
    if not logs:
        raise ValueError("identify: no log given")
    cols = logs[0].columns
    for lg in logs[1:]:
        if lg.columns != cols:
            raise ValueError(f"{lg.source}: measured columns {list(lg.columns)} differ from "
                             f"{logs[0].source}'s {list(cols)}; all logs of one fit must log the "
                             "same columns")
    if "theta" not in cols or not any(c in cols for c in REQUIRED_ONE_OF):
        raise ValueError(f"{logs[0].source}: measured columns {list(cols)}: must include theta "
                         "and at least one of v, theta_dot")
    return cols


def build_problem(spec: IdentifySpec, logs) -> Problem:
    """Cut the logs into segments and build the segment functions."""
    columns = check_logs(logs)
    starts = start_states(columns)
    dts = np.concatenate([np.diff(lg.t) for lg in logs])
    L = max(2, int(round(spec.segment_s / float(np.median(dts)))) + 1)
    L = min(L, min(lg.t.size for lg in logs))    # a short log: one segment, single shooting
    U, Y, T, seg_log, unused = [], [], [], [], 0
    for j, lg in enumerate(logs):
        n_seg = lg.t.size // L
        unused += lg.t.size - n_seg * L
        for s in range(n_seg):
            k = slice(s * L, (s + 1) * L)
            t = lg.t[k]
            U.append(np.vstack([lg.tau[k][:-1].T, np.diff(t)[None, :]]))
            Y.append(np.vstack([lg.measured[c][k] for c in columns]))
            T.append(t)
            seg_log.append(j)
    S = len(seg_log)
    U, Y, T = np.hstack(U), np.hstack(Y), np.concatenate(T)
    sigma0 = np.array([np.sqrt(np.mean([noise_level(lg.measured[c]) ** 2 for lg in logs]))
                       for c in columns])
    fy, fj = segment_functions(spec.variant, spec.actuation, spec.substeps, L, columns)
    return Problem(spec, columns, starts, L, S, U, Y, T, seg_log, sigma0, fy.map(S), fj.map(S),
                   unused)


@lru_cache(maxsize=8)
def compiled_steps(variant, actuation, substeps: int):
    """(``wip_id_interval``, ``wip_id_sens``): the interval function (with its reverse
    derivative, which IPOPT's gradient needs) and its sensitivity step
    ``Z = [x, vec(dx/dx0) (49), vec(dx/dp) (70)] -> Z_next`` (forward sensitivities:
    S' = A S + [0 B], A = dx_next/dx, B = dx_next/dp), compiled once (``wipcas.sim.compiler``;
    cached on disk) or, without a C compiler, on CasADi's virtual machine."""
    from wipcas.sim.compiler import compiled
    F = interval_function(variant, actuation, substeps)
    x, u, p = ca.SX.sym("x", 7), ca.SX.sym("u", 3), ca.SX.sym("p", len(PARAM_NAMES))
    Z = ca.SX.sym("Z", 7 + 49 + 70)
    xn = F(Z[:7], u, p)
    A, B = ca.jacobian(xn, Z[:7]), ca.jacobian(xn, p)
    Sx, Sp = ca.reshape(Z[7:56], 7, 7), ca.reshape(Z[56:], 7, 10)
    Zn = ca.vertcat(xn, ca.vec(ca.mtimes(A, Sx)), ca.vec(ca.mtimes(A, Sp) + B))
    H = ca.Function("wip_id_sens", [Z, u, p], [Zn], ["Z", "u", "p"], ["Z_next"], {"cse": True})
    tag = f"wip_id_{variant.value}_{actuation.value}_{substeps}"
    lib = compiled([F, F.reverse(1), H], tag)
    return (F, H) if lib is None else (lib[F.name()], lib[H.name()])


@lru_cache(maxsize=8)
def segment_functions(variant, actuation, substeps: int, L: int, columns: tuple):
    """(``wip_id_y``, ``wip_id_j``) of one shooting segment of L samples:
    ``(x0[7], U[3 x L-1], p[10]) -> Y[n_col x L]`` (the model output) and
    ``-> (dy/dx0, dy/dp)`` (its forward sensitivities, y = vec(Y) sample by sample)."""
    F, H = compiled_steps(variant, actuation, substeps)
    rows = [STATE_NAMES.index(c) for c in columns]
    x0 = ca.MX.sym("x0", 7)
    U = ca.MX.sym("U", 3, L - 1)
    p = ca.MX.sym("p", len(PARAM_NAMES))
    X = ca.horzcat(x0, F.mapaccum("wip_id_roll", L - 1)(x0, U, p))
    fy = ca.Function("wip_id_y", [x0, U, p], [X[rows, :]], ["x0", "U", "p"], ["Y"])
    Z0 = ca.vertcat(x0, ca.vec(ca.DM.eye(7)), ca.DM.zeros(70))
    Z = ca.horzcat(Z0, H.mapaccum("wip_id_sens_roll", L - 1)(Z0, U, p))
    Jx = ca.vertcat(*[ca.reshape(Z[7:56, k], 7, 7)[rows, :] for k in range(L)])
    Jp = ca.vertcat(*[ca.reshape(Z[56:, k], 7, 10)[rows, :] for k in range(L)])
    fj = ca.Function("wip_id_j", [x0, U, p], [Jx, Jp], ["x0", "U", "p"], ["dy_dx0", "dy_dp"])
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
    lb = np.concatenate([np.full(nq, -math.log(BOUND_FACTOR)), np.full(prob.n_starts, -np.inf)])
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

    @property
    def std_q(self) -> np.ndarray:
        """Standard deviations of the identified parameters: the square roots of the
        covariance's diagonal (negative round-off clipped to 0)."""
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    def table(self) -> list[dict]:
        """One row per free parameter: name, guess, value, se, lo, hi, reported."""
        rows = []
        for i, k in enumerate(self.spec.free):
            g = getattr(self.spec.guess, k)
            v = getattr(self.params, k)
            sd = float(self.std_q[i])
            rows.append({"name": k, "guess": g, "value": v, "se": v * sd,
                         "lo": v * math.exp(-Z95 * sd), "hi": v * math.exp(Z95 * sd),
                         "rel_sd": sd, "reported": k not in self.not_reported})
        return rows

    def vary(self) -> dict[str, float]:
        """``[montecarlo] vary`` widths from the intervals: w = exp(1.96 sd) - 1 (the wider
        side of the interval, relative), within [1e-4, 0.95]; parameters that are not
        identified get 0.5 (their guess is all that is known)."""
        out = {}
        for row in self.table():
            w = 0.5 if not row["reported"] else math.exp(Z95 * row["rel_sd"]) - 1.0
            out[row["name"]] = float(min(max(w, 1e-4), 0.95))
        return out


def identify(spec: IdentifySpec, logs, progress=None) -> Identified:
    """Fit ``spec``'s free parameters to ``logs`` (see the module docstring).  ``progress``,
    if given, is called with one line at each stage."""
    say = progress or (lambda _msg: None)
    prob = build_problem(spec, logs)
    pbase = spec.guess.as_vector()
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
    sigma = prob.sigma0 * np.sqrt(np.mean(R * R, axis=1) * n_obs / dof)
    _, Jq, Jx = _jacobians(prob, q, xs, pbase, sigma)
    post = analyse(prob, Jq, Jx)
    # covariance within the identifiable subspace of the fit
    B = prior.directions[:, [k for k in range(prob.n_free) if k not in prior.unidentifiable]]
    Fi = B.T @ post.information @ B
    cov = B @ np.linalg.pinv(Fi) @ B.T if B.size else np.zeros((prob.n_free, prob.n_free))
    not_rep = tuple(sorted(set(prior.not_reported()) | set(post.not_reported()),
                           key=spec.free.index))
    vals = spec.guess.as_dict()
    for i, k in enumerate(spec.free):
        vals[k] = float(pbase[PARAM_NAMES.index(k)] * math.exp(q[i])) if k not in not_rep \
            else vals[k]
    fitted = prob.fitted(q, xs, pbase)
    rms0 = np.sqrt(np.mean((r0.reshape(-1, n_col).T * prob.sigma0[:, None]) ** 2, axis=1))
    rms = np.sqrt(np.mean((R * prob.sigma0[:, None]) ** 2, axis=1))
    return Identified(spec, prob, prior, post, q, cov, Params(**vals), sigma, rms0, rms,
                      status, iters, fitted, not_rep)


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
}


def advice(ident: Identifiability, columns) -> list[str]:
    """One line per unidentifiable direction: the combination and what would resolve it."""
    lines = []
    for k in ident.unidentifiable:
        v = ident.directions[:, k]
        names = [n for n, w in zip(ident.free, v) if abs(w) > DIRECTION_WEIGHT]
        tips = "; ".join(f"{n}: {ADVICE[n]}" for n in names)
        lines.append(f"direction {ident.describe(k)} (sd {ident.std[k]:.3g} in log units) is not "
                     f"identifiable from a log of {list(columns)}: only the orthogonal "
                     f"combinations are. To identify it: {tips}")
    return lines
