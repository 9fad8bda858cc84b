"""Robot descriptions: loading URDF arms into a Pinocchio model.

A :class:`Robot` wraps a Pinocchio ``Model`` restricted to the joint types that
hybridgen can express symbolically (revolute and prismatic, axis-aligned or
not, and continuous revolute joints).  Pinocchio is the parser and the numeric
oracle; the symbolic kinematics and dynamics live in :mod:`hybridgen.symbolic.dynamics`.

Generalised coordinates
-----------------------
hybridgen always uses one coordinate per degree of freedom (``nq == nv``).  A
continuous joint, which Pinocchio stores as ``(cos θ, sin θ)``, is represented
by its angle ``θ``; :meth:`Robot.pin_q` converts to Pinocchio's configuration.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from importlib import metadata
from typing import Iterable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from hybridgen.errors import FrameError, RobotError, UnsupportedJointError
from hybridgen.symbolic import exact
from hybridgen.symbolic.linalg import snap as _snap, snap_rotation as _snap_rotation

__all__ = ["Robot", "JointInfo", "EXAMPLE_ROBOTS", "example_robots_dir", "load_robot", "planar_arm", "snap_model",
           "describe_robots"]

# Joint kinds hybridgen supports: Pinocchio short name -> (kind, axis or None, continuous)
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
_SUPPORTED = {}
for _a, _v in _AXES.items():
    _SUPPORTED[f"JointModelR{_a}"] = ("revolute", _v, False)
    _SUPPORTED[f"JointModelRUB{_a}"] = ("revolute", _v, True)
    _SUPPORTED[f"JointModelP{_a}"] = ("prismatic", _v, False)
_SUPPORTED["JointModelRevoluteUnaligned"] = ("revolute", None, False)
_SUPPORTED["JointModelRevoluteUnboundedUnaligned"] = ("revolute", None, True)
_SUPPORTED["JointModelPrismaticUnaligned"] = ("prismatic", None, False)
#: A URDF limit at or beyond this magnitude is "no limit" (Pinocchio's default is the largest double).
_UNBOUNDED = 1e10


@dataclass(frozen=True)
class ExampleRobot:
    """An arm shipped in the ``example-robot-data`` wheel."""

    urdf: str
    lock: tuple[str, ...] = ()
    tool_frame: str = ""
    description: str = ""


EXAMPLE_ROBOTS: dict[str, ExampleRobot] = {
    "panda": ExampleRobot("panda_description/urdf/panda.urdf",
                          ("panda_finger_joint1", "panda_finger_joint2"), "panda_hand_tcp",
                          "Franka Emika Panda, 7 DoF (fingers locked)"),
    "ur3": ExampleRobot("ur_description/urdf/ur3_robot.urdf", (), "tool0", "Universal Robots UR3, 6 DoF"),
    "ur5": ExampleRobot("ur_description/urdf/ur5_robot.urdf", (), "tool0", "Universal Robots UR5, 6 DoF"),
    "ur10": ExampleRobot("ur_description/urdf/ur10_robot.urdf", (), "tool0", "Universal Robots UR10, 6 DoF"),
    "kinova": ExampleRobot("kinova_description/robots/kinova.urdf", (), "j2s6s200_end_effector",
                           "Kinova Jaco2 j2s6s200, 6 DoF (3 continuous joints)"),
    "z1": ExampleRobot("z1_description/urdf/z1.urdf", ("jointGripper",), "gripperStator",
                       "Unitree Z1, 6 DoF (gripper locked)"),
    "so_arm": ExampleRobot("so_arm_description/urdf/so101.urdf", ("gripper",), "gripper_frame_link",
                           "SO-ARM101, 5 DoF (gripper locked)"),
    "xarm": ExampleRobot("xarm_description/urdf/xarm7.urdf", (), "link_eef", "UFactory xArm7, 7 DoF"),
    # issue 21b: a light-wrist arm
    "tiago": ExampleRobot("tiago_description/robots/tiago_no_hand.urdf",
                          ("torso_lift_joint", "head_1_joint", "head_2_joint", "wheel_left_joint",
                           "wheel_right_joint"), "wrist_ft_tool_link",
                          "PAL TIAGo arm, 7 DoF (torso lift, head and wheels locked; light wrist)"),
    "double_pendulum": ExampleRobot("double_pendulum_description/urdf/double_pendulum_continuous.urdf",
                                    (), "link2", "double pendulum with continuous joints"),
}
EXAMPLE_ALIASES = {"so101": "so_arm", "xarm7": "xarm", "kinova_jaco": "kinova"}


def example_robots_dir() -> str:
    """Folder of the URDFs shipped by the ``example-robot-data`` wheel.

    Raises
    ------
    RobotError
        If the wheel is not installed.
    """
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError as exc:  # pragma: no cover - install problem
        raise RobotError("the 'example-robot-data' wheel is not installed; "
                         "run `pip install example-robot-data`") from exc
    path = str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    if not os.path.isdir(path):  # pragma: no cover - install problem
        raise RobotError(f"example-robot-data is installed but {path} does not exist")
    return path


@dataclass(frozen=True)
class JointInfo:
    """One degree of freedom of a :class:`Robot`.

    Attributes
    ----------
    name : str
    index : int
        Pinocchio joint index (1-based; 0 is the universe).
    parent : int
        Pinocchio index of the parent joint (0 for the base).
    kind : {'revolute', 'prismatic'}
    axis : numpy.ndarray
        Unit axis in the joint frame.
    continuous : bool
        True when Pinocchio stores the joint as ``(cos, sin)``.
    placement_R, placement_p : numpy.ndarray
        Constant placement of the joint frame in the parent joint frame.
    mass, com, inertia : float, numpy.ndarray, numpy.ndarray
        Inertia of the body carried by the joint (inertia about the centre of mass).
    """

    name: str
    index: int
    parent: int
    kind: str
    axis: np.ndarray
    continuous: bool
    placement_R: np.ndarray
    placement_p: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray


class Robot:
    """A fixed-base serial or tree arm with revolute/prismatic joints.

    Use :meth:`from_urdf`, :meth:`from_example` or :func:`planar_arm` to build one.

    Parameters
    ----------
    model : pinocchio.Model
        Model with supported joints only.
    name : str
        Short name used in generated symbol names.
    tool_frame : str, optional
        Default frame for constraints.
    """

    def __init__(self, model: pin.Model, name: str, tool_frame: str = ""):
        # one model for the symbolic and the numeric side: the placements without the
        # rounding noise of the URDF's rpy (linalg.snap), in the Pinocchio model as well
        self.model = model = snap_model(model)
        self.name = name
        self.joints: list[JointInfo] = []
        for jid in range(1, model.njoints):
            jm = model.joints[jid]
            short = jm.shortname()
            if short not in _SUPPORTED:
                raise UnsupportedJointError(
                    f"robot '{name}': joint '{model.names[jid]}' is of type {short}, which hybridgen "
                    f"does not support (only revolute, continuous and prismatic joints); lock it "
                    f"(Python: lock=['{model.names[jid]}'], task file: robot.lock = ['{model.names[jid]}'])")
            kind, axis, continuous = _SUPPORTED[short]
            if axis is None:
                axis = _joint_axis(model, jid, kind)
                norm = exact.norm(axis) if np.all(np.isfinite(axis)) else math.nan
                if not math.isfinite(norm) or norm < 1e-9:
                    raise RobotError(f"robot '{name}': joint '{model.names[jid]}' has the axis "
                                     f"{np.asarray(axis).tolist()}, which cannot be normalised; give a finite, "
                                     f"non-zero axis")
                axis = axis / norm
            M = model.jointPlacements[jid]
            Y = model.inertias[jid]
            _check_body(name, model.names[jid], M, Y)
            self.joints.append(JointInfo(
                name=model.names[jid], index=jid, parent=int(model.parents[jid]), kind=kind,
                axis=_snap(np.asarray(axis, dtype=float)), continuous=continuous,
                placement_R=_snap(M.rotation), placement_p=_snap(M.translation),
                mass=float(Y.mass), com=np.array(Y.lever, dtype=float),
                inertia=np.array(Y.inertia, dtype=float)))
        if not self.joints:
            raise RobotError(f"robot '{name}' has no movable joint left; check robot.lock / robot.joints")
        g = np.asarray(model.gravity.linear, dtype=float)
        if not np.all(np.isfinite(g)):
            raise RobotError(f"robot '{name}': gravity {g.tolist()} is not finite")
        for fr in model.frames:
            if not (np.all(np.isfinite(fr.placement.translation)) and np.all(np.isfinite(fr.placement.rotation))):
                raise RobotError(f"robot '{name}': frame '{fr.name}' has a non-finite placement (origin xyz/rpy)")
        self.nq = len(self.joints)
        self.tool_frame = tool_frame
        # identified model terms ([robot.identified]): armature (also in the Pinocchio model, whose
        # crba/rnea add it) and joint friction tau_f = viscous q' + coulomb tanh(q' / coulomb_vel)
        self.armature = np.array([float(model.armature[model.joints[j.index].idx_v]) for j in self.joints])
        self.viscous = np.zeros(self.nq)
        self.coulomb = np.zeros(self.nq)
        self.coulomb_vel = 0.05
        self._symbolic = None

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_urdf(cls, path: str, *, lock: Iterable[str] | Mapping[str, float] = (),
                  joints: Sequence[str] | None = None, name: str | None = None,
                  tool_frame: str = "") -> "Robot":
        """Load a URDF file.

        Parameters
        ----------
        path : str
            URDF file.
        lock : list of str or dict
            Joints to lock (at 0, or at the value given in a dict).
        joints : list of str, optional
            Joints to keep; every other movable joint is locked at 0.
        name : str, optional
            Short name (default: the file's stem).
        tool_frame : str, optional
            Default constraint frame (default: the last frame of the model).
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise RobotError(f"URDF file '{path}' does not exist; give an existing path or the short "
                             f"name of a shipped robot ({', '.join(sorted(EXAMPLE_ROBOTS))})")
        try:
            model = snap_model(pin.buildModelFromUrdf(path))  # before _reduce: as bench/pinocchio_baseline
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
            raise RobotError(f"cannot parse URDF '{path}': {exc}") from exc
        name = name or _identifier(os.path.splitext(os.path.basename(path))[0])
        model = _reduce(model, lock, joints, name)
        _refuse_mimic(path, model, name)
        if not tool_frame:
            tool_frame = model.frames[len(model.frames) - 1].name
        return cls(model, name, tool_frame)

    @classmethod
    def from_example(cls, name: str, *, lock: Iterable[str] | Mapping[str, float] | None = None,
                     joints: Sequence[str] | None = None) -> "Robot":
        """Load an arm of ``example-robot-data`` by short name (see :data:`EXAMPLE_ROBOTS`).

        ``lock=None`` applies the default lock list (e.g. Panda's fingers).
        """
        key = EXAMPLE_ALIASES.get(name, name)
        if key not in EXAMPLE_ROBOTS:
            raise RobotError(f"unknown robot '{name}'; shipped robots: {', '.join(sorted(EXAMPLE_ROBOTS))} "
                             f"(or give a URDF path, or 'planar' with links)")
        ex = EXAMPLE_ROBOTS[key]
        return cls.from_urdf(os.path.join(example_robots_dir(), ex.urdf),
                             lock=ex.lock if lock is None else lock, joints=joints, name=key,
                             tool_frame=ex.tool_frame)

    # ------------------------------------------------------------------ queries
    @property
    def joint_names(self) -> list[str]:
        """Names of the model's joints, in configuration order."""
        return [j.name for j in self.joints]

    @property
    def frame_names(self) -> list[str]:
        """Names of every frame of the model."""
        return [f.name for f in self.model.frames]

    def frame_id(self, frame: str) -> int:
        """Pinocchio index of ``frame``; raises :class:`FrameError` with suggestions."""
        if not isinstance(frame, str) or not self.model.existFrame(frame):
            names = self.frame_names
            close = [n for n in names if isinstance(frame, str) and (frame.lower() in n.lower()
                                                                  or n.lower() in frame.lower())]
            hint = f"; did you mean {', '.join(repr(c) for c in close[:4])}?" if close else ""
            raise FrameError(f"robot '{self.name}' has no frame {frame!r}{hint} "
                             f"(frames: {', '.join(names[1:])})")
        matches = [i for i, f in enumerate(self.model.frames) if f.name == frame]
        rank = {pin.FrameType.BODY: 0, pin.FrameType.OP_FRAME: 1}
        return min(matches, key=lambda i: (rank.get(self.model.frames[i].type, 2), i))

    def pin_q(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration of hybridgen coordinates ``q`` (angles for continuous joints)."""
        q = np.asarray(q, dtype=float).reshape(-1)
        out = np.zeros(self.model.nq)
        for k, j in enumerate(self.joints):
            iq = self.model.joints[j.index].idx_q
            if j.continuous:
                out[iq], out[iq + 1] = math.cos(q[k]), math.sin(q[k])
            else:
                out[iq] = q[k]
        return out

    def pin_v(self, v: np.ndarray) -> np.ndarray:
        """Pinocchio velocity vector (same layout as hybridgen's; joints in model order)."""
        v = np.asarray(v, dtype=float).reshape(-1)
        out = np.zeros(self.model.nv)
        for k, j in enumerate(self.joints):
            out[self.model.joints[j.index].idx_v] = v[k]
        return out

    def random_q(self, rng: np.random.Generator, scale: float = math.pi) -> np.ndarray:
        """Random configuration within joint limits where they are finite, else in [-scale, scale]."""
        q = np.empty(self.nq)
        for k, j in enumerate(self.joints):
            lo, hi = -scale, scale
            if not j.continuous:
                iq = self.model.joints[j.index].idx_q
                llo, lhi = self.model.lowerPositionLimit[iq], self.model.upperPositionLimit[iq]
                if abs(llo) < 1e6 and abs(lhi) < 1e6 and lhi > llo:
                    lo, hi = max(lo, llo), min(hi, lhi)
            q[k] = rng.uniform(lo, hi)
        return q

    # ------------------------------------------------------------------ limits (URDF <limit>)
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` joint position limits in hybridgen coordinates (rad or m).

        Continuous joints, and limits Pinocchio stores as unbounded (``|limit| >= 1e10``, an
        empty range or a non-finite value), are ``-inf`` / ``+inf``.
        """
        lo, hi = np.full(self.nq, -np.inf), np.full(self.nq, np.inf)
        for k, j in enumerate(self.joints):
            if j.continuous:
                continue
            iq = self.model.joints[j.index].idx_q
            a, b = float(self.model.lowerPositionLimit[iq]), float(self.model.upperPositionLimit[iq])
            if math.isfinite(a) and math.isfinite(b) and b > a:
                lo[k] = a if abs(a) < _UNBOUNDED else -np.inf
                hi[k] = b if abs(b) < _UNBOUNDED else np.inf
        return lo, hi

    def velocity_limits(self) -> np.ndarray:
        """Joint speed limits ``|qdot| <= limit`` (rad/s or m/s); ``inf`` where the URDF gives none (0 or unbounded)."""
        return self._positive_limits(self.model.velocityLimit)

    def effort_limits(self) -> np.ndarray:
        """Joint torque/force limits ``|u| <= limit`` (N m or N); ``inf`` where the URDF gives none (0 or unbounded)."""
        return self._positive_limits(self.model.effortLimit)

    def _positive_limits(self, values) -> np.ndarray:
        out = np.full(self.nq, np.inf)
        for k, j in enumerate(self.joints):
            v = float(values[self.model.joints[j.index].idx_v])
            if math.isfinite(v) and 0.0 < v < _UNBOUNDED:
                out[k] = v
        return out

    # ------------------------------------------------------------------ identified model (issue 24)
    @property
    def identified(self) -> bool:
        """True when the model has armature or joint friction terms."""
        return bool(np.any(self.armature != 0) or np.any(self.viscous != 0) or np.any(self.coulomb != 0))

    def joint_friction(self, qdot: np.ndarray) -> np.ndarray:
        """The model's joint friction ``viscous q' + coulomb tanh(q' / coulomb_vel)`` (numeric)."""
        qdot = np.asarray(qdot, dtype=float)
        return self.viscous * qdot + self.coulomb * np.tanh(qdot / self.coulomb_vel)

    def inertial_parameters(self) -> np.ndarray:
        """``(n, 10)`` dynamic parameters of the bodies, Pinocchio's order (m, m c, I about the joint frame)."""
        return np.array([np.asarray(self.model.inertias[j.index].toDynamicParameters(), dtype=float)
                         for j in self.joints])

    def with_identified(self, *, armature=None, viscous=None, coulomb=None, coulomb_vel=None,
                        inertial=None) -> "Robot":
        """A copy of this robot with identified model terms (the ``[robot.identified]`` table).

        Parameters
        ----------
        armature, viscous, coulomb : float or sequence of float, optional
            Per joint (a scalar applies to every joint), >= 0; None keeps the current values.
        coulomb_vel : float, optional
            Velocity scale (rad/s) of the Coulomb friction's tanh, > 0.
        inertial : sequence of float, optional
            ``10 n`` dynamic parameters (Pinocchio's order, per joint) replacing the bodies' inertias.

        Returns
        -------
        Robot

        Raises
        ------
        RobotError
            For a wrong size, a negative value or a physically impossible body.
        """
        n = self.nq

        def vec(v, what, cur):
            if v is None:
                return cur.copy()
            arr = np.full(n, float(v)) if np.isscalar(v) else np.asarray(v, dtype=float).reshape(-1)
            if arr.shape != (n,):
                raise RobotError(f"robot '{self.name}': identified {what} must have {n} entries (one per joint), "
                                 f"got {arr.size}")
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise RobotError(f"robot '{self.name}': identified {what} must be finite and >= 0, got "
                                 f"{arr.tolist()}")
            return arr

        arm = vec(armature, "armature", self.armature)
        model = pin.Model(self.model)
        if inertial is not None:
            pi = np.asarray(inertial, dtype=float).reshape(-1)
            if pi.size != 10 * n or not np.all(np.isfinite(pi)):
                raise RobotError(f"robot '{self.name}': identified inertial must have 10 x {n} = {10 * n} finite "
                                 f"numbers (10 per joint), got {pi.size}")
            for k, j in enumerate(self.joints):
                if pi[10 * k] <= 0:
                    raise RobotError(f"robot '{self.name}': identified inertial: the mass of the body of joint "
                                     f"'{j.name}' must be positive, got {pi[10 * k]!r}")
                model.inertias[j.index] = pin.Inertia.FromDynamicParameters(pi[10 * k:10 * k + 10])
        a = np.array(model.armature, dtype=float)
        for k, j in enumerate(self.joints):
            a[model.joints[j.index].idx_v] = arm[k]
        model.armature = a
        out = Robot(model, self.name, self.tool_frame)
        out.viscous = vec(viscous, "viscous", self.viscous)
        out.coulomb = vec(coulomb, "coulomb", self.coulomb)
        cv = self.coulomb_vel if coulomb_vel is None else float(coulomb_vel)
        if not (math.isfinite(cv) and cv > 0):
            raise RobotError(f"robot '{self.name}': identified coulomb_vel must be > 0, got {coulomb_vel!r}")
        out.coulomb_vel = cv
        return out

    def symbolic(self):
        """The :class:`hybridgen.symbolic.dynamics.SymbolicModel` of this robot (cached)."""
        if self._symbolic is None:
            from hybridgen.symbolic.dynamics import SymbolicModel
            self._symbolic = SymbolicModel(self)
        return self._symbolic

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, joints={self.joint_names})"


def snap_model(model: pin.Model) -> pin.Model:
    """A copy of ``model`` whose joint and frame placements are snapped.

    Rotations by :func:`~hybridgen.symbolic.linalg.snap_rotation` (entries within 1e-9 of
    0 or +-1 made exact where the result stays a rotation: URDFs write pi/2 with a few
    digits, ``1.57079632679`` in the UR5), translations by
    :func:`~hybridgen.symbolic.linalg.snap` (1e-12).  The exact zeros keep the symbolic
    expressions small.  :class:`Robot` keeps this model, so Pinocchio, the MuJoCo model
    and the generated code all compute with the same placements.

    Parameters
    ----------
    model : pinocchio.Model

    Returns
    -------
    pinocchio.Model
    """
    model = pin.Model(model)
    for jid in range(1, model.njoints):
        M = model.jointPlacements[jid]
        model.jointPlacements[jid] = pin.SE3(_snap_rotation(M.rotation), _snap(M.translation))
    for i in range(len(model.frames)):
        f = model.frames[i]
        f.placement = pin.SE3(_snap_rotation(f.placement.rotation), _snap(f.placement.translation))
        model.frames[i] = f
    return model


def _joint_axis(model: pin.Model, jid: int, kind: str) -> np.ndarray:
    """Axis of a one-DoF joint in its own frame: the column of its local Jacobian at the neutral
    configuration (works for every Pinocchio joint model, including the unbounded unaligned
    revolute joint, whose Python binding has no ``axis``)."""
    axis = getattr(model.joints[jid].extract(), "axis", None)
    if axis is not None:
        return np.asarray(axis, dtype=float)
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL)[:, model.joints[jid].idx_v]
    return np.array(J[3:] if kind == "revolute" else J[:3], dtype=float)


#: Relative tolerance of the positive-definiteness check of inertias.
INERTIA_TOL = 1e-9
#: Relative tolerance of the triangle inequality I1 + I2 >= I3 (URDF inertias are often rounded CAD
#: estimates; tests/test_dynamics.py's 'mixed' arm violates it by 2 %).
TRIANGLE_TOL = 0.05


def _check_body(robot: str, joint: str, M, Y) -> None:
    """Physics of the body carried by ``joint``: finite placement, positive finite mass, positive
    definite rotational inertia about the centre of mass satisfying the triangle inequality."""
    where = f"robot '{robot}': joint '{joint}'"
    if not (np.all(np.isfinite(M.translation)) and np.all(np.isfinite(M.rotation))):
        raise RobotError(f"{where} has a non-finite origin (xyz/rpy) {np.asarray(M.translation).tolist()}")
    mass = float(Y.mass)
    if not math.isfinite(mass) or mass <= 0:
        raise RobotError(f"{where}: the mass of the body it carries must be positive and finite, got {mass!r}; "
                         f"give the link an <inertial> with a positive mass, or lock the joint")
    com, inertia = np.asarray(Y.lever, dtype=float), np.asarray(Y.inertia, dtype=float)
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
        raise RobotError(f"{where}: the centre of mass {com.tolist()} or the inertia of the body it carries is not "
                         f"finite")
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    scale = max(float(np.max(np.abs(eig))), 1e-300)
    if eig[0] <= INERTIA_TOL * scale:
        raise RobotError(f"{where}: the rotational inertia of the body it carries must be positive definite, got "
                         f"eigenvalues {np.round(eig, 12).tolist()}")
    a, b, c = eig
    if a + b < c * (1 - TRIANGLE_TOL):
        raise RobotError(f"{where}: the principal inertias {np.round(eig, 12).tolist()} of the body it carries "
                         f"break the triangle inequality (I1 + I2 >= I3, {TRIANGLE_TOL:.0%} tolerance): no rigid body "
                         f"has them")


def _refuse_mimic(path: str, model: pin.Model, name: str) -> None:
    """Mimic joints are not independent coordinates: refuse them unless they are locked."""
    import xml.etree.ElementTree as ET
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:  # pinocchio parsed it; leave the XML details to it
        return
    movable = {model.names[i] for i in range(1, model.njoints)}
    for joint in root.iter("joint"):
        if joint.find("mimic") is not None and joint.get("name") in movable:
            j = joint.get("name")
            raise UnsupportedJointError(
                f"robot '{name}': joint '{j}' is a mimic joint (it copies '{joint.find('mimic').get('joint')}'), "
                f"which hybridgen does not support as an independent coordinate; lock it "
                f"(Python: lock=['{j}'], task file: robot.lock = ['{j}'])")


def _identifier(text: str) -> str:
    out = "".join(c if c.isalnum() else "_" for c in text).strip("_").lower()
    return out if out and not out[0].isdigit() else f"r_{out}"


def _reduce(model: pin.Model, lock, joints, name: str) -> pin.Model:
    """Lock joints (by name) with ``pinocchio.buildReducedModel``."""
    movable = [model.names[i] for i in range(1, model.njoints)]
    values: dict[str, float] = {}
    if isinstance(lock, Mapping):
        values = {str(k): float(v) for k, v in lock.items()}
    else:
        if isinstance(lock, str):
            raise RobotError(f"robot '{name}': lock must be a list of joint names, not the string {lock!r}")
        values = {str(k): 0.0 for k in lock}
    if joints is not None:
        for j in joints:
            if j not in movable:
                raise RobotError(f"robot '{name}': joint {j!r} in the joint subset does not exist "
                                 f"(movable joints: {', '.join(movable)})")
        for j in movable:
            if j not in joints:
                values.setdefault(j, 0.0)
    for j in values:
        if j not in movable:
            raise RobotError(f"robot '{name}': cannot lock joint {j!r}: no such movable joint "
                             f"(movable joints: {', '.join(movable)})")
    if not values:
        return model
    qref = pin.neutral(model)
    ids = []
    for j, val in values.items():
        jid = model.getJointId(j)
        jm = model.joints[jid]
        if jm.nq == 1:
            qref[jm.idx_q] = val
        elif jm.shortname().startswith(("JointModelRUB", "JointModelRevoluteUnbounded")):
            qref[jm.idx_q:jm.idx_q + 2] = (math.cos(val), math.sin(val))
        ids.append(jid)
    return pin.buildReducedModel(model, sorted(ids), qref)


def planar_arm(n: int = 2, lengths: Sequence[float] | float = 1.0, masses: Sequence[float] | float = 1.0,
               inertias: Sequence[float] | None = None, coms: Sequence[float] | None = None,
               gravity: float = 9.81, name: str | None = None) -> Robot:
    """A planar serial arm in the vertical x-y plane (gravity along -y), joints about z.

    Parameters
    ----------
    n : int
        Number of links (>= 1).
    lengths, masses : float or sequence of float
        Link lengths (> 0) and masses (> 0).
    inertias : sequence of float, optional
        Inertia of each link about its centre of mass, around z (default: slender rod
        ``m l^2 / 12``).
    coms : sequence of float, optional
        Distance of each centre of mass from its joint along the link (default ``l / 2``).
    gravity : float
        Magnitude of gravity (along -y); 0 for a horizontal arm.

    The tip frame is called ``tip``; each link frame ``link{i}``.
    """
    if not isinstance(n, int) or n < 1:
        raise RobotError(f"planar arm: n must be a positive integer, got {n!r}")

    def vec(v, what):
        arr = np.full(n, float(v)) if np.isscalar(v) else np.asarray(v, dtype=float).reshape(-1)
        if arr.shape != (n,):
            raise RobotError(f"planar arm: {what} must have {n} entries, got {arr.size}")
        return arr

    L = vec(lengths, "lengths")
    M = vec(masses, "masses")
    if not (np.all(np.isfinite(L)) and np.all(np.isfinite(M))) or np.any(L <= 0) or np.any(M <= 0):
        raise RobotError(f"planar arm: lengths and masses must be positive and finite, got lengths {L.tolist()}, "
                         f"masses {M.tolist()}")
    I = M * L ** 2 / 12.0 if inertias is None else vec(inertias, "inertias")
    C = L / 2.0 if coms is None else vec(coms, "coms")
    if not np.all(np.isfinite(I)) or np.any(I <= 0):
        raise RobotError(f"planar arm: inertias must be positive and finite, got {I.tolist()}")
    if not np.all(np.isfinite(C)):
        raise RobotError(f"planar arm: coms must be finite, got {C.tolist()}")
    if not math.isfinite(float(gravity)):
        raise RobotError(f"planar arm: gravity must be finite, got {gravity!r}")
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, -gravity, 0.0]), np.zeros(3))
    parent = 0
    for i in range(n):
        placement = pin.SE3(np.eye(3), np.array([L[i - 1] if i else 0.0, 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        inertia = pin.Inertia(float(M[i]), np.array([C[i], 0.0, 0.0]), np.diag([I[i] * 1e-3, I[i], I[i]]))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, pin.SE3.Identity(), pin.FrameType.BODY))
        parent = jid
    model.addFrame(pin.Frame("tip", parent, pin.SE3(np.eye(3), np.array([L[-1], 0.0, 0.0])),
                             pin.FrameType.OP_FRAME))
    return Robot(model, name or f"planar{n}", "tip")


def load_robot(spec) -> Robot:
    """Build a robot from a short name, a URDF path, or a dict (task-file ``[robot]`` table).

    Dict keys: ``name`` (short name, ``"planar"`` or ignored with ``urdf``), ``urdf``,
    ``lock``, ``joints``, and for planar arms ``n``, ``lengths``, ``masses``,
    ``inertias``, ``coms``, ``gravity``.
    """
    if isinstance(spec, Robot):
        return spec
    if isinstance(spec, str):
        if spec.endswith(".urdf") or os.sep in spec:
            return Robot.from_urdf(spec)
        return Robot.from_example(spec)
    if not isinstance(spec, Mapping):
        raise RobotError(f"robot must be a name, a URDF path or a table, got {type(spec).__name__}")
    spec = dict(spec)
    planar_keys = {"name", "n", "lengths", "masses", "inertias", "coms", "gravity"}
    urdf_keys = {"name", "urdf", "lock", "joints", "tool_frame"}
    allowed = planar_keys if spec.get("name") == "planar" else urdf_keys
    unknown = sorted(set(spec) - allowed)
    known_name = "urdf" in spec or spec.get("name") == "planar" or \
        EXAMPLE_ALIASES.get(spec.get("name"), spec.get("name")) in EXAMPLE_ROBOTS
    if unknown and known_name:
        raise RobotError(f"unknown robot key(s) {', '.join(repr(k) for k in unknown)}; allowed keys for "
                         f"{'a planar arm' if spec.get('name') == 'planar' else 'a URDF robot'}: "
                         f"{', '.join(sorted(allowed))}")
    if spec.get("name") == "planar":
        kw = {k: spec[k] for k in ("n", "lengths", "masses", "inertias", "coms", "gravity") if k in spec}
        return planar_arm(**kw)
    lock = spec.get("lock")
    joints = spec.get("joints")
    if "urdf" in spec:
        return Robot.from_urdf(spec["urdf"], lock=lock or (), joints=joints, name=spec.get("name"),
                               tool_frame=spec.get("tool_frame", ""))
    if "name" not in spec:
        raise RobotError("robot table needs 'name' (a shipped robot or 'planar') or 'urdf'")
    return Robot.from_example(spec["name"], lock=lock, joints=joints)


def describe_robots(names=None) -> str:
    """The shipped robots (:data:`EXAMPLE_ROBOTS`) with their joints, limits and frames (``hybridgen robots``).

    Parameters
    ----------
    names : sequence of str, optional
        Robots to describe (default every shipped robot); an unknown name raises RobotError.

    Returns
    -------
    str
        Per robot: its name, description, default lock and tool frame; a table of the joints (kind,
        position limits, velocity and effort limits, ``-`` where the URDF gives none) and its frames.
    """
    out = []
    for name in names or sorted(EXAMPLE_ROBOTS):
        r = Robot.from_example(name)
        ex = EXAMPLE_ROBOTS[EXAMPLE_ALIASES.get(name, name)]
        lo, hi = r.position_limits()
        vel, eff = r.velocity_limits(), r.effort_limits()
        out.append(f"{r.name}: {ex.description}; n = {r.nq}; tool frame {r.tool_frame}"
                   + (f"; locked by default: {', '.join(ex.lock)}" if ex.lock else ""))

        def num(v, unit):
            return f"{v:.4g} {unit}" if np.isfinite(v) else "-"
        out.append(f"  {'joint':28s} {'kind':10s} {'lower':>12s} {'upper':>12s} {'velocity':>14s} {'effort':>10s}")
        for j, a, b, v, e in zip(r.joints, lo, hi, vel, eff):
            u = "m" if j.kind == "prismatic" else "rad"
            out.append(f"  {j.name:28s} {j.kind:10s} {num(a, u):>12s} {num(b, u):>12s} {num(v, u + '/s'):>14s} "
                       f"{num(e, 'N' if u == 'm' else 'N m'):>10s}")
        out.append("  frames: " + ", ".join(dict.fromkeys(f for f in r.frame_names if f != "universe")))
    return "\n".join(out)
