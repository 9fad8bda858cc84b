"""Symbolic kinematics and dynamics on CasADi SX.

The ``pin`` wheel has no CasADi bindings, so this module re-implements, from a
:class:`hybridgen.symbolic.robot.Robot`, the algorithms hybridgen needs in Pinocchio's
conventions (joint frames, spatial quantities in local frames):

* forward kinematics of joints and frames (:meth:`SymbolicModel.frame_placement`),
* frame Jacobians in the ``LOCAL_WORLD_ALIGNED`` convention (:meth:`frame_jacobian`),
* the recursive Newton-Euler algorithm (:meth:`rnea`), giving ``c(q, q') = nle`` and
  gravity, and the composite-rigid-body algorithm (:meth:`crba`) giving ``D(q)``.

Inertias can be overridden per body (scaled masses, payloads) for plant models
that differ from the controller's; parameters may be SX symbols.

Spatial algebra uses 3-vectors: a motion is ``(w, v)``, a force ``(n, f)``, an
inertia ``(m, h, Io)`` with ``h = m c`` (first moment) and ``Io`` the rotational
inertia about the frame origin.  No 6x6 matrices are formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hybridgen.symbolic import exact
from hybridgen.symbolic.linalg import snap as _snap

__all__ = ["SymbolicModel", "BodyInertia", "skew"]


def skew(a):
    """Skew-symmetric matrix of a 3-vector (SX or numpy)."""
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0))


@dataclass
class BodyInertia:
    """Spatial inertia ``(m, h = m c, Io)`` about the joint-frame origin (SX or numbers)."""

    m: object
    h: object
    Io: object

    @classmethod
    def from_com(cls, mass, com, inertia_com):
        """Spatial inertia of a body from its mass, centre of mass and rotational inertia about the com."""
        c = np.asarray(com, dtype=float)
        Io = np.asarray(inertia_com, dtype=float) + mass * (exact.dot(c, c) * np.eye(3) - np.outer(c, c))
        return cls(ca.SX(mass), ca.SX(mass * c), ca.SX(Io))

    def scaled(self, s) -> "BodyInertia":
        """The inertia with mass, first moment and rotational inertia multiplied by ``s`` (may be symbolic)."""
        return BodyInertia(self.m * s, self.h * s, self.Io * s)

    def __add__(self, other: "BodyInertia") -> "BodyInertia":
        return BodyInertia(self.m + other.m, self.h + other.h, self.Io + other.Io)

    @classmethod
    def point_mass(cls, mass, p):
        """A point mass ``mass`` at position ``p`` (numeric 3-vector) of the frame."""
        p = np.asarray(p, dtype=float)
        return cls(mass, mass * ca.SX(p), mass * ca.SX(exact.dot(p, p) * np.eye(3) - np.outer(p, p)))

    def times(self, w, v):
        """Force ``I * (w, v)``: ``f = m v - h x w``, ``n = Io w + h x v``."""
        f = self.m * v - ca.cross(self.h, w)
        n = ca.mtimes(self.Io, w) + ca.cross(self.h, v)
        return n, f

    def bias_force(self, w, aw, acl):
        """Body force ``I a + v x* (I v)`` from the angular velocity ``w``, angular acceleration ``aw``
        and classical acceleration ``acl`` of the frame origin (``acl = av + w x v`` for the
        spatial acceleration ``(aw, av)``)::

            f = m acl + aw x h + w x (w x h)
            n = Io aw + w x (Io w) + h x acl

        (the terms ``v x (m v)`` of ``v x* (I v)`` cancel, and a Jacobi identity merges the
        rest): the linear velocity is not needed, and it is about a fifth fewer operations
        than the two products ``I a``, ``I v`` and the cross products of ``v x*``.
        """
        f = self.m * acl + ca.cross(aw, self.h) + ca.cross(w, ca.cross(w, self.h))
        n = ca.mtimes(self.Io, aw) + ca.cross(w, ca.mtimes(self.Io, w)) + ca.cross(self.h, acl)
        return n, f

    def to_parent(self, R, p) -> "BodyInertia":
        """Express the inertia in the parent frame; ``(R, p)`` is the child placement in the parent."""
        Rh = ca.mtimes(R, self.h)
        Sp, SRh = skew(p), skew(Rh)
        Io = ca.mtimes(ca.mtimes(R, self.Io), R.T) - ca.mtimes(SRh, Sp) - ca.mtimes(Sp, SRh) \
            - self.m * ca.mtimes(Sp, Sp)
        return BodyInertia(self.m, Rh + self.m * p, Io)


def _axis_rotation(axis: np.ndarray, c, s):
    """Rotation about a unit axis with cos ``c`` and sin ``s``; exact zeros for aligned axes."""
    ax = [float(a) for a in axis]
    if ax == [1.0, 0.0, 0.0]:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if ax == [0.0, 1.0, 0.0]:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if ax == [0.0, 0.0, 1.0]:
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    K = ca.SX(skew(ca.DM(ax)))
    return ca.SX.eye(3) + s * K + (1 - c) * ca.mtimes(K, K)


class SymbolicModel:
    """Symbolic kinematics and dynamics of a :class:`~hybridgen.symbolic.robot.Robot`.

    All methods take SX (or numeric) arguments and return SX expressions; wrap them
    in ``casadi.Function`` to evaluate.  Joint order is the robot's ``joints`` order.
    """

    def __init__(self, robot):
        self.robot = robot
        self.nq = robot.nq
        self.joints = robot.joints
        # map pinocchio joint index -> position in our list
        self._pos = {j.index: k for k, j in enumerate(self.joints)}
        g = robot.model.gravity.linear
        self.gravity = np.array(g, dtype=float)
        self.inertias = [BodyInertia.from_com(j.mass, j.com, j.inertia) for j in self.joints]
        # identified terms of the model (Robot.with_identified): zero entries add nothing to the expressions
        n = self.nq
        self.armature = np.asarray(getattr(robot, "armature", np.zeros(n)), dtype=float)
        self.viscous = np.asarray(getattr(robot, "viscous", np.zeros(n)), dtype=float)
        self.coulomb = np.asarray(getattr(robot, "coulomb", np.zeros(n)), dtype=float)
        self.coulomb_vel = float(getattr(robot, "coulomb_vel", 0.05))

    def joint_friction(self, v):
        """The model's joint friction ``viscous q' + coulomb tanh(q' / coulomb_vel)`` (SX; zero terms omitted)."""
        tau = [ca.SX(0)] * self.nq
        for k in range(self.nq):
            if self.viscous[k] != 0:
                tau[k] = tau[k] + float(self.viscous[k]) * v[k]
            if self.coulomb[k] != 0:
                tau[k] = tau[k] + float(self.coulomb[k]) * ca.tanh(v[k] / self.coulomb_vel)
        return ca.vertcat(*tau)

    def joint_friction_slope(self, v):
        """``d tau_f / d q'`` of the model's joint friction, per joint (SX)."""
        cv = self.coulomb_vel
        return ca.vertcat(*[float(self.viscous[k]) + float(self.coulomb[k]) / cv * (1 - ca.tanh(v[k] / cv) ** 2)
                            for k in range(self.nq)])

    @property
    def has_friction(self) -> bool:
        """True when the model has joint friction terms."""
        return bool(np.any(self.viscous != 0) or np.any(self.coulomb != 0))

    # ------------------------------------------------------------------ kinematics
    def joint_transforms(self, q):
        """Placements ``(R, p)`` of each joint frame in its parent joint frame."""
        out = []
        for k, j in enumerate(self.joints):
            qk = q[k]
            Rm, pm = ca.SX(j.placement_R), ca.SX(j.placement_p)
            if j.kind == "revolute":
                RJ = _axis_rotation(j.axis, ca.cos(qk), ca.sin(qk))
                out.append((ca.mtimes(Rm, RJ), pm))
            else:
                out.append((Rm, pm + ca.mtimes(Rm, ca.SX(j.axis)) * qk))
        return out

    def joint_placements(self, q, transforms=None):
        """World placements ``(R, p)`` of every joint frame."""
        transforms = transforms or self.joint_transforms(q)
        world = []
        for k, j in enumerate(self.joints):
            R, p = transforms[k]
            if j.parent == 0:
                world.append((R, p))
            else:
                Rp, pp = world[self._pos[j.parent]]
                world.append((ca.mtimes(Rp, R), pp + ca.mtimes(Rp, p)))
        return world

    def frame_placement(self, frame, q):
        """World placement ``(R, p)`` of a frame (name or Pinocchio id) as SX."""
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        Rf = ca.SX(_snap(f.placement.rotation))
        pf = ca.SX(_snap(f.placement.translation))
        if f.parentJoint == 0:
            return Rf, pf
        R, p = self.joint_placements(q)[self._pos[f.parentJoint]]
        return ca.mtimes(R, Rf), p + ca.mtimes(R, pf)

    def _support(self, joint_index: int) -> list[int]:
        """Positions (in our joint list) of the joints supporting a Pinocchio joint, base first."""
        chain = []
        jid = joint_index
        while jid != 0:
            chain.append(self._pos[jid])
            jid = self.robot.model.parents[jid]
        return chain[::-1]

    def frame_jacobian(self, frame, q):
        """6 x n geometric Jacobian ``[linear; angular]`` of a frame, ``LOCAL_WORLD_ALIGNED``."""
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        _, pf = self.frame_placement(fid, q)
        world = self.joint_placements(q)
        Jac = ca.SX.zeros(6, self.nq)
        if f.parentJoint == 0:
            return Jac
        for k in self._support(f.parentJoint):
            R, p = world[k]
            a = ca.mtimes(R, ca.SX(self.joints[k].axis))
            if self.joints[k].kind == "revolute":
                Jac[0:3, k] = ca.cross(a, pf - p)
                Jac[3:6, k] = a
            else:
                Jac[0:3, k] = a
        return Jac

    def frame_motion(self, frame, q, qdot):
        """World-frame kinematics of a frame and its first and second derivatives at ``q'' = 0``.

        Returns a dict with ``p``, ``R`` (placement), ``Jlin``, ``Jang`` (the 6 x n
        geometric Jacobian, ``LOCAL_WORLD_ALIGNED``), ``dR`` (list over joints of
        ``dR/dq_k``, None where zero), ``v``, ``w`` (velocity) and ``a``, ``alpha``: the
        classical linear and the angular acceleration of the frame at zero joint
        acceleration (the drift terms of ``Jdot q'``).  With ``J_k`` the linear Jacobian
        column of joint ``k`` at the frame's origin, ``a_k`` its world axis and ``w_k`` the
        angular velocity of its body (``w_k = w_{k-1} + a_k qd_k`` for a revolute joint)::

            v = sum_k J_k qd_k          w = w_K
            a = sum_k (w_{k-1} + w_k) x (J_k qd_k)        alpha = sum_k w_{k-1} x a_k qd_k

        (``d/dt (a_k x r_k) qd_k`` with ``r_k' = w_{k-1} x r_k + sum_{j>=k} J_j qd_j``, a
        Jacobi identity and an exchange of the double sum; prismatic joints have
        ``w_k = w_{k-1}``).  No velocity or acceleration of the intermediate joint origins is
        formed: a few cross products per joint.  For the joint that carries the frame, the
        Jacobian column and ``dR/dq`` are a rotation times constants, so that a frame on
        that joint's axis (a tool flange) gives exact zeros.
        """
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        Rf, pf = self.frame_placement(fid, q)
        n = self.nq
        zero3 = ca.SX.zeros(3)
        out = {"p": pf, "R": Rf, "Jlin": ca.SX.zeros(3, n), "Jang": ca.SX.zeros(3, n), "dR": [None] * n,
               "v": zero3, "w": zero3, "a": zero3, "alpha": zero3}
        out["K"] = None
        if f.parentJoint == 0:
            return out
        world = self.joint_placements(q)
        w, v, acc, alpha = zero3, zero3, zero3, zero3
        K = out["K"] = self._pos[f.parentJoint]
        Rl = _snap(np.array(f.placement.rotation))
        pl = _snap(np.array(f.placement.translation))
        for k in self._support(f.parentJoint):
            j = self.joints[k]
            R, pk = world[k]
            axis = ca.mtimes(R, ca.SX(j.axis))
            if j.kind == "revolute":
                if k == K:
                    # the frame is fixed to this joint's body: a x (p_f - p_k) = R (axis x p_local)
                    # and a^ R_f = R (axis^ R_local), constant factors with their exact zeros
                    Jk = ca.mtimes(R, ca.SX(_snap(np.cross(j.axis, pl))))
                    out["dR"][k] = ca.mtimes(R, ca.SX(_snap(np.cross(j.axis, Rl, axisb=0, axisc=0))))
                else:
                    Jk = ca.cross(axis, pf - pk)
                    out["dR"][k] = ca.mtimes(skew(axis), Rf)
                out["Jang"][:, k] = axis
                uk = axis * qdot[k]
                w_next = w + uk
                alpha = alpha + ca.cross(w, uk)
            else:
                Jk = axis
                w_next = w
            out["Jlin"][:, k] = Jk
            jq = Jk * qdot[k]
            v = v + jq
            acc = acc + ca.cross(w + w_next, jq)
            w = w_next
        out["v"], out["w"], out["a"], out["alpha"] = v, w, acc, alpha
        return out

    # ------------------------------------------------------------------ dynamics
    def _subspace(self, k):
        a = ca.SX(self.joints[k].axis)
        z = ca.SX.zeros(3)
        return (a, z) if self.joints[k].kind == "revolute" else (z, a)

    def rnea(self, q, v, a, inertias=None, gravity=True):
        """Inverse dynamics ``tau = D(q) a + c(q, v)`` (recursive Newton-Euler).

        Parameters
        ----------
        q, v, a : SX or array (n)
        inertias : list of BodyInertia, optional
            Override of the body inertias (plant models with mismatch).
        gravity : bool
            Include gravity.
        """
        inertias = inertias or self.inertias
        n = self.nq
        T = self.joint_transforms(q)
        # forward pass in body coordinates: angular velocity, angular acceleration and the
        # classical acceleration of each joint-frame origin (no linear velocity is needed:
        # see BodyInertia.bias_force); gravity as an upward acceleration of the base
        vel, acc, frc = [None] * n, [None] * n, [None] * n
        z3 = ca.SX.zeros(3)
        g0 = ca.SX(-self.gravity if gravity else np.zeros(3))
        for k, j in enumerate(self.joints):
            R, p = T[k]
            if j.parent == 0:
                wl, awl, acll = z3, z3, g0
            else:
                kp = self._pos[j.parent]
                wl, (awl, acll) = vel[kp], acc[kp]
            Sw, Sv = self._subspace(k)
            wr = ca.mtimes(R.T, wl)
            w = wr + Sw * v[k]
            aw = ca.mtimes(R.T, awl) + Sw * a[k] + ca.cross(wr, Sw * v[k])
            acl = ca.mtimes(R.T, acll + ca.cross(awl, p) + ca.cross(wl, ca.cross(wl, p))) \
                + Sv * a[k] + 2 * ca.cross(wr, Sv * v[k])
            vel[k], acc[k] = w, (aw, acl)
            frc[k] = list(inertias[k].bias_force(w, aw, acl))
        tau = [None] * n
        fric = self.joint_friction(v) if self.has_friction else None
        for k in range(n - 1, -1, -1):
            j = self.joints[k]
            nk, fk = frc[k]
            Sw, Sv = self._subspace(k)
            tau[k] = ca.dot(Sw, nk) + ca.dot(Sv, fk)
            if j.parent != 0:
                R, p = T[k]
                fpar = ca.mtimes(R, fk)
                npar = ca.mtimes(R, nk) + ca.cross(p, fpar)
                kp = self._pos[j.parent]
                frc[kp][0] = frc[kp][0] + npar
                frc[kp][1] = frc[kp][1] + fpar
        for k in range(n):
            if self.armature[k] != 0:
                tau[k] = tau[k] + float(self.armature[k]) * a[k]
            if fric is not None:
                tau[k] = tau[k] + fric[k]
        return ca.vertcat(*tau)

    def nle(self, q, v, inertias=None):
        """``c(q, q')``: Coriolis, centrifugal and gravity torques (Pinocchio's ``nle``)."""
        return self.rnea(q, v, ca.SX.zeros(self.nq), inertias)

    def gravity_torque(self, q, inertias=None):
        """Generalised gravity ``g(q)``."""
        z = ca.SX.zeros(self.nq)
        return self.rnea(q, z, z, inertias)

    def crba(self, q, inertias=None):
        """Joint-space inertia ``D(q)`` (composite-rigid-body algorithm), symmetric n x n."""
        inertias = inertias or self.inertias
        n = self.nq
        T = self.joint_transforms(q)
        comp = list(inertias)
        for k in range(n - 1, -1, -1):
            j = self.joints[k]
            if j.parent != 0:
                kp = self._pos[j.parent]
                comp[kp] = comp[kp] + comp[k].to_parent(*T[k])
        D = ca.SX.zeros(n, n)
        for k in range(n):
            Sw, Sv = self._subspace(k)
            nk, fk = comp[k].times(Sw, Sv)
            D[k, k] = ca.dot(Sw, nk) + ca.dot(Sv, fk)
            jj = k
            while self.joints[jj].parent != 0:
                R, p = T[jj]
                fk = ca.mtimes(R, fk)
                nk = ca.mtimes(R, nk) + ca.cross(p, fk)
                jj = self._pos[self.joints[jj].parent]
                Sw2, Sv2 = self._subspace(jj)
                D[jj, k] = ca.dot(Sw2, nk) + ca.dot(Sv2, fk)
                D[k, jj] = D[jj, k]
        for k in range(n):
            if self.armature[k] != 0:
                D[k, k] = D[k, k] + float(self.armature[k])
        return D

    def payload_inertia(self, frame, mass):
        """(joint position, BodyInertia) of a point mass at the origin of ``frame``."""
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        if f.parentJoint == 0:
            return None, None
        return self._pos[f.parentJoint], BodyInertia.point_mass(mass, np.array(f.placement.translation))

