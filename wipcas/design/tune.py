"""Gains for any vehicle, designed from its model (``wipcas tune``): pole placement for the
corrected controller (:func:`design`), Bryson's rule for the lqr baseline (:func:`design_lqr`).

Method for ``corrected`` (README, "Gains for your vehicle: wipcas tune"):

1. **Linearise the nominal model** -- the controller's own belief -- about upright
   straight-line motion (theta = theta' = omega = 0, any speed).  Every number comes
   from the generated ``wip_subsystems`` (16)-(18) by CasADi differentiation:
   a_theta = df_theta/dtheta, a_v = df_v/dtheta, g_theta, g_v, g_omega.
   omega_0 = sqrt(a_theta) is the unstable pole of the pendulum, 1/omega_0 =
   sqrt(l_eff/g) its time constant.
2. **Linearise the closed loop as it is simulated**: the corrected law with its fuzzy
   estimates at Theta-hat(0) (f-hat = 0, g-hat = the nominal g), so the f-hat
   adaptation (44) is an integrator F' = gamma1 |xi(0)|^2 s of the surface (38) and
   gravity is *not* cancelled at the start.  On a line the loop splits into
   longitudinal (theta, theta', v, x_e, F_s): a quintic whose coefficients are::

       [1, k + T, Gamma - a_theta + k T, (k + lambda3) W + Gamma T,
        (Gamma + k lambda3) W, Gamma lambda3 W]

   with k = k1 + k2, Gamma = gamma1 |xi(0)|^2, g_s = g_theta + c_v g_v,
   W = c_v (a_v g_theta - a_theta g_v) / g_s, T = (c g_theta + c_v g_v lambda3) / g_s,
   and lateral (e_omega, F_omega) x (y_e, phi_e): s^2 + k4 s + gamma5 |xi(0)|^2 and
   s^2 + lambda2 s + lambda1 v_ref^2 (the planner (21) along (20)).
3. **Place the poles** relative to omega_0 (:class:`PoleSpec`).  At Theta-hat(0) the
   regularisation (72) scales the law by eps = 1/(1 + rho) (g-hat = g_nom), which
   multiplies every coefficient above except the plant's -a_theta by eps; that is
   included exactly.  The five longitudinal gains (c, c_v, k, lambda3, gamma1) follow
   from the five requested coefficients: T, Gamma, lambda3 and W are explicit in k,
   and k is a real root of one polynomial of degree 7 (:func:`_solve_longitudinal`);
   every root that gives positive gains and a g_s of the sign of g_theta is a
   solution, the one with the smallest k is taken.  The lateral quartic is split
   into the yaw and the planner quadratic (:func:`_solve_lateral`).
4. **Scale the rest by the nominal model**: k1/k2 keep the Section 6 ratio 2:1,
   the normalised g-hat rates (45), (68) (units s^2, see ``Gains``) are 1/Gamma and
   1/Gamma_omega, rho stays 1e-3 (it is normalised by g_nom^2 in the law).
5. **Verify**: the predicted poles are the eigenvalues of the CasADi Jacobian of
   the closed loop actually simulated (:func:`closed_loop_poles`), and the tuned
   scenario is simulated (``wipcas tune`` refuses to write gains that do not settle).

Assumptions: the nominal model is right near upright (no friction, rigid
wheels); the fuzzy basis is the Section 6 one (xi(0) enters Gamma); the reference
speed enters lambda1 through v_ref, the RMS reference speed of the scenario.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wipcas.base.errors import UsageError

from wipcas.model import exported as model
from wipcas.control import registry
from wipcas.control.controllers import Controller, Gains
from wipcas.control.fuzzy import FuzzySystem
from wipcas.model.exported import Actuation
from wipcas.model.params import Params
from wipcas.control.trajectory import make_trajectory

__all__ = ["UprightLinearisation", "PoleSpec", "Design", "TuneError", "linearise",
           "plant_jacobians", "place", "design", "design_lqr", "design_for", "closed_loop_poles",
           "reference_speed", "tuned_scenario"]

#: Section 6 split of the surface gain k = k1 + k2 (k1 = 4, k2 = 2).
K1_SHARE = 2.0 / 3.0
#: Regularisation of 1/g-hat (72), dimensionless after the g_nom^2 normalisation.
RHO = 1e-3


class TuneError(UsageError):
    """The model admits no gains of the requested kind (the message says why): a usage
    error of `wipcas tune` (exit 2), not a bug."""


# --------------------------------------------------------------------------- linearisation
@dataclass(frozen=True)
class UprightLinearisation:
    """The nominal subsystems (16)-(18) at upright straight-line motion."""

    a_theta: float
    """df_theta/dtheta, 1/s^2 (> 0: gravity tips the pendulum over)."""
    a_v: float
    """df_v/dtheta, m/s^2/rad."""
    g_theta: float
    """g_theta (18), rad/s^2/(N m)."""
    g_v: float
    """g_v (17), m/s^2/(N m)."""
    g_omega: float
    """g_omega (16), rad/s^2/(N m)."""
    gravity: float
    """g of the parameters, m/s^2."""

    @property
    def omega0(self) -> float:
        """Unstable pole of the open-loop pendulum sqrt(a_theta), 1/s."""
        return math.sqrt(self.a_theta)

    @property
    def l_eff(self) -> float:
        """Length of the equivalent simple pendulum g/a_theta, m (1/omega0 = sqrt(l_eff/g))."""
        return self.gravity / self.a_theta

    @property
    def coupling(self) -> float:
        """a_v g_theta - a_theta g_v (appears in W)."""
        return self.a_v * self.g_theta - self.a_theta * self.g_v

    @property
    def speed_zero(self) -> float | None:
        """Right-half-plane zero of tau_v -> v, 1/s: s^2 = -coupling/g_v (None if none).
        It bounds how fast the velocity loop can be."""
        z2 = -self.coupling / self.g_v
        return math.sqrt(z2) if z2 > 0 else None


def linearise(params: Params, actuation=Actuation.WHEEL) -> UprightLinearisation:
    """Jacobians of the generated ``wip_subsystems`` (of ``actuation``) at upright rest (CasADi AD)."""
    f = model.subsystems("derived", actuation)
    x = ca.SX.sym("x", 7)
    out = f(x=x, p=params.as_vector())
    x0 = np.zeros(7)
    d = ca.Function("d", [x], [ca.jacobian(out["f_theta"], x), ca.jacobian(out["f_v"], x),
                               ca.jacobian(out["f_omega"], x)])(x0)
    d_th, d_v, d_w = (np.array(m).ravel() for m in d)
    if np.max(np.abs(np.delete(d_th, 3))) > 1e-9 * abs(d_th[3]) or np.max(np.abs(d_w)) > 0:
        raise TuneError("the nominal model does not decouple at upright rest as (16)-(18) assume")
    g = f(x=x0, p=params.as_vector())
    lin = UprightLinearisation(float(d_th[3]), float(d_v[3]), float(g["g_theta"]),
                               float(g["g_v"]), float(g["g_omega"]), params.g)
    if not lin.a_theta > 0:
        raise TuneError(f"df_theta/dtheta = {lin.a_theta:g} <= 0: the model is not an inverted pendulum")
    return lin


def plant_jacobians(params: Params, v: float = 0.0, actuation=Actuation.WHEEL):
    """(A, B) = d wip_plant / d(x, u) at x = [0, 0, 0, 0, v, 0, 0], u = 0 (CasADi AD)."""
    f = model.plant("derived", actuation)
    x, u = ca.SX.sym("x", 7), ca.SX.sym("u", 2)
    xdot = f(x, u, params.as_vector())
    J = ca.Function("J", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    A, B = J(np.array([0, 0, 0, 0, v, 0, 0.0]), np.zeros(2))
    return np.array(A), np.array(B)


# --------------------------------------------------------------------------- requested poles
@dataclass(frozen=True)
class PoleSpec:
    """Requested closed-loop poles, as multiples of -omega0 (all > 0)."""

    longitudinal: tuple[float, ...] = (2.0, 1.0, 0.6, 0.45, 0.3)
    """The five poles of (theta, theta', v, x_e, F_s)."""
    yaw: float = 1.0
    """Double pole of the yaw-rate loop (e_omega, F_omega)."""
    planner: float = 0.5
    """Double pole of the lateral planner loop (y_e, phi_e)."""

    def __post_init__(self):
        lon = tuple(float(v) for v in self.longitudinal)
        if len(lon) != 5 or not all(math.isfinite(v) and v > 0 for v in lon):
            raise ValueError(f"PoleSpec.longitudinal = {self.longitudinal!r}: five finite numbers > 0")
        object.__setattr__(self, "longitudinal", lon)
        for name in ("yaw", "planner"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"PoleSpec.{name} = {v!r}: a finite number > 0")
            object.__setattr__(self, name, float(v))

    def poles(self, omega0: float) -> dict[str, np.ndarray]:
        """The requested poles in 1/s for the unstable pole ``omega0`` (1/s):
        {"longitudinal": 5, "yaw": 2, "planner": 2 poles}."""
        return {"longitudinal": -omega0 * np.array(self.longitudinal),
                "yaw": -omega0 * np.array([self.yaw, self.yaw]),
                "planner": -omega0 * np.array([self.planner, self.planner])}


@dataclass(frozen=True)
class Design:
    """A gain design: the ``gains``, the linearisation they were designed on, the reference
    speed, the fuzzy basis norm and the poles that were requested."""

    gains: Gains
    linearisation: UprightLinearisation
    v_ref: float
    """Reference speed used for lambda1, m/s."""
    xi0_sq: float
    """|xi(0, 0)|^2 of the fuzzy basis (enters gamma1, gamma5)."""
    requested: dict
    """name -> requested poles (1/s)."""
    method: str = "pole placement"
    """How the gains were made (for the output)."""

    def requested_all(self) -> np.ndarray:
        """Every requested pole (1/s), sorted as :func:`closed_loop_poles` sorts its result."""
        return _sorted(np.concatenate(list(self.requested.values())))


def _sorted(ev) -> np.ndarray:
    ev = np.asarray(ev, dtype=complex)
    return ev[np.lexsort((ev.imag, np.round(ev.real, 9)))]


def _solve_longitudinal(lin: UprightLinearisation, poles, eps: float) -> dict[str, float]:
    """(c, c_v, k, lambda3, Gamma) giving the requested quintic (module docstring, step 3).

    The law's output is scaled by eps = 1/(1 + rho) at Theta-hat(0) (g-hat = g_nom in (72)),
    which multiplies every coefficient but the plant's -a_theta by eps."""
    a = np.real(np.poly(poles))
    a4, a2, a1, a0 = a[1] / eps, a[3] / eps, a[4] / eps, a[5] / eps
    a3 = (a[2] + lin.a_theta) / eps                  # = Gamma + k T
    P = np.polynomial.Polynomial
    k = P([0.0, 1.0])
    gam = k * k - a4 * k + a3                        # from a3, with T = a4 - k
    # a2 = (k + lambda3) W + Gamma T, with lambda3 = a0 Gamma/(a1 Gamma - a0 k), W = a0/(Gamma lambda3),
    # multiplied by Gamma^2:
    h = k * (a1 * gam - a0 * k) + a0 * gam + gam ** 3 * (a4 - k) - a2 * gam ** 2
    found = []
    for r in h.roots():
        if abs(r.imag) > 1e-9 * max(1.0, abs(r)) or r.real <= 0:
            continue
        kk = float(r.real)
        G = float(gam(kk))
        den = a1 * G - a0 * kk
        if G <= 0 or den <= 0:
            continue
        l3 = a0 * G / den
        W = a0 / (G * l3)
        c_v = W * lin.g_theta / (lin.coupling - W * lin.g_v)
        g_s = lin.g_theta + c_v * lin.g_v
        c = ((a4 - kk) * g_s - c_v * lin.g_v * l3) / lin.g_theta
        if c_v > 0 and c > 0 and g_s * lin.g_theta > 0:
            found.append({"k": kk, "Gamma": G, "lambda3": l3, "c_v": c_v, "c": c})
    if not found:
        raise TuneError(
            f"no positive gains place the longitudinal poles at {np.round(poles, 3).tolist()} "
            f"for this vehicle (omega0 = {lin.omega0:.3f} 1/s); try other --poles")
    return min(found, key=lambda d: d["k"])


def _solve_lateral(yaw, planner, eps: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(k4, Gamma_w), (lambda2, lambda1 v_ref^2) giving the requested lateral quartic.

    Its coefficients are eps times those of (s^2 + k4 s + Gamma_w)(s^2 + lambda2 s + lambda1 v^2)
    (module docstring, step 2; the leading one is 1), so that product must be
    Q = s^4 + (W - s^4)/eps with W the requested quartic: Q's roots are paired into two real
    quadratics, the faster one for the yaw loop when the yaw poles are the faster ones."""
    w = np.real(np.poly(np.concatenate([yaw, planner])))
    q = np.concatenate([[1.0], w[1:] / eps])
    roots = np.roots(q)
    cplx = [z for z in roots if z.imag > 1e-9 * abs(z)]
    real = sorted((z.real for z in roots if abs(z.imag) <= 1e-9 * abs(z)), key=abs)
    pairs = [(z, np.conj(z)) for z in cplx] + [tuple(real[i:i + 2]) for i in range(0, len(real), 2)]
    quads = sorted((np.real(np.poly(pr)) for pr in pairs), key=lambda c: c[2])   # slow first
    if len(quads) != 2 or any(np.any(c[1:] <= 0) for c in quads):
        raise TuneError(f"no positive gains place the lateral poles at yaw {yaw.tolist()}, "
                        f"planner {planner.tolist()}")
    slow, fast = quads
    yaw_q, plan_q = (fast, slow) if abs(yaw[0]) >= abs(planner[0]) else (slow, fast)
    return (yaw_q[1], yaw_q[2]), (plan_q[1], plan_q[2])


def reference_speed(trajectory, t_end: float) -> float:
    """RMS reference speed v_d over [0, t_end], m/s."""
    v = trajectory.evaluate(np.linspace(0.0, t_end, 2001))["v_d"]
    return float(np.sqrt(np.mean(np.square(v))))


def fuzzy_xi0_sq(fuzzy: FuzzySystem) -> float:
    xi = np.array(fuzzy.basis(ca.DM.zeros(fuzzy.n_inputs))).ravel()
    return float(xi @ xi)


def _gains(c, c_v, k, lambda3, Gamma, k4, Gamma_w, lambda1, lambda2, xi2) -> Gains:
    return Gains(
        c=c, c_v=c_v, k1=K1_SHARE * k, k2=(1 - K1_SHARE) * k, k4=k4,
        lambda1=lambda1, lambda2=lambda2, lambda3=lambda3,
        gamma1=Gamma / xi2, gamma2=1.0 / Gamma,          # (44); (45) normalised, units s^2
        gamma5=Gamma_w / xi2, gamma6=1.0 / Gamma_w,      # (67); (68) normalised
        # used by the printed variant only; scaled like their corrected counterparts
        k3=lambda3, gamma3=Gamma / xi2, gamma4=1.0 / Gamma,
        rho=RHO, ghat_omega0_scale=1.0)                # g-hat_omega(0) = the nominal g_omega


def place(lin: UprightLinearisation, req: dict, v_ref: float, xi2: float, rho: float = RHO) -> Gains:
    """Steps 3-4: the gains that give the loop as simulated exactly the requested poles."""
    eps = 1.0 / (1.0 + rho)
    lon = _solve_longitudinal(lin, req["longitudinal"], eps)
    (k4, gam_w), (l2, l1v2) = _solve_lateral(req["yaw"], req["planner"], eps)
    return dataclasses.replace(
        _gains(c=lon["c"], c_v=lon["c_v"], k=lon["k"], lambda3=lon["lambda3"], Gamma=lon["Gamma"],
               k4=k4, Gamma_w=gam_w, lambda1=l1v2 / v_ref ** 2, lambda2=l2, xi2=xi2), rho=rho)


def design(nominal: Params, v_ref: float, spec: PoleSpec = PoleSpec(),
           fuzzy: FuzzySystem | None = None, actuation=Actuation.WHEEL) -> Design:
    """Every gain of the corrected variant for the vehicle ``nominal`` (module docstring)."""
    if not (math.isfinite(v_ref) and v_ref > 0):
        raise TuneError(f"reference speed v_ref = {v_ref!r}: must be a finite number > 0")
    fuzzy = fuzzy or FuzzySystem.section6(2)
    lin = linearise(nominal, actuation)
    req = spec.poles(lin.omega0)
    xi2 = fuzzy_xi0_sq(fuzzy)
    return Design(place(lin, req, v_ref, xi2), lin, float(v_ref), xi2, req)


# --------------------------------------------------------------------------- the loop as simulated
def closed_loop_poles(controller: Controller, v_ref: float) -> np.ndarray:
    """Eigenvalues of the Jacobian of the closed loop as simulated (controller law -- any
    variant -- with its adaptive state at Theta-hat(0), generated plant of the believed actuation with the nominal
    parameters; no torque limit: it is not reached in the linear range) about
    straight-line motion at v_ref along +x.  The n_adaptive - 2 eigenvalues of the adaptive
    directions that the loop does not excite at rest (exactly 0) are dropped."""
    traj = make_trajectory("line", speed=float(v_ref), heading=0.0)
    n_a = controller.n_adaptive
    t = ca.SX.sym("t")
    X = ca.SX.sym("X", 7 + n_a)
    tau, a_dot, _ = controller.law(t, X[:7], X[7:], traj.function()(t))
    xdot = model.plant("derived", controller.actuation)(X[:7], tau, controller.nominal.as_vector())
    rhs = ca.vertcat(xdot, a_dot)
    X0 = np.concatenate([[0, 0, 0, 0, v_ref, 0, 0], controller.initial_adaptive()])
    J = np.array(ca.Function("J", [t, X], [ca.jacobian(rhs, X)])(0.0, X0))
    ev = np.linalg.eigvals(J)
    keep = np.argsort(np.abs(ev))[max(n_a - 2, 0):]      # lqr: no adaptive state
    return _sorted(ev[keep])


def tuned_scenario(scenario, gains, variant="corrected"):
    """The scenario with its controller's variant and gains replaced (everything else kept)."""
    ctrl = dataclasses.replace(scenario.controller,
                               variant=registry.get(variant, "--variant").name, gains=gains)
    return dataclasses.replace(scenario, controller=ctrl)


#: lqr (Bryson's rule): the tilt the design allows, rad (Section 6's initial tilt).
BRYSON_TILT = 0.15
#: lqr: the planner's double pole and lambda3 at this fraction of the slowest inner-loop pole.
LQR_PLANNER_FRACTION = 0.5


def design_lqr(nominal: Params, v_ref: float, actuation=Actuation.WHEEL) -> Design:
    """LqrGains for the vehicle ``nominal``: Bryson's rule with scales from the model, the
    planner (21) slower than the resulting inner loop.

    With theta_max = BRYSON_TILT: theta_dot_max = omega0 theta_max, v_max = g theta_max/omega0
    (the speed that tilting by theta_max gains in one time constant), omega_max =
    v_max/(d/2), tau_max = a_theta theta_max/(2 |g_theta|) per wheel (the torque that
    balances gravity at theta_max); q = 1/max^2, r = 1/tau_max^2.  The planner pair
    (y_e, phi_e) and lambda3 are placed at LQR_PLANNER_FRACTION of the slowest pole of
    the LQR inner loop (lqr.design, python-control)."""
    from wipcas.control import lqr
    from wipcas.control.lqr import LqrGains
    if not (math.isfinite(v_ref) and v_ref > 0):
        raise TuneError(f"reference speed v_ref = {v_ref!r}: must be a finite number > 0")
    lin = linearise(nominal, actuation)
    th = BRYSON_TILT
    v_max = nominal.g * th / lin.omega0
    tau_max = lin.a_theta * th / (2 * abs(lin.g_theta))
    weights = LqrGains(q_v=1 / v_max ** 2, q_theta=1 / th ** 2, q_theta_dot=1 / (lin.omega0 * th) ** 2,
                       q_omega=(nominal.d / 2 / v_max) ** 2, r=1 / tau_max ** 2,
                       lambda1=1.0, lambda2=1.0, lambda3=1.0)
    K, _ = lqr.design(nominal.as_vector(), actuation, weights)
    A, B = lqr.linearisation(nominal.as_vector(), actuation)
    inner = np.linalg.eigvals(A - B @ K)
    w_p = LQR_PLANNER_FRACTION * float(np.min(np.abs(inner.real)))
    gains = dataclasses.replace(weights, lambda1=w_p ** 2 / v_ref ** 2, lambda2=2 * w_p, lambda3=w_p)
    req = {"LQR inner loop (v, theta, theta', omega)": _sorted(inner),
           "planner (y_e, phi_e), as if the inner loop were ideal": np.array([-w_p, -w_p]),
           "planner x_e (lambda3)": np.array([-w_p])}
    return Design(gains, lin, float(v_ref), float("nan"), req, "LQR weights by Bryson's rule")


def _pole_placement(scenario, spec: PoleSpec) -> Design:
    ctrl = scenario.controller
    v_ref = reference_speed(scenario.trajectory, scenario.sim.t_end)
    return design(ctrl.nominal, v_ref, spec, ctrl.fuzzy, ctrl.actuation)


def _bryson(scenario, spec: PoleSpec) -> Design:
    ctrl = scenario.controller
    return design_lqr(ctrl.nominal, reference_speed(scenario.trajectory, scenario.sim.t_end),
                      ctrl.actuation)


#: the tuning methods a controller family may name (``ControllerFamily.tuning``)
TUNERS = {"pole_placement": _pole_placement, "bryson": _bryson}


def design_for(scenario, spec: PoleSpec = PoleSpec(), variant="corrected") -> Design:
    """The tuning method of the family ``variant`` (``ControllerFamily.tuning``: pole
    placement, :func:`design`, for corrected; Bryson's rule, :func:`design_lqr`, for lqr; a
    plug-in's callable) for a scenario's controller: its nominal model, believed actuation,
    fuzzy system and reference.  TuneError if the family cannot be tuned."""
    family = registry.get(variant, "--variant")
    if family.tuning is None:
        tunable = [n for n in registry.names() if registry.get(n).tuning is not None]
        raise TuneError(f"variant = {family.name!r}: "
                        + (family.tuning_note or f"the {family.name!r} family has no tuning method")
                        + "; use --variant " + " or --variant ".join(tunable))
    tuner = TUNERS[family.tuning] if isinstance(family.tuning, str) else family.tuning
    return tuner(scenario, spec)


def format_poles(poles) -> str:
    out = []
    for z in np.asarray(poles, dtype=complex):
        if abs(z.imag) < 1e-4 * max(1.0, abs(z)):        # split of a double pole by round-off
            out.append(f"{z.real:.4g}")
        else:
            out.append(f"{z.real:.4g}{z.imag:+.4g}j")
    return "[" + ", ".join(out) + "]"


def tune(scenario, spec: PoleSpec = PoleSpec(), variant="corrected"):
    """Gains for ``scenario``'s vehicle, as ``wipcas tune`` designs them: the scenario with its
    controller's gains replaced (nominal model, believed actuation, fuzzy system and reference
    kept).  ``spec``: the requested poles (corrected variant); ``variant``: ``"corrected"``
    (pole placement) or ``"lqr"`` (Bryson's rule).  Not verified by simulation here: run
    ``wipcas.simulate`` on the result (``wipcas tune`` does, and writes only what settles).

        import wipcas, wipcas.tune
        sc = wipcas.tune.tune(wipcas.load_scenario("vehicles/desktop"))
    """
    d = design_for(scenario, spec, variant)
    return tuned_scenario(scenario, d.gains, variant)
