"""Holonomic constraints ``F(q) = 0`` on a robot frame (paper eq. (2)-(4)).

Each constraint is a small object with a dimension ``m`` and a method
``expr(kin)`` returning the SX column ``F`` given a :class:`FrameKinematics`.
Geometric constraints are scaled to a unit gradient on the surface so that the
multiplier ``lam`` is the contact force in newtons (or a torque in N·m for the
orientation constraint), positive when the surface pushes the tool towards the
free side (the side the normal points to).

Registry: :data:`CONSTRAINTS` maps the task-file ``type`` to the class; each class
carries its ``type`` and exposes its normalised parameters as public attributes
(``p0``, ``n`` unit normal, ``c`` centre, ``r`` radius, ``a`` unit axis, ``basis`` the
two unit vectors ``e1, e2`` orthogonal to a direction), which the numeric oracle reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError
from hybridgen.symbolic import exact

__all__ = ["FrameKinematics", "FrameSymbols", "Constraint", "Plane", "Sphere", "Cylinder", "Line", "Point",
           "AxisAlignment", "Expression", "Stack", "CONSTRAINTS", "make_constraint", "orthonormal_complement"]


class FrameKinematics:
    """Lazily built symbolic placements of frames at the symbolic configuration ``q``.

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
    q : casadi.SX
        Joint coordinates (n x 1).
    default_frame : str
    """

    def __init__(self, robot, q, default_frame: str):
        self.robot = robot
        self.q = q
        self.default_frame = default_frame
        self._cache: dict[str, tuple] = {}

    def placement(self, frame: str | None = None):
        """``(R, p)`` of ``frame`` (default: the task frame) as SX expressions of q."""
        frame = frame or self.default_frame
        if frame not in self._cache:
            self._cache[frame] = self.robot.symbolic().frame_placement(frame, self.q)
        return self._cache[frame]

    @property
    def frames(self) -> list:
        """Frames whose placement was requested, in order of first use."""
        return list(self._cache)

    def names(self, frame: str | None = None) -> dict:
        """Names available to user expressions: x y z p, r00..r22, q and q0..q{n-1}."""
        R, p = self.placement(frame)
        out = {"x": p[0], "y": p[1], "z": p[2], "p": p, "q": self.q}
        for i in range(3):
            for j in range(3):
                out[f"r{i}{j}"] = R[i, j]
        for k in range(self.q.numel()):
            out[f"q{k}"] = self.q[k]
        return out


class FrameSymbols(FrameKinematics):
    """Like :class:`FrameKinematics`, but each frame's placement is a pair of free symbols
    ``(R_f, p_f)``: expressions built on it are functions of ``(p_f, R_f, q)``, so their
    time derivatives follow by the chain rule from the frames' geometric kinematics
    (:class:`hybridgen.symbolic.projection.TaskModel`), a much smaller expression than
    differentiating the forward kinematics twice.
    """

    def placement(self, frame: str | None = None):
        """``(R, p)`` of ``frame`` (default: the task frame) as SX symbols."""
        frame = frame or self.default_frame
        if frame not in self._cache:
            self.robot.frame_id(frame)  # validates the name
            tag = "".join(ch if ch.isalnum() else "_" for ch in frame)
            self._cache[frame] = (ca.SX.sym(f"R_{tag}", 3, 3), ca.SX.sym(f"p_{tag}", 3))
        return self._cache[frame]


def vec3(value, what: str) -> np.ndarray:
    """A parameter that must be a 3-vector, as a float array.

    Parameters
    ----------
    value : array_like
        Three finite numbers.
    what : str
        What the vector is, for the error message (``"plane point"``).

    Returns
    -------
    numpy.ndarray
        The vector, shape (3,).

    Raises
    ------
    ConstraintError
        Not three finite numbers.
    """
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConstraintError(f"{what} must be 3 finite numbers, got {value!r}")
    return arr


def unit_vector(value, what: str) -> np.ndarray:
    """A parameter that must be a direction: the 3-vector normalised (norm of :func:`hybridgen.symbolic.exact.norm`).

    Parameters
    ----------
    value : array_like
        Three finite numbers, not all zero.
    what : str
        What the direction is, for the error message (``"plane normal"``).

    Returns
    -------
    numpy.ndarray
        The unit vector, shape (3,).

    Raises
    ------
    ConstraintError
        Not three finite numbers, or the zero vector.
    """
    v = vec3(value, what)
    nrm = exact.norm(v)
    if nrm < 1e-12:
        raise ConstraintError(f"{what} must be a non-zero vector, got {value!r}")
    return v / nrm


def _positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConstraintError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ConstraintError(f"{what} must be positive, got {value!r}")
    return v


def orthonormal_complement(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``e1, e2`` with ``(e1, e2, d)`` a right-handed orthonormal basis."""
    d = exact.unit(d)
    helper = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(helper, d)
    e1 = exact.unit(e1)
    return e1, np.cross(d, e1)


@dataclass
class Constraint:
    """Base class: ``m`` equations on frame ``frame`` (None: the task's frame)."""

    frame: str | None = field(default=None, kw_only=True)
    m = 1
    #: Task-file ``type`` of the constraint (public: the oracle dispatches on it).
    #: SI unit of the multiplier ``lam`` of each equation: a force for position constraints.
    force_unit = "N"
    type = None

    def expr(self, kin: FrameKinematics):  # pragma: no cover - abstract
        """The constraint equations ``F(q)`` (``size`` x 1 SX) on the frame kinematics ``kin``; ``F = 0`` on the
        surface, ``F > 0`` on the free side."""
        raise NotImplementedError

    def describe(self) -> str:
        """One line naming the primitive and its parameters (for messages and reports)."""
        return type(self).__name__.lower()


@dataclass
class Plane(Constraint):
    """``n . (p - p0) = 0``; ``normal`` points to the free side (lam > 0: pressing)."""

    type = "plane"

    point: Sequence[float] = (0.0, 0.0, 0.0)
    normal: Sequence[float] = (0.0, 0.0, 1.0)

    def __post_init__(self):
        self.p0 = vec3(self.point, "plane point")
        self.n = unit_vector(self.normal, "plane normal")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        return ca.dot(ca.SX(self.n), p - ca.SX(self.p0))


@dataclass
class Sphere(Constraint):
    """``(|p - c|^2 - r^2) / (2 r) = 0``: the tool on a sphere, touching from outside
    (``inside = false``, lam > 0 pushes outward) or from inside (``inside = true``)."""

    type = "sphere"

    center: Sequence[float] = (0.0, 0.0, 0.0)
    radius: float = 1.0
    inside: bool = False

    def __post_init__(self):
        self.c = vec3(self.center, "sphere center")
        self.r = _positive(self.radius, "sphere radius")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        f = (ca.dot(d, d) - self.r ** 2) / (2 * self.r)
        return -f if self.inside else f


@dataclass
class Cylinder(Constraint):
    """Distance to the axis through ``point`` along ``axis`` equals ``radius`` (unit gradient)."""

    type = "cylinder"

    point: Sequence[float] = (0.0, 0.0, 0.0)
    axis: Sequence[float] = (0.0, 0.0, 1.0)
    radius: float = 1.0
    inside: bool = False

    def __post_init__(self):
        self.c = vec3(self.point, "cylinder point")
        self.a = unit_vector(self.axis, "cylinder axis")
        self.r = _positive(self.radius, "cylinder radius")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        a = ca.SX(self.a)
        d = d - ca.dot(d, a) * a
        f = (ca.dot(d, d) - self.r ** 2) / (2 * self.r)
        return -f if self.inside else f


@dataclass
class Line(Constraint):
    """The frame origin stays on a line (m = 2): ``[e1; e2] . (p - p0) = 0``."""

    type = "line"

    point: Sequence[float] = (0.0, 0.0, 0.0)
    direction: Sequence[float] = (1.0, 0.0, 0.0)
    m = 2

    def __post_init__(self):
        self.p0 = vec3(self.point, "line point")
        self.basis = orthonormal_complement(unit_vector(self.direction, "line direction"))

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.p0)
        return ca.vertcat(*[ca.dot(ca.SX(e), d) for e in self.basis])


@dataclass
class Point(Constraint):
    """The frame origin is fixed at a point (m = 3)."""

    type = "point"

    point: Sequence[float] = (0.0, 0.0, 0.0)
    m = 3

    def __post_init__(self):
        self.p0 = vec3(self.point, "point")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        return p - ca.SX(self.p0)


@dataclass
class AxisAlignment(Constraint):
    """A tool axis (in the frame) is kept along a world direction (m = 2).

    ``F = [e1; e2] . (R a)`` with ``e1, e2`` orthogonal to ``direction``; lam are
    torques (N·m) about ``e2`` and ``-e1`` for a unit axis.
    """

    force_unit = "N m"
    type = "axis"

    axis: Sequence[float] = (0.0, 0.0, 1.0)
    direction: Sequence[float] = (0.0, 0.0, -1.0)
    m = 2

    def __post_init__(self):
        self.a = unit_vector(self.axis, "tool axis")
        self.basis = orthonormal_complement(unit_vector(self.direction, "axis direction"))

    def expr(self, kin):
        R, _ = kin.placement(self.frame)
        aw = ca.mtimes(R, ca.SX(self.a))
        return ca.vertcat(*[ca.dot(ca.SX(e), aw) for e in self.basis])


@dataclass
class Expression(Constraint):
    """User expression(s) of ``x y z p r00..r22 q q0..``, one per equation."""

    force_unit = "1"
    type = "expression"

    expressions: Sequence[str] = ()

    def __post_init__(self):
        if isinstance(self.expressions, str):
            self.expressions = [self.expressions]
        if not self.expressions:
            raise ConstraintError("expression constraint needs at least one expression")
        self.m = len(self.expressions)

    def expr(self, kin):
        from hybridgen.symbolic.expression import parse
        names = kin.names(self.frame)
        rows = []
        for k, text in enumerate(self.expressions):
            e = parse(text, names, what=f"constraint expression {k}")
            if e.numel() != 1:
                raise ConstraintError(f"constraint expression {k} ({text!r}) must be scalar, "
                                      f"got {e.numel()} entries; use one string per equation")
            rows.append(e)
        return ca.vertcat(*rows)


@dataclass
class Stack(Constraint):
    """Several constraints stacked: ``F = [F_1; F_2; ...]``."""

    type = "stack"

    parts: Sequence[Constraint] = ()

    def __post_init__(self):
        if not self.parts:
            raise ConstraintError("a constraint stack needs at least one constraint")
        self.m = sum(p.m for p in self.parts)

    def expr(self, kin):
        """All parts' equations stacked (m x 1 SX)."""
        return ca.vertcat(*[p.expr(kin) for p in self.parts])

    def describe(self) -> str:
        """The parts' descriptions joined with ``; ``."""
        return " + ".join(p.describe() for p in self.parts)


CONSTRAINTS = {"plane": Plane, "sphere": Sphere, "cylinder": Cylinder, "line": Line, "point": Point,
               "axis": AxisAlignment, "expression": Expression}


def make_from_registry(registry: dict, what: str, kind: str, params: dict):
    """Instantiate ``registry[kind](**params)``; unknown types and keys raise :class:`ConstraintError`."""
    import dataclasses
    if kind not in registry:
        raise ConstraintError(f"unknown {what} type {kind!r}; known types: {', '.join(registry)}")
    cls = registry[kind]
    try:
        return cls(**params)
    except TypeError as exc:
        allowed = [f.name for f in dataclasses.fields(cls)]
        raise ConstraintError(f"{what} {kind!r}: {exc}; allowed keys: {', '.join(allowed)}") from None


def make_constraint(kind: str, **params) -> Constraint:
    """Build a constraint from its registry name and parameters (raises on unknown keys)."""
    return make_from_registry(CONSTRAINTS, "constraint", kind, params)
