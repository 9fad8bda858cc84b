"""Impedance / admittance control (Hogan 1985) in the admittance form of force-control practice.

See ``docs/baselines.md`` section 4.  In every force direction (the constraint ``F(q)``,
``F > 0`` on the free side) a virtual point ``x_c`` -- the compliant set-point of ``F`` --
obeys the target mass-damper-spring, pushed by the measured contact force ``lam``::

    M_imp v_c' + D_imp v_c + K_imp (x_c - x_0) = lam,    x_c' = v_c,    x_0 = -lamd / K_imp

The spring's rest point ``x_0`` is the *set-point offset into the surface* ``delta =
lamd / K_imp``: at rest the force is ``K_imp (x_c - x_0)``, and ``lamd`` on a surface that
does not give way.  The state ``x = [x_c; v_c]`` is advanced by forward Euler at the
control period.  The inner loop tracks the compliant set-point in the force directions and
``z1d`` in the motion directions, with the measured contact force compensated::

    a_F = v_c' + (D_imp / M_imp) (v_c - F') + (K_imp / M_imp) (x_c - F)
    a1  = z1d'' - K1 e' - K2 e                                    (ctc's motion loop)
    u   = rnea(q, q', S^-1 [a1 - S1dot q'; a_F - Jdot q']) - J^T lam

(``F' = J q'``; one QR of ``S``, one Newton-Euler pass.)  With the inner-loop gains equal to
the target ratios, ``a_F = M_imp^-1 (lam - D_imp F' - K_imp (F - x_0))``: the robot's force
coordinate obeys the target impedance itself around ``x_0``.
"""

from __future__ import annotations

import casadi as ca

from hybridgen.symbolic.linalg import qr_solve
from .base import Law, register


@register
class Admittance(Law):
    """Admittance law: target ``M_imp, D_imp, K_imp`` around the set-point ``x_0 = -lamd / K_imp``."""

    name = "imp"

    def expressions(self):
        M, s = self.model, self.sym
        st = self.state()
        x_c, v_c = st["x_c"], st["v_c"]
        Mi, Di, Ki = s["M_imp"], s["D_imp"], s["K_imp"]
        x_0 = -s["lamd"] / Ki
        v_c_dot = (s["lam"] - Di * v_c - Ki * (x_c - x_0)) / Mi
        a_F = v_c_dot + Di / Mi * (v_c - M.Jqdot) + Ki / Mi * (x_c - M.F)
        a1 = self.motion_command("K1", "K2")
        rhs = ca.vertcat(a1 - M.S1dot_qdot, a_F - M.Jdot_qdot)
        qddot, rcond = qr_solve(M.S, rhs, return_rcond=True)
        u = M.torque(qddot, s["lam"])
        return {"u": u, "xdot": ca.vertcat(v_c, v_c_dot), "sigma": ca.SX.zeros(0, 1), "rcond": rcond}

    def init_expression(self):
        """``x_c(0) = F(q)``, ``v_c(0) = J q'``: the compliant set-point starts where the robot is."""
        M = self.model
        return ca.vertcat(M.F, M.Jqdot)
