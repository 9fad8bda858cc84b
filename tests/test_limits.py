"""Joint limits in ``check`` and the start configuration without a hand-found guess (issue 11).

* the start and the desired trajectory against the URDF's position (with a margin), velocity
  and effort limits, at the control period; failures name the joint, the time and the margin;
* a NaN or a singularity that falls between two samples of the coarse 101-sample pass;
* ``[initial]``: ``ik = "limits"`` / no ``q_guess`` (limit-aware inverse kinematics),
  ``ik = "newton"`` (the projection of a hand-found guess), ``z1`` (start pose in task coordinates).
"""

from __future__ import annotations

import copy
import math
import os

import numpy as np
import pytest

from hybridgen import cli
from hybridgen.errors import ConvergenceError, TaskError
from hybridgen.symbolic.consistency import (LimitError, NumericTask, SingularityError, check_limits, check_task,
                                            initial_state, start_configuration)
from hybridgen.symbolic.task import load_task

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "tasks")
Z1 = os.path.join(EXAMPLES, "z1_tilted_plane.toml")

_INERTIAL = ('<inertial><mass value="1"/><origin xyz="0.5 0 0"/>'
             '<inertia ixx="0.001" iyy="0.0833" izz="0.0833" ixy="0" ixz="0" iyz="0"/></inertial>')


def planar_urdf(tmp_path, lower=(-3.0, -3.0), upper=(3.0, 3.0), effort=(100.0, 100.0), velocity=(10.0, 10.0)):
    """A 2-link arm in URDF form (1 m, 1 kg links about z, gravity along -z: none in the plane)."""
    lim = [f'<limit lower="{lower[k]}" upper="{upper[k]}" effort="{effort[k]}" velocity="{velocity[k]}"/>'
           for k in range(2)]
    text = f"""<?xml version="1.0"?>
<robot name="limarm">
  <link name="base"/><link name="l1">{_INERTIAL}</link><link name="l2">{_INERTIAL}</link><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>{lim[0]}</joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/><axis xyz="0 0 1"/>
    {lim[1]}</joint>
  <joint name="jt" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="1 0 0"/></joint>
</robot>
"""
    path = tmp_path / "limarm.urdf"
    path.write_text(text, encoding="utf-8")
    return str(path)


def wall_task(urdf, z1d="0.3*sin(t)", lamd="10 + 2*sin(2*t)", duration=5.0, **initial):
    """planar2_wall on the URDF arm: tip on the wall x = 1.2, sliding along y."""
    return load_task({
        "name": "limwall", "frame": "tool", "robot": {"urdf": urdf},
        "constraint": [{"type": "plane", "point": [1.2, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
        "coordinate": [{"type": "position", "axis": "y"}],
        "reference": {"z1d": [z1d], "lamd": [lamd]},
        "initial": dict({"q_guess": [-0.9, 1.8]}, **initial),
        "simulation": {"duration": duration},
    })


# --------------------------------------------------------------------------- limits along the trajectory
def test_within_limits_passes_and_reports_margins(tmp_path):
    task = wall_task(planar_urdf(tmp_path))
    rep = check_task(task, limits=True)
    assert rep.ok, rep.message
    lim = rep.limits
    assert len(lim.times) == round(task.settings.duration / task.settings.period) + 1  # the control period
    assert np.all(lim.position_margin > 0.5) and np.all(lim.effort_ratio < 1) and np.all(lim.velocity_ratio < 1)
    assert "control-period pass" in rep.summary() and "effort" in rep.summary()


def test_position_limit_along_the_trajectory(tmp_path):
    # along 0.3 sin t the elbow j2 goes from 1.855 rad (y = 0) down to 1.808 rad; a lower limit of 1.83 is crossed
    task = wall_task(planar_urdf(tmp_path, lower=(-3.0, 1.83)))
    with pytest.raises(LimitError) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    assert "joint 'j2'" in msg and "position limit" in msg and "margin of 0.02 rad" in msg
    t = float(msg.split("near t = ")[1].split(" s")[0])
    assert 0.0 < t < 5.0
    # the named time is where q crosses the limit minus the margin (interpolated between instants)
    nt = NumericTask(task)
    rep = check_limits(task, nt=nt, raise_on_fail=False)
    k = int(np.argmin(np.abs(rep.times - t))) if len(rep.times) else 0
    assert not rep.ok and abs(rep.q[min(k, len(rep.q) - 1), 1] - 1.85) < 2e-3
    # the coarse pass alone (the check of before) accepts it
    assert check_task(task).ok
    # and the margin is the user's
    rep = check_task(task, limits=True, margin=0.0, raise_on_fail=False)
    assert "margin of 0 rad" in rep.message


def test_start_violates_position_limit(tmp_path):
    # q_guess (-0.9, 1.8) projects to an elbow of about 1.78 rad; an upper limit of 1.5 refuses the start
    task = wall_task(planar_urdf(tmp_path, upper=(3.0, 1.5)), ik="newton")
    with pytest.raises(LimitError) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    assert "joint 'j2'" in msg and "t = 0 s" in msg and "margin 0.02" in msg and "start" in msg


def test_velocity_limit(tmp_path):
    task = wall_task(planar_urdf(tmp_path, velocity=(0.5, 10.0)), z1d="0.3*sin(3*t)")  # |q1'| up to 0.76 rad/s
    with pytest.raises(LimitError) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    assert "joint 'j1'" in msg and "velocity limit" in msg and "rad/s" in msg and "limit 0.5 rad/s" in msg


def test_effort_limit_of_the_nominal_torque(tmp_path):
    # pressing 10 + 2 sin 2t N on the wall takes up to 10.7 N m at the elbow; a limit of 8 N m is refused
    task = wall_task(planar_urdf(tmp_path, effort=(100.0, 8.0)))
    with pytest.raises(LimitError) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    assert "joint 'j2'" in msg and "effort limit" in msg and "limit 8 N m" in msg and "nominal torque" in msg
    # with a lighter force the same arm passes
    assert check_task(wall_task(planar_urdf(tmp_path, effort=(100.0, 8.0)), lamd="2"), limits=True).ok


# --------------------------------------------------------------------------- between two samples
def test_nan_between_two_coarse_samples(tmp_path):
    """A coordinate that is NaN only for |y - a| < 1e-3, a between the coarse samples t = 0 and 0.05 s."""
    a = 0.3 * math.sin(0.025)
    d = {"name": "nanwall", "robot": {"name": "planar", "n": 2}, "frame": "tip",
         "constraint": [{"type": "plane", "point": [1.2, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
         "coordinate": [{"type": "expression", "expression": f"y + 1e-9*sqrt((y - {a!r})**2 - 1e-6)"}],
         "reference": {"z1d": ["0.3*sin(t)"], "lamd": ["10"]},
         "initial": {"q_guess": [-0.9, 1.8]}}
    task = load_task(d)
    assert check_task(task).ok  # 101 samples miss it
    with pytest.raises((SingularityError, ConvergenceError)) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    t = float(msg.split("t = ")[1].split(" s")[0])
    assert 0.0 < t <= 0.03, msg


def test_singularity_between_two_coarse_samples():
    """y_d = 1.6 sin t on the wall x = 1.2 touches the stretched arm at t = pi/2 only: det S does not change
    sign there, and pi/2 falls between the coarse samples 1.56 and 1.59 s of a 3 s task."""
    d = {"name": "touch", "robot": {"name": "planar", "n": 2}, "frame": "tip",
         "constraint": [{"type": "plane", "point": [1.2, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
         "coordinate": [{"type": "position", "axis": "y"}],
         "reference": {"z1d": ["1.6*sin(t)"], "lamd": ["10"]},
         "initial": {"q_guess": [-0.9, 1.8]}, "simulation": {"duration": 3.0}}
    task = load_task(d)
    assert check_task(task).ok
    with pytest.raises(SingularityError) as info:
        check_task(task, limits=True)
    msg = str(info.value)
    assert "singular" in msg
    t = float(msg.split("near t = ")[1].split(" s")[0])
    assert abs(t - math.pi / 2) < 2e-3, msg


# --------------------------------------------------------------------------- the start without guessing
def test_z1_task_starts_from_task_coordinates():
    task = load_task(Z1)
    assert task.spec.q_guess is None and task.spec.ik == "limits"
    nt = NumericTask(task)
    q = start_configuration(nt)
    lo, hi = task.robot.position_limits()
    assert np.all(q > lo + 0.02) and np.all(q < hi - 0.02)
    s = np.array(nt.s(q)).ravel()
    assert np.allclose(s, np.concatenate([nt.references(0.0)[0], [0.0]]), atol=1e-10)
    assert check_task(task, nt=nt, limits=True).ok


def test_newton_start_outside_limits_refused_auto_falls_back():
    """A hand-found Z1 guess on the other elbow branch violates joint limits: 'newton' refuses, 'auto' replaces it."""
    base = load_task(Z1).spec
    q_ok = start_configuration(NumericTask(load_task(Z1)))
    bad_guess = list(q_ok)
    bad_guess[2] = -bad_guess[2]  # joint3 in [-2.88, 0]: the mirrored elbow
    from hybridgen.spec.task import load_spec
    import tomllib
    with open(Z1, "rb") as fh:
        data = tomllib.load(fh)
    data["initial"] = {"q_guess": bad_guess, "ik": "newton"}
    task = load_task(data)
    rep = check_task(task, limits=True, raise_on_fail=False)
    assert not rep.ok and "start configuration" in rep.message and "position limits" in rep.message, rep.message
    assert "joint 'joint4'" in rep.message and "t = 0 s" in rep.message  # the wrist follows the mirrored elbow
    data["initial"]["ik"] = "auto"
    task = load_task(data)
    rep = check_task(task, limits=True, raise_on_fail=False)
    assert rep.ok, rep.message
    assert base.name == task.name


def test_panda_without_q_guess():
    import tomllib
    from hybridgen.spec.task import find_task
    with open(find_task("panda_plane"), "rb") as fh:
        data = tomllib.load(fh)
    data["initial"].pop("q_guess")
    task = load_task(data)
    nt = NumericTask(task)
    q0, qdot0 = initial_state(nt)
    lo, hi = task.robot.position_limits()
    assert np.all(q0 > lo) and np.all(q0 < hi)
    assert check_task(task, nt=nt, limits=True).ok


def test_initial_z1_start_pose():
    import tomllib
    with open(Z1, "rb") as fh:
        data = tomllib.load(fh)
    data["initial"] = {"z1": [0.395, -0.005, 0.3420201433, 0.0, 0.0]}
    task = load_task(data)
    nt = NumericTask(task)
    q0, _ = initial_state(nt)
    z1 = np.array(nt.s(q0)).ravel()[:task.nz]
    assert np.allclose(z1, data["initial"]["z1"], atol=1e-10)
    data["initial"]["z1_offset"] = [0.0] * 5
    with pytest.raises(TaskError) as info:
        load_task(data)
    assert info.value.key == "initial.z1"
    data["initial"] = {"ik": "sometimes"}
    with pytest.raises(TaskError) as info:
        load_task(data)
    assert info.value.key == "initial.ik"


def test_cli_check_refuses_limits(tmp_path, capsys):
    urdf = planar_urdf(tmp_path, effort=(100.0, 8.0))
    text = f"""name = "limwall"
frame = "tool"
[robot]
urdf = "{os.path.basename(urdf)}"
[[constraint]]
type = "plane"
point = [1.2, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
[[coordinate]]
type = "position"
axis = "y"
[reference]
z1d = ["0.3*sin(t)"]
lamd = ["10 + 2*sin(2*t)"]
[initial]
q_guess = [-0.9, 1.8]
"""
    path = tmp_path / "limwall.toml"
    path.write_text(text, encoding="utf-8")
    assert cli.main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "effort limit" in err and "joint 'j2'" in err and len(err.strip().splitlines()) == 1
    assert cli.main(["check", Z1]) == 0
