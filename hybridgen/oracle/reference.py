"""Independent numeric reference implementation of the control laws (numpy + Pinocchio).

This module re-implements, with plain numerics and without CasADi, what the generated
C computes: the constraint ``F``, its Jacobian ``J`` and drift ``Jdot q'``, the task
coordinates ``s1``, ``S1`` and ``S1dot q'``, and the control laws ``ctc``,
``ctc_desired`` and ``vsc`` of ``docs/derivation.md`` (sections 6 and 7).  It is what
most users would write by hand:

* frame placements, frame Jacobians (``LOCAL_WORLD_ALIGNED``) and the frame's classical
  acceleration at zero joint acceleration come from Pinocchio;
* ``F`` and ``s1`` are evaluated with explicit formulas for the geometric types, and
  with a small second-order forward "jet" (value, gradient, second time derivative
  at ``q'' = 0``) for angles and user expressions;
* the dynamics are ``pin.rnea`` / ``pin.crba``, and the linear algebra is
  ``numpy.linalg.solve``.

It serves as the comparison baseline of the benchmarks and as a cross-check of the
generated code (``tests/test_reference.py``).

>>> from hybridgen.symbolic.task import load_task
>>> task = load_task("planar2_wall")
>>> ref_laws = ReferenceLaws(task)
>>> ref = ref_laws.references(0.0)
>>> u = ref_laws.ctc(task.q_guess, [0.0, 0.0], ref, task.gains)

Notes
-----
``Jdot(q, q') w`` for ``w != q'`` (needed by ``ctc_desired``) is the symmetric bilinear
Hessian form of ``F``; it is obtained from drifts at three velocities by polarisation,
``H(a, b) = (H(a + b, a + b) - H(a, a) - H(b, b)) / 2``, where ``H(v, v) = Jdot(q, v) v``.

The module reads the public, already normalised parameters of the task's constraint and
coordinate objects and dispatches on their public ``type`` (the task-file type), so that
it imports neither CasADi nor the CasADi-based modules of hybridgen.  User expressions
go through the one grammar of :mod:`hybridgen.spec.expr` with the jet backend
:data:`JETS` below.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hybridgen.errors import ExpressionError
from hybridgen.spec.expr import Backend, compile_expression
from hybridgen.spec.gains import Gains

__all__ = ["ReferenceLaws", "Geometry"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


# ============================================================================ jets
class _Jet:
    """Second-order jet of a scalar along a trajectory with ``q'' = 0``.

    ``v`` value, ``g`` gradient with respect to ``q`` (n,), ``d1`` first time
    derivative (``g . q'``), ``d2`` second time derivative at zero joint acceleration
    (``q'^T Hess q'``).
    """

    __slots__ = ("v", "g", "d1", "d2")

    def __init__(self, v, g, d1, d2):
        self.v, self.g, self.d1, self.d2 = v, g, d1, d2

    def chain(self, f, f1, f2):
        """``h(self)`` with ``h = f, h' = f1, h'' = f2`` at ``self.v``."""
        return _Jet(f, f1 * self.g, f1 * self.d1, f1 * self.d2 + f2 * self.d1 * self.d1)

    def __add__(self, o):
        if isinstance(o, _Jet):
            return _Jet(self.v + o.v, self.g + o.g, self.d1 + o.d1, self.d2 + o.d2)
        return _Jet(self.v + o, self.g, self.d1, self.d2)

    __radd__ = __add__

    def __neg__(self):
        return _Jet(-self.v, -self.g, -self.d1, -self.d2)

    def __pos__(self):
        return self

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, _Jet):
            return _Jet(self.v * o.v, self.g * o.v + o.g * self.v, self.d1 * o.v + o.d1 * self.v,
                        self.d2 * o.v + o.d2 * self.v + 2.0 * self.d1 * o.d1)
        return _Jet(self.v * o, self.g * o, self.d1 * o, self.d2 * o)

    __rmul__ = __mul__

    def recip(self):
        r = 1.0 / self.v
        return self.chain(r, -r * r, 2.0 * r * r * r)

    def __truediv__(self, o):
        if isinstance(o, _Jet):
            return self * o.recip()
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        return self.recip() * o

    def __pow__(self, o):
        if isinstance(o, _Jet):
            return _exp(o * _log(self))
        b = float(o)
        if b == 0.0:
            return 1.0
        v = self.v
        return self.chain(v ** b, b * v ** (b - 1.0), b * (b - 1.0) * v ** (b - 2.0) if b != 1.0 else 0.0)

    def __rpow__(self, o):  # constant ** jet
        a = float(o)
        f = a ** self.v
        la = math.log(a)
        return self.chain(f, f * la, f * la * la)


def _unary(fn, d1, d2):
    """Function of a float or a jet, given its value, first and second derivative."""
    def f(x):
        if isinstance(x, _Jet):
            return x.chain(fn(x.v), d1(x.v), d2(x.v))
        return fn(x)
    return f


def _sqrt_d1(x):
    return 0.5 / math.sqrt(x)


def _sign(x):
    return float(int(x > 0) - int(x < 0))


_sin = _unary(math.sin, math.cos, lambda x: -math.sin(x))
_cos = _unary(math.cos, lambda x: -math.sin(x), lambda x: -math.cos(x))
_tan = _unary(math.tan, lambda x: 1.0 + math.tan(x) ** 2, lambda x: 2.0 * math.tan(x) * (1.0 + math.tan(x) ** 2))
_asin = _unary(math.asin, lambda x: 1.0 / math.sqrt(1.0 - x * x), lambda x: x / (1.0 - x * x) ** 1.5)
_acos = _unary(math.acos, lambda x: -1.0 / math.sqrt(1.0 - x * x), lambda x: -x / (1.0 - x * x) ** 1.5)
_atan = _unary(math.atan, lambda x: 1.0 / (1.0 + x * x), lambda x: -2.0 * x / (1.0 + x * x) ** 2)
_sinh = _unary(math.sinh, math.cosh, math.sinh)
_cosh = _unary(math.cosh, math.sinh, math.cosh)
_tanh = _unary(math.tanh, lambda x: 1.0 - math.tanh(x) ** 2,
               lambda x: -2.0 * math.tanh(x) * (1.0 - math.tanh(x) ** 2))
_exp = _unary(math.exp, math.exp, math.exp)
_log = _unary(math.log, lambda x: 1.0 / x, lambda x: -1.0 / (x * x))
_sqrt = _unary(math.sqrt, _sqrt_d1, lambda x: -0.25 / x ** 1.5)
_abs = _unary(abs, _sign, lambda x: 0.0)
_floor = _unary(lambda x: float(math.floor(x)), lambda x: 0.0, lambda x: 0.0)
_ceil = _unary(lambda x: float(math.ceil(x)), lambda x: 0.0, lambda x: 0.0)
_signf = _unary(_sign, lambda x: 0.0, lambda x: 0.0)


def _val(x):
    return x.v if isinstance(x, _Jet) else x


def _atan2(y, x):
    if not isinstance(y, _Jet) and not isinstance(x, _Jet):
        return math.atan2(y, x)
    yv, xv = _val(y), _val(x)
    r2 = xv * xv + yv * yv
    fy, fx = xv / r2, -yv / r2
    fyy, fxx, fxy = -2.0 * xv * yv / r2 ** 2, 2.0 * xv * yv / r2 ** 2, (yv * yv - xv * xv) / r2 ** 2
    f = math.atan2(yv, xv)
    if not isinstance(x, _Jet):
        return y.chain(f, fy, fyy)
    if not isinstance(y, _Jet):
        return x.chain(f, fx, fxx)
    return _Jet(f, fy * y.g + fx * x.g, fy * y.d1 + fx * x.d1,
                fy * y.d2 + fx * x.d2 + fyy * y.d1 * y.d1 + 2.0 * fxy * y.d1 * x.d1 + fxx * x.d1 * x.d1)


def _fmin(a, b):
    return a if _val(a) <= _val(b) else b


def _fmax(a, b):
    return a if _val(a) >= _val(b) else b


def _hypot(a, b):
    return _sqrt(a * a + b * b)


#: The jet backend of the task expression language (:mod:`hybridgen.spec.expr`): floats and jets.
JETS = Backend(
    functions={
        "sin": _sin, "cos": _cos, "tan": _tan, "asin": _asin, "acos": _acos, "atan": _atan,
        "atan2": _atan2, "sinh": _sinh, "cosh": _cosh, "tanh": _tanh, "exp": _exp, "log": _log,
        "sqrt": _sqrt, "abs": _abs, "fabs": _abs, "min": _fmin, "max": _fmax, "pow": lambda a, b: a ** b,
        "floor": _floor, "ceil": _ceil, "sign": _signf, "hypot": _hypot,
    },
    constant=float,
    vector=list,
    length=lambda v: len(v) if isinstance(v, _Vec) else 1,
    index=lambda v, i: v[i],
    shape=lambda v: (len(v), 1) if isinstance(v, (_Vec, list)) else (1, 1),
    errors=(TypeError,),
)


class _Vec:
    """A vector name (``p``, ``q``) whose entries are built lazily by ``entry(i)``."""

    __slots__ = ("size", "entry")

    def __init__(self, size, entry):
        self.size, self.entry = size, entry

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        return self.entry(i)


def _compile(text: str, what: str):
    """``fn(names) -> float or jet`` of a scalar expression of the task language (the shared grammar)."""
    expr = compile_expression(text, what).check()

    def fn(names):
        value = expr.evaluate(JETS, names)
        if isinstance(value, (list, _Vec)):
            if len(value) != 1:
                raise ExpressionError(f"{what} must be a scalar expression, got {len(value)} entries")
            value = value[0]
        return value
    return fn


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
        return _Jet(e @ (self.p - c), e @ self.Jv, e @ self.pd, e @ self.pdd)

    def p_jet(self, i):
        return _Jet(self.p[i], self.Jv[i], self.pd[i], self.pdd[i])

    def r_jet(self, i, j):
        g, d1, d2 = self.column(j)
        return _Jet(self.R[i, j], g[i], d1[i], d2[i])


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
            c = _Vec(3, lambda i: self["xyz"[i]])
        elif name == "q":
            c = _Vec(n, lambda i: self[f"q{i}"])
        elif len(name) == 3 and name[0] == "r" and name[1] in "012" and name[2] in "012":
            c = self.frame.r_jet(int(name[1]), int(name[2]))
        elif name in _joint_names(n):
            k = int(name[1:])
            c = _Jet(self.q[k], self.eye[k], self.qdot[k], 0.0)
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


def _time_env(t):
    """The single name ``t`` of reference expressions, as a jet with ``t' = 1``, ``t'' = 0``."""
    return {"t": _Jet(float(t), np.ones(1), 1.0, 0.0)}


def _jet_rows(jets, n):
    """Stack scalar jets (or constants) into ``(value, gradient, d2)`` arrays."""
    v = np.empty(len(jets))
    G = np.zeros((len(jets), n))
    d2 = np.zeros(len(jets))
    for k, j in enumerate(jets):
        if isinstance(j, _Jet):
            v[k], G[k], d2[k] = j.v, j.g, j.d2
        else:
            v[k] = j
    return v, G, d2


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
        return _jet_rows([mk(env) for mk in makers], n)
    return fn


def _orientation(angle):
    if angle == "yaw":
        return lambda env: _atan2(env("r10"), env("r00"))
    if angle == "pitch":
        return lambda env: _atan2(-env("r20"), _sqrt(env("r00") * env("r00") + env("r10") * env("r10")))
    if angle == "roll":
        return lambda env: _atan2(env("r21"), env("r22"))
    raise NotImplementedError(f"orientation angle {angle!r} is not supported")


def _sphere_angle(c, angle):
    ex, ey, ez = np.eye(3)
    if angle == "azimuth":
        def mk(env):
            return _atan2(env.linear(ey, c), env.linear(ex, c))
    elif angle == "elevation":
        def mk(env):
            dx, dy = env.linear(ex, c), env.linear(ey, c)
            return _atan2(env.linear(ez, c), _sqrt(dx * dx + dy * dy))
    else:
        raise NotImplementedError(f"sphere angle {angle!r} is not supported")
    return mk


def _cylinder_angle(c, e1, e2):
    def mk(env):
        return _atan2(env.linear(e2, c), env.linear(e1, c))
    return mk


def _sign(inside):
    return -1.0 if inside else 1.0


#: Constraint ``type`` -> evaluator maker, from the public, normalised parameters of the object.
_CONSTRAINT_TERMS = {
    "plane": lambda c, eye: _linear_in_p(np.asarray(c.n, float)[None, :], np.asarray(c.p0, float)),
    "line": lambda c, eye: _linear_in_p(np.array(c.basis, dtype=float), np.asarray(c.p0, float)),
    "point": lambda c, eye: _linear_in_p(np.eye(3), np.asarray(c.p0, float)),
    "sphere": lambda c, eye: _quadratic(np.eye(3), np.asarray(c.c, float), float(c.r), _sign(c.inside)),
    "cylinder": lambda c, eye: _quadratic(np.eye(3) - np.outer(c.a, c.a), np.asarray(c.c, float), float(c.r),
                                          _sign(c.inside)),
    "axis": lambda c, eye: _axis(np.asarray(c.a, float), np.array(c.basis, dtype=float)),
    "expression": lambda c, eye: _jets([_compile(e, f"constraint expression {k}")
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
    "expression": lambda c, names, eye: _jets([_compile(c.expression, "coordinate expression")], eye),
}


def _constraint_term(part, eye):
    kind = getattr(part, "type", None)
    if kind not in _CONSTRAINT_TERMS:
        raise NotImplementedError(f"ReferenceLaws: constraint type {kind!r} ({type(part).__name__}) is not "
                                  f"supported (supported: {', '.join(_CONSTRAINT_TERMS)})")
    return _CONSTRAINT_TERMS[kind](part, eye)


def _coordinate_term(coord, robot, eye):
    kind = getattr(coord, "type", None)
    if kind not in _COORDINATE_TERMS:
        raise NotImplementedError(f"ReferenceLaws: coordinate type {kind!r} ({type(coord).__name__}) is not "
                                  f"supported (supported: {', '.join(_COORDINATE_TERMS)})")
    return _COORDINATE_TERMS[kind](coord, robot.joint_names, eye)


# ============================================================================ public API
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

    @property
    def S(self) -> np.ndarray:
        """``S = [S1; J]`` (n x n)."""
        return np.vstack([self.S1, self.J])


class ReferenceLaws:
    """Numeric (numpy + Pinocchio) implementation of the ``ctc``, ``ctc_desired`` and ``vsc`` laws.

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
        reference implementation does not support.

    Notes
    -----
    All methods take hybridgen coordinates (one per degree of freedom, angles for
    continuous joints) in hybridgen's joint order.  ``ref`` is a dict with ``z1d, z1d_dot,
    z1d_ddot`` (nz) and ``lamd, lamd_dot`` (m), as returned by :meth:`references` or by
    ``hybridgen.runtime.Package.references``.  ``gains`` is a :class:`~hybridgen.spec.gains.Gains`
    or a dict accepted by :meth:`Gains.from_values` (``As`` also as a flat column-major
    list); a dict is converted and validated at every call, so pass a ``Gains`` in loops.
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
        self._z1d = [_compile(e, f"reference.z1d[{k}]") for k, e in enumerate(task.z1d)]
        self._lamd = [_compile(e, f"reference.lamd[{k}]") for k, e in enumerate(task.lamd)]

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

    def _evaluate(self, q, qdot):
        q = np.asarray(q, dtype=float).reshape(-1)
        qdot = np.asarray(qdot, dtype=float).reshape(-1)
        pq, pv = self.pin_q(q), self.pin_v(qdot)
        frames = self._kinematics(pq, pv)
        F, J, Jdq = self._stack(self._constraints, frames, q, qdot, self.n)
        s1, S1, S1dq = self._stack(self._coordinates, frames, q, qdot, self.n)
        return Geometry(F, J, Jdq, s1, S1, S1dq), q, qdot, pq, pv, frames

    def geometry(self, q, qdot) -> Geometry:
        """``F, J, Jdot q', s1, S1, S1dot q'`` at the state ``(q, q')``.

        Parameters
        ----------
        q, qdot : array_like (n,)

        Returns
        -------
        Geometry
        """
        return self._evaluate(q, qdot)[0]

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
        geo, q, qdot, pq, pv, frames = self._evaluate(q, qdot)
        return self._jdot_times(geo, q, qdot, pq, frames, np.asarray(w, dtype=float).reshape(-1))

    def _jdot_times(self, geo, q, qdot, pq, frames, w):
        h_sum = self._constraint_drift(pq, frames, q, qdot + w)
        h_w = self._constraint_drift(pq, frames, q, w)
        return 0.5 * (h_sum - geo.Jdot_qdot - h_w)

    def coordinates(self, q, qdot):
        """``(z1, z1', F)`` at a state, like ``hybridgen.runtime.Package.coordinates``."""
        geo = self.geometry(q, qdot)
        return geo.s1, geo.S1 @ np.asarray(qdot, dtype=float).reshape(-1), geo.F

    def references(self, t: float) -> dict:
        """Desired trajectory at time ``t`` (dict of ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``).

        The task's reference expressions are differentiated with second-order jets.
        """
        env = _time_env(t)

        def rows(makers):
            v = np.zeros(len(makers))
            d1 = np.zeros(len(makers))
            d2 = np.zeros(len(makers))
            for k, mk in enumerate(makers):
                j = mk(env)
                if isinstance(j, _Jet):
                    v[k], d1[k], d2[k] = j.v, j.d1, j.d2
                else:
                    v[k] = j
            return v, d1, d2

        z, zd, zdd = rows(self._z1d)
        lam, lamd, _ = rows(self._lamd)
        return {"z1d": z, "z1d_dot": zd, "z1d_ddot": zdd, "lamd": lam, "lamd_dot": lamd}

    # ------------------------------------------------------------------ dynamics
    def rnea(self, q, qdot, qddot) -> np.ndarray:
        """``D(q) q'' + c(q, q')`` (Pinocchio RNEA), hybridgen joint order."""
        return self._rnea(self.pin_q(q), self.pin_v(qdot), qddot)

    def _rnea(self, pq, pv, qddot):
        return pin.rnea(self.model, self.data, pq, pv, self.pin_v(qddot))[self._iv]

    def inertia(self, q) -> np.ndarray:
        """Joint-space inertia ``D(q)`` (Pinocchio CRBA, symmetrised), hybridgen joint order."""
        return self._inertia(self.pin_q(q))

    def _inertia(self, pq):
        M = pin.crba(self.model, self.data, pq)
        M = np.triu(M) + np.triu(M, 1).T
        return M[np.ix_(self._iv, self._iv)]

    # ------------------------------------------------------------------ laws
    def _gains(self, gains):
        if isinstance(gains, Gains):
            return gains
        values = {}
        for k, v in dict(gains).items():
            arr = np.asarray(v, dtype=float)
            size = self.nz if k == "As1" else self.m
            if k in ("As1", "As2") and arr.ndim == 1 and arr.size == size * size and size > 1:
                arr = arr.reshape(size, size, order="F")  # C parameter layout (column-major)
            values[k] = arr
        return Gains.from_values(self.nz, self.m, values)

    @staticmethod
    def _ref(ref):
        return tuple(np.asarray(ref[k], dtype=float).reshape(-1)
                     for k in ("z1d", "z1d_dot", "z1d_ddot", "lamd", "lamd_dot"))

    @staticmethod
    def _accel(geo, a, extra=None):
        """``S^-1 [a - S1dot q'; -Jdot q']`` (and ``S^-1 extra`` in the same solve)."""
        rhs = np.concatenate([a - geo.S1dot_qdot, -geo.Jdot_qdot])
        if extra is None:
            return np.linalg.solve(geo.S, rhs), None
        sol = np.linalg.solve(geo.S, np.column_stack([rhs, extra]))
        return sol[:, 0], sol[:, 1]

    def ctc(self, q, qdot, ref, gains) -> np.ndarray:
        """Computed-torque law with the measured-velocity force feed-forward.

        ``a = z1d'' - K1 e' - K2 e``, ``qddot* = S^-1 [a - S1dot q'; -Jdot q']``,
        ``u = rnea(q, q', qddot*) - J^T lamd``.

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        gains : Gains or dict
            Only ``K1``, ``K2`` are used.

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        """
        g = self._gains(gains)
        z1d, z1d_dot, z1d_ddot, lamd, _ = self._ref(ref)
        geo, q, qdot, pq, pv, _ = self._evaluate(q, qdot)
        a = z1d_ddot - g.K1 * (geo.S1 @ qdot - z1d_dot) - g.K2 * (geo.s1 - z1d)
        qddot, _ = self._accel(geo, a)
        return self._rnea(pq, pv, qddot) - geo.J.T @ lamd

    def ctc_desired(self, q, qdot, ref, gains) -> np.ndarray:
        """Computed-torque law with the paper's desired-velocity force feed-forward (31).

        ``u = ctc(...) + J^T A^-1 (Jdot q' - Jdot(q, q') q'_d)`` with ``q'_d = Q1 z1d'``,
        ``Q1`` the first ``n - m`` columns of ``S^-1`` and ``A = J D^-1 J^T``.

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        gains : Gains or dict
            Only ``K1``, ``K2`` are used.

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        """
        g = self._gains(gains)
        z1d, z1d_dot, z1d_ddot, lamd, _ = self._ref(ref)
        geo, q, qdot, pq, pv, frames = self._evaluate(q, qdot)
        a = z1d_ddot - g.K1 * (geo.S1 @ qdot - z1d_dot) - g.K2 * (geo.s1 - z1d)
        qddot, qdot_des = self._accel(geo, a, np.concatenate([z1d_dot, np.zeros(self.m)]))  # qdot_des = Q1 z1d'
        u = self._rnea(pq, pv, qddot) - geo.J.T @ lamd
        w = geo.Jdot_qdot - self._jdot_times(geo, q, qdot, pq, frames, qdot_des)
        D = self._inertia(pq)
        A = geo.J @ np.linalg.solve(D, geo.J.T)
        return u + geo.J.T @ np.linalg.solve(A, w)

    @staticmethod
    def _switch(sigma, K, phi):
        """``K sgn(sigma)``, or ``K sat(sigma / phi)`` where ``phi > 0``, elementwise."""
        out = K * np.sign(sigma)
        layer = phi > 0
        if np.any(layer):
            out[layer] = K[layer] * np.clip(sigma[layer] / phi[layer], -1.0, 1.0)
        return out

    def vsc_step(self, q, qdot, lam, ref, x, dt, gains):
        """One evaluation of the dynamic-compensator variable-structure law.

        State ``x = [y1 (nz); y2 (m); lamc (m)]``::

            sigma1 = z1' + y1,           sigma2 = -lam / K3 + y2
            y1'    = K2 e + K1 e' - z1d'',  y2' = -(lam - lamd) + lamd' / K3
            a1     = As1 sigma1 - sw(sigma1, Ks1, phi1) - y1'
            lamc'  = K3 (y2' - As2 sigma2 + sw(sigma2, Ks2, phi2))
            u      = rnea(q, q', S^-1 [a1 - S1dot q'; -Jdot q']) - J^T lamc
            x_next = x + dt [y1'; y2'; lamc']

        Parameters
        ----------
        q, qdot : array_like (n,)
            Measured state.
        lam : array_like (m,)
            Measured constraint force.
        ref : dict
            ``z1d, z1d_dot, z1d_ddot, lamd, lamd_dot``.
        x : array_like (nz + 2 m,)
            Law state.
        dt : float
            Control period (forward Euler step of the law state).
        gains : Gains or dict

        Returns
        -------
        u : ndarray (n,)
            Joint torques.
        x_next : ndarray (nz + 2 m,)
            Next law state.
        sigma : ndarray (nz + m,)
            Switching functions ``[sigma1; sigma2]``.
        """
        g = self._gains(gains)
        nz, m = self.nz, self.m
        z1d, z1d_dot, z1d_ddot, lamd, lamd_dot = self._ref(ref)
        lam = np.asarray(lam, dtype=float).reshape(-1)
        x = np.asarray(x, dtype=float).reshape(-1)
        y1, y2, lamc = x[:nz], x[nz:nz + m], x[nz + m:]
        geo, q, qdot, pq, pv, _ = self._evaluate(q, qdot)
        z1_dot = geo.S1 @ qdot
        e, ed = geo.s1 - z1d, z1_dot - z1d_dot
        sigma1 = z1_dot + y1
        sigma2 = -lam / g.K3 + y2
        y1_dot = g.K2 * e + g.K1 * ed - z1d_ddot
        y2_dot = -(lam - lamd) + lamd_dot / g.K3
        a1 = g.As1 @ sigma1 - self._switch(sigma1, g.Ks1, g.phi1) - y1_dot
        lamc_dot = g.K3 * (y2_dot - g.As2 @ sigma2 + self._switch(sigma2, g.Ks2, g.phi2))
        qddot, _ = self._accel(geo, a1)
        u = self._rnea(pq, pv, qddot) - geo.J.T @ lamc
        x_next = x + float(dt) * np.concatenate([y1_dot, y2_dot, lamc_dot])
        return u, x_next, np.concatenate([sigma1, sigma2])

    def vsc_init(self, q, qdot, lam, sigma0=None, gains=None) -> np.ndarray:
        """Initial VSC state ``x0 = [-z1' + sigma0_1; lam / K3 + sigma0_2; lam]``.

        Parameters
        ----------
        q, qdot : array_like (n,)
        lam : array_like (m,)
            Measured constraint force.
        sigma0 : array_like (nz + m,), optional
            Initial switching functions (default 0: start on the sliding surface).
        gains : Gains or dict, optional
            Only ``K3`` is used (default: the task's gains).

        Returns
        -------
        x0 : ndarray (nz + 2 m,)
        """
        g = self._gains(self.task.gains if gains is None else gains)
        nz = self.nz
        lam = np.asarray(lam, dtype=float).reshape(-1)
        s0 = np.zeros(nz + self.m) if sigma0 is None else np.asarray(sigma0, dtype=float).reshape(-1)
        geo, q, qdot, *_ = self._evaluate(q, qdot)
        return np.concatenate([-(geo.S1 @ qdot) + s0[:nz], lam / g.K3 + s0[nz:], lam])

    # ------------------------------------------------------------------ baseline laws (docs/baselines.md)
    def _pi_force(self, g, suffix, lam, lamd, xi):
        """``(lamc, xi')`` of the PI force loop ``lamc = lamd + Kf (lamd - lam) + Ki xi``, ``xi' = lamd - lam``."""
        err = lamd - lam
        return lamd + getattr(g, f"Kf_{suffix}") * err + getattr(g, f"Ki_{suffix}") * xi, err

    def rc_step(self, q, qdot, lam, ref, x, dt, gains):
        """Raibert-Craig hybrid law (Jacobian-transpose form, gravity and velocity terms compensated).

        ``w1 = -Kp_rc e - Kd_rc e'``, ``lamc = lamd + Kf_rc (lamd - lam) + Ki_rc xi``,
        ``u = c(q, q') + S1^T w1 - J^T lamc``, ``x = xi``, ``x_next = xi + dt (lamd - lam)``.

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (m,)
        """
        g = self._gains(gains)
        z1d, z1d_dot, _, lamd, _ = self._ref(ref)
        lam = np.asarray(lam, dtype=float).reshape(-1)
        xi = np.asarray(x, dtype=float).reshape(-1)
        geo, q, qdot, pq, pv, _ = self._evaluate(q, qdot)
        w1 = -g.Kp_rc * (geo.s1 - z1d) - g.Kd_rc * (geo.S1 @ qdot - z1d_dot)
        lamc, xi_dot = self._pi_force(g, "rc", lam, lamd, xi)
        u = self._rnea(pq, pv, np.zeros(self.n)) + geo.S1.T @ w1 - geo.J.T @ lamc
        return u, xi + float(dt) * xi_dot

    def osc_step(self, q, qdot, lam, ref, x, dt, gains):
        """Khatib operational-space hybrid law in the constraint frame.

        ``a1 = z1d'' - Kd_os e' - Kp_os e`` (``-Kn_os z1'`` on joint-type coordinates),
        ``lamc`` the PI force command with ``Kf_os``, ``Ki_os``; with the operational-space
        inertia ``Lambda = S^-T D S^-1`` and ``mu + p = S^-T c - Lambda [S1dot q'; Jdot q']``::

            u = S^T (Lambda [a1; 0] + mu + p) - J^T lamc

        computed here literally (``D`` from CRBA, ``Lambda`` by explicit solves).

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (m,)
        """
        g = self._gains(gains)
        z1d, z1d_dot, z1d_ddot, lamd, _ = self._ref(ref)
        lam = np.asarray(lam, dtype=float).reshape(-1)
        xi = np.asarray(x, dtype=float).reshape(-1)
        geo, q, qdot, pq, pv, _ = self._evaluate(q, qdot)
        z1_dot = geo.S1 @ qdot
        a1 = z1d_ddot - g.Kd_os * (z1_dot - z1d_dot) - g.Kp_os * (geo.s1 - z1d)
        null = np.array([c.type == "joint" for c in self.task.coordinates for _ in range(c.size)])
        a1[null] = -(g.Kn_os * z1_dot)[null]
        lamc, xi_dot = self._pi_force(g, "os", lam, lamd, xi)
        D = self._inertia(pq)
        c = self._rnea(pq, pv, np.zeros(self.n))
        Sinv = np.linalg.inv(geo.S)
        Lam = Sinv.T @ D @ Sinv
        mu_p = Sinv.T @ c - Lam @ np.concatenate([geo.S1dot_qdot, geo.Jdot_qdot])
        u = geo.S.T @ (Lam @ np.concatenate([a1, np.zeros(self.m)]) + mu_p) - geo.J.T @ lamc
        return u, xi + float(dt) * xi_dot

    def imp_step(self, q, qdot, lam, ref, x, dt, gains):
        """Admittance (impedance) law: target mass-damper-spring in the force directions.

        State ``x = [x_c; v_c]``; ``x_0 = -lamd / K_imp``;
        ``v_c' = (lam - D_imp v_c - K_imp (x_c - x_0)) / M_imp``;
        ``a_F = v_c' + D_imp / M_imp (v_c - J q') + K_imp / M_imp (x_c - F)``;
        ``a1 = z1d'' - K1 e' - K2 e``;
        ``u = D S^-1 [a1 - S1dot q'; a_F - Jdot q'] + c - J^T lam`` (``D`` from CRBA here).

        Returns
        -------
        u : ndarray (n,)
        x_next : ndarray (2 m,)
        """
        g = self._gains(gains)
        m = self.m
        z1d, z1d_dot, z1d_ddot, lamd, _ = self._ref(ref)
        lam = np.asarray(lam, dtype=float).reshape(-1)
        x = np.asarray(x, dtype=float).reshape(-1)
        x_c, v_c = x[:m], x[m:]
        geo, q, qdot, pq, pv, _ = self._evaluate(q, qdot)
        x_0 = -lamd / g.K_imp
        v_c_dot = (lam - g.D_imp * v_c - g.K_imp * (x_c - x_0)) / g.M_imp
        a_F = v_c_dot + g.D_imp / g.M_imp * (v_c - geo.J @ qdot) + g.K_imp / g.M_imp * (x_c - geo.F)
        a1 = z1d_ddot - g.K1 * (geo.S1 @ qdot - z1d_dot) - g.K2 * (geo.s1 - z1d)
        qddot = np.linalg.solve(geo.S, np.concatenate([a1 - geo.S1dot_qdot, a_F - geo.Jdot_qdot]))
        u = self._inertia(pq) @ qddot + self._rnea(pq, pv, np.zeros(self.n)) - geo.J.T @ lam
        return u, x + float(dt) * np.concatenate([v_c, v_c_dot])

    def baseline_init(self, law, q, qdot, lam=None) -> np.ndarray:
        """Initial state of a baseline law: ``xi = 0`` (``rc``, ``osc``); ``[F(q); J q']`` (``imp``)."""
        if law in ("rc", "osc"):
            return np.zeros(self.m)
        if law == "imp":
            geo = self.geometry(q, qdot)
            return np.concatenate([geo.F, geo.J @ np.asarray(qdot, dtype=float).reshape(-1)])
        raise KeyError(law)
