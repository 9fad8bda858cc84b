"""The symbolic task: robot model, constraint objects, coordinates, references, gains, settings.

:func:`load_task` validates a task file into a :class:`~hybridgen.spec.task.TaskSpec`
(:func:`hybridgen.spec.task.load_spec`, no CasADi) and builds the :class:`Task` from it:
the robot model, the constraint and coordinate objects and their CasADi expressions.
The checks that need them happen here: frames, ``m < n``, ``n - m`` coordinates, the
physics of the robot, and the finiteness of every reference along the trajectory at
the control period.

Every error is a :class:`~hybridgen.errors.TaskError` naming its key path
(``reference.z1d[1]: ...``).  Shipped tasks live in ``hybridgen/tasks/`` and are found by name.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ExpressionError, HybridgenError, TaskError
from hybridgen.interface import GAINS
from hybridgen.spec.gains import Gains
from hybridgen.spec.task import TASKS_DIR, Settings, TaskSpec, load_spec, task_names
from hybridgen.symbolic.constraint import Stack, make_constraint
from hybridgen.symbolic.coordinates import make_coordinate
from hybridgen.symbolic.robot import Robot, load_robot

__all__ = ["Task", "load_task", "build_task", "task_names", "TASKS_DIR", "Settings"]


@dataclass
class Task:
    """A hybrid position/force control task.

    Attributes
    ----------
    name : str
        Identifier (also the C prefix of the generated package).
    robot : Robot
    frame : str
        Default frame of constraints and coordinates.
    constraint : Stack
    coordinates : list of Coordinate
    z1d, lamd : list of str
        Desired motion (n - m) and force (m) as expressions of ``t``.
    gains : Gains
    settings : Settings
    q_guess : ndarray
        Initial guess of the configuration for the Newton projection.
    z1_offset : ndarray
        Initial motion error ``z1(0) - z1d(0)`` of simulations.
    spec : TaskSpec or None
        The validated task file it was built from.
    """

    name: str
    robot: Robot
    frame: str
    constraint: Stack
    coordinates: list
    z1d: list
    lamd: list
    gains: Gains
    settings: Settings = field(default_factory=Settings)
    q_guess: np.ndarray | None = None
    z1_offset: np.ndarray | None = None
    description: str = ""
    source: str = ""
    spec: TaskSpec | None = field(default=None, repr=False, compare=False)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.robot.nq

    @property
    def m(self) -> int:
        """Number of constraint equations."""
        return self.constraint.m

    @property
    def nz(self) -> int:
        """Number of motion coordinates, n - m."""
        return self.n - self.m

    # ---------------------------------------------------------------- symbolic pieces
    def F(self, kin):
        """Constraint ``F(q)`` (m x 1) on a :class:`~hybridgen.symbolic.constraint.FrameKinematics`."""
        return self.constraint.expr(kin)

    def s1(self, kin):
        """Task coordinates ``s1(q)`` ((n - m) x 1)."""
        return ca.vertcat(*[c.expr(kin) for c in self.coordinates])

    def references(self, t):
        """``(z1d, z1d', z1d'', lamd, lamd')`` as SX of the scalar symbol ``t``."""
        from hybridgen.symbolic.expression import parse
        z = ca.vertcat(*[parse(e, {"t": t}, what=f"reference.z1d[{k}]") for k, e in enumerate(self.z1d)])
        lam = ca.vertcat(*[parse(e, {"t": t}, what=f"reference.lamd[{k}]") for k, e in enumerate(self.lamd)])
        zd = ca.jacobian(z, t)
        zdd = ca.jacobian(zd, t)
        return z, zd, zdd, lam, ca.jacobian(lam, t)

    def setting(self, name: str):
        """Value of the task setting ``name`` (:attr:`hybridgen.interface.Field.setting`):
        a :class:`Settings` attribute, or a robot setting of :func:`robot_setting`."""
        if name in ROBOT_SETTINGS:
            return robot_setting(self.robot, name)
        return getattr(self.settings, name)

    def with_gains(self, **values) -> "Task":
        """Copy with some gains replaced (validated)."""
        import dataclasses
        merged = {k: v for k, v in self.gains.as_dict().items()}
        merged.update(values)
        return dataclasses.replace(self, gains=Gains.from_values(self.nz, self.m, merged))


#: Settings that come from the robot description rather than the task file.
ROBOT_SETTINGS = ("effort_limits",)


def robot_setting(robot, name: str) -> np.ndarray:
    """Robot setting ``name``: ``effort_limits`` is the URDF effort limits, 0 where none is given."""
    if name == "effort_limits":
        lim = np.asarray(robot.effort_limits(), dtype=float)
        return np.where(np.isfinite(lim), lim, 0.0)
    raise KeyError(name)


def task_setting(robot, spec, constraint, name: str) -> np.ndarray:
    """A gain default derived from the task (:data:`hybridgen.interface.SAFE_DEFAULTS`).

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
    spec : hybridgen.spec.task.TaskSpec
        The validated task (period, duration, desired forces).
    constraint : hybridgen.symbolic.constraint.Stack
        The task's constraints (which rows are contacts).
    name : str
        ``effort_limits`` (:func:`robot_setting`), ``safe_lam_cutoff``, ``safe_lost_ratio`` or
        ``safe_lost_window``.

    Returns
    -------
    ndarray
        The full-size default (one entry per constraint row, or a 0-d array for a scalar).
    """
    from hybridgen import interface
    from hybridgen.symbolic.plant import CONTACT_TYPES
    if name in ROBOT_SETTINGS:
        return robot_setting(robot, name)
    dt = spec.settings.period
    rows = np.array([part.type in CONTACT_TYPES for part in constraint.parts for _ in range(part.m)], dtype=bool)
    if name == "safe_lam_cutoff":
        fc = min(interface.SAFE_LAM_CUTOFF, interface.SAFE_CUTOFF_RATE / dt)
        return np.full(rows.size, fc)
    if name == "safe_lost_ratio":
        from hybridgen.symbolic.expression import parse
        t = ca.SX.sym("t")
        lamd = ca.Function("lamd", [t], [ca.vertcat(*[parse(e, {"t": t}, what=f"reference.lamd[{k}]")
                                                       for k, e in enumerate(spec.lamd)])])
        ts = np.linspace(0.0, spec.settings.duration, 201)
        values = np.array(lamd.map(ts.size)(ts.reshape(1, -1)), dtype=float).reshape(rows.size, -1)
        pressing = np.all(np.isfinite(values) & (values > 0), axis=1)
        return np.where(rows & pressing, interface.SAFE_LOST_RATIO, 0.0)
    if name == "safe_lost_window":
        return np.asarray(max(interface.SAFE_LOST_WINDOW, interface.SAFE_WINDOW_PERIODS * dt))
    raise KeyError(name)


# --------------------------------------------------------------------------- loading
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def load_task(source: str | os.PathLike | dict | TaskSpec, *, name: str | None = None) -> Task:
    """Load a task from a TOML path, a shipped task name, a parsed dict or a :class:`TaskSpec`.

    Raises
    ------
    TaskError
        With the key path of the first problem found.
    """
    spec = source if isinstance(source, TaskSpec) else load_spec(source, name=name)
    return build_task(spec)


def build_task(spec: TaskSpec) -> Task:
    """The symbolic :class:`Task` of a validated :class:`TaskSpec` (checks that need the robot)."""
    try:
        robot = load_robot(spec.robot.as_dict())
    except (HybridgenError, ValueError, RuntimeError, OverflowError, TypeError) as exc:
        raise TaskError(_one_line(exc), "robot") from exc
    if spec.robot.identified:
        try:
            robot = robot.with_identified(**dict(spec.robot.identified))
        except (HybridgenError, ValueError, RuntimeError) as exc:
            raise TaskError(_one_line(exc), "robot.identified") from exc

    frame = spec.frame if spec.frame is not None else robot.tool_frame
    try:
        robot.frame_id(frame)
    except HybridgenError as exc:
        raise TaskError(_one_line(exc), "frame") from exc

    constraint = Stack(parts=[_item(robot, item, make_constraint) for item in spec.constraints])
    coordinates = [_item(robot, item, make_coordinate) for item in spec.coordinates]
    n, m = robot.nq, constraint.m
    if m >= n:
        raise TaskError(f"the constraints have m = {m} equations but the robot has only n = {n} joints; "
                        f"need m < n", "constraint")
    nz = sum(c.size for c in coordinates)
    if nz != n - m:
        raise TaskError(f"need n - m = {n} - {m} = {n - m} coordinates, got {nz}", "coordinate")
    if spec.q_guess is not None and len(spec.q_guess) != n:
        raise TaskError(f"must have {n} entries (one per joint), got {len(spec.q_guess)}", "initial.q_guess")
    q_guess = np.array(spec.q_guess, dtype=float) if spec.q_guess is not None else np.zeros(n)
    task = Task(name=spec.name, robot=robot, frame=frame, constraint=constraint, coordinates=coordinates,
                z1d=list(spec.z1d), lamd=list(spec.lamd), gains=spec.gains, settings=spec.settings,
                q_guess=q_guess, z1_offset=np.array(spec.z1_offset, dtype=float), description=spec.description,
                source=spec.source, spec=spec)
    _check_expressions(task)
    from hybridgen.symbolic.consistency import check_references
    check_references(task)
    import dataclasses
    gains = spec.gains.resolve({f.name: task_setting(robot, spec, constraint, f.setting) for f in GAINS
                                if f.setting})
    return dataclasses.replace(task, gains=gains)


def _item(robot, item, make):
    if item.frame is not None:
        try:
            robot.frame_id(item.frame)
        except HybridgenError as exc:
            raise TaskError(_one_line(exc), f"{item.key}.frame") from exc
    try:
        return make(item.type, **item.kwargs())
    except (ConstraintError, ExpressionError) as exc:
        raise TaskError(_one_line(exc), item.key) from exc


def _check_expressions(task: Task) -> None:
    """Build F, s1 and references once so that expression errors surface at load time."""
    from hybridgen.symbolic.constraint import FrameKinematics
    from hybridgen.symbolic.expression import parse
    q = ca.SX.sym("q", task.n)
    kin = FrameKinematics(task.robot, q, task.frame)
    for k, part in enumerate(task.constraint.parts):
        key = f"constraint[{k}]"
        if part.type == "expression":
            names = kin.names(part.frame)
            for j, text in enumerate(part.expressions):
                try:
                    e = parse(text, names, what=f"constraint expression {j}")
                except HybridgenError as exc:
                    raise TaskError(_one_line(exc), f"{key}.expressions[{j}]") from exc
                if e.numel() != 1:
                    raise TaskError(f"must be a scalar expression (one string per equation), got {e.numel()} "
                                    f"entries", f"{key}.expressions[{j}]")
        try:
            part.expr(kin)
        except HybridgenError as exc:
            raise TaskError(_one_line(exc), key) from exc
    for k, c in enumerate(task.coordinates):
        key = f"coordinate[{k}]" + (".expression" if c.type == "expression" else ".joint" if c.type == "joint"
                                    else "")
        try:
            c.expr(kin)
        except HybridgenError as exc:
            raise TaskError(_one_line(exc), key) from exc
    t = ca.SX.sym("t")
    for key in ("z1d", "lamd"):
        for k, e in enumerate(getattr(task, key)):
            try:
                v = parse(e, {"t": t}, what="expression")
            except ExpressionError as exc:
                raise TaskError(_one_line(exc), f"reference.{key}[{k}]") from exc
            if v.numel() != 1:
                raise TaskError(f"must be a scalar expression of t, got {v.numel()} entries", f"reference.{key}[{k}]")
