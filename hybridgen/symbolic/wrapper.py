"""Symbolic kernels of the C wrapper's stages around the laws (the safe output, the free-space control).

The wrapper (``templates/api.c.j2``) applies the gains that are not law-kernel inputs
(:data:`hybridgen.interface.KERNEL_GAINS`): force filter, contact supervision and torque
saturation.  The safe output after a contact loss and the phase supervisor's free-space
control need the model; they run instead of a law (never beside it), and their kernels are
declared in :data:`hybridgen.interface.WRAPPER_KERNELS` and built here.  The friction
compensation is part of every law's kernel (:func:`hybridgen.symbolic.laws.base.friction_compensation`).
"""

from __future__ import annotations

import casadi as ca

from hybridgen import interface
from hybridgen.symbolic.linalg import qr_solve

__all__ = ["wrapper_expressions"]


def wrapper_expressions(model, name: str) -> tuple[dict, dict]:
    """Inputs and outputs of the wrapper kernel ``name`` (:data:`hybridgen.interface.WRAPPER_KERNELS`).

    ``grav``: the nominal gravity torques ``g(q)`` of the safe output.  ``free``: the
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
