"""Input hardening (issue 12): hostile task files and robots are refused with one line naming the key.

One focused test per class of the issue, then a property-based test (hypothesis) that mutates the
shipped task files key by key: every case loads (and `check` runs) or raises TaskError naming a key
path -- never another exception, never a hang.
"""

import copy
import math
import os
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hybridgen import cli
from hybridgen.errors import HybridgenError, TaskError
from hybridgen.spec import schema
from hybridgen.spec.task import TASKS_DIR
from hybridgen.symbolic.consistency import NumericTask, check_task
from hybridgen.symbolic.robot import Robot
from hybridgen.symbolic.task import load_task


def shipped(name):
    with open(os.path.join(TASKS_DIR, f"{name}.toml"), "rb") as fh:
        return tomllib.load(fh)


BASE = shipped("planar2_wall")


def base():
    return copy.deepcopy(BASE)


def refused(data, key, *needles):
    with pytest.raises(TaskError) as info:
        load_task(data)
    err = info.value
    assert err.key == key, str(err)
    assert "\n" not in str(err) and str(err).startswith(f"{key}: ")
    for needle in needles:
        assert needle in str(err), str(err)
    return err


def one_line_exit_2(capsys, path):
    assert cli.main(["check", str(path)]) == 2
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("hybridgen: error: ") and "Traceback" not in err, err
    return lines[0]


def edit(d, path, value):
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return d


# --------------------------------------------------------------------------- type errors name the key
@pytest.mark.parametrize("path, value, key, needle", [
    (("control", "period"), "fast", "control.period", "must be a number"),
    (("constraint", 0, "normal"), "up", "constraint[0].normal", "list of 3 numbers"),
    (("frame",), ["tip"], "frame", "must be a string"),
    (("initial", "q_guess"), {"a": 1}, "initial.q_guess", "list of 2 numbers"),
    (("robot", "lengths"), "long", "robot.lengths", "list of 2 numbers"),
    (("reference", "z1d"), {"x": "t"}, "reference.z1d", "list of expression strings"),
    (("gains", "As1"), {"a": 1}, "gains.As1", "a number"),
    (("coordinate",), "y", "coordinate", "tables"),
    (("robot",), ["planar"], "robot", "must be a table"),
    (("simulation", "plant"), 3, "simulation.plant", "one of 'nominal'"),
])
def test_type_errors_name_the_key(path, value, key, needle):
    refused(edit(base(), path, value), key, needle)


def test_binary_and_non_utf8_files(tmp_path, capsys):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(open(os.path.join(TASKS_DIR, "planar2_wall.toml"), "rb").read().replace(
        b"2-link", "2-Glied \u00e9".encode("latin-1")))
    assert "not a UTF-8 text file" in one_line_exit_2(capsys, bad)
    binary = tmp_path / "blob.toml"
    binary.write_bytes(bytes(range(256)) * 4)
    assert "UTF-8" in one_line_exit_2(capsys, binary)
    nul = tmp_path / "nul.toml"
    nul.write_bytes(b'name = "a"\x00\n')
    assert "NUL" in one_line_exit_2(capsys, nul)


def test_cli_type_error_is_one_line(tmp_path, capsys):
    text = open(os.path.join(TASKS_DIR, "planar2_wall.toml"), encoding="utf-8").read()
    path = tmp_path / "t.toml"
    path.write_text(text.replace("normal = [-1.0, 0.0, 0.0]", 'normal = "left"'), encoding="utf-8")
    line = one_line_exit_2(capsys, path)
    assert "constraint[0].normal" in line and "'left'" in line


# --------------------------------------------------------------------------- no silent coercion
def test_no_silent_coercion():
    d = base()
    d["constraint"] = [{"type": "sphere", "center": [1.4, 0.0, 0.0], "radius": 0.3, "inside": "false"}]
    refused(d, "constraint[0].inside", "boolean", "'false'")
    refused(edit(base(), ("initial", "q_guess"), [[-0.9], [1.8]]), "initial.q_guess", "entry 0")
    for joint in (1.0, True, -1):
        d = base()
        d["robot"]["n"], d["robot"]["lengths"], d["robot"]["masses"] = 3, [1.0, 0.6, 0.4], [1.0, 1.0, 1.0]
        d["coordinate"].append({"type": "joint", "joint": joint})
        d["reference"]["z1d"].append("0")
        d["initial"]["z1_offset"].append(0.0)
        d["initial"]["q_guess"].append(0.0)
        refused(d, "coordinate[1].joint", "integer index")
    err = refused(edit(base(), ("reference", "z1d"), ["0.3*\uff53\uff49\uff4e(t)"]), "reference.z1d[0]", "non-ASCII")
    assert "column 5" in str(err)
    refused(edit(base(), ("simulation", "substeps"), 2.0), "simulation.substeps", "integer")
    refused(edit(base(), ("reference", "lamd"), [10]), "reference.lamd[0]", "expression string")


# --------------------------------------------------------------------------- unphysical values
@pytest.mark.parametrize("key, value, needle", [
    ("masses", [1.0, math.nan], "finite"), ("masses", [1.0, -1.0], "> 0"), ("inertias", [0.1, 0.0], "> 0"),
    ("lengths", [1.0, math.inf], "finite"), ("gravity", math.nan, "finite"),
])
def test_unphysical_planar_values(key, value, needle):
    refused(edit(base(), ("robot", key), value), f"robot.{key}" + ("[1]" if isinstance(value, list) else ""),
            needle)


@pytest.mark.parametrize("normal", [[0.0, 0.0, 0.0], [1e308, 1e308, 0.0], [1e-200, 0.0, 0.0], [math.nan, 0, 1]])
def test_zero_or_overflowing_normals(normal):
    key = "constraint[0].normal" + ("[0]" if math.isnan(normal[0]) else "")
    err = refused(edit(base(), ("constraint", 0, "normal"), normal), key)
    assert "non-zero direction" in str(err) or "finite" in str(err)


_LINK = '<link name="{name}"><inertial><mass value="{mass}"/><origin xyz="0.5 0 0"/>' \
        '<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>'


def urdf(tmp_path, mass=1.0, inertia=(0.01, 0.1, 0.1), axis="0 0 1", kind="revolute", origin="1 0 0",
         gravity_ok=True):
    links = "".join(_LINK.format(name=n, mass=mass if n == "b" else 1.0, ixx=i[0], iyy=i[1], izz=i[2])
                    for n, i in (("a", (0.01, 0.1, 0.1)), ("b", inertia)))
    limit = '<limit lower="-3" upper="3" effort="1" velocity="1"/>' if kind != "continuous" else ""
    text = f"""<robot name="arm"><link name="base"/>{links}<link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>{limit or
        '<limit lower="-3" upper="3" effort="1" velocity="1"/>'}</joint>
  <joint name="j2" type="{kind}"><parent link="a"/><child link="b"/><origin xyz="{origin}"/><axis xyz="{axis}"/>{limit}</joint>
  <joint name="jt" type="fixed"><parent link="b"/><child link="tool"/><origin xyz="1 0 0"/></joint></robot>"""
    path = tmp_path / "arm.urdf"
    path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("kw, needle", [
    (dict(mass=-1.0), "mass"), (dict(mass="nan"), "mass"), (dict(inertia=(0.1, -0.1, 0.1)), "positive definite"),
    (dict(inertia=(0.01, 0.01, 0.1)), "triangle inequality"), (dict(inertia=("nan", 0.1, 0.1)), "positive definite"),
    (dict(axis="0 0 0"), "normalised"), (dict(origin="nan 0 0"), "cannot parse"),
])
def test_unphysical_urdf_is_refused(tmp_path, kw, needle):
    from hybridgen.errors import RobotError
    with pytest.raises(RobotError, match=needle):
        Robot.from_urdf(urdf(tmp_path, **kw))
    d = base()
    d["robot"] = {"urdf": urdf(tmp_path, **kw)}
    d["frame"] = "tool"
    refused(d, "robot", needle)


def test_non_finite_gravity_is_refused(tmp_path):
    import pinocchio as pin
    from hybridgen.errors import RobotError
    model = pin.buildModelFromUrdf(urdf(tmp_path))
    model.gravity = pin.Motion(np.array([0.0, 0.0, math.nan]), np.zeros(3))
    with pytest.raises(RobotError, match="gravity"):
        Robot(model, "arm", "tool")


def test_unaligned_continuous_joint_is_supported(tmp_path):
    """A continuous joint about (0, 0.6, 0.8) loads (JointModelRevoluteUnboundedUnaligned has no .axis) and its
    symbolic kinematics match Pinocchio's."""
    import casadi as ca
    import pinocchio as pin
    path = urdf(tmp_path, kind="continuous", axis="0 0.6 0.8")
    robot = Robot.from_urdf(path)
    j2 = robot.joints[1]
    assert robot.model.joints[j2.index].shortname() == "JointModelRevoluteUnboundedUnaligned"
    assert j2.continuous and np.allclose(j2.axis, [0.0, 0.6, 0.8])
    q = ca.SX.sym("q", 2)
    R, p = robot.symbolic().frame_placement("tool", q)
    f = ca.Function("fk", [q], [R, p])
    data = robot.model.createData()
    for qq in ([0.3, -1.1], [2.0, 2.9]):
        pin.framesForwardKinematics(robot.model, data, robot.pin_q(qq))
        M = data.oMf[robot.frame_id("tool")]
        Rs, ps = f(qq)
        assert np.allclose(np.array(Rs), M.rotation, atol=1e-12)
        assert np.allclose(np.array(ps).ravel(), M.translation, atol=1e-12)


# --------------------------------------------------------------------------- references along the trajectory
@pytest.mark.parametrize("key, text, needle", [
    ("lamd", "10 + 1/(t - 2.5)", "t = 2.5"),
    ("lamd", "10*sqrt(1 - t)", "not finite"),
    ("z1d", "0.3*sin(t) + log(t - 1)", "t = 0"),
    ("lamd", "10 + 0.001*sqrt(4.2 - t)", "t = 4.2 s"),
    ("z1d", "0.1*sqrt(abs(t - 2.5))", "first derivative"),
])
def test_non_finite_references_are_refused(key, text, needle):
    refused(edit(base(), ("reference", key), [text]), f"reference.{key}[0]", needle)


def test_huge_durations_are_refused():
    err = refused(edit(base(), ("simulation", "duration"), 1e9), "simulation.duration", "exceeds the bound",
                  f"{schema.MAX_STEPS:,}")
    assert "control steps" in str(err)
    refused(edit(base(), ("control", "period"), 1e-300), "simulation.duration", "exceeds the bound")
    refused(edit(base(), ("simulation", "substeps"), 10 ** 9), "simulation.substeps", "<= 1000")
    refused(edit(base(), ("simulation", "duration"), 1e-4), "simulation.duration", ">= control.period")


def test_check_brackets_a_sign_change_between_samples(monkeypatch):
    """det S changing sign between two samples is a singularity the samples straddle: located by bisection."""
    from hybridgen.symbolic import consistency, manifold
    task = load_task("planar2_wall")
    nt = NumericTask(task)
    # pretend det S changes sign where the tip crosses y = 0.1 (0.3 sin t = 0.1 at t = asin(1/3))
    monkeypatch.setattr(manifold, "det_sign",
                        lambda nt_, q, S=None: float(np.sign(float(np.array(nt_.s(q))[0, 0]) - 0.1)))
    rep = check_task(task, samples=6, nt=nt, raise_on_fail=False)
    assert not rep.ok and "between the samples t = 0 s and t = 1 s" in rep.message, rep.message
    assert f"near t = {math.asin(1 / 3):.4f}" in rep.message
    with pytest.raises(consistency.SingularityError, match="det S changes sign"):
        check_task(task, samples=6, nt=nt)


# --------------------------------------------------------------------------- C-safe names
@pytest.mark.parametrize("name", ["_", "arm_", "_arm", "my__arm", "caf\u00e9", "a" * 300, "math", "Math", "stdio",
                                  "string", "assert", "int", "exit", "sin", "NULL", "9lives", "my-task", "",
                                  "class"])
def test_unsafe_task_names(name):
    refused(edit(base(), ("name",), name), "name", "C-safe task name")


@pytest.mark.parametrize("name", ["planar2_wall", "Arm2", "a", "x" * 64, "my_arm_v2"])
def test_safe_task_names(name):
    assert load_task(edit(base(), ("name",), name)).name == name


def test_file_stem_must_be_a_safe_name(tmp_path, capsys):
    text = open(os.path.join(TASKS_DIR, "planar2_wall.toml"), encoding="utf-8").read()
    path = tmp_path / "math.toml"
    path.write_text(text.replace('name = "planar2_wall"\n', ""), encoding="utf-8")
    assert "<math.h>" in one_line_exit_2(capsys, path)


# --------------------------------------------------------------------------- property-based: mutate every key
_HOSTILE = st.sampled_from([
    None, "", "x", "false", "true", "nan", True, False, 0, 1, -1, 2, 1.5, -0.0, 1e308, -1e308, math.nan, math.inf,
    -math.inf, 10 ** 30, [], [[]], [[1.0]], [1.0], [1.0, 2.0], [1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [1, "a"],
    ["t"], ["sin(t"], ["1/0*t"], ["sqrt(-1 - t)"], {}, {"a": 1}, {"type": "plane"}, "sin(t", "\uff53in(t)",
    "__import__('os')", "t" * 300, "a" * 70, "q[99]", "x.real", "\x00", "caf\u00e9", "math", "_", "tip",
    "-1", [math.nan, 0.0, 0.0], [1e308, 1e308, 0.0], [[1.0, 2.0], [3.0]], ["0", "0", "0", "0", "0", "0", "0"],
])


def _paths(node, prefix=()):
    """Every key path of a parsed task (tables, arrays and leaves)."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


@st.composite
def mutated(draw, data):
    d = copy.deepcopy(data)
    for _ in range(draw(st.integers(1, 2))):
        paths = _paths(d)
        path = draw(st.sampled_from(paths))
        parent = d
        for p in path[:-1]:
            parent = parent[p]
        action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "extra"]))
        value = copy.deepcopy(draw(_HOSTILE))
        if action == "delete" or value is None:
            del parent[path[-1]]
        elif action == "extra" and isinstance(parent, dict):
            parent[draw(st.sampled_from(["speed", "Type", "frame", "radius", "z1d_offset", "K9"]))] = value
        else:
            parent[path[-1]] = value
    return d


def _property(d):
    try:
        task = load_task(d)
    except TaskError as exc:
        text = str(exc)
        assert exc.key, text
        assert "\n" not in text and text.startswith(f"{exc.key}: "), text
        return
    rep = check_task(task, samples=3, raise_on_fail=False)
    assert isinstance(rep.ok, (bool, np.bool_)) and isinstance(rep.message, str)


_SETTINGS = dict(deadline=3000, derandomize=True, database=None, print_blob=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                        HealthCheck.filter_too_much])


@settings(max_examples=1500, **_SETTINGS)
@given(mutated(shipped("planar2_wall")))
def test_mutated_planar2_wall_loads_or_names_a_key(d):
    _property(d)


@settings(max_examples=400, **_SETTINGS)
@given(mutated(shipped("planar3_circle")))
def test_mutated_planar3_circle_loads_or_names_a_key(d):
    _property(d)


@settings(max_examples=100, **_SETTINGS)
@given(mutated(shipped("ur5_table_normal")))
def test_mutated_ur5_table_normal_loads_or_names_a_key(d):
    _property(d)
