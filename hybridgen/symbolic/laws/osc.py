"""Khatib operational-space hybrid control (1987), in the task's constraint frame.

See ``docs/baselines.md`` section 3.  The operational space is ``x = s(q) = [z1; F]`` with
Jacobian ``S`` and operational-space inertia ``Lambda = S^-T D S^-1``; its dynamics are
``Lambda x'' + mu + p = S^-T u + [0; lam]``.  Khatib's decoupling ``u = S^T (Lambda a* + mu
+ p) - J^T lamc`` with ``a* = [a1; 0]`` is, because ``S^T Lambda = D S^-1``::

    u = D S^-1 [a1 - S1dot q'; -Jdot q'] + c - J^T lamc  =  rnea(q, q', qddot*) - J^T lamc

so ``Lambda`` is never formed (one QR of ``S``, one Newton-Euler pass).  Commands:

* motion coordinates (PD with feed-forward): ``a1 = z1d'' - Kd_os e' - Kp_os e``;
* coordinates of type ``joint`` (the self-motion that fixes a redundant arm's posture) are
  the null space of the Cartesian operational space; they get null-space damping
  ``a1 = -Kn_os z1'`` (dynamically consistent: it does not accelerate the other coordinates);
* force (PI, force units): ``lamc = lamd + Kf_os (lamd - lam) + Ki_os xi``, ``xi' = lamd - lam``.

Nominal closed loop: ``e'' + Kd_os e' + Kp_os e = 0`` on every motion coordinate and
``lam = lamc``, whatever the force loop does (decoupling).
"""

from __future__ import annotations

import casadi as ca

from .base import ForcePILaw, register


def nullspace_rows(model) -> list[bool]:
    """True for the coordinates of type ``joint`` (the redundancy), False for the others."""
    return [c.type == "joint" for c in model.task.coordinates for _ in range(c.size)]


@register
class OperationalSpace(ForcePILaw):
    """Khatib operational-space hybrid law: ``u = rnea(q, q', S^-1 [a1 - S1dot q'; -Jdot q']) - J^T lamc``."""

    name = "osc"
    force_gains = ("Kf_os", "Ki_os")

    def expressions(self):
        M, s = self.model, self.sym
        a_task = self.motion_command("Kd_os", "Kp_os")
        a_null = -s["Kn_os"] * M.z1_dot
        a1 = ca.vertcat(*[a_null[i] if null else a_task[i] for i, null in enumerate(nullspace_rows(M))])
        lamc, xi_dot = self.force_pi()
        qddot, rcond = M.accel_from_task(a1)
        u = M.torque(qddot, lamc)
        return {"u": u, "xdot": xi_dot, "sigma": ca.SX.zeros(0, 1), "rcond": rcond}
