"""Symbolic kernels of the C wrapper's stages around every law (gravity, friction compensation).

The wrapper (``templates/api.c.j2``) applies the gains that are not law-kernel inputs
(:data:`hybridgen.interface.KERNEL_GAINS`): force filter, contact supervision, torque
saturation and friction compensation.  Two of them need the model; their kernels are
declared in :data:`hybridgen.interface.WRAPPER_KERNELS` and built here.
"""

from __future__ import annotations

import casadi as ca

from hybridgen import interface
from hybridgen.symbolic.linalg import qr_solve
from hybridgen.symbolic.plant import contact_geometry, friction_torque

__all__ = ["wrapper_expressions"]


def wrapper_expressions(model, name: str) -> tuple[dict, dict]:
    """Inputs and outputs of the wrapper kernel ``name`` (:data:`hybridgen.interface.WRAPPER_KERNELS`).

    ``grav``: the nominal gravity torques ``g(q)`` of the safe output.  ``fric``: the
    torque that cancels the surface friction of the plant model (:func:`friction_torque`)
    with coefficient ``mu_hat`` at the desired normal force ``|lamd|``, regularised below
    ``mu_slip_vel``: ``-Jp^T (-mu_hat |lamd| v_t / sqrt(|v_t|^2 + v_eps^2))``.  ``free``: the
    free-space control of the phase supervisor, ``u = D q'' + c - J^T fn`` with
    ``q'' = S^-1 [a1 - S1' q'; aF - J' q']``, the motion channels
    ``a1 = z1d'' - K1 (z1' - z1d') - K2 (z1 - z1d)`` and the normal channel
    ``aF = Fr'' - Kd_free (J q' - Fr') - Kp_free (F(q) - Fr)`` (docs/phases.md).
    """
    M = model
    ins, outs = interface.WRAPPER_KERNELS[name]
    if name == "grav":
        sym = {"q": M.q}
        out = [M.sym.gravity_torque(M.q)]
    elif name == "fric":
        sym = {"q": M.q, "qdot": M.qdot, "lamd": ca.SX.sym("lamd", M.m), "mu_hat": ca.SX.sym("mu_hat"),
               "mu_slip_vel": ca.SX.sym("mu_slip_vel")}
        out = [-friction_torque(contact_geometry(M), sym["lamd"], M.qdot, sym["mu_hat"], 0, sym["mu_slip_vel"])]
    elif name == "free":
        # the free-space control of the phase supervisor (docs/phases.md): computed torque in (z1, F)
        nz = M.n - M.m
        sym = {"q": M.q, "qdot": M.qdot, "Fr": ca.SX.sym("Fr", M.m),
               "Fr_dot": ca.SX.sym("Fr_dot", M.m), "Fr_ddot": ca.SX.sym("Fr_ddot", M.m),
               "Kp_free": ca.SX.sym("Kp_free"), "Kd_free": ca.SX.sym("Kd_free"), "fn": ca.SX.sym("fn", M.m)}
        sym.update({k: ca.SX.sym(k, nz) for k in ("z1d", "z1d_dot", "z1d_ddot") + interface.FREE_MOTION_GAINS})
        kv, kp = (sym[k] for k in interface.FREE_MOTION_GAINS)
        sym["a1"] = (sym["z1d_ddot"] - kv * (M.z1_dot - sym["z1d_dot"]) - kp * (M.s1 - sym["z1d"]))
        F_dot = ca.mtimes(M.J, M.qdot)
        aF = sym["Fr_ddot"] - sym["Kd_free"] * (F_dot - sym["Fr_dot"]) - sym["Kp_free"] * (M.F - sym["Fr"])
        rhs = ca.vertcat(sym["a1"] - M.S1dot_qdot, aF - M.Jdot_qdot)
        qddot, rcond = qr_solve(M.S, rhs, return_rcond=True)
        out = [M.torque(qddot, sym["fn"]), rcond, F_dot]
    else:
        raise KeyError(name)
    return {k: sym[k] for k in ins}, dict(zip(outs, out))
