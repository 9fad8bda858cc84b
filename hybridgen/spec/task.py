"""Task files (TOML) into frozen, validated records, without CasADi or Pinocchio.

:func:`load_spec` reads a task file (a path, a shipped task name, or an already parsed
dict), checks every key against :mod:`hybridgen.spec.schema` and returns a
:class:`TaskSpec`.  :func:`hybridgen.symbolic.task.load_task` builds the symbolic
:class:`~hybridgen.symbolic.task.Task` from it (robot model, constraint objects,
expressions), which is where the checks that need the robot happen (frames, joint
count, physics of the robot, finiteness of the references along the trajectory).

Every error is a :class:`~hybridgen.errors.TaskError` naming its key path
(``constraint[1].normal: ...``).
"""

from __future__ import annotations

import glob
import os
import tomllib
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from hybridgen.errors import GainError, TaskError
from hybridgen.interface import Dims
from hybridgen.spec import schema
from hybridgen.spec.gains import Gains
from hybridgen.spec.schema import check_table, check_value

__all__ = ["TASKS_DIR", "EXAMPLES_DIR", "task_names", "example_names", "find_task",
           "Settings", "RobotSpec", "ItemSpec", "TaskSpec", "load_spec",
           "MAX_FILE_BYTES"]

TASKS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tasks")

_PACKAGE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The example tasks (``examples/tasks/`` of the repository; in a wheel the data package ``hybridgen.examples``).
EXAMPLES_DIR = (os.path.join(_PACKAGE, "examples") if os.path.isdir(os.path.join(_PACKAGE, "examples")) else
                os.path.join(os.path.dirname(_PACKAGE), "examples", "tasks"))

#: Largest task file read, in bytes.
MAX_FILE_BYTES = 1 << 20


def task_names() -> list[str]:
    """Names of the shipped example tasks."""
    return sorted(os.path.splitext(os.path.basename(p))[0] for p in glob.glob(os.path.join(TASKS_DIR, "*.toml")))


def example_names() -> list[str]:
    """Names of the example tasks (:data:`EXAMPLES_DIR`; ``hybridgen tasks`` lists them after the shipped ones)."""
    return sorted(os.path.splitext(os.path.basename(p))[0] for p in glob.glob(os.path.join(EXAMPLES_DIR, "*.toml")))


def find_task(source: str) -> str:
    """Path of a task file given as a path or as the name of a shipped task."""
    if not isinstance(source, (str, os.PathLike)):
        raise TaskError(f"a task is a path, a shipped task name or a dict, got {type(source).__name__}")
    source = os.fspath(source)
    if os.path.isfile(source):
        return source
    if source.isidentifier():
        for folder in (TASKS_DIR, EXAMPLES_DIR):
            path = os.path.join(folder, f"{source}.toml")
            if os.path.isfile(path):
                return path
    raise TaskError(f"no task file {source!r}: give a path to a .toml file or one of the shipped tasks "
                    f"({', '.join(task_names())}) or examples ({', '.join(example_names())})")


@dataclass(frozen=True)
class Settings:
    """Control and simulation settings of a task (defaults in brackets).

    period [1e-3] s, ctc_feedforward ['measured'], duration [5.0] s, substeps ['auto': from the
    simulated plant's fastest mode, or an integer], integrator ['rk4'], baumgarte_alpha [20],
    baumgarte_beta [20], plant ['nominal'], vsc_start ['surface'].
    """

    period: float = 1e-3
    ctc_feedforward: str = "measured"
    duration: float = 5.0
    substeps: int | str = "auto"
    integrator: str = "rk4"
    baumgarte_alpha: float = 20.0
    baumgarte_beta: float = 20.0
    plant: str = "nominal"
    vsc_start: str = "surface"
    # task phases ([approach], [release]; issue 22): None = derived from the task (hybridgen.symbolic.phases)
    approach_clearance: float = 0.01
    approach_stiffness: float = 1e6
    approach_impact: float = 0.5
    approach_speed: float | None = None
    approach_threshold: float | None = None
    approach_search: float | None = None
    approach_engage_time: float = 0.05
    release_time: float = 0.2
    release_retract: float | None = None
    release_retract_speed: float | None = None

    @property
    def steps(self) -> int:
        """Control steps of a simulation, ``round(duration / period)``."""
        return int(round(self.duration / self.period))


@dataclass(frozen=True)
class RobotSpec:
    """The validated ``[robot]`` table.

    ``kind`` is ``planar``, ``urdf`` or ``shipped``; ``urdf`` is an absolute path.
    """

    kind: str
    name: str | None = None
    urdf: str | None = None
    lock: Any = None
    joints: tuple | None = None
    tool_frame: str | None = None
    n: int | None = None
    lengths: Any = None
    masses: Any = None
    inertias: Any = None
    coms: Any = None
    gravity: float | None = None
    identified: Any = None

    def as_dict(self) -> dict:
        """The table accepted by :func:`hybridgen.symbolic.robot.load_robot`."""
        out = {}
        for k in ("name", "urdf", "joints", "tool_frame", "n", "lengths", "masses", "inertias", "coms", "gravity"):
            v = getattr(self, k)
            if v is not None:
                out[k] = list(v) if isinstance(v, tuple) else v
        if self.lock is not None:
            out["lock"] = dict(self.lock) if isinstance(self.lock, Mapping) else list(self.lock)
        return out


@dataclass(frozen=True)
class ItemSpec:
    """One ``[[constraint]]`` or ``[[coordinate]]`` table: its ``type``, ``frame`` and parameters.

    ``params`` holds the validated parameters the file gives (the registry's defaults
    apply to the others); ``size`` is the number of equations (constraints) or scalars.
    """

    type: str
    key: str
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    frame: str | None = None
    size: int = 1

    def kwargs(self) -> dict:
        """Keyword arguments of the registry constructor (lists for vectors)."""
        out = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.params.items()}
        if self.frame is not None:
            out["frame"] = self.frame
        return out


@dataclass(frozen=True)
class TaskSpec:
    """A validated task file (no CasADi, no robot model yet).

    Attributes
    ----------
    name, description : str
    frame : str or None
        Default frame (None: the robot's tool frame).
    robot : RobotSpec
    constraints, coordinates : tuple of ItemSpec
    z1d, lamd : tuple of str
        Reference expressions of ``t`` (nz and m of them).
    q_guess : tuple of float or None
        None: zeros (the size n is known once the robot is loaded); the start configuration
        then comes from the limit-aware inverse kinematics.
    z1_offset : tuple of float
    gains : Gains
    settings : Settings
    source : str
        Absolute path of the file ('' for a dict).
    base : str
        Folder that relative paths (``robot.urdf``) are resolved against.
    ik : str
        ``initial.ik``: ``auto``, ``newton`` or ``limits`` (how the start configuration is found).
    z1_start : tuple of float or None
        ``initial.z1``: start pose in task coordinates (None: ``z1d(0) + z1_offset``).
    requirements : mapping
        ``[requirements]``: the bounds the task sets (name -> number, or a tuple per coordinate); the
        others keep their defaults (:data:`hybridgen.interface.REQUIREMENTS`).
    """

    name: str
    description: str
    frame: str | None
    robot: RobotSpec
    constraints: tuple
    coordinates: tuple
    z1d: tuple
    lamd: tuple
    q_guess: tuple | None
    z1_offset: tuple
    gains: Gains
    settings: Settings
    source: str = ""
    base: str = ""
    ik: str = "auto"
    z1_start: tuple | None = None
    requirements: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def m(self) -> int:
        """Number of constraint equations."""
        return sum(c.size for c in self.constraints)

    @property
    def nz(self) -> int:
        """Number of motion coordinates (n - m)."""
        return sum(c.size for c in self.coordinates)


def _read(path: str) -> dict:
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise TaskError(f"{path}: the task file has {size} bytes (at most {MAX_FILE_BYTES})")
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise TaskError(f"{path}: cannot read the task file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TaskError(f"{path}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start:exc.start + 1]!r})") \
            from None
    if "\x00" in text:
        raise TaskError(f"{path}: not a text file (it contains NUL bytes)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"{path}: invalid TOML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise TaskError(f"{path}: invalid TOML: nested too deeply") from None


def _keys(table: dict, where: str, keys: tuple) -> dict:
    check_table(table, where, keys)
    return table


def _section(data: dict, name: str) -> dict:
    spec = {k.name: k for k in schema.TOP}[name]
    value = data.get(name, {})
    return _keys(value, name, spec.keys)


def _robot(data: dict, base: str) -> RobotSpec:
    if "robot" not in data:
        raise TaskError("missing; e.g. [robot] name = \"ur5\"", "robot")
    tbl = data["robot"]
    keys = {k.name: k for k in schema.ROBOT}
    check_table(tbl, "robot", schema.ROBOT)
    if "urdf" in tbl:
        kind, allowed = "urdf", schema._URDF_KEYS
    elif tbl.get("name") == "planar":
        kind, allowed = "planar", schema._PLANAR_KEYS
    elif "name" in tbl:
        kind, allowed = "shipped", schema._SHIPPED_KEYS
    else:
        raise TaskError("needs 'name' (a shipped robot or 'planar') or 'urdf'", "robot")
    check_table(tbl, "robot", allowed)
    values = {}
    n = None
    if kind == "planar":
        n = check_value(tbl.get("n", keys["n"].default), "robot.n", keys["n"])
    for k, v in tbl.items():
        if k == "identified":
            values[k] = _identified(v)
            continue
        values[k] = check_value(v, f"robot.{k}", keys[k], {"n": n})
    if kind == "urdf" and not os.path.isabs(values["urdf"]):
        values["urdf"] = os.path.join(base, values["urdf"])
    if isinstance(values.get("lock"), dict):
        values["lock"] = MappingProxyType(values["lock"])
    return RobotSpec(kind=kind, **values)


def _identified(tbl) -> MappingProxyType:
    """The validated ``[robot.identified]`` table (sizes are checked against the robot in build_task)."""
    check_table(tbl, "robot.identified", schema.IDENTIFIED)
    keys = {k.name: k for k in schema.IDENTIFIED}
    return MappingProxyType({k: check_value(v, f"robot.identified.{k}", keys[k]) for k, v in tbl.items()})


def _items(data: dict, key: str, types: dict) -> tuple:
    top = {k.name: k for k in schema.TOP}[key]
    if key not in data:
        raise TaskError(f"missing; add at least one [[{key}]] table with type = one of {', '.join(types)}", key)
    items = data[key]
    if isinstance(items, dict):
        items = [items]
    if not isinstance(items, list) or not items:
        raise TaskError(f"must be one or more [[{key}]] tables, got {schema._show(items)}", key)
    out = []
    for k, item in enumerate(items):
        where = f"{key}[{k}]"
        if not isinstance(item, dict):
            raise TaskError(f"must be a table, got {schema._show(item)} ({schema._type_name(item)})", where)
        if "type" not in item:
            raise TaskError(f"missing 'type' (one of {', '.join(types)})", f"{where}.type")
        kind = item["type"]
        if not isinstance(kind, str) or kind not in types:
            raise TaskError(f"unknown {key} type {schema._show(kind)}; known types: {', '.join(types)}",
                            f"{where}.type")
        entry = types[kind]
        params = {p.name: p for p in entry[-1]}
        allowed = ("type", "frame") + tuple(params)
        for name in item:
            if name not in allowed:
                raise TaskError(f"unknown key {schema._show(name)} for a {key} of type {kind!r}; allowed keys: "
                                f"{', '.join(sorted(allowed))}", f"{where}.{name}")
        frame = None
        if "frame" in item:
            frame = check_value(item["frame"], f"{where}.frame", top.keys[1])
        values = {}
        for name, p in params.items():
            if name in item:
                values[name] = check_value(item[name], f"{where}.{name}", p)
            elif p.required:
                raise TaskError(f"missing ({p.doc})", f"{where}.{name}")
        if key == "coordinate" and kind == "cylinder" and "reference" in values:
            import math
            a = values.get("axis", params["axis"].default)
            r = values["reference"]
            na, nr = math.sqrt(sum(x * x for x in a)), math.sqrt(sum(x * x for x in r))
            cross = (a[1] * r[2] - a[2] * r[1], a[2] * r[0] - a[0] * r[2], a[0] * r[1] - a[1] * r[0])
            if math.sqrt(sum(x * x for x in cross)) <= 1e-9 * na * nr:
                raise TaskError(f"must not be parallel to the axis {list(a)}, got {list(r)}", f"{where}.reference")
        size = entry[1] if key == "constraint" else 1
        if size is None:
            size = len(values["expressions"])
        out.append(ItemSpec(type=kind, key=where, params=MappingProxyType(values), frame=frame, size=size))
    return tuple(out)


def _gains(data: dict, nz: int, m: int, period: float) -> Gains:
    tbl = _section(data, "gains")
    values = {}
    keys = {k.name: k for k in schema.SECTIONS["gains"]}
    for k, v in tbl.items():
        values[k] = check_value(v, f"gains.{k}", keys[k], Dims(nz + m, m))
    values = {k: ([list(r) for r in v] if isinstance(v, tuple) and v and isinstance(v[0], tuple) else
                  (list(v) if isinstance(v, tuple) else v)) for k, v in values.items()}
    try:
        gains = Gains.from_values(nz, m, values)
        gains.validate(period=period)
    except GainError as exc:
        raise TaskError(str(exc)[len(exc.key) + 2:] if exc.key else str(exc), exc.key) from exc
    return gains


def _settings(data: dict) -> Settings:
    out = {}
    for section in ("control", "simulation"):
        tbl = _section(data, section)
        keys = {k.name: k for k in schema.SECTIONS[section]}
        for k, v in tbl.items():
            out[k] = check_value(v, f"{section}.{k}", keys[k])
    for section in ("approach", "release"):
        tbl = _section(data, section)
        keys = {k.name: k for k in schema.SECTIONS[section]}
        for k, v in tbl.items():
            out[f"{section}_{k}"] = check_value(v, f"{section}.{k}", keys[k])
    settings = Settings(**out)
    steps = settings.duration / settings.period
    if settings.duration < settings.period:
        raise TaskError(f"must be >= control.period = {settings.period:g} s, got {settings.duration:g}",
                        "simulation.duration")
    if steps > schema.MAX_STEPS:
        raise TaskError(f"duration / period = {settings.duration:g} / {settings.period:g} = {steps:.4g} control "
                        f"steps exceeds the bound of {schema.MAX_STEPS:,} (the simulation log holds one row per "
                        f"step); shorten the duration or lengthen control.period", "simulation.duration")
    return settings


def load_spec(source: str | os.PathLike | dict, *, name: str | None = None) -> TaskSpec:
    """Load and validate a task: a TOML path, a shipped task name, or an already parsed dict.

    Raises
    ------
    TaskError
        With the key path of the first problem found.
    """
    base, path = os.getcwd(), ""
    if isinstance(source, dict):
        data = source
    else:
        file = find_task(source)
        path = os.path.abspath(file)
        base = os.path.dirname(path)
        data = _read(file)
        name = name or os.path.splitext(os.path.basename(file))[0]
    check_table(data, "", schema.TOP)
    top = {k.name: k for k in schema.TOP}
    if "name" in data:
        name = check_value(data["name"], "name", top["name"])
    else:
        name = schema.check_task_name(name or "task", "name")
    description = check_value(data["description"], "description", top["description"]) \
        if "description" in data and data["description"] != "" else ""
    frame = check_value(data["frame"], "frame", top["frame"]) if "frame" in data else None
    robot = _robot(data, base)
    constraints = _items(data, "constraint", schema.CONSTRAINT_TYPES)
    coordinates = _items(data, "coordinate", schema.COORDINATE_TYPES)
    m, nz = sum(c.size for c in constraints), len(coordinates)
    dims = {"m": m, "nz": nz, "n": robot.n}  # nz: the coordinate tables given (checked against n - m later)

    ref = _section(data, "reference")
    for key in ("z1d", "lamd"):
        if key not in ref:
            raise TaskError("missing (desired trajectory as expressions of t)", f"reference.{key}")
    rkeys = {k.name: k for k in schema.SECTIONS["reference"]}
    z1d = check_value(ref["z1d"], "reference.z1d", rkeys["z1d"], dims)
    lamd = check_value(ref["lamd"], "reference.lamd", rkeys["lamd"], dims)

    init = _section(data, "initial")
    ikeys = {k.name: k for k in schema.SECTIONS["initial"]}
    q_guess = check_value(init["q_guess"], "initial.q_guess", ikeys["q_guess"], dims) if "q_guess" in init else None
    z1_offset = check_value(init["z1_offset"], "initial.z1_offset", ikeys["z1_offset"], dims) \
        if "z1_offset" in init else (0.0,) * nz
    ik = check_value(init["ik"], "initial.ik", ikeys["ik"], dims) if "ik" in init else "auto"
    z1_start = check_value(init["z1"], "initial.z1", ikeys["z1"], dims) if "z1" in init else None
    if z1_start is not None and "z1_offset" in init:
        raise TaskError("give the start pose either as z1 or as z1_offset, not both", "initial.z1")

    settings = _settings(data)
    gains = _gains(data, nz, m, settings.period)
    req_tbl = _section(data, "requirements")
    rkeys = {k.name: k for k in schema.SECTIONS["requirements"]}
    requirements = MappingProxyType({k: check_value(v, f"requirements.{k}", rkeys[k], dims)
                                     for k, v in req_tbl.items()})
    return TaskSpec(name=name, description=description, frame=frame, robot=robot, constraints=constraints,
                    requirements=requirements, coordinates=coordinates, z1d=z1d, lamd=lamd, q_guess=q_guess,
                    z1_offset=z1_offset, gains=gains,
                    ik=ik, z1_start=z1_start, settings=settings, source=path, base=base)
