"""Command-line interface: ``hybridgen COMMAND ...`` (same as ``python cli.py COMMAND ...``).

Exit code 0 on success; on failure one clear line on stderr and a non-zero code
(2 for bad input, 3 when a run FAILs its verdict, 1 for other failures).
"""

from __future__ import annotations

import argparse
import os
import sys

DEFAULT_TASK = "planar2_wall"
#: tasks of the law comparison (README "Which law when")
COMPARE_TASKS = ("planar2_wall", "ur5_table", "panda_plane")


def _cmd_check(args) -> int:
    from hybridgen.symbolic.consistency import check_task
    from hybridgen.symbolic.task import load_task
    task = load_task(args.task)
    rep = check_task(task, samples=args.samples, raise_on_fail=False, limits=True, margin=args.margin)
    if not rep.ok:
        lines = [line for line in rep.summary().splitlines() if rep.message not in line]
        if len(lines) > 1 or (lines and "FAIL" not in lines[0]):
            print("\n".join(lines))                      # the figures; the failure once, on stderr
        raise SystemExit(_fail(f"check failed: {rep.message}", 1))
    print(rep.summary())
    return 0


def _cmd_tasks(args) -> int:
    from hybridgen.spec.task import example_names, load_spec
    from hybridgen.symbolic.task import task_names
    for kind, names in (("shipped", task_names()), ("example", example_names())):
        for name in names:
            t = load_spec(name)
            print(f"{name:20s} {kind:8s} n={t.nz + t.m} m={t.m}  {t.description}")
    return 0


def _cmd_robots(args) -> int:
    from hybridgen.symbolic.robot import describe_robots
    print(describe_robots(args.robots or None))
    return 0


def _fail(message: str, code: int) -> int:
    print(f"hybridgen: error: {message}", file=sys.stderr)
    return code


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage plus error."""

    def error(self, message):
        raise SystemExit(_fail(f"{self.prog}: {message} (see {self.prog} --help)", 2))


def _number(kind, strict: bool, what: str):
    """An argparse type: a finite ``kind`` (int or float) that is > 0 (``strict``) or >= 0."""
    import math

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            v = None
        if v is None or not math.isfinite(v) or (v <= 0 if strict else v < 0):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    return parse


_positive_int = _number(int, True, "a positive integer")
_nonnegative_int = _number(int, False, "an integer >= 0")
_positive_float = _number(float, True, "a positive finite number")
_nonnegative_float = _number(float, False, "a finite number >= 0")


_TASK_HELP = "task: a shipped task name (hybridgen tasks), a path to a .toml task file"
_PKG_HELP = _TASK_HELP + ", or the folder of a generated package (run as it is)"
_BUILD_HELP = "folder where packages are generated and reused while up to date (default out/packages)"


def _interface():
    from hybridgen import interface
    return interface


def _law_name(text: str) -> str:
    names = [d.name for d in _interface().LAWS]
    if text not in names:
        raise argparse.ArgumentTypeError(f"unknown law {text!r}; known laws: {', '.join(names)}")
    return text


def _law_list(text: str) -> tuple:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("give at least one law, e.g. --laws vsc,ctc")
    for t in items:
        _law_name(t)
    if len(set(items)) != len(items):
        raise argparse.ArgumentTypeError(f"a law is named twice in {text!r}")
    return tuple(items)


def build_parser() -> argparse.ArgumentParser:
    """The ``hybridgen`` argument parser (every option has help; errors are one line)."""
    from hybridgen import __version__
    from hybridgen.interface import SCENARIOS
    plants = ", ".join(SCENARIOS)
    p = _Parser(prog="hybridgen", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"hybridgen {__version__}",
                   help="print the version and exit")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    c = sub.add_parser("check", help="rank and conditioning of J, A, S along the desired trajectory")
    c.add_argument("task", help=_TASK_HELP)
    c.add_argument("--samples", type=_positive_int, default=101, help="samples along the trajectory (default 101)")
    c.add_argument("--margin", type=_nonnegative_float, default=0.02,
                   help="margin kept from the joint position limits, rad or m (default 0.02); the control-period "
                   "pass also checks velocity and effort limits")
    c.set_defaults(func=_cmd_check)
    t = sub.add_parser("tasks", help="list the shipped tasks and the example tasks (examples/tasks)")
    t.set_defaults(func=_cmd_tasks)
    ro = sub.add_parser("robots", help="list the shipped robots with their joints, limits and frames")
    ro.add_argument("robots", nargs="*", help="robots to describe (default every shipped robot)")
    ro.set_defaults(func=_cmd_robots)
    d = sub.add_parser("demo", help="generate, build and simulate the default task " + DEFAULT_TASK +
                       " with both laws on the nominal and the mismatched plant")
    d.add_argument("--task", default=DEFAULT_TASK, help=_TASK_HELP + f" (default {DEFAULT_TASK})")
    d.add_argument("--out", default=os.path.join("out", "demo"), help="output folder (default out/demo)")
    d.set_defaults(func=_cmd_demo)
    g = sub.add_parser("generate", help="generate the C package of a task")
    g.add_argument("task", help=_TASK_HELP)
    g.add_argument("--out", help="output folder (default generated/<task>); written atomically")
    g.add_argument("--real", choices=("double", "float"), default="double", help="floating-point type of the C code")
    g.add_argument("--laws", type=_law_list, default=None, metavar="LAW,LAW",
                   help="generate only these laws (they keep their C law ids; default every law: "
                        + ", ".join(d.name for d in _interface().LAWS) + ")")
    g.add_argument("--share-model", action="store_true",
                   help="one shared kernel for what every law computes from (q, qdot) alone, evaluated once "
                        "per step: less code for a package of several laws, 5-16 %% more instructions per "
                        "step (bench/README.md); default: each law kernel computes everything itself")
    g.add_argument("--kernel-order", choices=("scheduled", "casadi"), default="scheduled",
                   help="statement order of the kernels: scheduled (critical path first, faster on out-of-order "
                        "cores) or casadi (CasADi's order: about 10 %% smaller code and 10-20 %% less stack on "
                        "Cortex-M); same results either way")
    g.set_defaults(func=_cmd_generate)
    b = sub.add_parser("build", help="compile a generated package (shared library for the runtime)")
    b.add_argument("package", help="folder of a generated package")
    b.add_argument("--force", action="store_true", help="recompile even if the library is up to date")
    b.set_defaults(func=_cmd_build)
    s = sub.add_parser("simulate", help="closed-loop simulation in C; writes .npz and .png")
    s.add_argument("task", help=_PKG_HELP)
    s.add_argument("--law", default=_interface().DEFAULT_LAW, type=_law_name, metavar="LAW",
                   help="the law: " + "; ".join(f"{d.name}: {d.description}" for d in _interface().LAWS)
                        + f" (default {_interface().DEFAULT_LAW})")
    s.add_argument("--plant", default=None, help=f"plant: a scenario of the project's plant ({plants}; default "
                   "the task's) or 'mujoco' (MuJoCo with compliant frictional contact; needs the mujoco extra "
                   "and a task, not a package folder)")
    s.add_argument("--friction", type=_nonnegative_float, default=None,
                   help="--plant mujoco: Coulomb friction coefficient of the surface (default 0)")
    s.add_argument("--contact-time", type=_positive_float, default=None,
                   help="--plant mujoco: contact time constant in s (MuJoCo solref; default 0.002 = stiff)")
    s.add_argument("--sampling", choices=("average", "instantaneous"), default=None,
                   help="--plant mujoco: force fed to the controller, the period average (default) or the "
                   "instantaneous contact force")
    s.add_argument("--velocity", choices=("average", "instantaneous"), default=None,
                   help="--plant mujoco: joint velocity fed to the controller, the mean over the period (the "
                   "encoder difference a joint drive reports; default) or MuJoCo's instantaneous velocity")
    _mjcf_options(s)
    s.add_argument("--duration", type=_positive_float, default=None, help="seconds (default: the task's)")
    s.add_argument("--out", default=None, help="output .npz, .csv or .json (joint names and units in the file); "
                   "a .png is written beside it (default <task>_<law>.npz)")
    s.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a run-time gain or a plant parameter (hybridgen.interface.PLANT_PARAMS), e.g. "
                   "--set Ks1=[2,2,5,2,40] --set phi1=0.05 --set surface_mu=0.3 (no regeneration)")
    _require_option(s)
    s.add_argument("--start", choices=("surface", "free"), default="surface",
                   help="surface: start on the constraint (default); free: start at rest at the approach clearance "
                   "and run the whole cycle approach-engage-hybrid-release-retract (--duration is the hybrid phase; "
                   "docs/phases.md)")
    s.add_argument("--phase", action="append", default=[], metavar="NAME=VALUE",
                   help="--start free: override a phase parameter, e.g. --phase approach_speed=0.002")
    s.set_defaults(func=_cmd_simulate)
    sw = sub.add_parser("sweep", help="Monte-Carlo robustness sweep over random plant mismatches (all cores)")
    sw.add_argument("task", help=_PKG_HELP)
    sw.add_argument("--n", type=_positive_int, default=200, help="number of random plants (default 200)")
    sw.add_argument("--duration", type=_positive_float, default=3.0, help="seconds per run (default 3)")
    sw.add_argument("--seed", type=_nonnegative_int, default=0, help="seed of the random plants (default 0)")
    sw.add_argument("--out", default=os.path.join("out", "sweep"), help="folder for the figure and JSON")
    sw.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    _executor_options(sw)
    _require_option(sw)
    sw.set_defaults(func=_cmd_sweep)
    # issue 24: excitation and identification
    ex = sub.add_parser("excite", help="design an identification trajectory (free space, within the limits); "
                        "with --plant, track it and log t, q, qdot, u")
    ex.add_argument("task", help=_TASK_HELP)
    ex.add_argument("--out", required=True, help="the log: .npz, .csv or .json (simulate's layout)")
    ex.add_argument("--plant", default=None, help=f"track it on the project's plant ({plants}) or 'mujoco' and log "
                    "the run (default: write the desired trajectory and the model's torques)")
    _mjcf_options(ex)
    ex.add_argument("--duration", type=_positive_float, default=20.0, help="seconds (default 20)")
    ex.add_argument("--period", type=_positive_float, default=10.0, help="period of the base frequency (default 10 s)")
    ex.add_argument("--harmonics", type=_positive_int, default=5, help="harmonics per joint (default 5)")
    ex.add_argument("--clearance", type=_nonnegative_float, default=0.05,
                    help="smallest distance F(q) from the surface (default 0.05 m)")
    ex.add_argument("--lift", type=_positive_float, default=0.15, help="the centre configuration's distance from "
                    "the surface (default 0.15 m)")
    ex.add_argument("--seed", type=int, default=0, help="seed of the random search")
    ex.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    ex.set_defaults(func=_cmd_excite)
    idp = sub.add_parser("identify", help="identify armature, joint friction and inertial parameters from logs; "
                         "--write puts [robot.identified] into the task file")
    idp.add_argument("task", help=_TASK_HELP)
    idp.add_argument("logs", nargs="+", help="logs (.npz or .csv) with t, q, qdot, u")
    idp.add_argument("--write", action="store_true", help="write [robot.identified] into the task file")
    idp.add_argument("--window", type=_positive_int, default=5, help="Savitzky-Golay window in samples (odd; "
                     "default 5; wider for noisy logs)")
    idp.add_argument("--order", type=_positive_int, default=4, help="Savitzky-Golay order (default 4)")
    idp.set_defaults(func=_cmd_identify)
    tu = sub.add_parser("tune", help="design every run-time gain from requirements and an uncertainty box, "
                        "validated by a Monte-Carlo sweep (--write updates the task file's [gains])")
    tu.add_argument("task", help=_TASK_HELP)
    tu.add_argument("--uncertainty", default=None, metavar="NAME=LO..HI,...",
                    help="uncertainty box, e.g. mass=0.8..1.5,payload=0..1,viscous=0..1,coulomb=0..0.4,noise=0..0.1,"
                    "armature=0..0.02 "
                    "(parameters not named keep the standard box, whose armature is capped per joint by the "
                    "joint's own inertia)")
    tu.add_argument("--motion-bandwidth", type=_positive_float, default=10.0,
                    help="wn of the motion error, K1 = 2 wn, K2 = wn^2, rad/s (default 10; lowered to keep the "
                    "sampled-loop phase margin and the effort limits)")
    tu.add_argument("--force-bandwidth", type=_positive_float, default=50.0,
                    help="K3, rad/s (default 50; at most 1/5 of the sensor and contact bandwidths)")
    tu.add_argument("--reaching-bandwidth", type=_positive_float, default=30.0,
                    help="-As, rad/s (default 30; |As| dt <= 0.1)")
    tu.add_argument("--sensor-bandwidth", type=_positive_float, default=None,
                    help="force sensor bandwidth, rad/s (default the Nyquist rate pi/dt)")
    tu.add_argument("--contact-bandwidth", type=_positive_float, default=None,
                    help="contact bandwidth, rad/s (default: a rigid contact)")
    tu.add_argument("--phase-margin", type=_positive_float, default=60.0,
                    help="phase margin of the sampled motion loop, degrees (default 60)")
    tu.add_argument("--motion-error", type=_positive_float, default=None,
                    help="bound on the RMS motion error after 1 s of every coordinate, m or rad (default: the task's "
                    "[requirements] motion_error, else 2e-3)")
    tu.add_argument("--force-error", type=_positive_float, default=None,
                    help="bound on the RMS force error after 1 s, N (default: [requirements] force_error, else 0.5)")
    tu.add_argument("--torque-rate", type=_positive_float, default=None,
                    help="bound on the RMS torque rate, N m/s (default: [requirements] torque_rate, else 1e3)")
    tu.add_argument("--integrator", choices=("rosenbrock", "rk4"), default="rosenbrock",
                    help="plant integrator of the validation sweeps (default rosenbrock: linearly implicit in the "
                    "joint friction, substeps from the fastest friction mode)")
    tu.add_argument("--n", type=_positive_int, default=200, help="plants of the final validation sweep (default 200)")
    tu.add_argument("--n-tune", type=_positive_int, default=50,
                    help="plants of each validation sweep while iterating (default 50)")
    tu.add_argument("--write", action="store_true",
                    help="rewrite the task file's [gains] table with the design and its [simulation] integrator and "
                    "substeps with those of the validation (only when the validation passes)")
    tu.add_argument("--time-budget", type=_positive_float, default=240.0, metavar="SECONDS",
                    help="wall-clock budget of the whole tune (default 240 s); when it is spent tune stops and "
                    "fails naming the stage and what the rounds missed")
    tu.add_argument("--out", default=os.path.join("out", "tune"), help="folder for the figure and JSON "
                    "(default out/tune)")
    tu.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    _executor_options(tu)
    _require_option(tu)
    tu.set_defaults(func=_cmd_tune)
    ch = sub.add_parser("chattering", help="VSC chattering vs tracking: boundary layers and the As/K trade-off")
    ch.add_argument("task", help=_PKG_HELP)
    ch.add_argument("--plant", default="standard-mismatch", help=f"plant scenario: {plants}")
    ch.add_argument("--duration", type=_positive_float, default=3.0, help="seconds per run (default 3)")
    ch.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    ch.set_defaults(func=_cmd_chattering)
    cp = sub.add_parser("compare", help="every law side by side on the same tasks and scenarios: table, figures, "
                        "C cost per call")
    cp.add_argument("tasks", nargs="*", default=list(COMPARE_TASKS), help=_PKG_HELP + " (default "
                    + " ".join(COMPARE_TASKS) + ")")
    cp.add_argument("--laws", default=None, help="comma-separated laws (default: every law of the package)")
    cp.add_argument("--scenarios", default="nominal,standard-mismatch,monte-carlo,compliant-friction,mujoco",
                    help="comma-separated: nominal, standard-mismatch, monte-carlo, compliant-friction, mujoco "
                    "(default all)")
    cp.add_argument("--duration", type=_positive_float, default=3.0, help="seconds per run (default 3)")
    cp.add_argument("--mc", type=_positive_int, default=20, help="random plants of the monte-carlo scenario")
    cp.add_argument("--friction", type=_nonnegative_float, default=0.3, help="surface friction of the mujoco scenario")
    _mjcf_options(cp)
    cp.add_argument("--no-cost", action="store_true", help="skip timing the C laws (cost per call)")
    cp.add_argument("--out", default=os.path.join("out", "compare"), help="folder for the figures and the table")
    cp.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    _require_option(cp)
    cp.set_defaults(func=_cmd_compare)
    rp = sub.add_parser("report", help="regenerate the README's study figures and table")
    rp.add_argument("tasks", nargs="*", default=list(COMPARE_TASKS), help="tasks (default "
                    + " ".join(COMPARE_TASKS) + ")")
    rp.add_argument("--out", default=os.path.join("docs", "figures"), help="folder for the figures")
    rp.add_argument("--duration", type=_positive_float, default=3.0, help="seconds per run (default 3)")
    rp.add_argument("--mc", type=_positive_int, default=50, help="random plants of the monte-carlo scenario")
    rp.add_argument("--friction", type=_nonnegative_float, default=0.3, help="surface friction of the mujoco scenario")
    rp.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    _require_option(rp)
    rp.set_defaults(func=_cmd_report)
    fw = sub.add_parser("firmware", help="bare-metal Cortex-M image of one law; --run boots it on qemu-system-arm, "
                        "compares every period with the host and counts instructions per law step")
    fw.add_argument("task", help=_PKG_HELP)
    fw.add_argument("--law", required=True, help="the law the firmware runs (ctc, ctc_desired, vsc, rc, osc, imp)")
    fw.add_argument("--board", required=True, choices=("mps2-an500", "mps2-an386"),
                    help="mps2-an500 (Cortex-M7, double-precision FPU) or mps2-an386 (Cortex-M4F, float FPU)")
    fw.add_argument("--real", choices=("double", "float"),
                    help="precision of the controller (default: the board's FPU: double on the an500, float on the "
                         "an386)")
    fw.add_argument("--run", action="store_true",
                    help="boot the image on qemu-system-arm, compare with the host run of the same loop (FAIL: exit 1)")
    fw.add_argument("--steps", type=_positive_int, default=1000, help="control periods of the loop (>= 1000)")
    fw.add_argument("--only-law", action="store_true",
                    help="link only this law's kernels (the others become stubs): the text of a one-law firmware")
    fw.add_argument("--json", help="write the results to this JSON file")
    fw.add_argument("--build-dir", default=os.path.join("out", "packages"), help=_BUILD_HELP)
    fw.set_defaults(func=_cmd_firmware)
    be = sub.add_parser("bench", help="time the laws: C, ctypes runtime, CasADi VM, numpy+Pinocchio; simulation")
    be.add_argument("tasks", nargs="*", help="tasks (default: all shipped tasks)")
    be.add_argument("--json", help="write the figures to this JSON file")
    be.add_argument("--full", action="store_true", help="more repeats (slower, steadier)")
    be.add_argument("--build-dir", default=os.path.join("out", "bench"), help="folder for the timed packages")
    be.set_defaults(func=_cmd_bench)
    return p


def _require_option(parser) -> None:
    """``--require NAME=VALUE`` of the commands that judge their runs (hybridgen.study.verdict)."""
    names = ", ".join(f.name for f in _interface().REQUIREMENTS)
    parser.add_argument("--require", action="append", default=[], metavar="NAME=VALUE",
                        help=f"a bound of the runs' verdict over the task's [requirements] and the defaults: {names} "
                        "(docs/task-format.md, [requirements]); e.g. --require motion_error=1e-3 --require "
                        "force_error=2; any run that FAILs makes the exit status 3")


def _requirements(args) -> dict:
    """The ``--require`` bounds (validated before any work)."""
    from hybridgen.study.verdict import parse_requirements
    return parse_requirements(getattr(args, "require", []))


def _verdict_exit(failed: int, what: str, detail: str = "") -> int:
    """0, or the verdict failure: one line on stderr and exit status 3."""
    from hybridgen.study.verdict import EXIT_FAIL
    if failed:
        raise SystemExit(_fail(f"{what}: " + (detail or f"FAIL: {failed} run{'s' if failed > 1 else ''} "
                               f"{'fail' if failed > 1 else 'fails'} {'their' if failed > 1 else 'its'} verdict "
                               "(the lines above say which criterion)"), EXIT_FAIL))
    return 0


# --------------------------------------------------------------------------- argument checks (before any work)
def _output_file(path: str, what: str = "--out") -> str:
    """Refuse an output file path that cannot be written (checked before any work)."""
    from hybridgen.errors import TaskError
    full = os.path.abspath(path)
    if os.path.isdir(full):
        raise TaskError(f"{path} is a folder; give a file name", what)
    parent = os.path.dirname(full)
    if not os.path.isdir(parent):
        raise TaskError(f"folder {parent} does not exist", what)
    if not os.access(parent, os.W_OK | os.X_OK) or (os.path.exists(full) and not os.access(full, os.W_OK)):
        raise TaskError(f"{path} cannot be written (read-only folder or file)", what)
    return full


def _output_dir(path: str, what: str) -> str:
    """Refuse an output folder that is a file or lies in a folder that cannot be written."""
    from hybridgen.errors import TaskError
    full = os.path.abspath(path)
    probe = full
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise TaskError(f"{probe} is a file, not a folder", what)
    if not os.access(probe, os.W_OK | os.X_OK):
        raise TaskError(f"folder {probe} cannot be written", what)
    return full


def _mjcf_options(p) -> None:
    """``--mjcf FILE`` and ``--joint-map`` of the MuJoCo plant (issue 24)."""
    p.add_argument("--mjcf", default=None, metavar="FILE", help="--plant mujoco: the user's own MJCF as the plant "
                   "(joints matched by name, the task's tool point and surface added, actuators bypassed, "
                   "kinematics checked to 1e-6 m; prints its dynamics against the controller's model)")
    p.add_argument("--joint-map", default=None, metavar="A=B,...", help="--mjcf: controller joint A is MJCF "
                   "joint B (for names that differ)")


def _mujoco_plant(args, task: str, friction: float):
    """The MuJoCo plant of ``task``: its own scene or ``--mjcf`` (:func:`hybridgen.mujoco.user.plant_model`)."""
    from hybridgen.mujoco.user import plant_model
    return plant_model(_task_path(task), getattr(args, "mjcf", None), getattr(args, "joint_map", None),
                       friction=friction,
                       contact_time=getattr(args, "contact_time", None) or 0.002, say=_progress)


def _check_plant(name: str, what: str = "--plant", mujoco: bool = False) -> str:
    from hybridgen.errors import TaskError
    from hybridgen.interface import SCENARIOS
    known = list(SCENARIOS) + (["mujoco"] if mujoco else [])
    if name is not None and name not in known:
        raise TaskError(f"unknown plant {name!r}; known: {', '.join(known)}", what)
    if name == "mujoco":
        import importlib.util
        if importlib.util.find_spec("mujoco") is None:
            raise TaskError("the MuJoCo plant needs the mujoco package: pip install 'hybridgen[mujoco]'", what)
    return name


#: largest simulation log the CLI allocates, in bytes
MAX_LOG_BYTES = 2 << 30


def _check_run(pkg, law: str, duration: float | None) -> None:
    """Law known to the package and a log that fits in memory (before simulating)."""
    from hybridgen.errors import TaskError
    if law not in pkg.laws:
        raise TaskError(f"unknown law {law!r}; this package has {', '.join(pkg.laws)}", "--law")
    T = pkg.spec["duration"] if duration is None else duration
    steps = T / pkg.spec["period"]
    row = sum(max(f["size"], 1) for f in pkg.spec["log_fields"]) * 8 + 4
    if steps * row > MAX_LOG_BYTES:
        raise TaskError(f"{T:g} s at the control period {pkg.spec['period']:g} s needs a log of "
                        f"{steps * row / 2**30:.1f} GiB, more than the {MAX_LOG_BYTES / 2**30:g} GiB allowed; "
                        f"give a shorter --duration", "--duration")


def _progress(msg: str) -> None:
    print(f"[hybridgen] {msg}", file=sys.stderr, flush=True)


def _cmd_generate(args) -> int:
    from hybridgen.codegen import generate
    from hybridgen.symbolic.task import load_task
    if args.out:
        _output_dir(args.out, "--out")
    from hybridgen.codegen.reuse import source_hash
    path = _task_path(args.task)
    task = load_task(path)
    out = args.out or os.path.join("generated", task.name)
    _output_dir(out, "--out")
    from hybridgen.errors import TaskError
    from hybridgen.symbolic.consistency import check_task
    _progress(f"{task.name}: checking (as hybridgen check does)")
    rep = check_task(task, raise_on_fail=False, limits=True)
    if not rep.ok:       # the task `check` refuses is not generated
        raise TaskError(f"check failed: {rep.message}; nothing generated (hybridgen check {args.task})", "task")
    options = {"laws": args.laws, "kernel_order": args.kernel_order, "share_model": args.share_model}
    generate(task, out, real=args.real, progress=_progress, source_hash=source_hash(path, args.real, options),
             schedule=args.kernel_order == "scheduled", laws=args.laws, share_model=args.share_model)
    print(out)
    return 0


def _cmd_build(args) -> int:
    from hybridgen.runtime import build
    print(build(args.package, force=args.force))
    return 0


def _task_path(arg: str) -> str:
    """The task file of a shipped task name or a path (TaskError otherwise)."""
    from hybridgen.spec.task import find_task
    return find_task(arg)


def _task_name(path: str) -> str | None:
    """The ``name`` a task file declares (its file name otherwise); None if unreadable."""
    import tomllib
    try:
        with open(path, "rb") as fh:
            name = tomllib.load(fh).get("name")
    except (OSError, ValueError, tomllib.TOMLDecodeError):
        return None
    stem = os.path.splitext(os.path.basename(path))[0]
    return name if isinstance(name, str) and name.isidentifier() else (stem if name is None else None)


def _package_for(arg: str, out_root: str, real: str = "double", law: str | None = None):
    """The loaded package of ``arg``: a package folder as it is, or a task's package.

    A task's package lives in ``out_root/<name>``; it is reused while its recorded
    content hash equals the task's (:mod:`hybridgen.codegen.reuse`) and regenerated
    otherwise.  A ``law`` unknown to the law registry is refused before generation.
    """
    from hybridgen.errors import TaskError
    from hybridgen.runtime import load
    if os.path.isdir(arg):
        if not os.path.isfile(os.path.join(arg, "spec.json")):
            raise TaskError(f"{arg} is a folder but not a generated package (no spec.json)")
        return load(arg)
    from hybridgen.codegen.reuse import is_reuse_possible, source_hash
    path = _task_path(arg)
    digest = source_hash(path, real)
    name = _task_name(path)
    if name and is_reuse_possible(os.path.join(out_root, name), digest):
        _progress(f"{name}: reusing the up-to-date package in {os.path.join(out_root, name)}")
        return load(os.path.join(out_root, name))
    from hybridgen.codegen import generate
    from hybridgen.symbolic.laws import LAWS
    from hybridgen.symbolic.task import load_task
    if law is not None and law not in LAWS:
        raise TaskError(f"unknown law {law!r}; known laws: {', '.join(LAWS)}", "--law")
    task = load_task(path)
    folder = os.path.join(out_root, task.name)
    generate(task, folder, real=real, progress=_progress, source_hash=digest)
    _progress(f"{task.name}: compiling")
    return load(folder)


def _cmd_simulate(args) -> int:
    out = _output_file(args.out) if args.out else None
    if out and os.path.splitext(out)[1].lower() not in (".npz", ".csv", ".json"):
        from hybridgen.errors import TaskError
        raise TaskError(f"{args.out}: use a .npz, .csv or .json file name", "--out")
    _output_dir(args.build_dir, "--build-dir")
    _check_plant(args.plant, mujoco=True)
    from hybridgen.errors import TaskError
    if args.plant == "mujoco" and os.path.isdir(args.task):
        raise TaskError("the MuJoCo plant is built from the task (its robot and surfaces): give the task, "
                        "not a package folder", "--plant")
    for flag, value in (("--friction", args.friction), ("--contact-time", args.contact_time),
                        ("--sampling", args.sampling), ("--velocity", args.velocity), ("--mjcf", args.mjcf),
                        ("--joint-map", args.joint_map)):
        if value is not None and args.plant != "mujoco":
            raise TaskError("applies to the MuJoCo plant only: needs --plant mujoco (the project's plant takes "
                            "--set surface_mu=..., sensor_average=... instead)", flag)
    req = _requirements(args)
    xml = _mujoco_plant(args, args.task, args.friction or 0.0) if args.plant == "mujoco" else None  # checked first
    pkg = _package_for(args.task, args.build_dir, law=args.law)
    _check_run(pkg, args.law, args.duration)
    plant = args.plant or pkg.spec["plant_scenario"]
    gains, plant_set = _split_set(pkg, args.set)
    if plant_set and plant == "mujoco":
        raise TaskError(f"{', '.join(plant_set)}: plant parameters of the project's plant do not apply to the MuJoCo "
                        f"plant (it takes --friction, --contact-time, --sampling, --velocity)", "--set")
    params = pkg.params(**_gain_overrides(pkg, gains)) if gains else None
    start = {}
    if args.start == "free" or args.phase:
        from hybridgen.study.phases import parse_phase_overrides
        start = {"start": args.start, "phase": parse_phase_overrides(pkg, args.phase)}
    _progress(f"{pkg.prefix}: simulating {args.law} on the {plant} plant"
              + (f" with {', '.join(f'{k}={v}' for k, v in plant_set.items())}" if plant_set else "")
              + (" from free space" if args.start == "free" else ""))
    if plant == "mujoco":
        from hybridgen.mujoco.plant import simulate_mujoco
        friction = args.friction or 0.0
        res = simulate_mujoco(pkg, xml, args.law, args.duration, sampling=args.sampling or "average",
                              velocity=args.velocity or "average",
                              params=params, sigma0=_sigma0(pkg, args.law), **start)
        res.provenance.update(mujoco_friction=friction, mujoco_contact_time=args.contact_time or 0.002,
                              mujoco_mjcf=os.path.abspath(args.mjcf) if args.mjcf else None)
    else:
        pp = (dict(_interface().scenario(plant, pkg.spec["robot"], pkg.spec.get("joint_inertia")), **plant_set)
              if plant_set else plant)
        res = pkg.simulate(args.law, args.duration, plant=pp, sigma0=_sigma0(pkg, args.law), params=params,
                           **start)
        res.plant = plant + ("+" + ",".join(plant_set) if plant_set else "")
    from hybridgen.study.verdict import judge
    verdict = judge(res, req)
    res.verdict = verdict.as_dict()
    out = out or _output_file(f"{pkg.prefix}_{args.law}.npz")
    res.export(out)
    png = os.path.splitext(out)[0] + ".png"
    from hybridgen.study.plots import plot_result
    plot_result(res, png)
    print(_table([res]))
    if args.start == "free":
        from hybridgen.study.phases import cycle_summary
        print(cycle_summary(res, pkg))
    print(f"verdict: {verdict.line(limit=20)}")
    print(f"wrote {out} and {png}")
    return _verdict_exit(0 if verdict.passed else 1, f"simulate {pkg.prefix} {args.law} on the {res.plant} plant",
                         verdict.line())


def _split_set(pkg, items) -> tuple:
    """``--set NAME=VALUE`` items split into gain items and plant-parameter overrides (validated)."""
    import json

    import numpy as np

    from hybridgen.errors import TaskError
    plant_fields = {f.name: f for f in _interface().PLANT_PARAMS}
    gains, plant = [], {}
    for item in items:
        name, sep, text = (t.strip() for t in item.partition("="))
        if not sep or name not in plant_fields:
            gains.append(item)
            continue
        f = plant_fields[name]
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise TaskError(f"{name}: {text!r} is not a number or a JSON list", "--set") from None
        arr = np.asarray(value, dtype=float) if isinstance(value, (int, float, list)) and not isinstance(
            value, bool) else None
        size = _interface().size(f.shape, {"n": pkg.nq, "m": pkg.nlam, "nz": pkg.nz})
        ok = arr is not None and arr.ndim <= 1 and arr.size in (1, size) and np.all(np.isfinite(arr))
        ok = ok and not (f.rule == "nonnegative" and np.any(arr < 0)) and not (f.rule == "positive" and
                                                                               np.any(arr <= 0))
        ok = ok and (f.maximum is None or np.all(arr <= f.maximum))
        ok = ok and (f.ctype != "ulong" or np.all(arr == np.round(arr)))
        if not ok:
            rule = _interface().RULES[f.rule] + (f", <= {f.maximum:g}" if f.maximum is not None else "") + (
                ", an integer" if f.ctype == "ulong" else "")
            raise TaskError(f"plant parameter {name} ({f.unit}): expected {rule}"
                            f"{f' (a number or {size} numbers)' if size > 1 else ''}, got {text!r}", "--set")
        plant[name] = int(value) if f.ctype == "ulong" else value
    return gains, plant


def _gain_overrides(pkg, items) -> dict:
    """``NAME=VALUE`` run-time gain overrides (JSON values), validated like task-file gains.

    The package's own defaults (``spec.json``) complete the set, so the checks that
    involve several gains and the control period apply.
    """
    import json

    from hybridgen.errors import GainError, TaskError
    from hybridgen.spec.gains import Gains
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise TaskError(f"expects NAME=VALUE (e.g. Ks1=[2,2,5,2,40]), got {item!r}", "--set")
        try:
            values[name.strip()] = json.loads(text)
        except json.JSONDecodeError:
            raise TaskError(f"{name}: {text!r} is not a number or a JSON list", "--set") from None
    from hybridgen import interface
    defaults = {k: (v.tolist() if interface.gain(k).shape else float(v[0]))
                for k, v in interface.field_values(pkg.spec["params"], interface.GAINS).items()}
    try:
        gains = Gains.from_values(pkg.nz, pkg.nlam, {**defaults, **values}, where="--set")
        gains.validate(where="--set", period=pkg.spec["period"])
    except GainError as exc:
        raise TaskError(str(exc)) from None
    return {k: gains.as_dict()[k] for k in values}


def _sigma0(pkg, law):
    """The initial distance to the sliding surface of a sliding law whose start option is 'off'."""
    decl = _interface().law(law)
    if decl.sliding and any(pkg.spec.get(o.name) == "off" for o in decl.options):
        return [0.5] * pkg.nsigma
    return None


def _table(results) -> str:
    head = f"{'task':18s} {'law':12s} {'plant':18s} {'rms e after 1 s (m, rad)':>24s} {'rms lam-lamd (N)':>16s} " \
           f"{'max |F| (m)':>11s} {'chatter (N m/s)':>15s} {'peak |u| (N m)':>14s}  status; verdict"
    lines = [head, "-" * len(head)]
    for r in results:
        m = r.metrics
        v = "" if r.verdict is None else ("; PASS" if r.verdict["passed"] else
                                           "; FAIL: " + ", ".join(r.verdict["failed"]))
        lines.append(f"{r.task:18s} {r.law:12s} {r.plant:18s} {m['rms_motion']:24.3e} {m['rms_force']:16.3e} "
                     f"{m['max_F']:11.1e} {m['chattering']:15.2e} {m['peak_torque']:14.2f}  "
                     f"{r.message}{v}")
    return "\n".join(lines)


def _cmd_demo(args) -> int:
    from hybridgen.study.plots import plot_comparison
    _output_dir(args.out, "--out")
    pkg = _package_for(args.task, os.path.join(args.out, "packages"))
    os.makedirs(args.out, exist_ok=True)
    results = []
    for plant in ("nominal", "standard-mismatch"):
        for law in (d.name for d in _interface().LAWS if d.paper):
            _progress(f"{pkg.prefix}: simulating {law} on the {plant} plant ({pkg.spec['duration']:g} s)")
            r = pkg.simulate(law, plant=plant)
            from hybridgen.study.verdict import judge
            r.verdict = judge(r).as_dict()       # shown in the table (the demo's point: CTC FAILs under mismatch)
            r.save(os.path.join(args.out, f"{pkg.prefix}_{law}_{plant}.npz"))
            results.append(r)
    print(_table(results))
    for plant in ("nominal", "standard-mismatch"):
        png = os.path.join(args.out, f"{pkg.prefix}_{plant}.png")
        plot_comparison([r for r in results if r.plant == plant], png,
                        title=f"{pkg.prefix}: {' vs '.join(d.name.upper() for d in _interface().LAWS if d.paper)}, "
                              f"{plant} plant")
        print(f"wrote {png}")
    bad = [r for r in results if not r.success]
    if bad:
        raise SystemExit(_fail(bad[0].message, 1))
    return 0


def _bench_harness():
    """The benchmark harness ``bench/harness.py`` of the source checkout next to the ``hybridgen`` package, or
    None (an installed hybridgen has no ``bench/``: the benchmarks are part of the repository, not the library)."""
    import importlib.util
    name = "hybridgen_bench_harness"
    if name in sys.modules:
        return sys.modules[name]
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench", "harness.py")
    if not os.path.isfile(path):
        return None
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod


def _cmd_bench(args) -> int:
    import json

    from hybridgen.symbolic.task import load_task, task_names
    harness = _bench_harness()
    if harness is None:
        raise SystemExit(_fail("hybridgen bench runs from a source checkout of hybridgen (it needs bench/harness.py "
                               "next to the hybridgen package)", 1))
    bench_task, format_table, machine = harness.bench_task, harness.format_table, harness.machine
    names = args.tasks or task_names()
    results = [bench_task(load_task(n), out_root=args.build_dir, quick=not args.full, log=_progress) for n in names]
    print(f"machine: {machine()}")
    print(format_table(results))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine(), "results": results}, fh, indent=1, sort_keys=True)
        print(f"wrote {args.json}")
    return 0


def _cmd_sweep(args) -> int:
    import json

    from hybridgen.study.sweep import sweep
    _output_dir(args.out, "--out")
    _output_dir(args.build_dir, "--build-dir")
    _check_executor(args)
    req = _requirements(args)
    pkg = _package_for(args.task, args.build_dir)
    design = _interface().DESIGN_LAW
    _check_run(pkg, design if design in pkg.laws else pkg.laws[0], args.duration)
    _progress(f"{pkg.prefix}: {args.n} random plants x {sum(d.paper for d in _interface().LAWS)} laws on "
              f"{os.cpu_count()} cores")
    executor = _executor(args)
    try:
        from hybridgen.study.progress import Progress
        res = sweep(pkg.folder, args.n, duration=args.duration, seed=args.seed, executor=executor,
                    requirements=req, progress=Progress(f"{pkg.prefix}: sweep", args.n, _progress))
    finally:
        if executor is not None:
            executor.close()
    print(res.table())
    for line in res.verdict_lines():
        print(line)
    os.makedirs(args.out, exist_ok=True)
    png = res.plot(os.path.join(args.out, f"{pkg.prefix}_sweep.png"))
    js = os.path.join(args.out, f"{pkg.prefix}_sweep.json")
    from hybridgen.study.verdict import thresholds
    with open(js, "w") as fh:
        json.dump({"task": pkg.prefix, "n": args.n, "ranges": res.ranges, "summary": res.summary(),
                   "verdict": {"passed": res.passed, "lines": res.verdict_lines(),
                               "requirements": thresholds(pkg.spec.get("requirements"), req),
                               "runs": {law: [{"passed": bool(p), "failed": list(c)} for p, c in zip(
                                   ms["verdict"], ms["failed_criteria"])] for law, ms in res.metrics.items()}},
                   "provenance": dict(pkg.provenance, duration=args.duration, seed=args.seed)}, fh, indent=1)
    print(f"wrote {png} and {js}")
    return _verdict_exit(sum(res.failed(law) for law in res.metrics), f"sweep {pkg.prefix}")


def _cmd_excite(args) -> int:
    """Design (and with --plant run) the identification trajectory (hybridgen.design.identify)."""
    from hybridgen.design.identify import excite_command
    from hybridgen.errors import TaskError
    path = _task_path(args.task)
    if (args.mjcf or args.joint_map) and args.plant != "mujoco":
        raise TaskError("needs --plant mujoco", "--mjcf" if args.mjcf else "--joint-map")
    pkg, model = None, None
    if args.plant == "mujoco":
        _check_plant("mujoco", mujoco=True)
        model = _mujoco_plant(args, args.task, 0.0)
    elif args.plant is not None:
        _check_plant(args.plant)
        _output_dir(args.build_dir, "--build-dir")
        pkg = _package_for(args.task, args.build_dir)
    excite_command(path, _output_file(args.out), pkg=pkg, plant=args.plant, mujoco_model=model,
                   duration=args.duration, period=args.period, harmonics=args.harmonics, clearance=args.clearance,
                   lift=args.lift, seed=args.seed, say=_progress)
    return 0


def _cmd_identify(args) -> int:
    """Identify the robot's model from logs (hybridgen.design.identify)."""
    from hybridgen.design.identify import identify_command
    identify_command(_task_path(args.task), args.logs, write=args.write, window=args.window, order=args.order,
                     say=print)
    return 0


def _cmd_tune(args) -> int:
    """Design the gains, validate them by Monte-Carlo sweeps, print the design; --write updates [gains]."""
    import json

    from hybridgen.errors import TaskError
    if os.path.isdir(args.task):
        raise TaskError("tune designs from the task file (it needs the model): give the task, not a package folder",
                        "task")
    path = _task_path(args.task)
    from hybridgen.design.tune import Requirements, parse_uncertainty
    box = parse_uncertainty(args.uncertainty, base={})   # what the user named; tune adds the standard box
    if args.write and not os.access(path, os.W_OK):
        raise TaskError(f"{path} cannot be written", "--write")
    _output_dir(args.out, "--out")
    _output_dir(args.build_dir, "--build-dir")
    _check_executor(args)
    from hybridgen.spec.task import load_spec
    from hybridgen.study.verdict import thresholds
    bounds = thresholds(dict(load_spec(path).requirements), _requirements(args),
                        {k: v for k, v in (("motion_error", args.motion_error), ("force_error", args.force_error),
                                           ("torque_rate", args.torque_rate)) if v is not None})
    motion = bounds["motion_error"]
    req = Requirements(motion_bandwidth=args.motion_bandwidth, force_bandwidth=args.force_bandwidth,
                       reaching_bandwidth=args.reaching_bandwidth, sensor_bandwidth=args.sensor_bandwidth,
                       contact_bandwidth=args.contact_bandwidth, phase_margin=args.phase_margin,
                       motion_error=float(min(motion)) if isinstance(motion, (list, tuple)) else float(motion),
                       force_error=float(bounds["force_error"]), torque_rate=float(bounds["torque_rate"]),
                       integrator=args.integrator, verdict=bounds)
    from hybridgen.design.tune import format_design, gains_for_file, tune
    executor = _executor(args)
    try:
        d, final, history = tune(path, box=box, req=req, n_tune=args.n_tune, n=args.n, build_dir=args.build_dir,
                                 executor=executor, progress=_progress, time_budget=args.time_budget)
    finally:
        if executor is not None:
            executor.close()
    for r, _, v in history:
        print(f"round {r}: " + ("meets every bound" if not v.failures(req.tune_margin) else
                                f"misses {', '.join(v.failures(req.tune_margin))} (bounds x {req.tune_margin:g})"))
    print(format_design(d))
    print(final.table())
    print(f"verdict: {final.verdict_line()}")
    os.makedirs(args.out, exist_ok=True)
    png = final.plot(os.path.join(args.out, f"{d.task}_tune.png"))
    js = os.path.join(args.out, f"{d.task}_tune.json")
    with open(js, "w") as fh:
        json.dump({"task": d.task, "box": d.box, "gains": gains_for_file(d.gains), "rows": d.rows, "notes": d.notes,
                   "validation": final.summary(), "requirements": bounds,
                   "verdict": {"passed": final.ok and not final.verdict_failed, "line": final.verdict_line()},
                   "provenance": {"task_file": os.path.abspath(path), "substeps": final.substeps,
                                  "integrator": final.integrator, "version": _version()}}, fh, indent=1)
    print(f"wrote {png} and {js}")
    from hybridgen.study.verdict import EXIT_FAIL
    if not final.ok:
        from hybridgen.design.tune import failure_reason
        raise SystemExit(_fail(f"tune: FAIL: {failure_reason(d, final, args.n)}"
                               f"{'; the task file is left as it is' if args.write else ''}", EXIT_FAIL))
    if final.verdict_failed:
        raise SystemExit(_fail(f"tune: {final.verdict_line()} on the {args.n}-plant sweep"
                               f"{'; the task file is left as it is' if args.write else ''}", EXIT_FAIL))
    if args.write:
        from hybridgen.design.taskfile import write_tuned
        sim = {"integrator": d.bounds["integrator"], "substeps": int(d.bounds["substeps"])}
        write_tuned(path, gains_for_file(d.gains), sim, comment="designed by hybridgen tune (see README, Tuning)")
        print(f"wrote the [gains] and the [simulation] integrator and substeps of {path}")
    return 0


def _version() -> str:
    from hybridgen import __version__
    return f"hybridgen {__version__}"


def _executor_options(parser) -> None:
    """``--executor`` / ``--dask`` of the commands that run Monte-Carlo jobs (sweep, tune)."""
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="where the jobs run: local process pool (default) or a Dask cluster (a new local one "
                        "unless --dask gives a scheduler; needs the cluster extra)")
    parser.add_argument("--dask", metavar="ADDRESS", default=None,
                        help="address of a Dask scheduler (e.g. tcp://host:8786); implies --executor dask")


def _check_executor(args) -> None:
    """Refuse a Dask executor without dask.distributed (before any work)."""
    import importlib.util

    from hybridgen.errors import TaskError
    if (args.executor == "dask" or args.dask) and importlib.util.find_spec("distributed") is None:
        raise TaskError("the Dask executor needs dask.distributed: pip install 'hybridgen[cluster]'",
                        "--dask" if args.dask else "--executor")


def _executor(args):
    """The executor of ``--executor`` / ``--dask`` (None: the local process pool)."""
    if not (args.executor == "dask" or args.dask):
        return None
    from hybridgen.study.sweep import DaskExecutor
    return DaskExecutor(args.dask)


def _cmd_chattering(args) -> int:
    from hybridgen.study.sweep import chattering_study, chattering_table
    _check_plant(args.plant)
    _output_dir(args.build_dir, "--build-dir")
    design = _interface().DESIGN_LAW
    pkg = _package_for(args.task, args.build_dir, law=design)
    _check_run(pkg, design, args.duration)
    rows = chattering_study(pkg.folder, plant=args.plant, duration=args.duration)
    print(f"{pkg.prefix}: {design.upper()} on the {args.plant} plant, {args.duration:g} s")
    print(chattering_table(rows))
    return 0


def _cmd_compare(args) -> int:
    """Every law on every task and scenario: the table (text and Markdown) and the figures."""
    from hybridgen.errors import TaskError
    from hybridgen.study.compare import SCENARIOS, compare
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    bad = [s for s in scenarios if s not in SCENARIOS]
    if bad or not scenarios:
        raise TaskError(f"unknown scenario(s) {', '.join(bad) or '(none given)'}; known: {', '.join(SCENARIOS)}",
                        "--scenarios")
    if "mujoco" in scenarios:
        _check_plant("mujoco", "--scenarios", mujoco=True)
    _output_dir(args.out, "--out")
    _output_dir(args.build_dir, "--build-dir")
    for name in args.tasks:
        if not os.path.isdir(name):
            _task_path(name)
    laws = [s.strip() for s in args.laws.split(",")] if args.laws else None
    req = _requirements(args)
    folders, models, costs = {}, {}, {}
    for name in args.tasks:
        pkg = _package_for(name, args.build_dir)
        for law in laws or []:
            _check_run(pkg, law, args.duration)
        folders[pkg.prefix] = pkg.folder
        if "mujoco" in scenarios and not os.path.isdir(name):
            from hybridgen.mujoco.mjcf import MujocoConstraintError
            try:
                models[pkg.prefix] = _mujoco_plant(args, name, args.friction)
            except MujocoConstraintError as exc:
                _progress(f"{pkg.prefix}: no MuJoCo scenario ({exc})")
        if not args.no_cost and _bench_harness() is None:
            _progress(f"{pkg.prefix}: no C cost per call (the timing harness bench/harness.py is in a source "
                      f"checkout only)")
        elif not args.no_cost:
            _progress(f"{pkg.prefix}: timing the C laws")
            for law, v in _bench_harness().c_law_times(pkg.folder, pkg.spec, repeats=5, calls=5000).items():
                costs[(pkg.prefix, law)] = v["median"]
    _progress(f"comparing {', '.join(laws or ['every law'])} on {', '.join(folders)}: {', '.join(scenarios)}")
    res = compare(folders, laws=laws, scenarios=scenarios, duration=args.duration, mc_runs=args.mc,
                  mujoco_models=models, friction=args.friction, costs=costs, requirements=req,
                  progress=_progress)
    os.makedirs(args.out, exist_ok=True)
    print(res.table())
    for line in res.verdict_lines():
        print(line)
    import json
    with open(os.path.join(args.out, "compare.json"), "w") as fh:
        json.dump({"rows": res.rows, "requirements": req, "duration": args.duration, "mc": args.mc,
                   "friction": args.friction}, fh, indent=1, default=str)
    md = os.path.join(args.out, "compare.md")
    with open(md, "w") as fh:
        fh.write(res.table(markdown=True) + "\n")
    with open(os.path.join(args.out, "compare_summary.md"), "w") as fh:
        fh.write("cells: RMS motion error after 1 s (m, rad) / RMS force error after 1 s (N) / RMS torque "
                 "rate (N m/s); bold: the best of the row\n\n" + res.pivot() + "\n")
    paths = res.plot(args.out)
    print(f"wrote {md}, compare.json and {len(paths)} figures in {args.out}")
    bad = sum(not r.get("passed", True) for r in res.rows)
    return _verdict_exit(bad, "compare", f"FAIL: {bad} of {len(res.rows)} rows (a run, or a Monte-Carlo set) fail "
                                         f"their verdict (the lines above say which criterion)")


def _package_dir(arg: str, out_root: str, real: str) -> str:
    """The folder of a task's package in ``real``: ``out_root/<name>`` (double) or ``<name>-float``,
    reused while up to date, generated otherwise (no compilation, no loading)."""
    from hybridgen.codegen.reuse import is_reuse_possible, source_hash
    path = _task_path(arg)
    digest = source_hash(path, real)
    name = _task_name(path) or os.path.splitext(os.path.basename(path))[0]
    folder = os.path.join(out_root, name if real == "double" else f"{name}-{real}")
    if is_reuse_possible(folder, digest):
        _progress(f"{name}: reusing the up-to-date {real} package in {folder}")
        return folder
    from hybridgen.codegen import generate
    from hybridgen.symbolic.task import load_task
    _progress(f"{name}: generating the {real} package in {folder}")
    generate(load_task(path), folder, real=real, progress=_progress, source_hash=digest)
    return folder


def _cmd_firmware(args) -> int:
    import json
    from hybridgen.errors import TaskError
    from hybridgen import firmware as fw
    out = _output_file(args.json, "--json") if args.json else None
    if args.steps < fw.STEPS_MIN:
        raise TaskError(f"expected at least {fw.STEPS_MIN} periods, got {args.steps}", "--steps")
    _output_dir(args.build_dir, "--build-dir")
    missing = fw.missing_tools(run=args.run)
    if missing:
        raise SystemExit(_fail(f"firmware: {', '.join(t for t, _ in missing)} not found: apt-get install "
                               f"--no-install-recommends {' '.join(sorted(set(d for _, d in missing)))}", 1))
    board = fw.BOARDS[args.board]
    if os.path.isdir(args.task):
        if not os.path.isfile(os.path.join(args.task, "spec.json")):
            raise TaskError(f"{args.task} is a folder but not a generated package (no spec.json)")
        folder = args.task
        with open(os.path.join(folder, "spec.json")) as fh:
            spec = json.load(fh)
        if args.real and args.real != spec["real"]:
            raise TaskError(f"the package in {folder} is {spec['real']}, not {args.real}", "--real")
        real = spec["real"]
    else:
        real = args.real or board.fpu_real
        from hybridgen.symbolic.laws import LAWS
        if args.law not in LAWS:
            raise TaskError(f"unknown law {args.law!r}; known laws: {', '.join(LAWS)}", "--law")
        folder = _package_dir(args.task, args.build_dir, real)
        with open(os.path.join(folder, "spec.json")) as fh:
            spec = json.load(fh)
    laws = [x["name"] for x in spec["laws"]]
    if args.law not in laws:
        raise TaskError(f"unknown law {args.law!r}; this package has {', '.join(laws)}", "--law")
    double = None
    if args.run and real == "float":
        double = _package_dir(args.task if not os.path.isdir(args.task) else spec["task"], args.build_dir, "double")
    work = os.path.join(args.build_dir, "firmware", f"{spec['prefix']}-{real}")
    os.makedirs(work, exist_ok=True)
    _progress(f"{spec['prefix']}: {args.law} firmware for {args.board} ({board.cpu}, {real})"
              + (", booting on qemu-system-arm" if args.run else ""))
    res = fw.firmware(folder, args.law, args.board, run=args.run, steps=args.steps, workdir=work,
                      only_law=args.only_law, double_folder=double)
    line = (f"{res['package']} {res['law']} on {res['board']} ({res['cpu']}, {res['real']}): image {res['elf']}, "
            f"text {res['text_bytes']} B, data {res['data_bytes']} B, bss {res['bss_bytes']} B")
    print(line)
    if args.run:
        print(f"{res['steps']} periods: max rel. diff vs host {res['max_rel_diff_vs_host']:.3g} (tolerance "
              f"{res['tolerance']:.3g}) {'PASS' if res['passed'] else 'FAIL'}; instructions per law step "
              f"{res['instructions_per_step']:.1f} (min {res['instructions_per_step_min']}, max "
              f"{res['instructions_per_step_max']}); stack: law step {res['stack_bytes']} B, image "
              f"{res['image_stack_bytes']} B (painted)")
    if out:
        tmp = out + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(res, fh, indent=1, sort_keys=True)
        os.replace(tmp, out)
    if args.run and not res["passed"]:
        raise SystemExit(_fail(f"firmware: FAIL: the {res['board']} results differ from the host's by "
                               f"{res['max_rel_diff_vs_host']:.3g} relative (tolerance {res['tolerance']:.3g})", 1))
    return 0


def _cmd_report(args) -> int:
    """Regenerate the README's study: the law comparison table and figures in docs/figures."""
    args.laws, args.no_cost = None, False
    args.scenarios = "nominal,standard-mismatch,monte-carlo,compliant-friction,mujoco"
    return _cmd_compare(args)


def main(argv=None) -> int:
    """Run ``hybridgen`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    0 on success, 2 for bad input (one line on stderr naming the key or argument),
    1 for other failures; never a traceback for a user error.
    """
    from hybridgen.errors import HybridgenError
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except SystemExit as exc:
        return int(exc.code or 0)
    except HybridgenError as exc:
        return _fail(str(exc), 2 if isinstance(exc, ValueError) else 1)
    except OSError as exc:  # a file system failure during the run (disk full, removed folder...)
        return _fail(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "), 1)
    except KeyboardInterrupt:  # pragma: no cover
        return _fail("interrupted", 130)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
