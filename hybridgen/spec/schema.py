"""The task-file schema: every key, its type, shape, unit, default, range and meaning.

This table is the one source of the task-file rules: :mod:`hybridgen.spec.task`
validates against it, ``docs/task-format.md`` and the JSON Schema
``docs/task-format.schema.json`` (for editors) are generated from it::

    python -m hybridgen.spec.schema            # rewrites both files
    python -m hybridgen.spec.schema --check    # exit 1 if they are stale

The ``[gains]`` section derives from :data:`hybridgen.interface.GAINS`, the plant
scenarios from :data:`hybridgen.interface.SCENARIOS`.  Validation is strict: no
coercion (``"false"`` is not a boolean, ``1.0`` is not a joint index, nested lists
are not flattened), every refusal is one line naming the key path, the expected type
or range and the value.
"""

from __future__ import annotations

import json
import keyword
import math
import os
import re
import sys
from dataclasses import dataclass
from typing import Any

from hybridgen.errors import TaskError
from hybridgen.interface import FORCE_WINDOW, GAINS, LAWS, REQUIREMENTS, RULES, SAFE_DEFAULTS, SCENARIOS

__all__ = ["Key", "TOP", "SECTIONS", "ROBOT", "CONSTRAINT_TYPES", "COORDINATE_TYPES", "MAX_STEPS", "MAX_SUBSTEPS",
           "NAME_MAX", "check_task_name", "check_value", "check_table", "markdown", "json_schema", "write", "main"]

#: Largest number of control steps ``duration / period`` of a simulation.  The closed-loop log
#: holds one row of ``1 + 4 n + 2 m + 4 nz + nz + m`` reals per step (448 bytes for a 7-DoF arm
#: with m = 1): 10^6 steps keep it below 0.5 GB.
MAX_STEPS = 1_000_000
#: Largest number of plant integration substeps per control step.
MAX_SUBSTEPS = 1000
#: Longest task name (it prefixes every C symbol and macro).
NAME_MAX = 64
#: Largest number of links of a planar arm.
PLANAR_MAX = 64

_REQUIRED = object()


@dataclass(frozen=True)
class Key:
    """One key of the task file.

    kind: ``table``, ``tables`` (array of tables, or one table), ``name`` (C-safe task name),
    ``string``, ``number``, ``integer``, ``boolean``, ``choice``, ``vector`` (list of
    numbers of length ``shape``), ``numbers`` (a number or a list of ``shape`` numbers),
    ``direction`` (a non-zero vector of 3 numbers), ``axis`` (``"x"``, ``"y"``, ``"z"`` or a
    direction), ``expression`` (a string of the expression language), ``expressions``
    (a list of ``shape`` of them), ``strings`` (a list of strings), ``joint`` (a joint
    name or a 0-based index), ``lock`` (a list of joint names or a table name -> value),
    ``gain`` (a number, a list of ``size`` numbers, or for matrices a list of ``size``
    lists of ``size`` numbers).
    """

    name: str
    kind: str
    doc: str
    shape: str = ""
    unit: str = ""
    default: Any = None
    required: bool = False
    minimum: float | None = None
    exclusive_minimum: bool = False
    maximum: float | None = None
    choices: tuple = ()
    keys: tuple = ()  # sub-keys of a table / of each table of an array

    @property
    def range(self) -> str:
        """The allowed values in words (for messages and the docs)."""
        parts = []
        if self.minimum is not None:
            parts.append(f"{'>' if self.exclusive_minimum else '>='} {self.minimum:g}")
        if self.maximum is not None:
            parts.append(f"<= {self.maximum:g}")
        if self.choices:
            parts.append("one of " + ", ".join(repr(c) for c in self.choices))
        return " and ".join(parts)


# ----------------------------------------------------------------------------- C-safe names
_C_KEYWORDS = set("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn _Static_assert _Thread_local
bool true false alignas alignof class delete new namespace template this throw try catch typename using virtual
operator private protected public friend mutable explicit export nullptr constexpr decltype noexcept asm""".split())
#: Standard C (C11) and common POSIX header names: a package header ``<name>.h`` would shadow them.
_HEADERS = set("""assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal stdalign
stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath threads time uchar wchar wctype
unistd fcntl pthread dirent strings sched semaphore poll termios syslog dlfcn regex glob libgen malloc memory
alloca endian features sys linux arm_math cmsis""".split())
#: Standard-library functions, macros and types that a symbol or header of the package must not shadow.
_LIBC = set("""sin cos tan asin acos atan atan2 sinh cosh tanh exp exp2 log log2 log10 sqrt cbrt fabs abs labs
fmin fmax pow floor ceil round trunc fmod hypot isnan isinf isfinite signbit copysign nan nextafter
printf fprintf sprintf snprintf scanf puts putchar getchar fopen fclose fread fwrite malloc calloc realloc free
exit abort atexit system getenv memcpy memmove memset memcmp strlen strcpy strncpy strcmp strncmp strcat strchr
strstr qsort bsearch rand srand time clock assert errno offsetof va_start va_end va_arg setjmp longjmp
signal raise main NULL EOF FILE size_t ptrdiff_t int8_t int16_t int32_t int64_t uint8_t uint16_t uint32_t
uint64_t intptr_t uintptr_t wchar_t bool true false INFINITY NAN HUGE_VAL M_PI stdin stdout stderr""".split())
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")

NAME_RULE = (f"a C identifier of ASCII letters, digits and single underscores: starts with a letter, at most "
             f"{NAME_MAX} characters, no leading, trailing or double underscore, not a C/C++ keyword, and not the "
             f"name of a standard header (math, stdio, string, assert, ...; compared case-insensitively) or of a "
             f"standard-library function or macro (sin, exit, NULL, ...), because it prefixes every C symbol and "
             f"names the header <name>.h")


def check_task_name(name: object, key: str = "name") -> str:
    """Return ``name`` if it is a C-safe task name (:data:`NAME_RULE`), else raise :class:`TaskError`."""
    if not isinstance(name, str):
        raise TaskError(f"must be a string (a C-safe task name), got {_show(name)}", key)
    why = None
    if not name.isascii():
        why = "contains non-ASCII characters"
    elif len(name) > NAME_MAX:
        why = f"has {len(name)} characters (at most {NAME_MAX})"
    elif name.startswith("_") or name.endswith("_"):
        why = "has a leading or trailing underscore"
    elif "__" in name:
        why = "has a double underscore"
    elif not _IDENT.fullmatch(name):
        why = "has characters other than letters, digits and _, or does not start with a letter"
    elif name in _C_KEYWORDS or keyword.iskeyword(name):
        why = "is a C/C++ keyword"
    elif name.lower() in _HEADERS:
        why = f"names the standard header <{name.lower()}.h>"
    elif name in _LIBC or name.lower() in _LIBC:
        why = "is the name of a standard-library function, macro or type"
    if why:
        raise TaskError(f"must be a C-safe task name ({NAME_RULE}); got {_show(name)}, which {why}", key)
    return name


# ----------------------------------------------------------------------------- the schema
def _vec3(name, doc, default=(0.0, 0.0, 0.0), unit="m"):
    return Key(name, "vector", doc, "3", unit, default)


def _dir(name, doc, default):
    return Key(name, "direction", doc, "3", "1", default)


_FRAME = Key("frame", "string", "frame of this item (default: the task's frame)", default=None)
_INSIDE = Key("inside", "boolean", "true: the tool touches the surface from inside (lam > 0 pushes inward)",
              default=False)
_RADIUS = Key("radius", "number", "radius", "", "m", 1.0, minimum=0.0, exclusive_minimum=True)

#: Constraint types: their parameters (besides ``type`` and ``frame``) and their number of equations.
CONSTRAINT_TYPES = {
    "plane": ("n . (p - point) = 0, a plane through point with normal (towards the free side)", 1, (
        _vec3("point", "a point of the plane"), _dir("normal", "normal, pointing to the free side", (0.0, 0.0, 1.0)))),
    "sphere": ("the tool on a sphere", 1, (
        _vec3("center", "centre"), _RADIUS, _INSIDE)),
    "cylinder": ("the tool on a cylinder (distance to the axis = radius)", 1, (
        _vec3("point", "a point of the axis"), _dir("axis", "direction of the axis", (0.0, 0.0, 1.0)), _RADIUS,
        _INSIDE)),
    "line": ("the frame origin on a line", 2, (
        _vec3("point", "a point of the line"), _dir("direction", "direction of the line", (1.0, 0.0, 0.0)))),
    "point": ("the frame origin fixed at a point", 3, (_vec3("point", "the point"),)),
    "axis": ("a tool axis (in the frame) kept along a world direction (lam: torques, N m)", 2, (
        _dir("axis", "tool axis, in the frame", (0.0, 0.0, 1.0)),
        _dir("direction", "world direction", (0.0, 0.0, -1.0)))),
    "expression": ("user equations F(x, y, z, p, r00..r22, q, q0..) = 0, one per string", None, (
        Key("expressions", "expressions", "one expression per equation", "1+", "m", None, required=True),)),
}

#: Coordinate types and their parameters (each coordinate is one scalar).
COORDINATE_TYPES = {
    "position": ("position of the frame origin along an axis", (
        Key("axis", "axis", "'x', 'y', 'z' or a direction vector", "", "1", "x"),
        _vec3("origin", "origin the position is measured from"))),
    "orientation": ("a Z-Y-X Euler angle of the frame", (
        Key("angle", "choice", "which angle", "", "rad", "yaw", choices=("roll", "pitch", "yaw")),)),
    "sphere": ("azimuth or elevation of the frame origin seen from a centre", (
        _vec3("center", "centre"),
        Key("angle", "choice", "which angle", "", "rad", "azimuth", choices=("azimuth", "elevation")))),
    "cylinder": ("angle about or height along a cylinder's axis", (
        _vec3("point", "a point of the axis"), _dir("axis", "direction of the axis", (0.0, 0.0, 1.0)),
        Key("which", "choice", "angle about or height along the axis", "", "rad or m", "angle",
            choices=("angle", "height")),
        Key("reference", "direction", "direction of angle 0 (default world x, or y for an axis near x); "
            "not parallel to the axis", "3", "1", None))),
    "joint": ("a joint coordinate, e.g. to fix a redundant arm's self-motion", (
        Key("joint", "joint", "joint name, or 0-based index among the robot's joints", "", "rad or m", 0,
            minimum=0),)),
    "expression": ("a user expression of x, y, z, p, r00..r22, q, q0..", (
        Key("expression", "expression", "the coordinate", "", "", None, required=True),
        Key("periodic", "boolean", "an angle on the whole circle: its motion error is taken in (-pi, pi], so a "
            "reference may cross +-pi (default: true when the expression is atan2(a, b) as a whole)", "", "",
            None))),
}


def _law_options(section: str) -> tuple:
    """The task-file keys the laws declare for ``section`` (:attr:`hybridgen.interface.LawDecl.options`)."""
    return tuple(Key(o.name, "choice", o.doc, "", "", o.default, choices=o.choices)
                 for d in LAWS for o in d.options if o.section == section)


def _items_keys(types: dict, has_m: bool) -> tuple:
    out = {"type": Key("type", "choice", "the item's type", required=True, choices=tuple(types)), "frame": _FRAME}
    for entry in types.values():
        for k in entry[-1]:
            out.setdefault(k.name, k)
    return tuple(out.values())


# ----------------------------------------------------------------------------- identified model (issue 24)
#: ``[robot.identified]``: what ``hybridgen identify --write`` writes; the controller's model (and the nominal
#: plant, tune's box and the reuse hash with it) is the robot description plus these terms.
IDENTIFIED = (
    Key("armature", "numbers", "rotor inertia reflected at each joint, added to the diagonal of the mass matrix",
        "n", "kg m^2", 0.0, minimum=0.0),
    Key("viscous", "numbers", "viscous friction of each joint, compensated by the laws", "n", "N m s/rad", 0.0,
        minimum=0.0),
    Key("coulomb", "numbers", "Coulomb friction of each joint (coulomb tanh(qdot / coulomb_vel)), compensated by "
        "the laws", "n", "N m", 0.0, minimum=0.0),
    Key("coulomb_vel", "number", "velocity scale of the Coulomb friction's tanh", "", "rad/s", 0.05, minimum=0.0,
        exclusive_minimum=True),
    Key("inertial", "numbers", "identified inertial parameters replacing the description's: 10 per joint "
        "(m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz about the joint frame, Pinocchio's "
        "dynamic parameters), joints in order; none: the description's", "10 n", "kg, kg m, kg m^2", None),
)

ROBOT = (
    Key("name", "string", "a shipped arm (panda ur3 ur5 ur10 kinova z1 so_arm xarm double_pendulum), 'planar', "
        "or with urdf the robot's short name", default=None),
    Key("urdf", "string", "path of a URDF file, relative to the task file", default=None),
    Key("lock", "lock", "joints to lock: a list of names (locked at 0) or a table name = value (rad or m)",
        default=None),
    Key("joints", "strings", "joints to keep (every other movable joint is locked at 0)", default=None),
    Key("tool_frame", "string", "default frame of a URDF robot (default: its last frame)", default=None),
    Key("n", "integer", "planar arm: number of links", "", "1", 2, minimum=1, maximum=PLANAR_MAX),
    Key("lengths", "numbers", "planar arm: link lengths", "n", "m", 1.0, minimum=0.0, exclusive_minimum=True),
    Key("masses", "numbers", "planar arm: link masses", "n", "kg", 1.0, minimum=0.0, exclusive_minimum=True),
    Key("inertias", "numbers", "planar arm: inertia of each link about its centre of mass (default m l^2 / 12)",
        "n", "kg m^2", None, minimum=0.0, exclusive_minimum=True),
    Key("coms", "numbers", "planar arm: distance of each centre of mass from its joint (default l / 2)", "n", "m",
        None),
    Key("gravity", "number", "planar arm: magnitude of gravity, along -y", "", "m/s^2", 9.81),
    Key("identified", "table", "identified model terms (armature, joint friction, inertial parameters) the "
        "controller's model adds to the description; written by `hybridgen identify --write`", keys=IDENTIFIED),
)
_PLANAR_KEYS = ("name", "n", "lengths", "masses", "inertias", "coms", "gravity", "identified")
_URDF_KEYS = ("name", "urdf", "lock", "joints", "tool_frame", "identified")
_SHIPPED_KEYS = ("name", "lock", "joints", "identified")

_GAIN_KEYS = tuple(
    Key(f.name, "gain", f.doc, "x".join(f.shape), f.unit,
        f"from the task: {SAFE_DEFAULTS[f.name][1]}" if f.name in SAFE_DEFAULTS else f.default,
        minimum=0.0 if f.rule in ("positive", "nonnegative") else None, exclusive_minimum=f.rule == "positive")
    for f in GAINS)
_GAIN_RULES = {f.name: f.rule for f in GAINS}

# [requirements] (issue 21): the bounds every run is judged against (hybridgen.interface.REQUIREMENTS)
_REQUIREMENT_KEYS = tuple(
    Key(f.name, "numbers" if f.shape else "number", f.doc + " (upper bound)", "x".join(f.shape), f.unit, f.default,
        minimum=0.0, exclusive_minimum=f.rule == "positive")
    for f in REQUIREMENTS)

SECTIONS = {
    "requirements": _REQUIREMENT_KEYS,
    "reference": (
        Key("z1d", "expressions", "desired task coordinates, expressions of t (derivatives are symbolic)", "nz",
            "m or rad", None, required=True),
        Key("lamd", "expressions", "desired constraint forces, expressions of t (lam > 0: the tool presses)", "m",
            "N (N m for axis constraints)", None, required=True),
    ),
    "initial": (
        Key("q_guess", "vector", "preferred configuration: the start is the solution of s(q) = [z1d(0); 0] it "
            "leads to (see ik); none: the middle of the joint ranges", "n", "rad or m", None),
        Key("ik", "choice", "how the start configuration is found: 'newton' projects q_guess; 'limits' runs a "
            "limit-aware damped-least-squares inverse kinematics from several seeds and keeps the solution inside "
            "the joint limits nearest q_guess (or the middle of the ranges); 'auto' projects q_guess when given and "
            "falls back to 'limits' when the result violates a limit", "", "", "auto",
            choices=("auto", "newton", "limits")),
        Key("z1", "vector", "start pose of simulations in task coordinates (instead of z1_offset: the initial "
            "motion error is z1 - z1d(0)); none: z1d(0) + z1_offset", "nz", "m or rad", None),
        Key("z1_offset", "vector", "initial motion error z1(0) - z1d(0) of simulations", "nz", "m or rad", 0.0),
    ),
    "gains": _GAIN_KEYS,
    "control": (
        Key("period", "number", f"control period dt (duration / period <= {MAX_STEPS:,} steps)", "", "s", 1e-3,
            minimum=0.0, exclusive_minimum=True, maximum=1.0),
        *_law_options("control"),
    ),
    "simulation": (
        Key("duration", "number", f"simulated time (duration / period <= {MAX_STEPS:,} steps)", "", "s", 5.0,
            minimum=0.0, exclusive_minimum=True),
        Key("substeps", "substeps", "plant substeps per control period: 'auto' picks them per run from the "
            "simulated plant's fastest mode (max(1, ceil(dt rate / limit)), limit 2.5 for rk4 and 100 for rosenbrock; "
            "docs/derivation.md section 12); an integer fixes them", "", "1", "auto", minimum=1,
            maximum=MAX_SUBSTEPS),
        Key("integrator", "choice", "plant integrator of simulations: 'rk4' (explicit) or 'rosenbrock' (linearly "
            "implicit in the joint friction: a light wrist needs few substeps)", "", "", "rk4",
            choices=("rk4", "rosenbrock")),
        Key("baumgarte_alpha", "number", "Baumgarte velocity gain of the plant's constraint stabilisation", "",
            "1/s", 20.0, minimum=0.0, maximum=1e6),
        Key("baumgarte_beta", "number", "Baumgarte position gain", "", "1/s", 20.0, minimum=0.0, maximum=1e6),
        Key("plant", "choice", "plant scenario of simulations", "", "", "nominal", choices=tuple(SCENARIOS)),
        *_law_options("simulation"),
    ),
}

# task phases (issue 22, docs/phases.md): every key optional; none = derived from the task
SECTIONS["approach"] = (
    Key("clearance", "number", "a --start free run starts at rest this far from the surface along its normal, "
        "above the first reference point", "", "m", 0.01, minimum=0.0, exclusive_minimum=True, maximum=10.0),
    Key("stiffness", "number", "contact stiffness k the approach speed is chosen for", "", "N/m", 1e6,
        minimum=0.0, exclusive_minimum=True),
    Key("impact", "number", "bound of the expected impact force v sqrt(k m_eff) as a multiple of |lamd(0)|", "",
        "1", 0.5, minimum=0.0, exclusive_minimum=True),
    Key("speed", "number", "approach speed along the normal; none: min(0.05 m/s, impact |lamd(0)| / sqrt(k m_eff)), "
        "m_eff = 1 / (J D^-1 J^T) at the start", "", "m/s", None, minimum=0.0, exclusive_minimum=True),
    Key("threshold", "number", "first touch: a contact's measured force exceeds this in two consecutive periods; "
        "none: 0.1 |lamd(0)|", "",
        "N", None, minimum=0.0, exclusive_minimum=True),
    Key("search", "number", "the approach ends in FAULT (PHASE_MISSED) when its target is this far past the "
        "surface without a touch; none: the clearance", "", "m", None, minimum=0.0, exclusive_minimum=True),
    Key("engage_time", "number", "ramp of the force reference from the touch force to lamd (and of the motion "
        "reference in)", "", "s", 0.05, minimum=0.0, exclusive_minimum=True),
)
SECTIONS["release"] = (
    Key("time", "number", "ramp of the force reference down to zero", "", "s", 0.2, minimum=0.0,
        exclusive_minimum=True),
    Key("retract", "number", "distance moved away from the surface along its normal; none: the approach clearance",
        "", "m", None, minimum=0.0, exclusive_minimum=True),
    Key("retract_speed", "number", "speed of the retract move; none: min(0.05 m/s, 4 approach speed)", "", "m/s",
        None, minimum=0.0, exclusive_minimum=True),
)

TOP = (
    Key("name", "name", "task name; prefixes every C symbol and names the header (rule: see Task names)",
        default="the file's stem"),
    Key("description", "string", "one line shown by `hybridgen tasks`", default=""),
    Key("frame", "string", "default frame of constraints and coordinates", default="the robot's tool frame"),
    Key("robot", "table", "the robot", required=True, keys=ROBOT),
    Key("constraint", "tables", "holonomic constraints F(q) = 0, stacked", required=True,
        keys=_items_keys(CONSTRAINT_TYPES, True)),
    Key("coordinate", "tables", "task coordinates s1(q), n - m scalars in all", required=True,
        keys=_items_keys(COORDINATE_TYPES, False)),
    Key("reference", "table", "desired motion and force", required=True, keys=SECTIONS["reference"]),
    Key("initial", "table", "initial configuration guess and motion error", keys=SECTIONS["initial"]),
    Key("gains", "table", "defaults of the run-time gains (hybridgen.interface.GAINS)", keys=SECTIONS["gains"]),
    Key("control", "table", "controller settings", keys=SECTIONS["control"]),
    Key("simulation", "table", "simulation settings", keys=SECTIONS["simulation"]),
    Key("requirements", "table", "bounds every run of the task is judged against (PASS / FAIL, "
        "hybridgen.interface.REQUIREMENTS)", keys=SECTIONS["requirements"]),
    Key("approach", "table", "task phases: from free space into contact (docs/phases.md)", keys=SECTIONS["approach"]),
    Key("release", "table", "task phases: release and retract (docs/phases.md)", keys=SECTIONS["release"]),
)


# ----------------------------------------------------------------------------- validation
def _show(value: object, limit: int = 60) -> str:
    """A one-line, bounded repr of a value for messages."""
    text = repr(value)
    if isinstance(value, dict):
        text = "a table {" + ", ".join(repr(k) for k in list(value)[:4]) + (", ...}" if len(value) > 4 else "}")
    text = text.replace("\n", "\\n")
    return text if len(text) <= limit else text[:limit] + "..."


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _type_name(v) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number"}.get(type(v), type(v).__name__)


def check_number(v, key: str, spec: Key | None = None, *, integer: bool = False) -> float | int:
    """A finite number (an integer if ``integer``) within ``spec``'s range."""
    what = "an integer" if integer else "a number"
    rng = spec.range if spec is not None else ""
    expected = f"{what}{' ' + rng if rng else ''}"
    if integer and not (isinstance(v, int) and not isinstance(v, bool)):
        raise TaskError(f"must be {expected}, got {_show(v)} ({_type_name(v)})", key)
    if not _is_number(v):
        raise TaskError(f"must be {expected}, got {_show(v)} ({_type_name(v)})", key)
    if not math.isfinite(v):
        raise TaskError(f"must be a finite number, got {_show(v)}", key)
    if spec is not None:
        lo, hi = spec.minimum, spec.maximum
        if lo is not None and (v < lo or (spec.exclusive_minimum and v <= lo)) or hi is not None and v > hi:
            raise TaskError(f"must be {expected}, got {_show(v)}", key)
    return v


def check_vector(v, key: str, size: int | None = None, spec: Key | None = None) -> tuple:
    """A list of finite numbers (of ``size`` entries)."""
    want = f"a list of {size} numbers" if size is not None else "a list of numbers"
    if not isinstance(v, list):
        raise TaskError(f"must be {want}, got {_show(v)} ({_type_name(v)})", key)
    if size is not None and len(v) != size:
        raise TaskError(f"must have {size} entries, got {len(v)}", key)
    for k, x in enumerate(v):
        if not _is_number(x):
            raise TaskError(f"must be a list of numbers; entry {k} is {_show(x)} ({_type_name(x)})", key)
        check_number(x, f"{key}[{k}]", spec)
    return tuple(float(x) for x in v)


def check_direction(v, key: str) -> tuple:
    """3 finite numbers with a finite, non-zero length (a direction that can be normalised)."""
    vec = check_vector(v, key, 3)
    scale = max(abs(x) for x in vec)
    norm = math.sqrt(sum(x * x for x in vec))
    if scale == 0 or not math.isfinite(norm) or norm < 1e-12:
        raise TaskError(f"must be a non-zero direction (3 numbers of finite length >= 1e-12), got {_show(v)}", key)
    return vec


def check_expression(v, key: str):
    """A string of the expression language; returns it (validated, without knowing the variables)."""
    from hybridgen.errors import ExpressionError
    from hybridgen.spec.expr import compile_expression
    if not isinstance(v, str):
        raise TaskError(f"must be an expression string, got {_show(v)} ({_type_name(v)})", key)
    try:
        compile_expression(v, "expression").check()
    except ExpressionError as exc:
        raise TaskError(str(exc).replace("\n", " "), key) from exc
    return v


def check_expressions(v, key: str, size: int | None, channel: str = "") -> tuple:
    """A list of expression strings (``size`` of them; at least one if ``size`` is None)."""
    if not isinstance(v, list):
        raise TaskError(f"must be a list of expression strings, got {_show(v)} ({_type_name(v)})", key)
    if size is not None and len(v) != size:
        raise TaskError(f"must have {size} entries{' (one per ' + channel + ' channel)' if channel else ''}, "
                        f"got {len(v)}", key)
    if size is None and not v:
        raise TaskError("must be a non-empty list of expression strings", key)
    return tuple(check_expression(x, f"{key}[{k}]") for k, x in enumerate(v))


def check_string(v, key: str) -> str:
    """``v`` if it is a string, else TaskError naming ``key``."""
    if not isinstance(v, str):
        raise TaskError(f"must be a string, got {_show(v)} ({_type_name(v)})", key)
    if not v or len(v) > 4096 or "\x00" in v:
        raise TaskError(f"must be a non-empty string of at most 4096 characters without NUL, got {_show(v)}", key)
    return v


def check_choice(v, key: str, spec: Key) -> str:
    """``v`` if it is one of ``spec.choices``, else TaskError naming ``key``."""
    if not isinstance(v, str) or v not in spec.choices:
        raise TaskError(f"must be {spec.range}, got {_show(v)}", key)
    return v


def check_table(v, key: str, keys: tuple | None = None) -> dict:
    """A table whose keys are all in ``keys`` (names)."""
    if not isinstance(v, dict):
        raise TaskError(f"must be a table, got {_show(v)} ({_type_name(v)})", key)
    if keys is not None:
        allowed = [k.name if isinstance(k, Key) else k for k in keys]
        for k in v:
            if k not in allowed:
                raise TaskError(f"unknown key {_show(k)}; allowed keys: {', '.join(sorted(allowed))}",
                                f"{key}.{k}" if key else str(k))
    return v


def check_value(v, key: str, spec: Key, dims: dict | None = None):
    """Validate ``v`` against ``spec`` (sizes from ``dims``: n, m, nz); returns the normalised value."""
    dims = dims or {}
    kind = spec.kind
    if kind == "number":
        return float(check_number(v, key, spec))
    if kind == "integer":
        return int(check_number(v, key, spec, integer=True))
    if kind == "substeps":
        if v == "auto":
            return v
        if isinstance(v, str):
            raise TaskError(f"must be 'auto' or an integer {spec.range}, got {_show(v)}", key)
        return int(check_number(v, key, spec, integer=True))
    if kind == "boolean":
        if not isinstance(v, bool):
            raise TaskError(f"must be a boolean (true or false), got {_show(v)} ({_type_name(v)})", key)
        return v
    if kind == "choice":
        return check_choice(v, key, spec)
    if kind == "string":
        return check_string(v, key)
    if kind == "name":
        return check_task_name(v, key)
    if kind == "vector":
        size = int(spec.shape) if spec.shape.isdigit() else dims.get(spec.shape)
        return check_vector(v, key, size, spec)
    if kind == "numbers":
        if _is_number(v):
            return float(check_number(v, key, spec))
        return check_vector(v, key, dims.get(spec.shape), spec)
    if kind == "direction":
        return check_direction(v, key)
    if kind == "axis":
        if isinstance(v, str):
            if v not in ("x", "y", "z"):
                raise TaskError(f"must be 'x', 'y', 'z' or a direction (3 numbers), got {_show(v)}", key)
            return v
        return check_direction(v, key)
    if kind == "expression":
        return check_expression(v, key)
    if kind == "expressions":
        return check_expressions(v, key, dims.get(spec.shape) if spec.shape != "1+" else None,
                                 {"nz": "motion", "m": "force"}.get(spec.shape, ""))
    if kind == "strings":
        if not isinstance(v, list):
            raise TaskError(f"must be a list of strings, got {_show(v)} ({_type_name(v)})", key)
        return tuple(check_string(x, f"{key}[{k}]") for k, x in enumerate(v))
    if kind == "joint":
        if isinstance(v, str):
            return check_string(v, key)
        if not (isinstance(v, int) and not isinstance(v, bool)) or v < 0:
            raise TaskError(f"must be a joint name or a 0-based integer index >= 0, got {_show(v)} "
                            f"({_type_name(v)})", key)
        return v
    if kind == "lock":
        if isinstance(v, dict):
            return {check_string(k, f"{key}.{k}"): float(check_number(x, f"{key}.{k}")) for k, x in v.items()}
        if not isinstance(v, list):
            raise TaskError(f"must be a list of joint names or a table joint = value, got {_show(v)} "
                            f"({_type_name(v)})", key)
        return tuple(check_string(x, f"{key}[{k}]") for k, x in enumerate(v))
    if kind == "gain":
        return _check_gain(v, key, spec, dims)
    raise AssertionError(kind)  # pragma: no cover


def _check_gain(v, key, spec: Key, dims):
    """Number, flat list or (matrices) list of lists of finite numbers; sizes and rules by Gains."""
    matrix = "x" in spec.shape
    size = dims.get(spec.shape.split("x")[0])
    if _is_number(v):
        return float(check_number(v, key))
    if not spec.shape:
        raise TaskError(f"must be a number, got {_show(v)} ({_type_name(v)})", key)
    if not isinstance(v, list):
        form = f"a number, {size} numbers" + (f" or a {size}x{size} matrix" if matrix else "")
        raise TaskError(f"must be {form}, got {_show(v)} ({_type_name(v)})", key)
    if matrix and v and all(isinstance(r, list) for r in v):
        return tuple(check_vector(r, f"{key}[{k}]", size) for k, r in enumerate(v)) if size is not None else \
            tuple(check_vector(r, f"{key}[{k}]") for k, r in enumerate(v))
    return check_vector(v, key, size)


# ----------------------------------------------------------------------------- docs and JSON Schema
def _default_text(k: Key) -> str:
    if k.required:
        return "required"
    if k.default is None:
        return "none"
    if isinstance(k.default, bool):
        return "true" if k.default else "false"
    if isinstance(k.default, tuple):
        return "[" + ", ".join(f"{x:g}" for x in k.default) + "]"
    if isinstance(k.default, float):
        return f"{k.default:g}"
    return f"`{k.default}`" if isinstance(k.default, str) and k.default and " " not in k.default else str(
        k.default or '""')


_KIND_TEXT = {
    "table": "table", "tables": "array of tables", "name": "string (C-safe name)", "string": "string",
    "number": "number", "integer": "integer", "substeps": "integer or 'auto'",
    "boolean": "boolean", "choice": "string", "vector": "list of numbers",
    "numbers": "number or list of numbers", "direction": "3 numbers, non-zero", "axis": "string or 3 numbers",
    "expression": "expression string", "expressions": "list of expression strings", "strings": "list of strings",
    "joint": "string or integer", "lock": "list of strings or table", "gain": "number, list or matrix",
}


def _row(path: str, k: Key) -> str:
    shape = k.shape.replace("1+", ">= 1")
    cells = [f"`{path}`", _KIND_TEXT[k.kind], shape, k.unit, _default_text(k), k.range, k.doc]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


#: The guide of docs/task-format.md to angle coordinates: holding a tool normal and a heading.
ANGLES_GUIDE = [
    "### Angles, a tool normal and a heading", "",
    "`r00..r22` are the entries of the frame's rotation `R` (world from frame): column `j` is the frame's axis "
    "`j` in world coordinates, so `r02, r12, r22` is the tool's z axis and `r00, r10, r20` its x axis.", "",
    "**A tool normal to a surface.** Hold two components of the tool axis: for a tool z axis along the world "
    "vertical (a table of normal +z), the coordinates `r02` and `r12` with references `0` and `0` (the third "
    "component follows, `r22 = -1` for a tool pointing down). For a surface of unit normal `n`, hold the tool "
    "axis along `-n` by two components of it that are not small there (for a tilted plane rising along x, "
    "`r00` and `r10` of an approach axis x, references `-n_x` and `-n_y`; `examples/tasks/z1_tilted_plane.toml`). "
    "Two components are the two rotational degrees of freedom of a direction; never hold all three.", "",
    "**A heading** (the rotation about the tool axis) is an angle: `type = \"orientation\"`, `angle = \"yaw\"` "
    "(`atan2(r10, r00)`, the heading of the tool x axis for a vertical tool), or an expression "
    "`atan2(a, b)` of two rotation entries that are not both small along the task, e.g. `atan2(r01, r11)` for an "
    "approach axis x.", "",
    "**Angles live on the circle.** A coordinate that is an angle (orientation roll and yaw, sphere azimuth, "
    "cylinder angle, a continuous joint, an expression that is `atan2(a, b)` as a whole, or any expression "
    "with `periodic = true`) has its motion error taken in (-pi, pi], in the generated laws, the inverse "
    "kinematics, `check` and every reported error. A reference may therefore be at or cross pi (`\"pi + "
    "0.3*sin(t)\"`, `\"-pi/2 + t\"`): the tool turns through 180 degrees without a 2 pi jump in the error. "
    "An angle's chart is singular where both arguments of its `atan2` vanish (a yaw when the tool x axis is "
    "vertical, an azimuth on the axis through the centre): `check` warns where the trajectory comes closer "
    "to that than 0.1 (rotation entries) or 0.01 m (positions); choose entries that stay large.", ""]


def markdown() -> str:
    """``docs/task-format.md``."""
    head = "| key | type | shape | unit | default | allowed | meaning |\n|---|---|---|---|---|---|---|"
    out = ["<!-- generated by `python -m hybridgen.spec.schema` from hybridgen/spec/schema.py: do not edit -->",
           "# Task file format", "",
           "A task file is TOML.  Every key is listed below with its type, shape, unit, default, allowed range and "
           "meaning.  Validation is strict: a value of another type is refused, never converted (`inside = "
           "\"false\"` is not a boolean, `joint = 1.0` is not an index, nested lists are not flattened), and every "
           "refusal is one line naming the key path, the expected type or range and the value, e.g. "
           "`constraint[0].normal: must be a non-zero direction ..., got [0.0, 0.0, 0.0]`.  Shapes name the "
           "task's dimensions: `n` joints, `m` constraint equations, `nz = n - m` task coordinates.", "",
           "A JSON Schema of the same rules, for editors, is [task-format.schema.json](task-format.schema.json).", "",
           "## Top level", "", head]
    out += [_row(k.name, k) for k in TOP]
    out += ["", "### Task names", "", f"`name` must be {NAME_RULE}.  Examples: `planar2_wall`, `ur5_table`; "
            "refused: `_`, `arm_`, `my__arm`, `math`, `Stdio`, `exit`, `int`, names of more than "
            f"{NAME_MAX} characters.", ""]
    out += ["## [robot]", "", "Three forms: a shipped arm (`name` = panda, ur5, ...; keys " +
            ", ".join(f"`{k}`" for k in _SHIPPED_KEYS) + "), a URDF file (`urdf`; keys " +
            ", ".join(f"`{k}`" for k in _URDF_KEYS) + "), or a planar arm (`name = \"planar\"`; keys " +
            ", ".join(f"`{k}`" for k in _PLANAR_KEYS) + ").  Any robot is checked physically when it is loaded: "
            "positive finite masses, positive definite inertias that satisfy the triangle inequality, finite joint "
            "origins, unit (normalisable) joint axes and finite gravity.", "", head]
    out += [_row(f"robot.{k.name}", k) for k in ROBOT]
    out += ["", "### [robot.identified]", "", "The identified model (`hybridgen identify TASK LOG... --write` writes "
            "it): the controller's mass matrix is the description's plus `diag(armature)`, its bias forces add "
            "`viscous qdot + coulomb tanh(qdot / coulomb_vel)`; every law compensates them.  Generation, the reuse "
            "hash, the nominal plant and `tune`'s box use this model.  All zero (the default) leaves the generated "
            "kernels as they are.", "", head]
    out += [_row(f"robot.identified.{k.name}", k) for k in IDENTIFIED]
    for title, key, types in (("constraint", "constraint", CONSTRAINT_TYPES),
                              ("coordinate", "coordinate", COORDINATE_TYPES)):
        out += ["", f"## [[{title}]]", "", f"Each `[[{key}]]` table has a `type` and an optional `frame`; one "
                "table alone may also be written `[" + key + "]`.", ""]
        for name, entry in types.items():
            doc, params = entry[0], entry[-1]
            m = f" (m = {entry[1]})" if key == "constraint" and entry[1] else (
                " (m = number of expressions)" if key == "constraint" else "")
            out += [f"### type = \"{name}\"{m}", "", doc + ".", "", head]
            out += [_row(f"{key}[k].{p.name}", p) for p in params]
            out.append("")
    out += ANGLES_GUIDE
    for section in ("reference", "initial", "gains", "control", "simulation", "requirements", "approach", "release"):
        out += ["", f"## [{section}]", ""]
        if section == "reference":
            out += ["Expressions of `t` in the language of README.md (numbers, `+ - * / **`, whitelisted "
                    "functions, `pi e tau`, ASCII names only).  Every reference and its derivatives must be finite "
                    "and real at every control period of the simulation (checked at load).", ""]
        if section == "gains":
            out += ["From `hybridgen.interface.GAINS`; a number means that value on every channel (times the "
                    "identity for the matrices `As1`, `As2`), a list gives every channel, a list of lists a full "
                    "matrix.  Rules: " + "; ".join(f"`{g.name}` {RULES[g.rule]}" for g in GAINS) + ".", ""]
            out += ["**Safe by default.** The force filter (`lam_cutoff`), the contact supervision (`lost_ratio`, "
                    "`lost_window`) and the torque saturation (`u_max`) around every law are on for every task; "
                    "their defaults come from the task (control period, desired force, constraint types, the "
                    "robot's effort limits): " + "; ".join(f"`{k}`: {rule}" for k, (_, rule) in SAFE_DEFAULTS.items())
                    + ".  Switch a stage off explicitly with the value 0 in `[gains]` (e.g. `lam_cutoff = 0`, "
                    "`lost_ratio = 0`, `u_max = 0`) or `--set lam_cutoff=0` at run time.", ""]
        if section == "requirements":
            out += ["`simulate`, `compare`, `sweep`, `report` and `tune` judge every run against these upper "
                    "bounds and print PASS or FAIL per run with the criterion that failed, its measured value and "
                    "its bound; any FAIL makes the command exit with status 3 (README, Commands).  Defaults: "
                    "`hybridgen tune`'s acceptance bounds and the safety limits below; a key here overrides its "
                    "default for every run of the task, and `--require NAME=VALUE` overrides both.  Errors are "
                    "measured after the first second (a run of at most 1 s is not judged on them); force errors "
                    f"and the peak torque rate over a moving average of {FORCE_WINDOW * 1e3:g} ms (a stiff "
                    "frictional contact micro-bounces); `torque_ratio` only on joints with an effort limit, "
                    "`lift_off` only on contact rows (plane, sphere, cylinder) while `lamd > 0`.  Example:", "",
                    "```toml", "[requirements]", "motion_error = [1e-3, 1e-3, 5e-3]   # per coordinate, m or rad",
                    "force_error = 1.0", "torque_rate = 5e3", "```", ""]
        if section == "simulation":
            out += [f"`duration / period` may not exceed {MAX_STEPS:,} control steps: the closed-loop log holds "
                    f"one row per step (448 bytes for a 7-DoF arm with m = 1, so at most about 0.5 GB).", ""]
        if section == "approach":
            out += ["The phases of `hybridgen simulate --start free` and of `<p>_task_step` (docs/phases.md). "
                    "Every key is optional; the defaults are derived from the task as stated.", ""]
        out += [head] + [_row(f"{section}.{k.name}", k) for k in SECTIONS[section]]
    return "\n".join(out).rstrip() + "\n"


def _json_value(k: Key, dims_free: bool = True) -> dict:
    num = {"type": "number"}
    if k.minimum is not None:
        num["exclusiveMinimum" if k.exclusive_minimum else "minimum"] = k.minimum
    if k.maximum is not None:
        num["maximum"] = k.maximum
    kind = k.kind
    vec = {"type": "array", "items": num}
    if k.shape.isdigit():
        vec.update(minItems=int(k.shape), maxItems=int(k.shape))
    string = {"type": "string", "minLength": 1}
    expr = {"type": "string", "minLength": 1, "maxLength": 10_000, "pattern": "^[\\x00-\\x7f]*$"}
    out: dict
    if kind == "number":
        out = num
    elif kind == "integer":
        out = dict(num, type="integer")
    elif kind == "substeps":
        out = {"oneOf": [dict(num, type="integer"), {"const": "auto"}]}
    elif kind == "boolean":
        out = {"type": "boolean"}
    elif kind == "choice":
        out = {"enum": list(k.choices)}
    elif kind == "string":
        out = string
    elif kind == "name":
        out = {"type": "string", "maxLength": NAME_MAX, "pattern": "^[A-Za-z](?:[A-Za-z0-9]|_(?!_))*(?<!_)$",
               "not": {"enum": sorted(_C_KEYWORDS | _LIBC | _HEADERS)}}
    elif kind == "vector":
        out = vec
    elif kind == "numbers":
        out = {"oneOf": [num, vec]}
    elif kind == "direction":
        out = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
    elif kind == "axis":
        out = {"oneOf": [{"enum": ["x", "y", "z"]},
                         {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}]}
    elif kind == "expression":
        out = expr
    elif kind == "expressions":
        out = {"type": "array", "items": expr, "minItems": 1}
    elif kind == "strings":
        out = {"type": "array", "items": string}
    elif kind == "joint":
        out = {"oneOf": [string, {"type": "integer", "minimum": 0}]}
    elif kind == "lock":
        out = {"oneOf": [{"type": "array", "items": string},
                         {"type": "object", "additionalProperties": {"type": "number"}}]}
    elif kind == "gain":
        row = {"type": "array", "items": num}
        out = {"oneOf": [num, row] + ([{"type": "array", "items": {"type": "array", "items": {"type": "number"}}}]
                                      if "x" in k.shape else [])}
    elif kind in ("table", "tables"):
        out = {"type": "object", "additionalProperties": False,
               "properties": {s.name: _json_value(s) for s in k.keys},
               "required": [s.name for s in k.keys if s.required]}
        if kind == "tables":
            out = {"oneOf": [{"type": "array", "items": out, "minItems": 1}, out]}
    else:  # pragma: no cover
        raise AssertionError(kind)
    out = dict(out)
    desc = k.doc + (f" [{k.unit}]" if k.unit and k.unit != "1" else "")
    out["description"] = desc
    if not k.required and k.default is not None and not (isinstance(k.default, str) and " " in k.default):
        out["default"] = list(k.default) if isinstance(k.default, tuple) else k.default
    return out


def _item_schema(types: dict, key: str) -> dict:
    variants = []
    for name, entry in types.items():
        params = entry[-1]
        props = {"type": {"const": name}, "frame": _json_value(_FRAME)}
        props.update({p.name: _json_value(p) for p in params})
        variants.append({"type": "object", "additionalProperties": False, "properties": props,
                         "required": ["type"] + [p.name for p in params if p.required],
                         "description": f"{key} type {name!r}: {entry[0]}"})
    one = {"oneOf": variants}
    return {"oneOf": [{"type": "array", "items": one, "minItems": 1}, one]}


def json_schema() -> dict:
    """``docs/task-format.schema.json`` (JSON Schema draft 2020-12)."""
    props = {}
    for k in TOP:
        if k.name == "constraint":
            props[k.name] = dict(_item_schema(CONSTRAINT_TYPES, "constraint"), description=k.doc)
        elif k.name == "coordinate":
            props[k.name] = dict(_item_schema(COORDINATE_TYPES, "coordinate"), description=k.doc)
        else:
            props[k.name] = _json_value(k)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://hybridgen.invalid/task-format.schema.json",
            "title": "hybridgen task file", "description": "generated from hybridgen/spec/schema.py",
            "type": "object", "additionalProperties": False, "properties": props,
            "required": [k.name for k in TOP if k.required]}


DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "docs")


def outputs() -> dict:
    """``{path: text}`` of the generated documentation files."""
    return {os.path.join(DOCS, "task-format.md"): markdown(),
            os.path.join(DOCS, "task-format.schema.json"): json.dumps(json_schema(), indent=2) + "\n"}


def write() -> list:
    """Rewrite the generated files; returns their paths."""
    for path, text in outputs().items():
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
    return list(outputs())


def main(argv=None) -> int:
    """``python -m hybridgen.spec.schema [--check]``: write (or check) docs/task-format.md and its JSON Schema."""
    argv = sys.argv[1:] if argv is None else argv
    if "--check" in argv:
        stale = [p for p, t in outputs().items() if not os.path.isfile(p) or open(p, encoding="utf-8").read() != t]
        for p in stale:
            print(f"{p} is stale: run python -m hybridgen.spec.schema", file=sys.stderr)
        return 1 if stale else 0
    for p in write():
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
