"""The simulation plant's symbolic model: constrained forward dynamics with model mismatch.

Its parameters are declared in :data:`hybridgen.interface.PLANT_PARAMS`; the kernel takes
``q, qdot, u, surface_shift`` and the :data:`~hybridgen.interface.PLANT_KERNEL_PARAMS`, in that order.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridgen.interface import PLANT_KERNEL_PARAMS, PLANT_LIN_OUTPUTS, PLANT_OUTPUTS, names, plant_param, size
from hybridgen.symbolic.linalg import ldl, ldl_solve, spd_solve

__all__ = ["plant_expressions", "joint_friction_slope", "surface_gradient"]


#: constraint types whose equation is a contact with a surface (one-sided when compliant)
CONTACT_TYPES = ("plane", "sphere", "cylinder")


def contact_geometry(model) -> list:
    """Per constraint equation: ``(contact, normal, Jp)`` as SX of q.

    ``contact`` says whether the equation is a surface contact (plane, sphere or cylinder),
    ``normal`` is the Cartesian gradient ``dF_i/dp`` of the equation at the tool point (it
    points to the free side), ``Jp`` the tool point's translational Jacobian ``dp/dq``
    (3 x n).  Other equations (axis, line, point, expressions) get ``None, None``.
    """
    from hybridgen.symbolic.constraint import FrameKinematics, FrameSymbols
    task, q = model.task, model.q
    kin, sym = FrameKinematics(task.robot, q, task.frame), FrameSymbols(task.robot, q, task.frame)
    rows = []
    for part in task.constraint.parts:
        if part.type not in CONTACT_TYPES:
            rows += [(False, None, None)] * part.m
            continue
        R, pq = kin.placement(part.frame)
        rows.append((True, surface_gradient(part, sym, R, pq), ca.jacobian(pq, q)))
    return rows


def surface_gradient(part, sym, R, p):
    """``dF/dp`` of the contact equation ``part`` at the frame placement ``(R, p)`` (SX).

    ``sym`` is a :class:`hybridgen.symbolic.constraint.FrameSymbols`: the equation is
    differentiated in its free placement symbols, then evaluated at ``(R, p)``; the gradient
    points to the free side.
    """
    Rs, ps = sym.placement(part.frame)
    return ca.substitute(ca.jacobian(part.expr(sym), ps).T, ca.vertcat(ca.vec(Rs), ps), ca.vertcat(ca.vec(R), p))


def friction_torque(rows, lam, qdot, mu, viscous, v_eps):
    """Generalised torque of surface friction at the tool point of every contact equation.

    ``f = -(mu |lam| v_t / sqrt(|v_t|^2 + v_eps^2) + viscous v_t)`` with the tangential
    slip velocity ``v_t = v - n (n . v)``, ``v = Jp q'`` and ``n`` the unit normal: Coulomb
    friction regularised below the slip velocity ``v_eps`` plus viscous friction; it acts
    through ``Jp^T``.  For stacked constraints every contact equation contributes its own.
    """
    tau = ca.SX.zeros(qdot.numel(), 1)
    for i, (contact, normal, Jp) in enumerate(rows):
        if not contact:
            continue
        nhat = normal / ca.norm_2(normal)
        v = ca.mtimes(Jp, qdot)
        vt = v - nhat * ca.dot(nhat, v)
        f = -(mu * ca.fabs(lam[i]) * vt / ca.sqrt(ca.dot(vt, vt) + v_eps ** 2) + viscous * vt)
        tau += ca.mtimes(Jp.T, f)
    return tau


def joint_friction_slope(qdot, viscous, coulomb, coulomb_vel):
    """``d tau_f / d q'`` of the joint friction, per joint.

    ``viscous + coulomb / coulomb_vel sech^2(q' / coulomb_vel)``.

    The diagonal ``B`` of the stiff part of the plant (docs/derivation.md section 12, the
    Rosenbrock plant step); works on CasADi SX and on numpy arrays alike.
    """
    th = ca.tanh(qdot / coulomb_vel) if isinstance(qdot, (ca.SX, ca.MX, ca.DM)) else np.tanh(qdot / coulomb_vel)
    return viscous + coulomb / coulomb_vel * (1 - th * th)


def plant_expressions(model, jacobian: bool = False) -> tuple[dict, dict]:
    """Forward dynamics of the arm on its surface, rigid or compliant, with model mismatch.

    Rigid (``contact_stiffness = 0``, the default): the KKT system with Baumgarte
    stabilisation, ``[D, -J^T; J, 0] [q''; lam] = [u - c - tau_f + tau_s; -Jdot q' -
    2 alpha J q' - beta^2 F]`` (two-sided: lam may be negative).

    Compliant (``contact_stiffness = k > 0``): ``D q'' = u - c - tau_f + J^T lam + tau_s``
    with a Kelvin-Voigt force per equation, ``lam_i = max(0, -k F_i - d F_i')`` while the
    tool penetrates a contact surface (``F_i < 0``) and 0 otherwise (one-sided: the tool
    can leave and come back); a non-contact equation (axis, line...) is a two-sided spring
    ``-k F_i - d F_i'``.  ``d`` is ``contact_damping``.

    The mass matrix is the controller model's (with its identified armature, if any) plus
    ``diag(armature)``; ``c`` holds the model's identified joint friction, if any.
    Link inertias are scaled by ``mass_scale``, a point ``payload`` (kg) sits at the task
    frame, contact surfaces are moved away from the tool by ``surface_shift`` (m; the
    residual of a contact equation, a distance for plane, sphere and cylinder, becomes
    ``F_i + surface_shift``), joint friction is ``tau_f = viscous q' + coulomb tanh(q' / coulomb_vel)`` and
    ``tau_s`` is the surface friction of :func:`friction_torque` (``surface_mu``,
    ``surface_viscous``, ``surface_slip_vel``); in the rigid model its magnitude uses the
    frictionless multiplier and the constraint force is then solved with it.

    With ``jacobian`` the outputs add ``W = G B``, minus the derivative of ``q''`` with
    respect to ``q'`` through the joint friction: ``B = diag(d tau_f / d q')``
    (:func:`joint_friction_slope`) and ``G`` the constrained inverse inertia, ``D^-1 - D^-1
    J^T A^-1 J D^-1`` (rigid) or ``D^-1`` (compliant).  Its eigenvalues are the rates of the
    plant's fast friction modes; the Rosenbrock plant step of ``<p>_simulate`` solves with
    ``I + gamma h W``; ``v_scale`` (``coulomb_vel``) scales its error tolerance.
    """
    M = model
    n = M.n
    q, qdot = M.q, M.qdot
    s = {"u": ca.SX.sym("u", n), "surface_shift": ca.SX.sym("surface_shift")}
    for k in PLANT_KERNEL_PARAMS:
        s[k] = ca.SX.sym(k, size(plant_param(k).shape, {"n": n}))
    sym = M.sym
    inertias = [I.scaled(s["mass_scale"][k]) for k, I in enumerate(sym.inertias)]
    k_pay, pay = sym.payload_inertia(M.task.frame, s["payload"])
    if k_pay is not None:
        inertias[k_pay] = inertias[k_pay] + pay
    D = sym.crba(q, inertias) + ca.diag(s["armature"])
    c = sym.nle(q, qdot, inertias)
    tau_f = s["viscous"] * qdot + s["coulomb"] * ca.tanh(qdot / s["coulomb_vel"])
    L, d = ldl(D)
    b = s["u"] - c - tau_f
    rows = contact_geometry(M)
    Fc = M.F + ca.vertcat(*[s["surface_shift"] if r[0] else 0 for r in rows])
    with_friction = any(r[0] for r in rows)

    def surface(lam):
        return friction_torque(rows, lam, qdot, s["surface_mu"], s["surface_viscous"], s["surface_slip_vel"])

    # rigid: KKT with Baumgarte; surface friction from the frictionless multiplier, then re-solved
    sol = ldl_solve(L, d, ca.horzcat(b, M.J.T))
    Dinv_b, DinvJT = sol[:, 0], sol[:, 1:]
    A = ca.mtimes(M.J, DinvJT)
    gamma = -M.Jdot_qdot - 2 * s["alpha"] * M.Jqdot - s["beta"] ** 2 * Fc
    lam_r = spd_solve(A, gamma - ca.mtimes(M.J, Dinv_b))
    if with_friction:
        Dinv_bs = Dinv_b + ldl_solve(L, d, surface(lam_r))
        lam_r = spd_solve(A, gamma - ca.mtimes(M.J, Dinv_bs))
    else:
        Dinv_bs = Dinv_b
    qddot_r = Dinv_bs + ca.mtimes(DinvJT, lam_r)
    # compliant: Kelvin-Voigt, one-sided on contact surfaces
    k, damp = s["contact_stiffness"], s["contact_damping"]
    spring = -k * Fc - damp * M.Jqdot
    lam_c = ca.vertcat(*[ca.if_else(Fc[i] < 0, ca.fmax(spring[i], 0), 0) if rows[i][0] else spring[i]
                         for i in range(M.m)])
    rhs_c = b + ca.mtimes(M.J.T, lam_c) + (surface(lam_c) if with_friction else 0)
    qddot_c = ldl_solve(L, d, rhs_c)
    compliant = k > 0
    qddot = ca.if_else(compliant, qddot_c, qddot_r)
    lam = ca.if_else(compliant, lam_c, lam_r)
    inputs = {"q": q, "qdot": qdot, "u": s["u"], "surface_shift": s["surface_shift"]}
    inputs.update({k: s[k] for k in PLANT_KERNEL_PARAMS})
    if not jacobian:
        return inputs, dict(zip(names(PLANT_OUTPUTS), (qddot, lam)))
    slope = joint_friction_slope(qdot, s["viscous"], s["coulomb"], s["coulomb_vel"])
    if sym.has_friction:  # the model's own (identified) joint friction is in c
        slope = slope + sym.joint_friction_slope(qdot)
    X = ldl_solve(L, d, ca.diag(slope))
    W_r = X - ca.mtimes(DinvJT, spd_solve(A, ca.mtimes(M.J, X)))
    W = ca.if_else(compliant, X, W_r)
    return inputs, dict(zip(names(PLANT_LIN_OUTPUTS), (qddot, lam, W, s["coulomb_vel"])))
