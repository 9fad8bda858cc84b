"""Computed-torque hybrid law, paper eqs. (30), (31), (39).

Commanded motion (30), with ``m = I`` for ``Q1`` = first ``n - m`` columns of ``S^-1``::

    a = z1d'' - K1 (z1' - z1d') - K2 (z1 - z1d)                 (closed loop (34))

Force channel (31), two variants:

* ``ctc`` (measured velocity): ``u2 = -A lamd - Jdot q'``.  On the nominal model
  ``lam = lamd`` exactly at every instant.
* ``ctc_desired`` (the paper's form): ``u2 = -A lamd - Jdot(q, q') q'_d`` with the
  desired velocity ``q'_d = Q1 z1d'`` at the current configuration; then
  ``A (lam - lamd) = -Jdot (q' - q'_d)`` (35) and ``lam -> lamd`` as the motion error decays.

Torques (39), in the compact exact form derived in ``docs/derivation.md``::

    qddot* = S^-1 [a - S1dot q'; -Jdot q']
    u    = D qddot* + c - J^T lamd               (one Newton-Euler pass: rnea(q, q', qddot*))
           [+ J^T A^-1 (Jdot q' - Jdot q'_d)   for ctc_desired]

which equals ``u = c + D Q1 u1 + J^T A^-1 u2`` with ``u1`` from (30) and ``u2`` from (31).
"""

from __future__ import annotations

import casadi as ca

from hybridgen.symbolic.linalg import spd_solve
from .base import Law, register


@register
class ComputedTorque(Law):
    """Computed-torque hybrid law (30), (31), (39) with the measured-velocity force feed-forward."""
    name = "ctc"

    def command(self):
        """The commanded task acceleration (30): ``z1d'' - K1 e' - K2 e``."""
        return self.motion_command("K1", "K2")

    def expressions(self):
        M, s = self.model, self.sym
        qddot, rcond = M.accel_from_task(self.command())
        u = M.torque(qddot, s["lamd"])
        return {"u": u, "xdot": ca.SX.zeros(0, 1), "sigma": ca.SX.zeros(0, 1), "rcond": rcond}


@register
class ComputedTorqueDesired(ComputedTorque):
    """Computed-torque hybrid law with the paper's desired-velocity force feed-forward (31), (35)."""
    name = "ctc_desired"

    def expressions(self):
        M, s = self.model, self.sym
        # one QR of S for both qddot* and the desired velocity q'_d = Q1 z1d' = S^-1 [z1d'; 0]
        qddot, qdot_des, rcond = M.accel_from_task(self.command(), ca.vertcat(s["z1d_dot"], ca.SX.zeros(M.m)))
        w = M.Jdot_qdot - M.jdot_times(qdot_des)
        # J^T A^-1 w with A = J D^-1 J^T (LDL^T solves only)
        # ctc's torque (friction compensation included) plus the term: the graph holds ctc's outputs
        u = self.compensated(M.torque(qddot, s["lamd"])) + ca.mtimes(M.J.T, spd_solve(M.A, w))
        return {"u": u, "xdot": ca.SX.zeros(0, 1), "sigma": ca.SX.zeros(0, 1), "rcond": rcond, "compensated": True}
