"""Task coordinates ``s1(q)`` along the constraint manifold (paper eq. (19)).

``z = s(q) = [s1(q); F(q)]`` must have a non-singular Jacobian ``S = [S1; J]``
along the task: choose ``n - m`` coordinates that, together with the constraint,
fix the configuration locally (e.g. the two in-plane positions of a tool on a
table, plus joint coordinates to fix the redundancy of a 7-DoF arm).

Registry: :data:`COORDINATES` maps the task-file ``type`` to the class; each class
carries its ``type`` and exposes its normalised parameters as public attributes
(``d`` unit direction and ``o`` origin of a position, ``c`` centre, ``a`` unit axis,
``basis`` of a cylinder angle, :meth:`JointCoordinate.index`).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from hybridgen.symbolic.constraint import FrameKinematics, make_from_registry, unit_vector, vec3
from hybridgen.errors import ConstraintError
from hybridgen.symbolic import exact

__all__ = ["Coordinate", "Position", "Orientation", "SphereAngle", "CylinderCoordinate", "JointCoordinate",
           "ExpressionCoordinate", "COORDINATES", "make_coordinate", "periodic_mask", "wrap_error",
           "CHART_RADIUS_WARN"]

#: ``check`` warns where the arguments of an angle's ``atan2(a, b)`` come closer to (0, 0) than this
#: radius ``hypot(a, b)``: 0.1 for rotation entries (the axis within 6 degrees of the chart's pole),
#: 0.01 m for positions (the frame within 1 cm of the axis or centre the angle is measured about).
CHART_RADIUS_WARN = {"1": 0.1, "m": 0.01}

_AXIS_NAMES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass
class Coordinate:
    """Base class: ``size`` scalar coordinates on frame ``frame`` (None: the task's frame)."""

    frame: str | None = field(default=None, kw_only=True)
    size = 1
    #: Task-file ``type`` of the coordinate (public: the oracle dispatches on it).
    type = None

    def expr(self, kin: FrameKinematics):  # pragma: no cover - abstract
        """The coordinates ``s1(q)`` (``size`` x 1 SX) on the frame kinematics ``kin``."""
        raise NotImplementedError

    #: SI unit of the coordinate (``m`` or ``rad``; ``1`` for user expressions).
    unit = "1"

    def label(self, robot=None) -> str:
        """Short name for tables, plots and exported files (e.g. ``position y``)."""
        return self.type

    def unit_for(self, robot) -> str:
        """SI unit of the coordinate on ``robot`` (a joint coordinate depends on the joint's type)."""
        return self.unit

    def periodic_for(self, robot) -> bool:
        """Whether the coordinate is an angle on the whole circle: its motion error is wrapped to (-pi, pi]."""
        return False

    def chart(self, kin):
        """``(radius, unit)`` of the angle's chart, ``radius = hypot(a, b)`` of its ``atan2(a, b)``
        (SX; the chart is singular where it is 0), or None for a coordinate without one."""
        return None


@dataclass
class Position(Coordinate):
    """Position of the frame origin along ``axis`` ('x', 'y', 'z' or a vector), relative to ``origin``."""

    type = "position"
    unit = "m"

    axis: object = "x"
    origin: Sequence[float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if isinstance(self.axis, str):
            if self.axis not in _AXIS_NAMES:
                raise ConstraintError(f"position axis must be 'x', 'y', 'z' or a vector, got {self.axis!r}")
            self.d = np.array(_AXIS_NAMES[self.axis])
        else:
            self.d = unit_vector(self.axis, "position axis")
        self.o = vec3(self.origin, "position origin")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        return ca.dot(ca.SX(self.d), p - ca.SX(self.o))

    def label(self, robot=None) -> str:
        """``position x`` (or ``position [dx, dy, dz]`` for a vector axis)."""
        return f"position {self.axis}" if isinstance(self.axis, str) else f"position {np.round(self.d, 3).tolist()}"


@dataclass
class Orientation(Coordinate):
    """An angle of the frame's orientation: ``roll``, ``pitch`` or ``yaw`` (Z-Y-X Euler angles)."""

    type = "orientation"
    unit = "rad"

    angle: str = "yaw"

    def __post_init__(self):
        if self.angle not in ("roll", "pitch", "yaw"):
            raise ConstraintError(f"orientation angle must be 'roll', 'pitch' or 'yaw', got {self.angle!r}")

    def expr(self, kin):
        R, _ = kin.placement(self.frame)
        if self.angle == "yaw":
            return ca.atan2(R[1, 0], R[0, 0])
        if self.angle == "pitch":
            return ca.atan2(-R[2, 0], ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2))
        return ca.atan2(R[2, 1], R[2, 2])

    def periodic_for(self, robot) -> bool:
        """Roll and yaw cover the circle; pitch stays in [-pi/2, pi/2]."""
        return self.angle != "pitch"

    def chart(self, kin):
        """Yaw and pitch: ``hypot(r00, r10) = cos(pitch)``; roll: ``hypot(r21, r22)`` (also ``cos(pitch)``)."""
        R, _ = kin.placement(self.frame)
        if self.angle == "roll":
            return ca.sqrt(R[2, 1] ** 2 + R[2, 2] ** 2), "1"
        return ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2), "1"

    def label(self, robot=None) -> str:
        """``orientation roll|pitch|yaw``."""
        return f"orientation {self.angle}"


@dataclass
class SphereAngle(Coordinate):
    """Azimuth (about z) or elevation (from the x-y plane) of the frame seen from ``center``."""

    type = "sphere"
    unit = "rad"

    center: Sequence[float] = (0.0, 0.0, 0.0)
    angle: str = "azimuth"

    def __post_init__(self):
        self.c = vec3(self.center, "sphere center")
        if self.angle not in ("azimuth", "elevation"):
            raise ConstraintError(f"sphere angle must be 'azimuth' or 'elevation', got {self.angle!r}")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        if self.angle == "azimuth":
            return ca.atan2(d[1], d[0])
        return ca.atan2(d[2], ca.sqrt(d[0] ** 2 + d[1] ** 2))

    def periodic_for(self, robot) -> bool:
        """The azimuth covers the circle; the elevation stays in [-pi/2, pi/2]."""
        return self.angle == "azimuth"

    def chart(self, kin):
        """The distance of the frame from the vertical through the centre (both angles are singular there)."""
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        return ca.sqrt(d[0] ** 2 + d[1] ** 2), "m"

    def label(self, robot=None) -> str:
        """``sphere azimuth|elevation``."""
        return f"sphere {self.angle}"


@dataclass
class CylinderCoordinate(Coordinate):
    """Angle about (``angle``) or height along (``height``) a cylinder's axis.

    The angle is measured from ``reference`` (default world x, or world y if the axis
    is close to x) projected onto the plane normal to the axis, positive about the
    axis; put the reference where the tool works to keep away from the +-pi cut.
    """

    type = "cylinder"

    point: Sequence[float] = (0.0, 0.0, 0.0)
    axis: Sequence[float] = (0.0, 0.0, 1.0)
    which: str = "angle"
    reference: Sequence[float] | None = None

    def __post_init__(self):
        self.c = vec3(self.point, "cylinder point")
        self.a = unit_vector(self.axis, "cylinder axis")
        if self.reference is None:
            ref = np.array([1.0, 0.0, 0.0]) if abs(self.a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        else:
            ref = unit_vector(self.reference, "cylinder reference direction")
        e1 = ref - exact.dot(ref, self.a) * self.a
        if exact.norm(e1) < 1e-9:
            raise ConstraintError("cylinder reference direction must not be parallel to the axis")
        e1 = exact.unit(e1)
        self.basis = (e1, np.cross(self.a, e1))
        if self.which not in ("angle", "height"):
            raise ConstraintError(f"cylinder coordinate must be 'angle' or 'height', got {self.which!r}")

    def expr(self, kin):
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        if self.which == "height":
            return ca.dot(ca.SX(self.a), d)
        return ca.atan2(ca.dot(ca.SX(self.basis[1]), d), ca.dot(ca.SX(self.basis[0]), d))

    def periodic_for(self, robot) -> bool:
        """The angle covers the circle."""
        return self.which == "angle"

    def chart(self, kin):
        """The angle: the distance of the frame from the axis."""
        if self.which != "angle":
            return None
        _, p = kin.placement(self.frame)
        d = p - ca.SX(self.c)
        a, b = ca.dot(ca.SX(self.basis[1]), d), ca.dot(ca.SX(self.basis[0]), d)
        return ca.sqrt(a ** 2 + b ** 2), "m"

    def label(self, robot=None) -> str:
        """``cylinder angle|height``."""
        return f"cylinder {self.which}"

    def unit_for(self, robot) -> str:
        """``rad`` for the angle, ``m`` for the height."""
        return "m" if self.which == "height" else "rad"


@dataclass
class JointCoordinate(Coordinate):
    """A joint coordinate ``q_i`` (by name or index), e.g. to fix a 7-DoF arm's redundancy."""

    type = "joint"

    joint: object = 0

    def index(self, joint_names) -> int:
        """Position of the joint in ``joint_names`` (raises :class:`ConstraintError`)."""
        names = list(joint_names)
        if isinstance(self.joint, str):
            if self.joint not in names:
                raise ConstraintError(f"joint coordinate: no joint {self.joint!r} (joints: {', '.join(names)})")
            return names.index(self.joint)
        if isinstance(self.joint, bool) or not isinstance(self.joint, numbers.Integral):
            raise ConstraintError(f"joint coordinate: joint must be a joint name or an integer index, "
                                  f"got {self.joint!r}")
        k = int(self.joint)
        if not 0 <= k < len(names):
            raise ConstraintError(f"joint coordinate: index {k} out of range 0..{len(names) - 1}")
        return k

    def expr(self, kin):
        return kin.q[self.index(kin.robot.joint_names)]

    def label(self, robot=None) -> str:
        """``joint <name>``."""
        return f"joint {robot.joint_names[self.index(robot.joint_names)] if robot is not None else self.joint}"

    def periodic_for(self, robot) -> bool:
        """A continuous (unlimited revolute) joint covers the circle."""
        return bool(robot.joints[self.index(robot.joint_names)].continuous)

    def unit_for(self, robot) -> str:
        """``rad`` for a revolute or continuous joint, ``m`` for a prismatic one."""
        j = robot.joints[self.index(robot.joint_names)]
        return "m" if j.kind == "prismatic" else "rad"


@dataclass
class ExpressionCoordinate(Coordinate):
    """A user expression of ``x y z p r00..r22 q q0..``."""

    type = "expression"

    expression: str = ""
    #: an angle on the circle (motion error wrapped to (-pi, pi]); None: when the expression is atan2(a, b)
    periodic: object = None

    def __post_init__(self):
        if self.periodic is not None and not isinstance(self.periodic, bool):
            raise ConstraintError(f"coordinate expression: periodic must be true or false, got {self.periodic!r}")

    def periodic_for(self, robot) -> bool:
        """``periodic`` as given, else whether the expression is ``atan2(a, b)`` as a whole."""
        if self.periodic is not None:
            return self.periodic
        from hybridgen.spec.expr import atan2_arguments
        return atan2_arguments(self.expression) is not None

    def chart(self, kin):
        """For ``atan2(a, b)``: ``hypot(a, b)``, unit ``1`` when ``a`` and ``b`` use only rotation entries."""
        from hybridgen.spec.expr import atan2_arguments, names_used
        from hybridgen.symbolic.expression import parse
        args = atan2_arguments(self.expression)
        if args is None:
            return None
        names = kin.names(self.frame)
        a, b = (parse(x, names, what="coordinate expression") for x in args)
        used = names_used(args[0]) | names_used(args[1])
        unit = "1" if used and all(u.startswith("r") for u in used) else "m"
        return ca.sqrt(a ** 2 + b ** 2), unit

    def expr(self, kin):
        from hybridgen.symbolic.expression import parse
        e = parse(self.expression, kin.names(self.frame), what="coordinate expression")
        if e.numel() != 1:
            raise ConstraintError(f"coordinate expression {self.expression!r} must be scalar")
        return e

    def label(self, robot=None) -> str:
        """The expression text (shortened)."""
        text = " ".join(self.expression.split())
        return text if len(text) <= 28 else text[:25] + "..."


COORDINATES = {"position": Position, "orientation": Orientation, "sphere": SphereAngle,
               "cylinder": CylinderCoordinate, "joint": JointCoordinate, "expression": ExpressionCoordinate}


def make_coordinate(kind: str, **params) -> Coordinate:
    """Build a coordinate from its registry name and parameters (raises on unknown keys)."""
    return make_from_registry(COORDINATES, "coordinate", kind, params)


def periodic_mask(coordinates, robot) -> list:
    """One bool per scalar task coordinate: whether it is an angle whose error lives on the circle."""
    return [bool(c.periodic_for(robot)) for c in coordinates for _ in range(c.size)]


def wrap_error(e, mask):
    """The motion error ``e`` (SX, nz x 1) with its periodic entries wrapped to (-pi, pi].

    ``e - 2 pi ceil((e - pi) / (2 pi))``: the same value where ``|e| < pi``, so a reference that
    crosses the branch cut of an ``atan2`` coordinate sees no 2 pi jump.
    """
    if not any(mask):
        return e
    rows = []
    for i, periodic in enumerate(mask):
        x = e[i]
        rows.append(x - 2 * np.pi * ca.ceil((x - np.pi) / (2 * np.pi)) if periodic else x)
    return ca.vertcat(*rows)
