"""The ``lqr`` family: a baseline that is not in the paper -- the planner (21) and an LQR
inner loop on the linearised derived model (the design is :mod:`wipcas.control.lqr`);
no adaptive state.  c = [nominal, LqrGains, K (2x4, row-major), N (3x2, row-major)]:
K and N are designed in Python from the nominal model and are runtime entries of c."""
from __future__ import annotations

import casadi as ca
import numpy as np

from wipcas.control import lqr
from wipcas.control.lqr import LqrGains
from wipcas.control.registry import ControllerFamily, extra_view, gains_view, register


def law(structure, t, y, a, ref, c):
    """The lqr variant: (tau, a_dot = [], diag)."""
    n = c.numel() if hasattr(c, "numel") else len(c)
    if n != structure.n_c:
        raise ValueError(f"controller parameter vector c: expected {structure.n_c} entries "
                         f"{structure.param_names()}, got {n}")
    c = c if hasattr(c, "numel") else ca.DM(np.asarray(c, dtype=float))
    view = gains_view(structure, c)
    g = {name: getattr(view, name) for name in structure.family.gain_names}
    km = extra_view(structure, c)
    K = ca.reshape(km[0:8], 4, 2).T
    N = ca.reshape(km[8:14], 2, 3).T
    tau, diag = lqr.law(t, y, ref, g, K, N)
    return tau, ca.DM.zeros(0, 1), diag


def design_matrices(controller) -> np.ndarray:
    """[K (row-major), N (row-major)] designed from the controller's nominal model."""
    K, N = lqr.design(controller.nominal.as_vector(), controller.actuation, controller.gains)
    return np.concatenate([K.ravel(), N.ravel()])


LQR = register(ControllerFamily(
    name="lqr",
    description="baseline (not in the paper): planner (21) + LQR inner loop on the linearised model",
    gains=LqrGains, default_gains=LqrGains.defaults, law=law,
    extra_names=lqr.K_NAMES + lqr.N_NAMES, extra_values=design_matrices,
    portable_gains=True,
    diagnostics=("x_e", "y_e", "phi_e", "v_c", "omega_c", "e_v", "e_omega", "v_c_dot",
                 "omega_c_dot", "theta_ref", "tau_v", "tau_omega"),
    figures=("fig5_xy", "fig6_errors", "fig7_velocities", "fig8_tilt", "fig9_fv_gv",
             "fig10_fw_gw", "fig_torques"),
    claims=("a", "b", "c", "fig5", "fig7"),
    deviations=lambda controller: ["variant 'lqr' is not the paper's controller"],
    tuning="bryson",
))
