"""Error reporting: every failure raises a typed hybridgen error whose message names the problem.

Covers the acceptance list "Errors: tests show the message for at least" (unknown robot, missing
URDF, unsupported joint, unknown frame, rank-deficient constraint, singular S, non-converging
projection, malformed / unsafe expressions, wrong trajectory dimensions), the task-file
validation errors (keys, types, gains) and the CLI's one-line error report.
"""

import copy
import math
import os
import tomllib

import numpy as np
import pytest

from hybridgen import cli
from hybridgen.symbolic.consistency import NumericTask, check_task, project
from hybridgen.errors import (ConstraintError, ConvergenceError, ExpressionError, FrameError, HybridgenError,
                              RobotError, SingularityError, TaskError, UnsupportedJointError)
from hybridgen.symbolic.robot import EXAMPLE_ROBOTS, Robot
from hybridgen.spec.task import TASKS_DIR
from hybridgen.symbolic.task import load_task

BASE_PATH = os.path.join(TASKS_DIR, "planar2_wall.toml")
with open(BASE_PATH, encoding="utf-8") as _fh:
    BASE_TEXT = _fh.read()
BASE = tomllib.loads(BASE_TEXT)
SHIPPED = sorted(EXAMPLE_ROBOTS)


def base():
    """A fresh, mutable copy of the planar2_wall task as a dict."""
    return copy.deepcopy(BASE)


def edited(old: str, new: str) -> str:
    """planar2_wall.toml with exactly one textual replacement."""
    assert BASE_TEXT.count(old) == 1, old
    return BASE_TEXT.replace(old, new)


def write(tmp_path, text: str, name: str = "bad_task.toml") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def task_error(spec) -> TaskError:
    with pytest.raises(TaskError) as info:
        load_task(spec)
    return info.value


def test_base_task_is_valid():
    """Sanity: the unmodified base text and dict load (every failure below is due to the edit)."""
    assert load_task(BASE_PATH).n == 2
    assert load_task(base()).n == 2


def test_error_hierarchy():
    """Typed errors also subclass the builtin exceptions (catchable either way)."""
    assert issubclass(TaskError, ValueError) and issubclass(TaskError, HybridgenError)
    assert issubclass(UnsupportedJointError, RobotError) and issubclass(RobotError, ValueError)
    assert issubclass(FrameError, KeyError)
    assert issubclass(SingularityError, ArithmeticError) and issubclass(ConvergenceError, ArithmeticError)
    # FrameError must not be quoted like a plain KeyError
    assert str(FrameError("no frame 'x'")) == "no frame 'x'"
    assert str(TaskError("bad", "a.b")) == "a.b: bad" and TaskError("bad", "a.b").key == "a.b"


# --------------------------------------------------------------------------- 1. unknown robot
def test_unknown_robot_from_example():
    with pytest.raises(RobotError) as info:
        Robot.from_example("nosuch")
    msg = str(info.value)
    assert "unknown robot 'nosuch'" in msg
    for name in SHIPPED:
        assert name in msg


def test_unknown_robot_in_task_file(tmp_path):
    path = write(tmp_path, edited('name = "planar"\nn = 2\nlengths = [1.0, 1.0]\nmasses = [1.0, 1.0]',
                                  'name = "nosuch"'))
    err = task_error(path)
    msg = str(err)
    assert err.key == "robot"
    assert msg.startswith("robot:")
    assert "'nosuch'" in msg
    assert "shipped robots" in msg
    for name in SHIPPED:
        assert name in msg
    assert isinstance(err.__cause__, RobotError)


# --------------------------------------------------------------------------- 2. missing URDF
def test_missing_urdf_from_urdf(tmp_path):
    missing = tmp_path / "nothere.urdf"
    with pytest.raises(RobotError) as info:
        Robot.from_urdf(missing)
    msg = str(info.value)
    assert str(missing) in msg
    assert "does not exist" in msg


def test_missing_urdf_in_task_file(tmp_path):
    text = edited('name = "planar"\nn = 2\nlengths = [1.0, 1.0]\nmasses = [1.0, 1.0]', 'urdf = "missing.urdf"')
    path = write(tmp_path, text)
    err = task_error(path)
    msg = str(err)
    assert err.key == "robot" and msg.startswith("robot:")
    # a relative URDF path is resolved against the task file's folder
    assert os.path.join(str(tmp_path), "missing.urdf") in msg
    assert "does not exist" in msg


def test_unparsable_urdf(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'>", encoding="utf-8")
    with pytest.raises(RobotError) as info:
        Robot.from_urdf(bad)
    assert "cannot parse URDF" in str(info.value) and str(bad) in str(info.value)


# --------------------------------------------------------------------------- 3. unsupported joint
_INERTIAL = ('<inertial><mass value="1"/><origin xyz="0.5 0 0"/>'
             '<inertia ixx="0.01" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>')
_URDF = f"""<?xml version="1.0"?>
<robot name="oddarm">
  <link name="base"/>
  <link name="l1">{_INERTIAL}</link>
  <link name="l2"/>
  <link name="l3">{_INERTIAL}</link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="odd" type="{{kind}}"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>{{axis}}</joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
  <joint name="jtool" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="1 0 0"/></joint>
</robot>
"""


def odd_urdf(tmp_path, kind: str) -> str:
    """A 2-revolute arm (links 1 m) with an extra ``kind`` joint 'odd' in the middle."""
    path = tmp_path / f"{kind}_arm.urdf"
    path.write_text(_URDF.format(kind=kind, axis='<axis xyz="0 0 1"/>' if kind == "planar" else ""),
                    encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("kind, pin_type", [("floating", "JointModelFreeFlyer"), ("planar", "JointModelPlanar")])
def test_unsupported_joint(tmp_path, kind, pin_type):
    path = odd_urdf(tmp_path, kind)
    with pytest.raises(UnsupportedJointError) as info:
        Robot.from_urdf(path)
    msg = str(info.value)
    assert "joint 'odd'" in msg
    assert pin_type in msg
    assert "lock" in msg and "lock=['odd']" in msg and "robot.lock = ['odd']" in msg

    robot = Robot.from_urdf(path, lock=["odd"])
    assert robot.joint_names == ["j1", "j3"]
    assert robot.tool_frame == "tool"


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_unsupported_joint_in_task_file(tmp_path, kind):
    urdf = odd_urdf(tmp_path, kind)
    robot_tbl = 'name = "planar"\nn = 2\nlengths = [1.0, 1.0]\nmasses = [1.0, 1.0]'
    text = edited(robot_tbl, f'urdf = "{os.path.basename(urdf)}"').replace('frame = "tip"', 'frame = "tool"')
    err = task_error(write(tmp_path, text))
    assert err.key == "robot" and "joint 'odd'" in str(err) and "lock" in str(err)
    assert isinstance(err.__cause__, UnsupportedJointError)

    # locked, the arm is a planar 2-link arm with 1 m links: the wall task is fine
    text = edited(robot_tbl, f'urdf = "{os.path.basename(urdf)}"\nlock = ["odd"]').replace(
        'frame = "tip"', 'frame = "tool"')
    task = load_task(write(tmp_path, text, "locked.toml"))
    assert task.n == 2 and task.m == 1
    assert check_task(task, samples=11).ok


def test_lock_unknown_joint():
    with pytest.raises(RobotError) as info:
        Robot.from_example("ur5", lock=["no_such_joint"])
    assert "'no_such_joint'" in str(info.value) and "shoulder_pan_joint" in str(info.value)
    with pytest.raises(RobotError, match="joint subset"):
        Robot.from_example("ur5", joints=["shoulder_pan_joint", "nope"])
    with pytest.raises(RobotError, match="list of joint names"):
        Robot.from_example("ur5", lock="elbow_joint")


# --------------------------------------------------------------------------- 4. unknown frame
def test_unknown_frame_robot():
    robot = Robot.from_example("ur5")
    with pytest.raises(FrameError) as info:
        robot.frame_id("nope")
    msg = str(info.value)
    assert "robot 'ur5' has no frame 'nope'" in msg
    assert "tool0" in msg  # the list of frames
    with pytest.raises(FrameError) as info:
        robot.frame_id("tool")
    assert "did you mean" in str(info.value) and "'tool0'" in str(info.value)
    with pytest.raises(KeyError):  # catchable as the builtin
        robot.frame_id("nope")


def test_unknown_frame_in_task(tmp_path):
    err = task_error(write(tmp_path, edited('frame = "tip"', 'frame = "nope"')))
    assert err.key == "frame"
    assert str(err).startswith("frame:")
    assert "'nope'" in str(err) and "tip" in str(err)


def test_unknown_frame_in_constraint():
    d = base()
    d["constraint"][0]["frame"] = "nope"
    err = task_error(d)
    assert err.key == "constraint[0].frame" and "'nope'" in str(err)


# --------------------------------------------------------------------------- 5. rank-deficient J
def _two_walls_planar3(q_guess, wall_x=1.2, z1d="0.3*sin(t)"):
    """planar3 (1 m links) with the same wall constraint twice (m = 2) and one coordinate y."""
    d = base()
    d["robot"] = {"name": "planar", "n": 3}
    wall = {"type": "plane", "point": [wall_x, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}
    d["constraint"] = [dict(wall), dict(wall)]
    d["coordinate"] = [{"type": "position", "axis": "y"}]
    d["reference"] = {"z1d": [z1d], "lamd": ["10", "10"]}
    d["initial"] = {"q_guess": list(q_guess)}
    task = load_task(d)
    assert (task.n, task.m, task.nz) == (3, 2, 1)
    return task


def test_rank_deficient_constraint_on_manifold():
    """Start exactly on the manifold: check_task reports the rank deficiency of J."""
    # q = (0, pi/2, 0): tip at (1, 2), on the wall x = 1 at y = 2
    task = _two_walls_planar3([0.0, math.pi / 2, 0.0], wall_x=1.0, z1d="2")
    with pytest.raises(ConstraintError) as info:
        check_task(task, samples=5)
    msg = str(info.value)
    assert "rank" in msg and "rank-deficient" in msg
    assert "rank 1 < m = 2" in msg
    assert "t = 0 s" in msg
    rep = check_task(task, samples=5, raise_on_fail=False)
    assert not rep.ok and "rank" in rep.message and int(rep.rank_J.min()) == 1


def test_rank_deficient_constraint_generic_guess():
    task = _two_walls_planar3([-0.9, 1.8, 0.0])
    with pytest.raises(ConstraintError, match="rank"):
        check_task(task, samples=5)


def test_too_many_constraints():
    d = base()
    d["constraint"].append({"type": "plane", "point": [0.0, 0.5, 0.0], "normal": [0.0, 1.0, 0.0]})
    d["reference"]["lamd"] = ["10", "10"]
    err = task_error(d)
    assert err.key == "constraint" and "m = 2" in str(err) and "n = 2" in str(err)


# --------------------------------------------------------------------------- 6. singular S
def test_singular_S_coordinate_parallel_to_constraint():
    """s1 = x on the wall x = 1.2: S1 = -J, S is singular everywhere."""
    d = base()
    d["coordinate"] = [{"type": "position", "axis": "x"}]
    d["reference"]["z1d"] = ["1.2"]
    task = load_task(d)
    with pytest.raises(SingularityError) as info:
        check_task(task, samples=5)
    msg = str(info.value)
    assert "S = [S1; J] is singular" in msg
    assert "q = [-0.9, 1.8]" in msg
    assert "planar2_wall" in msg
    # the same from the projection itself
    with pytest.raises(SingularityError, match="singular at q ="):
        project(NumericTask(task), [1.2], task.q_guess)


def test_singular_S_reported_by_check_sampling():
    """Ill conditioning detected on the samples (not during projection) names the time and the q."""
    task = load_task("planar2_wall")
    with pytest.raises(SingularityError) as info:
        check_task(task, samples=5, cond_limit=1.5)  # cond S ~ 2 along this task
    msg = str(info.value)
    assert "singular at t = 0 s" in msg and "at q = [" in msg and "cond" in msg
    rep = check_task(task, samples=5, cond_limit=1.5, raise_on_fail=False)
    assert not rep.ok and "t = 0 s" in rep.message


def test_workspace_singularity_along_trajectory():
    """y_d = 1.6 sin t on the wall x = 1.2 reaches y = 1.6 at t = pi/2, where the arm is stretched
    (1.2^2 + 1.6^2 = 2^2).  The projection gets stuck at the stretched configuration after it."""
    d = base()
    d["reference"]["z1d"] = ["1.6*sin(t)"]
    d["simulation"]["duration"] = math.pi
    task = load_task(d)
    with pytest.raises(ConvergenceError) as info:
        check_task(task)  # 101 samples over [0, pi]
    err = info.value
    msg = str(err)
    assert err.residual is not None and err.residual > 0
    assert "did not converge" in msg and "residual" in msg
    # names the configuration it got stuck at: q1 = atan2(1.6, 1.2), q2 = 0 (stretched)
    assert f"q_guess = [{round(math.atan2(1.6, 1.2), 4)}, 0.0]" in msg


def test_unreachable_trajectory():
    d = base()
    d["reference"]["z1d"] = ["2*sin(t)"]  # |(1.2, 2)| > 2: out of reach for t near pi/2
    d["simulation"]["duration"] = 3.0
    with pytest.raises(ConvergenceError) as info:
        check_task(load_task(d))
    assert "out of reach" in str(info.value) and info.value.residual > 0


# --------------------------------------------------------------------------- 7. non-converging projection
def test_projection_does_not_converge():
    task = load_task("planar2_wall")
    nt = NumericTask(task)
    with pytest.raises(ConvergenceError) as info:
        project(nt, [5.0], task.q_guess)  # tip at y = 5 on x = 1.2 with 2 m of arm
    err = info.value
    assert err.residual is not None and err.residual > 0.5
    msg = str(err)
    assert "residual" in msg and f"{err.residual:.3e}" in msg
    assert "did not converge" in msg and "q_guess = [-0.9, 1.8]" in msg
    assert isinstance(err, ArithmeticError)


def test_projection_converges_when_reachable():
    task = load_task("planar2_wall")
    nt = NumericTask(task)
    q = project(nt, [0.5], task.q_guess)
    assert np.allclose(np.array(nt.s(q)).ravel(), [0.5, 0.0], atol=1e-10)


# --------------------------------------------------------------------------- 8. malformed expression
def test_malformed_reference(tmp_path):
    err = task_error(write(tmp_path, edited('z1d = ["0.3*sin(t)"]', 'z1d = ["sin(t"]')))
    msg = str(err)
    assert err.key == "reference.z1d[0]"
    assert msg.startswith("reference.z1d[0]:")
    assert "malformed" in msg
    assert isinstance(err.__cause__, ExpressionError)
    assert err.__cause__.position is not None and "line 1" in msg


def test_malformed_second_entry():
    d = base()
    d["reference"]["lamd"] = ["10 +"]
    err = task_error(d)
    assert err.key == "reference.lamd[0]" and "malformed" in str(err)


def test_malformed_constraint_expression():
    d = base()
    d["constraint"] = [{"type": "expression", "expressions": ["1.2 - x)"]}]
    err = task_error(d)
    assert err.key == "constraint[0].expressions[0]" and "malformed" in str(err)


@pytest.mark.parametrize("text, needle", [("", "empty"), ("t t", "malformed"), ("q0", "unknown name 'q0'"),
                                          ("[t, t]", "scalar")])
def test_other_bad_references(text, needle):
    d = base()
    d["reference"]["z1d"] = [text]
    err = task_error(d)
    assert err.key == "reference.z1d[0]" and needle in str(err)


def test_reference_not_a_string():
    d = base()
    d["reference"]["z1d"] = [{"a": 1}]
    err = task_error(d)
    assert err.key == "reference.z1d[0]" and "expression string" in str(err)


# --------------------------------------------------------------------------- 9. unsafe expression
@pytest.mark.parametrize("text, needles", [
    ("t.__class__", ["unsafe", "attribute access", "__class__"]),
    ("eval(t)", ["unsafe", "call of 'eval'", "allowed functions"]),
    ("open(t)", ["unsafe", "call of 'open'"]),
    ("__import__('os')", ["unsafe", "call of '__import__'"]),
    ("(lambda: 1)()", ["unsafe", "call of a non-name"]),
    ("t if t else 1", ["unsafe", "conditional expression"]),
    ("t ^ 2", ["unsafe", "operator '^'", "use **"]),
])
def test_unsafe_reference(text, needles):
    d = base()
    d["reference"]["z1d"] = [text]
    err = task_error(d)
    assert err.key == "reference.z1d[0]"
    for needle in needles:
        assert needle in str(err)


@pytest.mark.parametrize("text, needles", [
    ("x.__class__", ["unsafe", "attribute access '.__class__'"]),
    ("eval(x)", ["unsafe", "call of 'eval'"]),
    ("open(x)", ["unsafe", "call of 'open'"]),
])
def test_unsafe_constraint_expression(text, needles):
    d = base()
    d["constraint"] = [{"type": "expression", "expressions": [text]}]
    err = task_error(d)
    assert err.key == "constraint[0].expressions[0]"
    for needle in needles:
        assert needle in str(err)


def test_unsafe_coordinate_expression():
    d = base()
    d["coordinate"] = [{"type": "expression", "expression": "y.real"}]
    err = task_error(d)
    assert err.key == "coordinate[0].expression" and "unsafe" in str(err) and ".real" in str(err)


# --------------------------------------------------------------------------- 10. dimensions
def test_z1d_wrong_count(tmp_path):
    err = task_error(write(tmp_path, edited('z1d = ["0.3*sin(t)"]', 'z1d = ["0.3*sin(t)", "0"]')))
    assert err.key == "reference.z1d"
    assert "must have 1 entries" in str(err) and "got 2" in str(err) and "motion" in str(err)


def test_lamd_wrong_count():
    d = base()
    d["reference"]["lamd"] = ["10", "5"]
    err = task_error(d)
    assert err.key == "reference.lamd" and "got 2" in str(err) and "force" in str(err)


def test_q_guess_wrong_length(tmp_path):
    err = task_error(write(tmp_path, edited("q_guess = [-0.9, 1.8]", "q_guess = [-0.9, 1.8, 0.0]")))
    assert err.key == "initial.q_guess" and "must have 2 entries" in str(err) and "got 3" in str(err)


def test_z1_offset_wrong_length_and_type():
    d = base()
    d["initial"]["z1_offset"] = [0.1, 0.2]
    err = task_error(d)
    assert err.key == "initial.z1_offset" and "must have 1 entries" in str(err)
    d = base()
    d["initial"]["q_guess"] = ["a", 1.0]
    err = task_error(d)
    assert err.key == "initial.q_guess" and "list of numbers" in str(err)


def test_missing_reference():
    d = base()
    del d["reference"]["lamd"]
    err = task_error(d)
    assert err.key == "reference.lamd" and "missing" in str(err)


# --------------------------------------------------------------------------- task-file validation
def test_unknown_top_level_key(tmp_path):
    err = task_error(write(tmp_path, "speed = 3\n" + BASE_TEXT))
    assert err.key == "speed"
    assert "unknown key 'speed'" in str(err) and "allowed keys" in str(err) and "simulation" in str(err)


def test_unknown_simulation_key():
    d = base()
    d["simulation"]["durration"] = 3.0
    err = task_error(d)
    assert err.key == "simulation.durration"
    assert "unknown key 'durration'" in str(err) and "duration" in str(err)


def test_unknown_reference_and_initial_keys():
    d = base()
    d["reference"]["z2d"] = ["0"]
    assert task_error(d).key == "reference.z2d"
    d = base()
    d["initial"]["q0"] = [0.0, 0.0]
    assert task_error(d).key == "initial.q0"


def test_period_wrong_type(tmp_path):
    err = task_error(write(tmp_path, edited("period = 0.001", 'period = "fast"')))
    assert err.key == "control.period" and "must be a number" in str(err) and "'fast'" in str(err)


@pytest.mark.parametrize("value", [-0.001, 0])
def test_period_not_positive(value):
    d = base()
    d["control"]["period"] = value
    err = task_error(d)
    assert err.key == "control.period" and "must be a number > 0" in str(err)


def test_other_settings():
    d = base()
    d["control"]["ctc_feedforward"] = "predicted"
    err = task_error(d)
    assert err.key == "control.ctc_feedforward"
    assert "one of 'measured', 'desired'" in str(err) and "'predicted'" in str(err)
    d = base()
    d["simulation"]["substeps"] = 1.5
    assert task_error(d).key == "simulation.substeps"
    d = base()
    d["simulation"]["baumgarte_alpha"] = -1
    assert "must be a number >= 0" in str(task_error(d))
    d = base()
    d["simulation"]["duration"] = True
    assert task_error(d).key == "simulation.duration"
    d = base()
    d["simulation"]["vsc_start"] = "later"
    assert task_error(d).key == "simulation.vsc_start"


def test_invalid_toml(tmp_path):
    err = task_error(write(tmp_path, BASE_TEXT + "\n[gains\n"))
    assert "invalid TOML" in str(err)


def test_no_such_task_file():
    err = task_error("no_such_task")
    assert "'no_such_task'" in str(err) and "planar2_wall" in str(err)


def test_bad_task_name():
    d = base()
    d["name"] = "my-task"
    err = task_error(d)
    assert err.key == "name" and "identifier" in str(err)


def test_missing_robot():
    d = base()
    del d["robot"]
    assert task_error(d).key == "robot"


def test_unknown_constraint_type():
    d = base()
    d["constraint"][0]["type"] = "torus"
    err = task_error(d)
    assert err.key == "constraint[0].type"
    assert "unknown constraint type 'torus'" in str(err) and "plane" in str(err)


def test_constraint_bad_parameters():
    d = base()
    d["constraint"][0]["radius"] = 1.0
    err = task_error(d)
    assert err.key == "constraint[0].radius" and "allowed keys" in str(err) and "normal" in str(err)
    d = base()
    d["constraint"][0]["normal"] = [0.0, 0.0, 0.0]
    err = task_error(d)
    assert err.key == "constraint[0].normal" and "non-zero" in str(err)
    d = base()
    d["constraint"] = [{"type": "sphere", "center": [1.0, 0.0, 0.0], "radius": -1}]
    err = task_error(d)
    assert err.key == "constraint[0].radius" and "must be a number > 0" in str(err) and "-1" in str(err)
    d = base()
    del d["constraint"][0]["type"]
    assert "missing 'type'" in str(task_error(d))


def test_unknown_coordinate_type():
    d = base()
    d["coordinate"][0]["type"] = "torus"
    err = task_error(d)
    assert err.key == "coordinate[0].type"
    assert "unknown coordinate type 'torus'" in str(err) and "position" in str(err)


def test_coordinate_bad_parameters():
    d = base()
    d["coordinate"][0]["axis"] = "w"
    err = task_error(d)
    assert err.key == "coordinate[0].axis" and "must be 'x', 'y', 'z' or a direction" in str(err)
    d = base()
    d["coordinate"] = [{"type": "joint", "joint": "elbow"}]
    err = task_error(d)
    assert err.key == "coordinate[0].joint" and "'elbow'" in str(err) and "joint1" in str(err)


@pytest.mark.parametrize("extra", [0, 1])
def test_coordinate_count(extra):
    d = base()
    if extra:
        d["coordinate"].append({"type": "position", "axis": "x"})
        d["reference"]["z1d"].append("0")
        d["initial"]["z1_offset"].append(0.0)
        got = 2
    else:
        d["coordinate"] = []
        got = 0
    err = task_error(d)
    assert err.key == "coordinate"
    if got:
        assert "need n - m = 2 - 1 = 1 coordinates, got 2" in str(err)


@pytest.mark.parametrize("gain, value, needle", [
    ("K1", -1, "must be positive"),
    ("As1", 1, "Hurwitz"),
    ("phi1", -0.1, ">= 0"),
    ("Ks2", 0, "must be positive"),
    ("K3", [1.0, 2.0], "must have 1 entries, got 2"),
    ("As2", [[-1.0, 0.0], [0.0, -1.0]], "must have 1 entries, got 2"),
    ("K2", "stiff", "number"),
])
def test_invalid_gains(gain, value, needle):
    d = base()
    d["gains"][gain] = value
    err = task_error(d)
    msg = str(err)
    assert f"gains.{gain}" in msg
    assert needle in msg


def test_unknown_gain():
    d = base()
    d["gains"]["Kp"] = 1
    err = task_error(d)
    assert err.key == "gains.Kp" and "unknown key 'Kp'" in str(err) and "K1" in str(err)


def test_with_gains_validates():
    from hybridgen.errors import GainError
    task = load_task("planar2_wall")
    with pytest.raises(GainError, match="As1"):
        task.with_gains(As1=[[0.0]])
    assert task.with_gains(K1=5).gains.K1.tolist() == [5.0]


# --------------------------------------------------------------------------- CLI
def _one_error_line(capsys):
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("hybridgen: error: ")
    return lines[0]


def test_cli_bad_task_file(tmp_path, capsys):
    path = write(tmp_path, edited("period = 0.001", 'period = "fast"'))
    assert cli.main(["check", path]) == 2
    line = _one_error_line(capsys)
    assert "control.period" in line and "'fast'" in line


def test_cli_unknown_robot(tmp_path, capsys):
    path = write(tmp_path, edited('name = "planar"\nn = 2\nlengths = [1.0, 1.0]\nmasses = [1.0, 1.0]',
                                  'name = "nosuch"'))
    assert cli.main(["check", path]) != 0
    line = _one_error_line(capsys)
    assert line.startswith("hybridgen: error: robot: unknown robot 'nosuch'")


def test_cli_missing_task(capsys):
    assert cli.main(["check", "no_such_task_anywhere"]) == 2
    assert "no_such_task_anywhere" in _one_error_line(capsys)


def test_cli_singular_task(tmp_path, capsys):
    text = edited('axis = "y"', 'axis = "x"').replace('z1d = ["0.3*sin(t)"]', 'z1d = ["1.2"]')
    rc = cli.main(["check", write(tmp_path, text), "--samples", "5"])
    assert rc == 1  # SingularityError is not a ValueError: exit code 1
    assert "singular" in _one_error_line(capsys)


def test_cli_check_fails_on_sampling(tmp_path, capsys):
    """A rank-deficient J found on the samples: summary on stdout, one error line on stderr."""
    text = (BASE_TEXT.replace('name = "planar"\nn = 2\nlengths = [1.0, 1.0]\nmasses = [1.0, 1.0]',
                              'name = "planar"\nn = 3')
            .replace("[[constraint]]\ntype = \"plane\"\npoint = [1.2, 0.0, 0.0]\nnormal = [-1.0, 0.0, 0.0]\n",
                     "[[constraint]]\ntype = \"plane\"\npoint = [1.0, 0.0, 0.0]\nnormal = [-1.0, 0.0, 0.0]\n" * 2)
            .replace('z1d = ["0.3*sin(t)"]', 'z1d = ["2"]')
            .replace('lamd = ["10 + 2*sin(2*t)"]', 'lamd = ["10", "10"]')
            .replace("q_guess = [-0.9, 1.8]", f"q_guess = [0.0, {math.pi / 2!r}, 0.0]"))
    # (the same task as in test_rank_deficient_constraint_on_manifold, as a file)
    rc = cli.main(["check", write(tmp_path, text), "--samples", "3"])
    assert rc == 1
    out, err = capsys.readouterr()
    assert "rank J" in out and "FAIL" not in out             # the figures on stdout; the failure once, on stderr
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("hybridgen: error: check failed:") and "rank" in lines[0]


def test_unknown_robot_key_is_refused():
    from hybridgen.symbolic.robot import load_robot
    with pytest.raises(RobotError, match="lenghts"):
        load_robot({"name": "planar", "n": 2, "lenghts": [1.0, 1.0]})


def test_mimic_joint_is_refused_unless_locked(tmp_path):
    urdf = tmp_path / "mimic.urdf"
    urdf.write_text("""<robot name="m">
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="finger" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/><mimic joint="j1" multiplier="1"/></joint>
</robot>""")
    with pytest.raises(UnsupportedJointError, match="'finger' is a mimic joint.*lock"):
        Robot.from_urdf(str(urdf))
    assert Robot.from_urdf(str(urdf), lock=["finger"]).joint_names == ["j1"]


def test_unknown_plant_scenario_in_task_file():
    data = tomllib.loads(open(os.path.join(TASKS_DIR, "planar2_wall.toml")).read())
    data["simulation"]["plant"] = "wobbly"
    with pytest.raises(TaskError, match="simulation.plant.*standard-mismatch"):
        load_task(data)
