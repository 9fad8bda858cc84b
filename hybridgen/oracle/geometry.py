"""Numeric geometry of a task (numpy + Pinocchio): frames, constraint and coordinate terms, dynamics.

What the generated C computes before any law, with plain numerics and without CasADi:
the constraint ``F``, its Jacobian ``J`` and drift ``Jdot q'``, the task coordinates
``s1``, ``S1`` and ``S1dot q'`` (a :class:`Geometry`), the references and the joint-space
dynamics.  It is what most users would write by hand:

* frame placements, frame Jacobians (``LOCAL_WORLD_ALIGNED``) and the frame's classical
  acceleration at zero joint acceleration come from Pinocchio;
* ``F`` and ``s1`` are evaluated with explicit formulas for the geometric types, and
  with the second-order jets of :mod:`hybridgen.oracle.jets` for angles and user
  expressions;
* the dynamics are ``pin.rnea`` / ``pin.crba``.

:class:`TaskGeometry` holds a task's terms; :meth:`TaskGeometry.evaluate` gives an
:class:`Evaluation` at one state, which the laws of :mod:`hybridgen.oracle.laws` read.

Notes
-----
``Jdot(q, q') w`` for ``w != q'`` (needed by ``ctc_desired``) is the symmetric bilinear
Hessian form of ``F``; it is obtained from drifts at three velocities by polarisation,
``H(a, b) = (H(a + b, a + b) - H(a, a) - H(b, b)) / 2``, where ``H(v, v) = Jdot(q, v) v``.

The module reads the public, already normalised parameters of the task's constraint and
coordinate objects and dispatches on their public ``type`` (the task-file type), so that
it imports neither CasADi nor the CasADi-based modules of hybridgen.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from hybridgen.oracle.jets import Jet, Vec, atan2, compile_scalar, jet_rows, sqrt, time_env

__all__ = ["Geometry", "TaskGeometry", "Evaluation"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


# ============================================================================ frames
def _skew(a):
    """``[a]x``, the matrix of ``b -> a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _cross(a, b):
    """``a x b`` for 3-vectors (``numpy.cross`` has a large per-call overhead)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class _Frame:
    """Numeric kinematics of one frame at ``(q, v)``: placement, Jacobian, velocity, drift.

    ``Jv, Jw`` (3 x n) are the linear and angular rows of the ``LOCAL_WORLD_ALIGNED``
    Jacobian; ``pd, w`` the linear and angular velocity; ``pdd, wd`` the classical
    acceleration at zero joint acceleration.
    """

    __slots__ = ("R", "p", "Jv", "Jw", "pd", "w", "pdd", "wd", "_cols")

    def __init__(self, R, p, Jv, Jw, pd, w, pdd, wd):
        self.R, self.p, self.Jv, self.Jw = R, p, Jv, Jw
        self.pd, self.w, self.pdd, self.wd = pd, w, pdd, wd
        self._cols = {}

    def with_velocity(self, v, pdd, wd):
        """Same placement and Jacobian, other velocity ``v`` (joint space) and drift."""
        return _Frame(self.R, self.p, self.Jv, self.Jw, self.Jv @ v, self.Jw @ v, pdd, wd)

    def column(self, j):
        """Derivatives of ``R[:, j]``: gradient (3 x n), first and second time derivative.

        ``dR/dq_k = [Jw_k]x R``, ``R' = [w]x R`` and ``R'' = [wd]x R + [w]x R'`` at ``q'' = 0``.
        """
        if j not in self._cols:
            c = self.R[:, j]
            d1 = _cross(self.w, c)
            self._cols[j] = (-_skew(c) @ self.Jw, d1, _cross(self.wd, c) + _cross(self.w, d1))
        return self._cols[j]

    def linear_jet(self, e, c):
        """Jet of ``e . (p - c)``."""
        return Jet(e @ (self.p - c), e @ self.Jv, e @ self.pd, e @ self.pdd)

    def p_jet(self, i):
        return Jet(self.p[i], self.Jv[i], self.pd[i], self.pdd[i])

    def r_jet(self, i, j):
        g, d1, d2 = self.column(j)
        return Jet(self.R[i, j], g[i], d1[i], d2[i])


class _Env(Mapping):
    """Names of user expressions (``x y z p r00..r22 q q0..``) as jets, built lazily."""

    def __init__(self, frame, q, qdot, eye):
        self.frame, self.q, self.qdot, self.eye = frame, q, qdot, eye
        self._cache = {}

    def __getitem__(self, name):
        c = self._cache.get(name)
        if c is not None:
            return c
        n = self.q.size
        if name in ("x", "y", "z"):
            c = self.frame.p_jet("xyz".index(name))
        elif name == "p":
            c = Vec(3, lambda i: self["xyz"[i]])
        elif name == "q":
            c = Vec(n, lambda i: self[f"q{i}"])
        elif len(name) == 3 and name[0] == "r" and name[1] in "012" and name[2] in "012":
            c = self.frame.r_jet(int(name[1]), int(name[2]))
        elif name in _joint_names(n):
            k = int(name[1:])
            c = Jet(self.q[k], self.eye[k], self.qdot[k], 0.0)
        else:
            raise KeyError(name)
        self._cache[name] = c
        return c

    def __iter__(self):
        return iter(("x", "y", "z", "p", "q") + _ROTATION_NAMES + _joint_names(self.q.size))

    def __len__(self):
        return 14 + self.q.size

    def __call__(self, name):
        return self[name]

    def linear(self, e, c):
        """Jet of ``e . (p - c)`` on the frame."""
        return self.frame.linear_jet(e, c)


_ROTATION_NAMES = tuple(f"r{i}{j}" for i in range(3) for j in range(3))


def _joint_names(n):
    return tuple(f"q{k}" for k in range(n))


# ============================================================================ F and s1 terms
# Each evaluator is ``fn(frames, q, qdot) -> (value (k,), gradient (k, n), d2 (k,))`` where
# ``frames`` maps frame names to :class:`_Frame` and ``d2`` is the second time derivative
# at zero joint acceleration (``Jdot q'`` for constraints, ``S1dot q'`` for coordinates).
def _linear_in_p(E, p0):
    """``E (p - p0)`` for a (k x 3) matrix ``E``."""
    def fn(fr, q, qdot):
        return E @ (fr.p - p0), E @ fr.Jv, E @ fr.pdd
    return fn


def _quadratic(P, c, r, sign):
    """``sign (|P (p - c)|^2 - r^2) / (2 r)`` with ``P`` a projector (sphere, cylinder)."""
    def fn(fr, q, qdot):
        d = P @ (fr.p - c)
        dd = P @ fr.pd
        f = (d @ d - r * r) / (2.0 * r)
        return (np.array([sign * f]), (sign / r) * (d @ fr.Jv)[None, :],
                np.array([sign * (d @ fr.pdd + dd @ dd) / r]))
    return fn


def _axis(a, E):
    """``E (R a)`` (axis alignment)."""
    def fn(fr, q, qdot):
        aw = fr.R @ a
        awd = _cross(fr.w, aw)
        awdd = _cross(fr.wd, aw) + _cross(fr.w, awd)
        return E @ aw, E @ (-_skew(aw) @ fr.Jw), E @ awdd
    return fn


def _joint(k, n):
    e = np.zeros((1, n))
    e[0, k] = 1.0

    def fn(fr, q, qdot):
        return np.array([q[k]]), e, np.zeros(1)
    return fn


def _jets(makers, eye):
    """Evaluator from functions ``maker(env) -> jet or float``, one per row."""
    n = eye.shape[0]

    def fn(fr, q, qdot):
        env = _Env(fr, q, qdot, eye)
        return jet_rows([mk(env) for mk in makers], n)
    return fn


def _orientation(angle):
    if angle == "yaw":
        return lambda env: atan2(env("r10"), env("r00"))
    if angle == "pitch":
        return lambda env: atan2(-env("r20"), sqrt(env("r00") * env("r00") + env("r10") * env("r10")))
    if angle == "roll":
        return lambda env: atan2(env("r21"), env("r22"))
    raise NotImplementedError(f"orientation angle {angle!r} is not supported")


def _sphere_angle(c, angle):
    ex, ey, ez = np.eye(3)
    if angle == "azimuth":
        def mk(env):
            return atan2(env.linear(ey, c), env.linear(ex, c))
    elif angle == "elevation":
        def mk(env):
            dx, dy = env.linear(ex, c), env.linear(ey, c)
            return atan2(env.linear(ez, c), sqrt(dx * dx + dy * dy))
    else:
        raise NotImplementedError(f"sphere angle {angle!r} is not supported")
    return mk


def _cylinder_angle(c, e1, e2):
    def mk(env):
        return atan2(env.linear(e2, c), env.linear(e1, c))
    return mk


def _inside_sign(inside):
    return -1.0 if inside else 1.0


#: Constraint ``type`` -> evaluator maker, from the public, normalised parameters of the object.
_CONSTRAINT_TERMS = {
    "plane": lambda c, eye: _linear_in_p(np.asarray(c.n, float)[None, :], np.asarray(c.p0, float)),
    "line": lambda c, eye: _linear_in_p(np.array(c.basis, dtype=float), np.asarray(c.p0, float)),
    "point": lambda c, eye: _linear_in_p(np.eye(3), np.asarray(c.p0, float)),
    "sphere": lambda c, eye: _quadratic(np.eye(3), np.asarray(c.c, float), float(c.r), _inside_sign(c.inside)),
    "cylinder": lambda c, eye: _quadratic(np.eye(3) - np.outer(c.a, c.a), np.asarray(c.c, float), float(c.r),
                                          _inside_sign(c.inside)),
    "axis": lambda c, eye: _axis(np.asarray(c.a, float), np.array(c.basis, dtype=float)),
    "expression": lambda c, eye: _jets([compile_scalar(e, f"constraint expression {k}")
                                        for k, e in enumerate(c.expressions)], eye),
}


def _cylinder_coordinate(c, eye):
    a, center = np.asarray(c.a, float), np.asarray(c.c, float)
    if c.which == "height":
        return _linear_in_p(a[None, :], center)
    e1, e2 = (np.asarray(e, float) for e in c.basis)
    return _jets([_cylinder_angle(center, e1, e2)], eye)


#: Coordinate ``type`` -> evaluator maker ``(coordinate, joint names, eye)``.
_COORDINATE_TERMS = {
    "position": lambda c, names, eye: _linear_in_p(np.asarray(c.d, float)[None, :], np.asarray(c.o, float)),
    "orientation": lambda c, names, eye: _jets([_orientation(c.angle)], eye),
    "sphere": lambda c, names, eye: _jets([_sphere_angle(np.asarray(c.c, float), c.angle)], eye),
    "cylinder": lambda c, names, eye: _cylinder_coordinate(c, eye),
    "joint": lambda c, names, eye: _joint(c.index(names), eye.shape[0]),
    "expression": lambda c, names, eye: _jets([compile_scalar(c.expression, "coordinate expression")], eye),
}


def _constraint_term(part, eye):
    kind = getattr(part, "type", None)
    if kind not in _CONSTRAINT_TERMS:
        raise NotImplementedError(f"oracle: constraint type {kind!r} ({type(part).__name__}) is not "
                                  f"supported (supported: {', '.join(_CONSTRAINT_TERMS)})")
    return _CONSTRAINT_TERMS[kind](part, eye)


def _coordinate_term(coord, robot, eye):
    kind = getattr(coord, "type", None)
    if kind not in _COORDINATE_TERMS:
        raise NotImplementedError(f"oracle: coordinate type {kind!r} ({type(coord).__name__}) is not "
                                  f"supported (supported: {', '.join(_COORDINATE_TERMS)})")
    return _COORDINATE_TERMS[kind](coord, robot.joint_names, eye)


# ============================================================================ the geometry of a task
@dataclass
class Geometry:
    """Constraint and coordinate terms at a state ``(q, q')``.

    Attributes
    ----------
    F : ndarray (m,)
        Constraint ``F(q)``.
    J : ndarray (m, n)
        ``dF/dq``.
    Jdot_qdot : ndarray (m,)
        ``Jdot q'`` (second time derivative of ``F`` at ``q'' = 0``).
    s1 : ndarray (nz,)
        Task coordinates ``s1(q)``.
    S1 : ndarray (nz, n)
        ``ds1/dq``.
    S1dot_qdot : ndarray (nz,)
        ``S1dot q'``.
    """

    F: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray
    s1: np.ndarray
    S1: np.ndarray
    S1dot_qdot: np.ndarray

    @cached_property
    def S(self) -> np.ndarray:
        """``S = [S1; J]`` (n x n), formed once."""
        return np.vstack([self.S1, self.J])


class TaskGeometry:
    """Numeric (numpy + Pinocchio) kinematics, geometry, references and dynamics of a task.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
        The task; its robot's Pinocchio model, constraint parts, coordinates, frame and
        reference expressions are used.  One Pinocchio ``Data`` is allocated and reused,
        so an instance is not thread-safe.

    Raises
    ------
    NotImplementedError
        If the task uses a constraint, coordinate or expression construct that the
        oracle does not support.

    Notes
    -----
    All methods take hybridgen coordinates (one per degree of freedom, angles for
    continuous joints) in hybridgen's joint order.
    """

    def __init__(self, task):
        self.task = task
        robot = task.robot
        self.robot = robot
        self.model = model = robot.model
        self.data = model.createData()
        self.n, self.m, self.nz = task.n, task.m, task.nz
        n = self.n
        self._eye = np.eye(n)
        self._iv = np.array([model.joints[j.index].idx_v for j in robot.joints], dtype=int)
        lin = [(model.joints[j.index].idx_q, k) for k, j in enumerate(robot.joints) if not j.continuous]
        cont = [(model.joints[j.index].idx_q, k) for k, j in enumerate(robot.joints) if j.continuous]
        self._iq_lin = np.array([a for a, _ in lin], dtype=int)
        self._k_lin = np.array([b for _, b in lin], dtype=int)
        self._iq_cont = np.array([a for a, _ in cont], dtype=int)
        self._k_cont = np.array([b for _, b in cont], dtype=int)
        self._zero_v = np.zeros(model.nv)

        self._constraints = [((p.frame or task.frame), _constraint_term(p, self._eye)) for p in task.constraint.parts]
        self._coordinates = [((c.frame or task.frame), _coordinate_term(c, robot, self._eye))
                             for c in task.coordinates]
        names = [f for f, _ in self._constraints + self._coordinates]
        self._frames = {f: robot.frame_id(f) for f in dict.fromkeys(names)}
        self._z1d = [compile_scalar(e, f"reference.z1d[{k}]") for k, e in enumerate(task.z1d)]
        self._lamd = [compile_scalar(e, f"reference.lamd[{k}]") for k, e in enumerate(task.lamd)]
        #: True for the rows of ``s1`` that are joint-type (self-motion) coordinates.
        self.joint_coordinates = np.array([c.type == "joint" for c in task.coordinates for _ in range(c.size)],
                                          dtype=bool)
        #: True for the rows of ``s1`` that are angles on the whole circle (error wrapped to (-pi, pi]).
        self.periodic = np.array([bool(c.periodic_for(robot)) for c in task.coordinates for _ in range(c.size)],
                                 dtype=bool)

    def motion_error(self, s1, z1d) -> np.ndarray:
        """``s1 - z1d`` with the angles' entries taken on the circle, in (-pi, pi].

        Parameters
        ----------
        s1, z1d : array_like (nz,)
            The coordinates and their reference (an angle's reference may lie anywhere on the real line).

        Returns
        -------
        numpy.ndarray (nz,)
            The motion error; an angle's entry is the argument of ``exp(i (s1 - z1d))``.
        """
        e = np.asarray(s1, dtype=float).reshape(-1) - np.asarray(z1d, dtype=float).reshape(-1)
        return np.where(self.periodic, np.angle(np.exp(1j * e)), e)

    # ------------------------------------------------------------------ conversions
    def pin_q(self, q) -> np.ndarray:
        """Pinocchio configuration of hybridgen coordinates ``q``."""
        q = np.asarray(q, dtype=float).reshape(-1)
        out = np.zeros(self.model.nq)
        out[self._iq_lin] = q[self._k_lin]
        if self._k_cont.size:
            out[self._iq_cont] = np.cos(q[self._k_cont])
            out[self._iq_cont + 1] = np.sin(q[self._k_cont])
        return out

    def pin_v(self, v) -> np.ndarray:
        """Pinocchio velocity (or acceleration) vector of hybridgen joint rates ``v``."""
        out = np.zeros(self.model.nv)
        out[self._iv] = np.asarray(v, dtype=float).reshape(-1)
        return out

    # ------------------------------------------------------------------ kinematics
    def _kinematics(self, pq, pv):
        """Frames at ``(q, v)``: placement, Jacobian, velocity and drift (one FK pass)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, pq, pv, self._zero_v)
        pin.computeJointJacobians(model, data)  # uses the placements of the FK pass above
        pin.updateFramePlacements(model, data)
        v = pv[self._iv]
        out = {}
        for name, fid in self._frames.items():
            M = data.oMf[fid]
            J6 = pin.getFrameJacobian(model, data, fid, _LWA)[:, self._iv]
            a = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
            Jv, Jw = J6[:3], J6[3:]
            out[name] = _Frame(np.array(M.rotation), np.array(M.translation), Jv, Jw, Jv @ v, Jw @ v,
                               np.array(a.linear), np.array(a.angular))
        return out

    def _drift_frames(self, pq, frames, v):
        """``frames`` at another joint velocity ``v`` (hybridgen order): new velocities and drifts."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, pq, self.pin_v(v), self._zero_v)
        out = {}
        for name, fid in self._frames.items():
            a = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
            out[name] = frames[name].with_velocity(v, np.array(a.linear), np.array(a.angular))
        return out

    @staticmethod
    def _stack(terms, frames, q, qdot, n):
        vals, grads, d2s = [], [], []
        for frame, fn in terms:
            v, G, d2 = fn(frames[frame], q, qdot)
            vals.append(v)
            grads.append(G)
            d2s.append(d2)
        return np.concatenate(vals), np.vstack(grads).reshape(-1, n), np.concatenate(d2s)

    def evaluate(self, q, qdot) -> "Evaluation":
        """The terms at the state ``(q, q')``: one forward-kinematics pass, reused by the laws.

        Parameters
        ----------
        q, qdot : array_like (n,)

        Returns
        -------
        Evaluation
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        qdot = np.asarray(qdot, dtype=float).reshape(-1)
        pq, pv = self.pin_q(q), self.pin_v(qdot)
        frames = self._kinematics(pq, pv)
        F, J, Jdq = self._stack(self._constraints, frames, q, qdot, self.n)
        s1, S1, S1dq = self._stack(self._coordinates, frames, q, qdot, self.n)
        return Evaluation(self, q, qdot, Geometry(F, J, Jdq, s1, S1, S1dq), pq, pv, frames)

    def geometry(self, q, qdot) -> Geometry:
        """``F, J, Jdot q', s1, S1, S1dot q'`` at the state ``(q, q')``.

        Parameters
        ----------
        q, qdot : array_like (n,)

        Returns
        -------
        Geometry
        """
        return self.evaluate(q, qdot).geo

    def _constraint_drift(self, pq, frames, q, v):
        """``H(v, v) = Jdot(q, v) v`` (drift of ``F`` at joint velocity ``v``)."""
        fr = self._drift_frames(pq, frames, v)
        return self._stack(self._constraints, fr, q, v, self.n)[2]

    def jdot_times(self, q, qdot, w) -> np.ndarray:
        """``Jdot(q, q') w``: the bilinear Hessian form of ``F`` on ``(q', w)`` (polarisation).

        Parameters
        ----------
        q, qdot, w : array_like (n,)

        Returns
        -------
        ndarray (m,)
        """
        return self.evaluate(q, qdot).jdot_times(w)

    def jdot_times_at(self, ev: "Evaluation", w) -> np.ndarray:
        """``Jdot(q, q') w`` at an evaluated state (see :meth:`jdot_times`).

        Parameters
        ----------
        ev : Evaluation
            Made by :meth:`evaluate` of this object.
        w : array_like (n,)

        Returns
        -------
        ndarray (m,)
        """
        w = np.asarray(w, dtype=float).reshape(-1)
        h_sum = self._constraint_drift(ev.pq, ev.frames, ev.q, ev.qdot + w)
        h_w = self._constraint_drift(ev.pq, ev.frames, ev.q, w)
        return 0.5 * (h_sum - ev.geo.Jdot_qdot - h_w)

    def friction_compensation(self, ev: "Evaluation", lamd, mu_hat, mu_slip_vel) -> np.ndarray:
        """The laws' surface-friction compensation at an evaluated state (docs/real-contact.md).

        ``sum_i Jp_i^T mu_hat |lamd_i| v_t / sqrt(|v_t|^2 + mu_slip_vel^2)`` over the contact
        equations (plane, sphere, cylinder), ``Jp`` the tool point's Jacobian (Pinocchio), ``v_t``
        its velocity less the part along the surface normal; zero at ``mu_hat = 0``.

        Parameters
        ----------
        ev : Evaluation
            Made by :meth:`evaluate` of this object.
        lamd : array_like (m,)
            Desired constraint force.
        mu_hat, mu_slip_vel : float
            Friction coefficient estimate and regularising slip velocity (m/s).

        Returns
        -------
        ndarray (n,)
        """
        lamd = np.asarray(lamd, dtype=float).reshape(-1)
        tau = np.zeros(self.n)
        k = 0
        for part in self.task.constraint.parts:
            fr = ev.frames[part.frame or self.task.frame]
            if part.type in ("plane", "sphere", "cylinder"):
                if part.type == "plane":
                    nrm = np.asarray(part.n, dtype=float)
                else:
                    P = np.eye(3) if part.type == "sphere" else np.eye(3) - np.outer(part.a, part.a)
                    nrm = P @ (fr.p - np.asarray(part.c, dtype=float))
                nrm = nrm / np.sqrt(nrm @ nrm)
                v = fr.Jv @ ev.qdot
                vt = v - nrm * (nrm @ v)
                tau += fr.Jv.T @ (float(mu_hat) * abs(lamd[k]) * vt / np.sqrt(vt @ vt + float(mu_slip_vel) ** 2))
            k += part.m
        return tau

    def coordinates(self, q, qdot):
        """``(z1, z1', F)`` at a state, like ``hybridgen.runtime.Package.coordinates``.

        Parameters
        ----------
        q, qdot : array_like (n,)

        Returns
        -------
        z1 : ndarray (nz,)
        z1_dot : ndarray (nz,)
        F : ndarray (m,)
        """
        geo = self.geometry(q, qdot)
        return geo.s1, geo.S1 @ np.asarray(qdot, dtype=float).reshape(-1), geo.F

    def references(self, t: float) -> dict:
        """Desired trajectory at time ``t``; the task's reference expressions differentiated with jets.

        Parameters
        ----------
        t : float

        Returns
        -------
        dict
            ``z1d, z1d_dot, z1d_ddot`` (nz) and ``lamd, lamd_dot`` (m).
        """
        env = time_env(t)

        def rows(makers):
            v = np.zeros(len(makers))
            d1 = np.zeros(len(makers))
            d2 = np.zeros(len(makers))
            for k, mk in enumerate(makers):
                j = mk(env)
                if isinstance(j, Jet):
                    v[k], d1[k], d2[k] = j.v, j.d1, j.d2
                else:
                    v[k] = j
            return v, d1, d2

        z, zd, zdd = rows(self._z1d)
        lam, lamd, _ = rows(self._lamd)
        return {"z1d": z, "z1d_dot": zd, "z1d_ddot": zdd, "lamd": lam, "lamd_dot": lamd}

    # ------------------------------------------------------------------ dynamics
    def rnea(self, q, qdot, qddot) -> np.ndarray:
        """``D(q) q'' + c(q, q')`` (Pinocchio RNEA), hybridgen joint order.

        Parameters
        ----------
        q, qdot, qddot : array_like (n,)

        Returns
        -------
        ndarray (n,)
        """
        return self.rnea_pin(self.pin_q(q), self.pin_v(qdot), qddot)

    def rnea_pin(self, pq, pv, qddot) -> np.ndarray:
        """:meth:`rnea` from Pinocchio's configuration ``pq`` and velocity ``pv`` (see :meth:`pin_q`).

        Parameters
        ----------
        pq : ndarray (nq,)
        pv : ndarray (nv,)
        qddot : array_like (n,)
            Joint accelerations, hybridgen order.

        Returns
        -------
        ndarray (n,)
        """
        tau = pin.rnea(self.model, self.data, pq, pv, self.pin_v(qddot))[self._iv]
        if np.any(getattr(self.robot, "viscous", 0)) or np.any(getattr(self.robot, "coulomb", 0)):
            tau = tau + self.robot.joint_friction(np.asarray(pv)[self._iv])  # an identified model's (issue 24)
        return tau

    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia ``D(q)`` (Pinocchio CRBA, symmetrised), hybridgen joint order.

        Parameters
        ----------
        q : array_like (n,)

        Returns
        -------
        ndarray (n, n)
        """
        return self.inertia_pin(self.pin_q(q))

    def inertia_pin(self, pq) -> np.ndarray:
        """:meth:`inertia` from Pinocchio's configuration ``pq``.

        Parameters
        ----------
        pq : ndarray (nq,)

        Returns
        -------
        ndarray (n, n)
        """
        M = pin.crba(self.model, self.data, pq)
        M = np.triu(M) + np.triu(M, 1).T
        return M[np.ix_(self._iv, self._iv)]


class Evaluation:
    """The oracle at one state ``(q, q')``: the :class:`Geometry` and the dynamics there.

    Made by :meth:`TaskGeometry.evaluate`; the laws of :mod:`hybridgen.oracle.laws` read it.

    Attributes
    ----------
    owner : TaskGeometry
    q, qdot : ndarray (n,)
        The state, hybridgen coordinates.
    geo : Geometry
    pq, pv : ndarray
        The state as Pinocchio configuration and velocity.
    frames : dict
        Kinematics of the task's frames at the state.
    """

    __slots__ = ("owner", "q", "qdot", "geo", "pq", "pv", "frames")

    def __init__(self, owner, q, qdot, geo, pq, pv, frames):
        self.owner, self.q, self.qdot, self.geo = owner, q, qdot, geo
        self.pq, self.pv, self.frames = pq, pv, frames

    def rnea(self, qddot) -> np.ndarray:
        """``D(q) q'' + c(q, q')`` at this state.

        Parameters
        ----------
        qddot : array_like (n,)

        Returns
        -------
        ndarray (n,)
        """
        return self.owner.rnea_pin(self.pq, self.pv, qddot)

    def bias(self) -> np.ndarray:
        """``c(q, q')`` (gravity, Coriolis, centrifugal): :meth:`rnea` at ``q'' = 0``.

        Returns
        -------
        ndarray (n,)
        """
        return self.rnea(np.zeros(self.q.size))

    def inertia(self) -> np.ndarray:
        """``D(q)`` at this state.

        Returns
        -------
        ndarray (n, n)
        """
        return self.owner.inertia_pin(self.pq)

    def jdot_times(self, w) -> np.ndarray:
        """``Jdot(q, q') w`` at this state (see :meth:`TaskGeometry.jdot_times`).

        Parameters
        ----------
        w : array_like (n,)

        Returns
        -------
        ndarray (m,)
        """
        return self.owner.jdot_times_at(self, w)

    def rcond(self) -> float:
        """Reciprocal condition number of ``S = [S1; J]``: ``sigma_min / sigma_max`` (singular values).

        The generated kernels return an estimate of the same quantity, ``min |R_ii| / max |R_ii|``
        of their Householder QR of ``S`` (with structurally simple rows and columns eliminated
        first), which is never below this one: the two agree in meaning (1 well conditioned,
        0 singular), not digit for digit.

        Returns
        -------
        float
        """
        sv = np.linalg.svd(self.geo.S, compute_uv=False)
        return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
