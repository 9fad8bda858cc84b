"""Raibert-Craig hybrid position/force control (1981), the model-light Jacobian-transpose form.

See ``docs/baselines.md`` section 2.  The constraint frame of the task splits the
directions into motion directions (the coordinates ``z1 = s1(q)``) and force directions
(the constraint ``F(q)``); ``S = [S1; J]`` maps joint rates to both, so a task-space
generalised force ``[w1; w2]`` is the joint torque ``S^T [w1; w2] = S1^T w1 + J^T w2``.

Motion loop (PD) and force loop (PI), with ``e = z1 - z1d``::

    w1   = -Kp_rc e - Kd_rc e'                                 (N or N m per coordinate)
    xi'  = lamd - lam                                          (state x = xi, m entries)
    lamc = lamd + Kf_rc (lamd - lam) + Ki_rc xi                (commanded force)
    u    = c(q, q') + S1^T w1 - J^T lamc         (gravity and velocity terms compensated)

No inertia and no solve: one Newton-Euler pass at zero acceleration (``nle``: gravity,
Coriolis, centrifugal, and an identified model's joint friction) and two transposed-Jacobian
products.  A model with identified armature (``[robot.identified]``) adds its torque at the desired
joint acceleration, ``diag(armature) S^-1 [z1d'' - S1dot q'; -Jdot q']``: the rotor inertia is
not the arm's and the Jacobian-transpose form cannot carry it.  ``rcond`` is still the QR estimate of ``S`` (the motion
directions are only defined where ``S`` is regular), from a factorisation without a
right-hand side.
"""

from __future__ import annotations

import casadi as ca

from hybridgen.symbolic.linalg import qr_solve
from .base import ForcePILaw, register


def rcond_of_S(model):
    """Reciprocal condition estimate of ``S`` (QR factorisation only)."""
    return qr_solve(model.S, ca.SX.zeros(model.n, 0), return_rcond=True)[1]


@register
class RaibertCraig(ForcePILaw):
    """Raibert-Craig hybrid law: ``u = c(q, q') + S1^T (-Kp_rc e - Kd_rc e') - J^T lamc`` (module docstring)."""

    name = "rc"
    force_gains = ("Kf_rc", "Ki_rc")

    def expressions(self):
        M, s = self.model, self.sym
        e, ed = self.tracking_error()
        w1 = -s["Kp_rc"] * e - s["Kd_rc"] * ed
        lamc, xi_dot = self.force_pi()
        u = M.c + ca.mtimes(M.S1.T, w1) - ca.mtimes(M.J.T, lamc)
        arm = M.sym.armature
        if any(a != 0 for a in arm):
            # an identified model's rotor inertia (issue 24): its torque at the desired acceleration
            qdd_d, rcond = M.accel_from_task(s["z1d_ddot"])
            u = u + ca.vertcat(*[float(a) * qdd_d[k] for k, a in enumerate(arm)])
            return {"u": u, "xdot": xi_dot, "sigma": ca.SX.zeros(0, 1), "rcond": rcond}
        return {"u": u, "xdot": xi_dot, "sigma": ca.SX.zeros(0, 1), "rcond": rcond_of_S(M)}
