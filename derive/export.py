"""Export of the derived and printed models to CasADi functions and C.

Every function has named inputs and outputs in the fixed orders

    x = [x, y, phi, theta, v, omega, theta_dot]
    u = [tau_l, tau_r]
    p = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]

and is written as ``generated/<name>.casadi`` (``Function.save``), its
descriptive block (:func:`header_lines`) appended.  The C in ``generated/c``
is written from these files by ``python -m wipcas.cgen`` (`make derive`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import sympy as sp

from . import energies as en
from . import euler_lagrange as el
from . import kinematics as kin
from . import printed as pr
from . import reduction as red
from . import sensors as sen
from . import subsystems as sub
from . import symbols as s
from .to_casadi import to_casadi

COMMAND = "make derive  (python -m derive --out generated)"

X_DOC = "x[7] = [x, y, phi, theta, v, omega, theta_dot]  (m, m, rad, rad, m/s, rad/s, rad/s)"
U_DOC = "u[2] = [tau_l, tau_r]  (N*m, wheel torques)"
P_DOC = ("p[10] = [m_p, m_c, m_w, J_w, J_phi, J_c, r, l, d, g]  "
         "(kg, kg, kg, kg*m^2, kg*m^2, kg*m^2, m, m, m, m/s^2)")
XDOT_DOC = ("xdot[7] = dx/dt, same order as x (the output of wip_plant*; wip_imu reads "
            "xdot[4:7] = [vdot, omegadot, theta_ddot] only)")
H_DOC = "h = height of the IMU above the axle on the pendulum axis (m, scalar)"
ARG_DOCS = {"x": X_DOC, "u": U_DOC, "p": P_DOC, "xdot": XDOT_DOC, "h": H_DOC}


@dataclass(frozen=True)
class Spec:
    name: str
    summary: str
    inputs: tuple[str, ...]
    outputs: tuple[tuple[str, str], ...]  # (name, doc)


def _sx_args():
    X = ca.SX.sym("x", 7)
    U = ca.SX.sym("u", 2)
    P = ca.SX.sym("p", 10)
    symmap = {sym: X[i] for i, sym in enumerate(s.X)}
    symmap.update({sym: U[i] for i, sym in enumerate(s.tau)})
    symmap.update({sym: P[i] for i, sym in enumerate(s.P)})
    return X, U, P, symmap


def _matrix_to_sx(mats, symmap):
    flat = [e for m in mats for e in m]
    out = to_casadi(flat, symmap)
    res, k = [], 0
    for m in mats:
        n = m.rows * m.cols
        block = ca.vertcat(*out[k:k + n]) if n > 1 else out[k]
        # sympy is row-major, CasADi column-major
        res.append(ca.reshape(block, m.cols, m.rows).T if n > 1 else block)
        k += n
    return res


def _xdot(sys):
    """State derivative from the subsystems (16)-(18) and the kinematics (13)."""
    tau_v = s.tau_l + s.tau_r          # (14)
    tau_w = -s.tau_l + s.tau_r         # (15)
    v_dot = sys["f_v"] + sys["g_v"] * tau_v
    w_dot = sys["f_omega"] + sys["g_omega"] * tau_w
    th_dd = sys["f_theta"] + sys["g_theta"] * tau_v
    return sp.Matrix([s.v * sp.cos(s.phi), s.v * sp.sin(s.phi), s.omega, s.thetad,
                      v_dot, w_dot, th_dd])


SUB_KEYS = ("f_omega", "g_omega", "f_v", "g_v", "f_theta", "g_theta")


@lru_cache(maxsize=None)
def _models():
    out = {}
    for actuation in el.ACTUATIONS:
        M, V, G, B, _, _ = red.reduced_matrices(actuation)
        out[actuation] = {"M": M, "V": V, "G": G, "B": B,
                          "sub": sub.derived_subsystems(actuation)}
    printed = {"M": pr.M, "V": pr.V, "G": pr.G, "B": pr.B,
               "sub": sub.printed_subsystems()}
    out["printed"] = printed
    return out


#: (model key, name suffix, what the functions compute), in export order
VARIANTS = (
    ("wheel", "", "the derived model (Lagrange-d'Alembert, eqs (12), (13), (16)-(18)), "
                  "wheel torques reacting on nothing (the paper's B-bar)"),
    ("printed", "_printed", "the paper's printed M-bar, V_m, G-bar, B-bar (Section 2.3), solved as (6)"),
    ("body", "_body", "the derived model (Lagrange-d'Alembert, eqs (12), (13), (16)-(18)), "
                      "motors with the stator on the chassis (reaction -(tau_l + tau_r) on theta)"),
)


def build_functions():
    """All exported CasADi functions with their specs, in a fixed order."""
    out = []
    for variant, suffix, src in VARIANTS:
        m = _models()[variant]
        X, U, P, symmap = _sx_args()
        (xdot,) = _matrix_to_sx([_xdot(m["sub"])], symmap)
        spec = Spec(f"wip_plant{suffix}", f"state derivative of {src}", ("x", "u", "p"),
                    (("xdot", "xdot[7] = dx/dt, same order as x"),))
        out.append((spec, ca.Function(spec.name, [X, U, P], [xdot], list(spec.inputs), ["xdot"])))

        X, U, P, symmap = _sx_args()
        Ms, Vs, Gs, Bs = _matrix_to_sx([m["M"], m["V"], m["G"], m["B"]], symmap)
        spec = Spec(f"wip_matrices{suffix}", f"reduced matrices of (6) for {src}", ("x", "p"),
                    (("M", "M[3x3], inertia matrix M-bar, rows/cols [v, omega, theta_dot]"),
                     ("Vm", "Vm[3x3], Coriolis/centripetal matrix V_m"),
                     ("G", "G[3], gravity vector G-bar"),
                     ("B", "B[3x2], input matrix B-bar (columns tau_l, tau_r)")))
        out.append((spec, ca.Function(spec.name, [X, P], [Ms, Vs, Gs, Bs], list(spec.inputs),
                                      [o for o, _ in spec.outputs])))

        X, U, P, symmap = _sx_args()
        subs = _matrix_to_sx([sp.Matrix([m["sub"][k]]) for k in SUB_KEYS], symmap)
        spec = Spec(f"wip_subsystems{suffix}",
                    f"subsystem terms of (16)-(18) for {src}: omega' = f_omega + g_omega*tau_omega, "
                    "v' = f_v + g_v*tau_v, theta'' = f_theta + g_theta*tau_v", ("x", "p"),
                    tuple((k, f"{k} (scalar)") for k in SUB_KEYS))
        out.append((spec, ca.Function(spec.name, [X, P], subs, list(spec.inputs), list(SUB_KEYS))))

    X, U, P, symmap = _sx_args()
    T = en.constrained(en.T).subs(s.J_v, s.J_v_of_J_phi)
    Ts, Us = _matrix_to_sx([sp.Matrix([T]), sp.Matrix([en.U])], symmap)
    spec = Spec("wip_energy", "kinetic energy T = T_w + T_c + T_p (7)-(9) and potential U (10)",
                ("x", "p"), (("T", "T (J)"), ("U", "U (J), zero upright")))
    out.append((spec, ca.Function(spec.name, [X, P], [Ts, Us], list(spec.inputs), ["T", "U"])))

    X, U, P, symmap = _sx_args()
    # the wheel-mounted encoders' rates (derive/sensors.py), which are the rolling rates
    (Rs,) = _matrix_to_sx([sen.encoders("wheel")], symmap)
    spec = Spec("wip_wheel_rates", "wheel spin rates under pure rolling (Section 2.3)", ("x", "p"),
                (("wheel_rates", "[theta_l', theta_r'] (rad/s)"),))
    out.append((spec, ca.Function(spec.name, [X, P], [Rs], list(spec.inputs), ["wheel_rates"])))
    out += sensor_functions()
    return out


#: (actuation, name suffix, what the encoder measures), in export order
ENCODERS = (
    ("wheel", "", "wheel-mounted motors (the paper's): the wheel's spin about the axle n, "
                  "theta_i' = v/r -+ omega d/(2r), equal to wip_wheel_rates"),
    ("body", "_body", "body-mounted motors (stator on the chassis): the wheel's spin relative "
                      "to the pitching body, theta_i' - theta'"),
)


def sensor_functions():
    """wip_encoders[_body](x, p) and wip_imu(x, xdot, p, h) (derive/sensors.py)."""
    out = []
    for actuation, suffix, what in ENCODERS:
        X, U, P, symmap = _sx_args()
        (Es,) = _matrix_to_sx([sen.encoders(actuation)], symmap)
        spec = Spec(f"wip_encoders{suffix}", f"rates the wheel encoders measure for {what}; "
                    "[left, right], positive rolling forward, theta' > 0 tilting forward", ("x", "p"),
                    (("encoder_rates", "encoder_rates[2] = [left, right] (rad/s)"),))
        out.append((spec, ca.Function(spec.name, [X, P], [Es], list(spec.inputs), ["encoder_rates"])))

    X, U, P, symmap = _sx_args()
    XD = ca.SX.sym("xdot", 7)
    H = ca.SX.sym("h")
    symmap.update({sym: XD[4 + i] for i, sym in enumerate(sen.ZDOT)})
    symmap[sen.h] = H
    Gs, As = _matrix_to_sx([sen.gyro(), sen.accel()], symmap)
    spec = Spec("wip_imu", "IMU on the pendulum axis at height h above the axle, in the body frame "
                "b = R_z(phi) R_y(theta) (x_b forward, y_b = the axle to the left, z_b along the "
                "pendulum, up at theta = 0); independent of the actuation (the accelerations come "
                "from xdot)", ("x", "xdot", "p", "h"),
                (("gyro", "gyro[3] = angular velocity of the body in b (rad/s)"),
                 ("accel", "accel[3] = specific force (inertial acceleration minus gravity) in b "
                           "(m/s^2), (0, 0, +g) at rest upright")))
    out.append((spec, ca.Function(spec.name, [X, XD, P, H], [Gs, As], list(spec.inputs),
                                  ["gyro", "accel"])))
    return out


def header_lines(spec: Spec):
    lines = [
        f"{spec.name}: {spec.summary}.",
        f"Generated by `{COMMAND}` from derive/ (Yue et al. 2015).  Do not edit.",
        f"SymPy {sp.__version__}, CasADi {ca.__version__}.",
        "Arguments, in order:",
    ]
    lines += [f"  {ARG_DOCS[a]}" for a in spec.inputs]
    lines.append("Results, in order:")
    lines += [f"  {doc}" for _, doc in spec.outputs]
    return lines


def write_all(outdir: Path):
    """Write the .casadi files; returns the written paths and the manifest entries."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    manifest = []
    for spec, f in build_functions():
        path = outdir / f"{spec.name}.casadi"
        f.save(str(path))
        # CasADi's serialisation must start the file; the descriptive block is
        # appended after it (Function.load ignores trailing text).
        with open(path, "a", encoding="ascii") as fh:
            fh.write("\n" + "".join(f"# {ln}\n" for ln in header_lines(spec)))
        written.append(path)
        manifest.append({
            "name": spec.name, "summary": spec.summary,
            "inputs": [{"name": n, "size": int(f.numel_in(i)), "doc": ARG_DOCS[n]}
                       for i, n in enumerate(spec.inputs)],
            "outputs": [{"name": n, "shape": list(f.size_out(i)), "doc": d}
                        for i, (n, d) in enumerate(spec.outputs)],
        })
    return written, manifest
