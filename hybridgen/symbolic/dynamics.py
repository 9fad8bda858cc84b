"""Symbolic kinematics and dynamics on CasADi SX.

The ``pin`` wheel has no CasADi bindings, so this module re-implements, from a
:class:`hybridgen.robot.Robot`, the algorithms hybridgen needs in Pinocchio's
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
        c = np.asarray(com, dtype=float)
        Io = np.asarray(inertia_com, dtype=float) + mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        return cls(ca.SX(mass), ca.SX(mass * c), ca.SX(Io))

    def scaled(self, s) -> "BodyInertia":
        return BodyInertia(self.m * s, self.h * s, self.Io * s)

    def __add__(self, other: "BodyInertia") -> "BodyInertia":
        return BodyInertia(self.m + other.m, self.h + other.h, self.Io + other.Io)

    @classmethod
    def point_mass(cls, mass, p):
        """A point mass ``mass`` at position ``p`` (numeric 3-vector) of the frame."""
        p = np.asarray(p, dtype=float)
        return cls(mass, mass * ca.SX(p), mass * ca.SX(np.dot(p, p) * np.eye(3) - np.outer(p, p)))

    def times(self, w, v):
        """Force ``I * (w, v)``: ``f = m v - h x w``, ``n = Io w + h x v``."""
        f = self.m * v - ca.cross(self.h, w)
        n = ca.mtimes(self.Io, w) + ca.cross(self.h, v)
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
    """Symbolic kinematics and dynamics of a :class:`~hybridgen.robot.Robot`.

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
        acceleration (the drift terms of ``Jdot q'``), by one forward recursion::

            w_k = w_j + a_k qd_k                 alpha_k = alpha_j + (w_j x a_k) qd_k
            v_k = v_j + w_j x (p_k - p_j) [+ a_k qd_k]
            acc_k = acc_j + alpha_j x (p_k - p_j) + w_j x (v_k - v_j) [+ (w_j x a_k) qd_k]

        (``[...]`` for prismatic joints; ``j`` is the parent joint, world frame).
        """
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        Rf, pf = self.frame_placement(fid, q)
        n = self.nq
        zero3 = ca.SX.zeros(3)
        out = {"p": pf, "R": Rf, "Jlin": ca.SX.zeros(3, n), "Jang": ca.SX.zeros(3, n), "dR": [None] * n,
               "v": zero3, "w": zero3, "a": zero3, "alpha": zero3}
        if f.parentJoint == 0:
            return out
        world = self.joint_placements(q)
        axes = [ca.mtimes(world[k][0], ca.SX(j.axis)) for k, j in enumerate(self.joints)]
        w, v, acc, alpha = [None] * n, [None] * n, [None] * n, [None] * n
        for k in self._support(f.parentJoint):
            j = self.joints[k]
            pk = world[k][1]
            if j.parent == 0:
                wj, vj, accj, alj, pj = zero3, zero3, zero3, zero3, zero3
            else:
                kp = self._pos[j.parent]
                wj, vj, accj, alj, pj = w[kp], v[kp], acc[kp], alpha[kp], world[kp][1]
            r = pk - pj
            wa = ca.cross(wj, axes[k]) * qdot[k]
            if j.kind == "revolute":
                w[k] = wj + axes[k] * qdot[k]
                alpha[k] = alj + wa
                v[k] = vj + ca.cross(wj, r)
                acc[k] = accj + ca.cross(alj, r) + ca.cross(wj, v[k] - vj)
            else:
                w[k], alpha[k] = wj, alj
                v[k] = vj + ca.cross(wj, r) + axes[k] * qdot[k]
                acc[k] = accj + ca.cross(alj, r) + ca.cross(wj, v[k] - vj) + wa
        K = self._pos[f.parentJoint]
        rf = pf - world[K][1]
        out["w"], out["alpha"] = w[K], alpha[K]
        out["v"] = v[K] + ca.cross(w[K], rf)
        out["a"] = acc[K] + ca.cross(alpha[K], rf) + ca.cross(w[K], out["v"] - v[K])
        for k in self._support(f.parentJoint):
            if self.joints[k].kind == "revolute":
                out["Jlin"][:, k] = ca.cross(axes[k], pf - world[k][1])
                out["Jang"][:, k] = axes[k]
                out["dR"][k] = ca.mtimes(skew(axes[k]), Rf)
            else:
                out["Jlin"][:, k] = axes[k]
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
        vel, acc, frc = [None] * n, [None] * n, [None] * n
        a0 = (ca.SX.zeros(3), ca.SX(-self.gravity if gravity else np.zeros(3)))
        for k, j in enumerate(self.joints):
            R, p = T[k]
            if j.parent == 0:
                wl, vl = ca.SX.zeros(3), ca.SX.zeros(3)
                awl, avl = a0
            else:
                wl, vl = vel[self._pos[j.parent]]
                awl, avl = acc[self._pos[j.parent]]
            Sw, Sv = self._subspace(k)
            # actInv: child = R^T (parent), with translation
            w = ca.mtimes(R.T, wl) + Sw * v[k]
            vv = ca.mtimes(R.T, vl - ca.cross(p, wl)) + Sv * v[k]
            aw = ca.mtimes(R.T, awl) + Sw * a[k] + ca.cross(w, Sw * v[k])
            av = ca.mtimes(R.T, avl - ca.cross(p, awl)) + Sv * a[k] \
                + ca.cross(w, Sv * v[k]) + ca.cross(vv, Sw * v[k])
            vel[k], acc[k] = (w, vv), (aw, av)
            Y = inertias[k]
            n1, f1 = Y.times(aw, av)
            n2, f2 = Y.times(w, vv)
            # v x* (I v): n = w x n2 + v x f2, f = w x f2
            frc[k] = [n1 + ca.cross(w, n2) + ca.cross(vv, f2), f1 + ca.cross(w, f2)]
        tau = [None] * n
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
        return D

    def payload_inertia(self, frame, mass):
        """(joint position, BodyInertia) of a point mass at the origin of ``frame``."""
        fid = self.robot.frame_id(frame) if isinstance(frame, str) else int(frame)
        f = self.robot.model.frames[fid]
        if f.parentJoint == 0:
            return None, None
        return self._pos[f.parentJoint], BodyInertia.point_mass(mass, np.array(f.placement.translation))

