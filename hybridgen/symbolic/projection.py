"""Task-specification projection operators and the decoupled dynamics (paper sec. 3).

:class:`TaskModel` holds, for one task, the symbols ``q, qdot`` and the SX
expressions every other layer builds on:

=============  ===================================================  =========
name           meaning                                              paper
=============  ===================================================  =========
``F``          constraint ``F(q)``                                  (4)
``J``          ``dF/dq``                                            (5)
``Jdot_qdot``    ``Jdot q' = d(J q')/dq q'`` (``jtimes``)             (23)
``D``, ``c``   inertia and ``c(q, q')`` (nle)                       (1)
``A``          ``J D^-1 J^T``                                       (15)
``Ptilde``     ``D^-1 J^T A^-1 J``                                  (9)
``P``          ``I - Ptilde``                                       (9)
``S``          ``[S1; J]``, ``S1 = ds1/dq``                         (19)
``Q1``         first ``n - m`` columns of ``S^-1`` (basis of ker J) (14)
``Q1inv``      ``(Q1^T D Q1)^-1 Q1^T D``                            (14)
``Q2``         ``D^-1 J^T A^-1``                                    (15)
``m``          ``S1 Q1`` (= I with this choice of Q1)               (19)
``S1dot_qdot``   ``S1dot q'``                                         (28)
=============  ===================================================  =========

and the decoupled dynamics (28), (29) in exact form (see ``docs/derivation.md``)::

    utilde = D^-1 (u - c),  u1 = Q1inv utilde,  u2 = J utilde
    z1'' = m u1 + (S1dot - S1 Q2 Jdot) q'        (28)
    A lam = -(u2 + Jdot q')                      (29)

``D^-1`` never appears as a matrix: products with it are LDL^T solves, and
``S^-1`` is a Householder QR solve (:mod:`hybridgen.symbolic.linalg`).
"""

from __future__ import annotations

import casadi as ca

from hybridgen.symbolic.constraint import FrameKinematics, FrameSymbols
from hybridgen.symbolic.coordinates import periodic_mask
from hybridgen.symbolic.dynamics import skew
from hybridgen.symbolic.linalg import qr_solve, spd_solve

__all__ = ["TaskModel"]


class TaskModel:
    """Symbolic model of a task: constraint, coordinates, dynamics and operators.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    """

    def __init__(self, task, derivatives: str = "chain"):
        if derivatives not in ("chain", "ad"):
            raise ValueError(f"derivatives must be 'chain' or 'ad', got {derivatives!r}")
        self.task = task
        n, m = task.n, task.m
        self.n, self.m, self.nz = n, m, n - m
        self.q = q = ca.SX.sym("q", n)
        self.qdot = qdot = ca.SX.sym("qdot", n)
        self.sym = task.robot.symbolic()
        if derivatives == "ad":
            # differentiate through the forward kinematics (reference formulation)
            kin = FrameKinematics(task.robot, q, task.frame)
            self.F = task.F(kin)
            self.s1 = task.s1(kin)
            self.J = ca.jacobian(self.F, q)
            self.S1 = ca.jacobian(self.s1, q)
            self.Jdot_qdot = ca.jtimes(ca.mtimes(self.J, qdot), q, qdot)
            self.S1dot_qdot = ca.jtimes(ca.mtimes(self.S1, qdot), q, qdot)
            self.Jqdot = ca.mtimes(self.J, qdot)
            self.z1_dot = ca.mtimes(self.S1, qdot)
        else:
            (self.F, self.J, self.Jdot_qdot, self.Jqdot, self.s1, self.S1, self.S1dot_qdot,
             self.z1_dot) = self._chain_rule(task)
        self.S = ca.vertcat(self.S1, self.J)
        #: per task coordinate: an angle on the circle (its motion error is wrapped to (-pi, pi])
        self.periodic = periodic_mask(task.coordinates, task.robot)
        self._cache = {}

    def _chain_rule(self, task):
        """``F, J, Jdot q', J q', s1, S1, S1dot q', S1 q'`` by the chain rule through the frames' kinematics.

        With ``X = [p_f; vec(R_f); ...; q]`` for the frames used, an expression ``E(X)``
        has ``dE/dq = E_X dX/dq``, ``E' = E_X X'`` and, at ``q'' = 0``,
        ``E'' = X'^T E_XX X' + E_X X''``, where ``dX/dq``, ``X'`` and ``X''`` come from the
        geometric recursion :meth:`hybridgen.symbolic.dynamics.SymbolicModel.frame_motion` (``E'``
        from the frame velocities costs a few operations; ``(E_X dX/dq) q'`` a row of
        products per coordinate).
        """
        q, qdot, n = self.q, self.qdot, self.n
        fk = FrameSymbols(task.robot, q, task.frame)
        F_sym, s1_sym = task.F(fk), task.s1(fk)
        frames = [(fk.placement(fr), self.sym.frame_motion(fr, q, qdot)) for fr in fk.frames]
        Xs, Xv, Xd = [], [], []
        for (Rs, ps), mo in frames:
            Xs += [ps, ca.vec(Rs)]
            Xv += [mo["p"], ca.vec(mo["R"])]
            Xd += [mo["v"], ca.vec(ca.mtimes(skew(mo["w"]), mo["R"]))]
        Xs, Xv, Xd = ca.vertcat(*Xs, q), ca.vertcat(*Xv, q), ca.vertcat(*Xd, qdot)
        V = ca.SX.sym("V", Xs.numel())
        out = []
        for E in (F_sym, s1_sym):
            E_X = ca.jacobian(E, Xs)
            H = ca.jtimes(ca.jtimes(E, Xs, V), Xs, V)
            val, EX, HV = ca.substitute([E, E_X, H], [Xs, V], [Xv, Xd])
            # the rotation block G = dE/dR of each frame enters through a single vector
            # g = sum_j R_j x G_j: G : (a^ R) = a . g for the derivative about an axis a, so
            # dE/dq_k = E_p J_k + a_k . g, E' = E_p v + w . g and the drift has alpha . g
            # (a row of products per joint instead of a 3 x 3 product per joint)
            dE, Ed, Edd = EX[:, 12 * len(frames):], ca.mtimes(EX[:, 12 * len(frames):], qdot), HV
            for f, ((Rs, ps), mo) in enumerate(frames):
                Ep, ER = EX[:, 12 * f:12 * f + 3], EX[:, 12 * f + 3:12 * f + 12]
                R, w = mo["R"], mo["w"]
                Rd = ca.mtimes(skew(w), R)
                rows_J, rows_d, rows_dd = [], [], []
                for r in range(E.numel()):
                    G = [ER[r, 3 * c:3 * c + 3].T for c in range(3)]
                    g = sum((ca.cross(R[:, c], G[c]) for c in range(3)), ca.SX.zeros(3))
                    g2 = sum((ca.cross(Rd[:, c], G[c]) for c in range(3)), ca.SX.zeros(3))
                    cols = []
                    for k in range(n):
                        d = ca.mtimes(Ep[r, :], mo["Jlin"][:, k])
                        if mo["dR"][k] is not None:
                            if k == mo["K"]:
                                d = d + ca.mtimes(ER[r, :], ca.vec(mo["dR"][k]))
                            else:
                                d = d + ca.dot(mo["Jang"][:, k], g)
                        cols.append(d)
                    rows_J.append(ca.horzcat(*cols))
                    rows_d.append(ca.mtimes(Ep[r, :], mo["v"]) + ca.dot(w, g))
                    rows_dd.append(ca.mtimes(Ep[r, :], mo["a"]) + ca.dot(mo["alpha"], g) + ca.dot(w, g2))
                dE = dE + ca.vertcat(*rows_J)
                Ed = Ed + ca.vertcat(*rows_d)
                Edd = Edd + ca.vertcat(*rows_dd)
            out += [val, dE, Edd, Ed]
        return tuple(out)

    # ------------------------------------------------------------------ lazily built pieces
    def _get(self, key, build):
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    @property
    def D(self):
        """Joint-space inertia matrix D(q) (CRBA)."""
        return self._get("D", lambda: self.sym.crba(self.q))

    @property
    def c(self):
        """Bias forces c(q, q') (Coriolis, centrifugal, gravity)."""
        return self._get("c", lambda: self.sym.nle(self.q, self.qdot))

    @property
    def DinvJT(self):
        """D^-1 J^T (LDL^T solves, no inverse formed)."""
        return self._get("DinvJT", lambda: spd_solve(self.D, self.J.T))

    @property
    def A(self):
        """A = J D^-1 J^T, the constraint-space inverse inertia."""
        return self._get("A", lambda: ca.mtimes(self.J, self.DinvJT))

    @property
    def Q2(self):
        """Q2 = D^-1 J^T A^-1 (9), the force-channel operator."""
        return self._get("Q2", lambda: spd_solve(self.A, self.DinvJT.T).T)

    @property
    def Ptilde(self):
        """Ptilde = Q2 J (10)."""
        return self._get("Ptilde", lambda: ca.mtimes(self.Q2, self.J))

    @property
    def P(self):
        """P = I - Ptilde (11), the projection onto admissible motions."""
        return self._get("P", lambda: ca.SX.eye(self.n) - self.Ptilde)

    @property
    def Q1(self):
        """First ``n - m`` columns of ``S^-1``: ``S^-1 [I; 0]``."""
        return self._get("Q1", lambda: qr_solve(self.S, ca.vertcat(ca.SX.eye(self.nz), ca.SX.zeros(self.m, self.nz))))

    @property
    def Q1inv(self):
        """The D-weighted left inverse of Q1, ``(Q1^T D Q1)^-1 Q1^T D`` (so ``Q1inv Q1 = I``)."""
        def build():
            DQ1 = ca.mtimes(self.D, self.Q1)
            return spd_solve(ca.mtimes(self.Q1.T, DQ1), DQ1.T)
        return self._get("Q1inv", build)

    @property
    def mq(self):
        """m(q) = S1 Q1 of the decoupled dynamics (28) (the identity for the task coordinates used here)."""
        return self._get("m", lambda: ca.mtimes(self.S1, self.Q1))

    # ------------------------------------------------------------------ control building blocks
    def accel_from_task(self, z1dd_cmd, extra=None):
        """Joint acceleration realising ``z1'' = z1dd_cmd`` and ``F'' = 0``.

        ``qddot = S^-1 [z1dd_cmd - S1dot q'; -Jdot q']``; returns ``(qddot, rcond)`` where
        ``rcond`` estimates the reciprocal condition number of ``S``.  With ``extra``
        (n x k), returns ``(qddot, S^-1 extra, rcond)`` from the same QR factorisation.
        """
        rhs = ca.vertcat(z1dd_cmd - self.S1dot_qdot, -self.Jdot_qdot)
        if extra is None:
            return qr_solve(self.S, rhs, return_rcond=True)
        X, rcond = qr_solve(self.S, ca.horzcat(rhs, extra), return_rcond=True)
        return X[:, 0], X[:, 1:], rcond

    def torque(self, qddot, lam_cmd):
        """``u = D qddot + c - J^T lam_cmd`` with one Newton-Euler pass (no D matrix)."""
        return self.sym.rnea(self.q, self.qdot, qddot) - ca.mtimes(self.J.T, lam_cmd)

    def jdot_times(self, w):
        """``Jdot(q, q') w`` for a vector ``w`` (bilinear, via ``jtimes`` on a free symbol)."""
        x = ca.SX.sym("w_free", self.n)
        e = ca.jtimes(ca.mtimes(self.J, x), self.q, self.qdot)
        return ca.substitute(e, x, w)

    # ------------------------------------------------------------------ decoupled dynamics
    def decoupled(self, u):
        """Exact (28), (29): returns ``(z1dd, lam, qddot, u1, u2)`` for torques ``u``."""
        ut = spd_solve(self.D, u - self.c)
        u1 = ca.mtimes(self.Q1inv, ut)
        u2 = ca.mtimes(self.J, ut)
        Q2Jd = ca.mtimes(self.Q2, self.Jdot_qdot)
        z1dd = ca.mtimes(self.mq, u1) + self.S1dot_qdot - ca.mtimes(self.S1, Q2Jd)
        lam = -spd_solve(self.A, u2 + self.Jdot_qdot)
        qddot = ca.mtimes(self.Q1, u1) - Q2Jd
        return z1dd, lam, qddot, u1, u2

    def operators(self) -> dict:
        """Named CasADi Functions of every operator (analysis and tests; not generated as C)."""
        q, qdot = self.q, self.qdot
        u = ca.SX.sym("u", self.n)
        z1dd, lam, qddot, u1, u2 = self.decoupled(u)
        fq = {"F": self.F, "J": self.J, "A": self.A, "Ptilde": self.Ptilde, "P": self.P, "Q1": self.Q1,
              "Q1inv": self.Q1inv, "Q2": self.Q2, "m": self.mq, "S": self.S, "S1": self.S1, "D": self.D,
              "s": ca.vertcat(self.s1, self.F), "Q": ca.horzcat(self.Q1, self.Q2),
              "Qinv": ca.vertcat(self.Q1inv, self.J)}
        out = {k: ca.Function(k, [q], [v], ["q"], [k]) for k, v in fq.items()}
        out["Jdot_qdot"] = ca.Function("Jdot_qdot", [q, qdot], [self.Jdot_qdot], ["q", "qdot"], ["Jdot_qdot"])
        out["S1dot_qdot"] = ca.Function("S1dot_qdot", [q, qdot], [self.S1dot_qdot], ["q", "qdot"], ["S1dot_qdot"])
        out["c"] = ca.Function("c", [q, qdot], [self.c], ["q", "qdot"], ["c"])
        out["decoupled"] = ca.Function("decoupled", [q, qdot, u], [z1dd, lam, qddot, u1, u2],
                                       ["q", "qdot", "u"], ["z1dd", "lam", "qddot", "u1", "u2"])
        return out
