"""Task files (TOML): robot, frame, constraint, coordinates, references, gains, settings.

A task is everything needed to generate a controller and to simulate it::

    name = "planar2_wall"
    frame = "tip"
    [robot]            # name = shipped robot | "planar" (+ n, lengths, masses...) ; or urdf = "path"
    [[constraint]]     # type = plane | sphere | cylinder | line | point | axis | expression
    [[coordinate]]     # type = position | orientation | sphere | cylinder | joint | expression
    [reference]        # z1d = ["expr of t", ...] (n - m entries), lamd = [...] (m entries)
    [initial]          # q_guess = [...], z1_offset = [...] (initial motion error)
    [gains]            # K1 K2 K3 As1 As2 Ks1 Ks2 phi1 phi2 (defaults of the run-time parameters)
    [control]          # period, ctc_feedforward = "measured" | "desired"
    [simulation]       # duration, substeps, baumgarte_alpha, baumgarte_beta, plant, vsc_start

Every error names its key path (``reference.z1d[1]: ...``).  Shipped tasks live in
``hybridgen/tasks/`` and are found by name.
"""

from __future__ import annotations

import glob
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from hybridgen.symbolic.constraint import CONSTRAINTS, Constraint, Stack, make_constraint
from hybridgen.symbolic.coordinates import COORDINATES, Coordinate, make_coordinate
from hybridgen.errors import ConstraintError, DimensionError, ExpressionError, GainError, HybridgenError, TaskError
from hybridgen.spec.gains import Gains
from hybridgen.symbolic.robot import Robot, load_robot

__all__ = ["Task", "load_task", "task_names", "TASKS_DIR", "Settings"]

TASKS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tasks")

_TOP_KEYS = {"name", "description", "frame", "robot", "constraint", "coordinate", "reference", "initial",
             "gains", "control", "simulation"}
_SECTION_KEYS = {
    "reference": {"z1d", "lamd"},
    "initial": {"q_guess", "z1_offset", "z1d_offset"},
    "control": {"period", "ctc_feedforward"},
    "simulation": {"duration", "substeps", "baumgarte_alpha", "baumgarte_beta", "plant", "vsc_start"},
}


@dataclass
class Settings:
    """Control and simulation settings of a task (defaults in brackets).

    period [1e-3] s, ctc_feedforward ['measured'], duration [5.0] s, substeps [1],
    baumgarte_alpha [20], baumgarte_beta [20], plant ['nominal'], vsc_start ['surface'].
    """

    period: float = 1e-3
    ctc_feedforward: str = "measured"
    duration: float = 5.0
    substeps: int = 1
    baumgarte_alpha: float = 20.0
    baumgarte_beta: float = 20.0
    plant: str = "nominal"
    vsc_start: str = "surface"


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

    @property
    def n(self) -> int:
        return self.robot.nq

    @property
    def m(self) -> int:
        return self.constraint.m

    @property
    def nz(self) -> int:
        return self.n - self.m

    # ---------------------------------------------------------------- symbolic pieces
    def F(self, kin):
        """Constraint ``F(q)`` (m x 1) on a :class:`~hybridgen.constraint.FrameKinematics`."""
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

    def with_gains(self, **values) -> "Task":
        """Copy with some gains replaced (validated)."""
        import dataclasses
        merged = {k: v for k, v in self.gains.as_dict().items()}
        merged.update(values)
        return dataclasses.replace(self, gains=Gains.from_values(self.nz, self.m, merged))


# --------------------------------------------------------------------------- loading
def task_names() -> list[str]:
    """Names of the shipped example tasks."""
    return sorted(os.path.splitext(os.path.basename(p))[0] for p in glob.glob(os.path.join(TASKS_DIR, "*.toml")))


def _find(spec: str) -> str:
    if os.path.isfile(spec):
        return spec
    path = os.path.join(TASKS_DIR, f"{spec}.toml")
    if os.path.isfile(path):
        return path
    raise TaskError(f"no task file {spec!r}: give a path to a .toml file or one of the shipped tasks "
                    f"({', '.join(task_names())})")


def _check_keys(table: dict, allowed: set, where: str):
    if not isinstance(table, dict):
        raise TaskError(f"must be a table, got {type(table).__name__}", where)
    for k in table:
        if k not in allowed:
            raise TaskError(f"unknown key {k!r}; allowed keys: {', '.join(sorted(allowed))}",
                            f"{where}.{k}" if where else k)


def _number(value, where: str, *, positive=False, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TaskError(f"must be a number, got {value!r}", where)
    if integer and (not isinstance(value, int)):
        raise TaskError(f"must be an integer, got {value!r}", where)
    if not math.isfinite(value):
        raise TaskError(f"must be finite, got {value!r}", where)
    if positive and value <= 0:
        raise TaskError(f"must be positive, got {value!r}", where)
    return value


def _vector(value, where: str, size: int | None = None) -> np.ndarray:
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                              for v in value):
        raise TaskError(f"must be a list of numbers, got {value!r}", where)
    if size is not None and len(value) != size:
        raise TaskError(f"must have {size} entries, got {len(value)}", where)
    return np.asarray(value, dtype=float)


def _strings(value, where: str, size: int) -> list[str]:
    if isinstance(value, (str, int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list):
        raise TaskError(f"must be a list of expressions of t, got {value!r}", where)
    if len(value) != size:
        raise TaskError(f"must have {size} entries (one per {'motion' if 'z1d' in where else 'force'} "
                        f"channel), got {len(value)}", where)
    out = []
    for k, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (str, int, float)):
            raise TaskError(f"must be an expression string or a number, got {v!r}", f"{where}[{k}]")
        out.append(str(v))
    return out


def load_task(spec: str | dict, *, name: str | None = None) -> Task:
    """Load a task from a TOML path, a shipped task name, or an already parsed dict.

    Raises
    ------
    TaskError
        With the key path of the first problem found.
    """
    base = os.getcwd()
    source = ""
    if isinstance(spec, dict):
        data = spec
    else:
        path = _find(spec)
        source = os.path.abspath(path)
        base = os.path.dirname(source)
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise TaskError(f"{path}: invalid TOML: {exc}") from None
        name = name or os.path.splitext(os.path.basename(path))[0]
    _check_keys(data, _TOP_KEYS, "")
    name = data.get("name", name or "task")
    if not isinstance(name, str) or not name.isidentifier():
        raise TaskError(f"must be an identifier (letters, digits, _), it prefixes C symbols; got {name!r}", "name")

    # robot
    if "robot" not in data:
        raise TaskError("missing; e.g. [robot] name = \"ur5\"", "robot")
    rspec = data["robot"]
    if isinstance(rspec, dict) and "urdf" in rspec and isinstance(rspec["urdf"], str) \
            and not os.path.isabs(rspec["urdf"]):
        rspec = dict(rspec, urdf=os.path.join(base, rspec["urdf"]))
    try:
        robot = load_robot(rspec)
    except HybridgenError as exc:
        raise TaskError(str(exc), "robot") from exc

    frame = data.get("frame", robot.tool_frame)
    if not isinstance(frame, str):
        raise TaskError(f"must be a frame name, got {frame!r}", "frame")
    try:
        robot.frame_id(frame)
    except HybridgenError as exc:
        raise TaskError(str(exc), "frame") from exc

    # constraints and coordinates
    constraint = Stack(parts=_items(data, "constraint", CONSTRAINTS, make_constraint, robot))
    coordinates = _items(data, "coordinate", COORDINATES, make_coordinate, robot)
    n, m = robot.nq, constraint.m
    if m >= n:
        raise TaskError(f"the constraints have m = {m} equations but the robot has only n = {n} joints; "
                        f"need m < n", "constraint")
    nz = sum(c.size for c in coordinates)
    if nz != n - m:
        raise TaskError(f"need n - m = {n} - {m} = {n - m} coordinates, got {nz}", "coordinate")

    ref = data.get("reference", {})
    _check_keys(ref, _SECTION_KEYS["reference"], "reference")
    for key in ("z1d", "lamd"):
        if key not in ref:
            raise TaskError("missing (desired trajectory as expressions of t)", f"reference.{key}")
    z1d = _strings(ref["z1d"], "reference.z1d", n - m)
    lamd = _strings(ref["lamd"], "reference.lamd", m)

    init = data.get("initial", {})
    _check_keys(init, _SECTION_KEYS["initial"], "initial")
    q_guess = _vector(init["q_guess"], "initial.q_guess", n) if "q_guess" in init else np.zeros(n)
    z1_offset = _vector(init["z1_offset"], "initial.z1_offset", n - m) if "z1_offset" in init \
        else np.zeros(n - m)

    gains_tbl = data.get("gains", {})
    if not isinstance(gains_tbl, dict):
        raise TaskError("must be a table", "gains")
    try:
        gains = Gains.from_values(n - m, m, gains_tbl)
    except GainError as exc:
        raise TaskError(str(exc)[len(exc.key) + 2:] if exc.key else str(exc), exc.key) from exc

    settings = Settings()
    for section in ("control", "simulation"):
        tbl = data.get(section, {})
        _check_keys(tbl, _SECTION_KEYS[section], section)
        for k, v in tbl.items():
            where = f"{section}.{k}"
            if k in ("period", "duration"):
                v = float(_number(v, where, positive=True))
            elif k == "substeps":
                v = int(_number(v, where, positive=True, integer=True))
            elif k in ("baumgarte_alpha", "baumgarte_beta"):
                v = float(_number(v, where))
                if v < 0:
                    raise TaskError(f"must be >= 0, got {v}", where)
            elif k == "ctc_feedforward":
                if v not in ("measured", "desired"):
                    raise TaskError(f"must be 'measured' or 'desired', got {v!r}", where)
            elif k == "vsc_start":
                if v not in ("surface", "off"):
                    raise TaskError(f"must be 'surface' (start on the sliding surface) or 'off', got {v!r}", where)
            elif k == "plant":
                from hybridgen.interface import SCENARIOS
                if v not in SCENARIOS:
                    raise TaskError(f"must be a plant scenario name ({', '.join(SCENARIOS)}), got {v!r}", where)
            setattr(settings, k, v)

    try:
        gains.validate(period=settings.period)
    except GainError as exc:
        raise TaskError(str(exc)[len(exc.key) + 2:] if exc.key else str(exc), exc.key) from exc
    task = Task(name=name, robot=robot, frame=frame, constraint=constraint, coordinates=coordinates,
                z1d=z1d, lamd=lamd, gains=gains, settings=settings, q_guess=q_guess, z1_offset=z1_offset,
                description=str(data.get("description", "")), source=source)
    _check_expressions(task)
    return task


def _items(data, key, registry, make, robot):
    items = data.get(key)
    if items is None:
        raise TaskError(f"missing; add at least one [[{key}]] table with type = one of {', '.join(registry)}", key)
    if isinstance(items, dict):
        items = [items]
    if not isinstance(items, list) or not items:
        raise TaskError(f"must be one or more [[{key}]] tables", key)
    out = []
    for k, item in enumerate(items):
        where = f"{key}[{k}]"
        if not isinstance(item, dict):
            raise TaskError("must be a table", where)
        params = dict(item)
        kind = params.pop("type", None)
        if kind is None:
            raise TaskError(f"missing 'type' (one of {', '.join(registry)})", where)
        if "frame" in params:
            try:
                robot.frame_id(params["frame"])
            except HybridgenError as exc:
                raise TaskError(str(exc), f"{where}.frame") from exc
        try:
            out.append(make(kind, **params))
        except (ConstraintError, ExpressionError) as exc:
            raise TaskError(str(exc), where) from exc
    return out


def _check_expressions(task: Task) -> None:
    """Build F, s1 and references once so that expression errors surface at load time."""
    from hybridgen.symbolic.constraint import FrameKinematics
    q = ca.SX.sym("q", task.n)
    kin = FrameKinematics(task.robot, q, task.frame)
    for k, part in enumerate(task.constraint.parts):
        try:
            part.expr(kin)
        except HybridgenError as exc:
            raise TaskError(str(exc), f"constraint[{k}]") from exc
    for k, c in enumerate(task.coordinates):
        try:
            c.expr(kin)
        except HybridgenError as exc:
            raise TaskError(str(exc), f"coordinate[{k}]") from exc
    t = ca.SX.sym("t")
    for key in ("z1d", "lamd"):
        for k, e in enumerate(getattr(task, key)):
            from hybridgen.symbolic.expression import parse
            try:
                v = parse(e, {"t": t}, what="expression")
            except ExpressionError as exc:
                raise TaskError(str(exc), f"reference.{key}[{k}]") from exc
            if v.numel() != 1:
                raise TaskError(f"must be a scalar expression of t, got {v.numel()} entries", f"reference.{key}[{k}]")
