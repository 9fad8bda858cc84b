"""Issue 24: armature and joint friction in the models, a user's MJCF as the plant, excitation, identification."""

import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import hybridgen.runtime as rt
from hybridgen.design.identify import (design_excitation, excitation_result, identify, load_log, regressor,
                                       rewrite_identified, run_excitation)
from hybridgen.errors import ArgumentError, TaskError
from hybridgen.symbolic.robot import Robot
from hybridgen.symbolic.task import load_task
from conftest import ROOT

PLANAR2 = """name = "p2id"
[robot]
name = "planar"
n = 2
lengths = [1.0, 1.0]
masses = [1.0, 1.0]
[[constraint]]
type = "plane"
point = [1.2, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
[[coordinate]]
type = "position"
axis = "y"
[reference]
z1d = ["0.3*sin(t)"]
lamd = ["10"]
[initial]
q_guess = [-0.9, 1.8]
"""


def _identified_ur5():
    return Robot.from_example("ur5").with_identified(armature=[0.05, 0.1, 0.15, 0.2, 0.25, 0.3], viscous=1.0,
                                                     coulomb=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5], coulomb_vel=0.1)


def test_armature_and_friction_model_matches_pinocchio(rng):
    # the symbolic D, c and inverse dynamics with armature and joint friction against Pinocchio (whose
    # Model.armature enters crba and rnea) with the friction added by hand
    r = _identified_ur5()
    sym = r.symbolic()
    q, v, a = (ca.SX.sym(x, r.nq) for x in "qva")
    f = ca.Function("f", [q, v, a], [sym.rnea(q, v, a), sym.crba(q), sym.nle(q, v)])
    model, data = r.model, r.model.createData()
    assert np.allclose(model.armature, r.armature)
    for _ in range(5):
        qq, vv, aa = r.random_q(rng), rng.normal(size=r.nq), rng.normal(size=r.nq)
        tau, D, c = (np.array(x) for x in f(qq, vv, aa))
        fr = r.viscous * vv + r.coulomb * np.tanh(vv / 0.1)
        Dp = pin.crba(model, data, qq)
        Dp = np.triu(Dp) + np.triu(Dp, 1).T
        assert np.allclose(D, Dp, atol=1e-12, rtol=0)
        assert np.allclose(np.diag(D) - np.diag(pin.crba(Robot.from_example("ur5").model,
                                                          pin.Data(Robot.from_example("ur5").model), qq)),
                           r.armature, atol=1e-12)
        assert np.allclose(tau.ravel(), pin.rnea(model, data, qq, vv, aa) + fr, atol=1e-11, rtol=0)
        assert np.allclose(c.ravel(), pin.nle(model, data, qq, vv) + fr, atol=1e-11, rtol=0)


def test_zero_identified_terms_leave_the_expressions_unchanged():
    r0, r1 = Robot.from_example("ur3"), Robot.from_example("ur3").with_identified(armature=0.0, viscous=0.0)
    q = ca.SX.sym("q", 6)
    assert str(r0.symbolic().crba(q)) == str(r1.symbolic().crba(q))


def test_task_file_identified_table(tmp_path):
    p = tmp_path / "p2id.toml"
    p.write_text(PLANAR2 + "[robot.identified]\narmature = [0.1, 0.2]\nviscous = 1.0\ncoulomb = [0.0, 0.3]\n")
    task = load_task(str(p))
    assert np.allclose(task.robot.armature, [0.1, 0.2]) and np.allclose(task.robot.viscous, 1.0)
    from hybridgen.symbolic.projection import TaskModel
    tm = TaskModel(task)
    Df = ca.Function("D", [tm.q], [tm.D])
    qq = np.array([-0.9, 1.8])
    D0 = pin.crba(load_task("planar2_wall").robot.model, load_task("planar2_wall").robot.model.createData(), qq)
    assert np.allclose(np.array(Df(qq)) - (np.triu(D0) + np.triu(D0, 1).T), np.diag([0.1, 0.2]), atol=1e-12)
    p.write_text(PLANAR2 + "[robot.identified]\narmature = [0.1, 0.2, 0.3]\n")
    with pytest.raises(TaskError, match=r"robot.identified.*armature must have 2 entries"):
        load_task(str(p))
    p.write_text(PLANAR2 + "[robot.identified]\nrotor = 1\n")
    with pytest.raises(TaskError, match=r"robot.identified.rotor: unknown key"):
        load_task(str(p))


def test_plant_armature_parameter_against_pinocchio():
    # the C plant with plant parameter armature, the tool clear of a compliant one-sided wall (free motion):
    # q'' = (D + diag(armature))^-1 (u - c - viscous q')
    pkg = rt.load(os.path.join(ROOT, "generated", "planar2_wall"))
    robot = load_task("planar2_wall").robot
    q, qd, u = np.array([1.2, 1.0]), np.array([0.5, -0.7]), np.array([3.0, -1.0])
    qdd, lam = pkg.plant(q, qd, u, {"contact_stiffness": 1e5, "armature": [0.2, 0.05], "viscous": [0.5, 0.5]})
    D = pin.crba(robot.model, robot.model.createData(), q)
    D = np.triu(D) + np.triu(D, 1).T + np.diag([0.2, 0.05])
    ref = np.linalg.solve(D, u - pin.nle(robot.model, robot.model.createData(), q, qd) - 0.5 * qd)
    assert np.allclose(lam, 0.0) and np.allclose(qdd, ref, rtol=1e-12, atol=1e-12)


def test_noiseless_nominal_identification_returns_the_model():
    task = load_task("planar2_wall")
    pkg = rt.load(os.path.join(ROOT, "generated", "planar2_wall"))
    ex = design_excitation(task, duration=2.5, period=1.25, ramp=0.4, dt=2e-4, candidates=6, refine=6)
    log = run_excitation(task, ex, pkg=pkg, plant="nominal", substeps=1)
    lg = {k: log.arrays[k] for k in ("t", "q", "qdot", "u", "lam")}
    lg["dt"] = ex.dt
    idn = identify(task.robot, [lg])
    pi0 = task.robot.inertial_parameters()
    scale = np.max(np.abs(pi0))
    assert np.max(np.abs(idn.inertial - pi0)) <= 1e-6 * scale
    assert max(idn.armature.max(), idn.viscous.max(), idn.coulomb.max()) <= 1e-6 * scale
    # the base parameters against the true parameters mapped onto the same base (least squares on the exact torques)
    from hybridgen.design.identify import base_columns, param_names, samples_from_logs
    Q, Qd, Qdd, _ = samples_from_logs(task.robot, [lg])
    W = regressor(task.robot, Q[::10], Qd[::10], Qdd[::10])
    base = base_columns(W)
    assert [param_names(task.robot)[c] for c in base] == [name for name, _, _ in idn.base]
    true = np.linalg.lstsq(W[:, base], W @ np.concatenate([pi0.reshape(-1), np.zeros(3 * task.n)]), rcond=None)[0]
    est = np.array([v for _, v, _ in idn.base])
    assert np.max(np.abs(est - true)) <= 1e-6 * np.max(np.abs(true))


def _write(path, **arrays):
    np.savez(path, **arrays)
    return str(path)


def test_bad_logs_refused(tmp_path):
    task = load_task("planar2_wall")
    ex = design_excitation(task, duration=3.0, period=1.5, ramp=0.5, candidates=4, refine=0)
    good = {k: excitation_result(task, ex).arrays[k] for k in ("t", "q", "qdot", "u")}
    n = task.n
    cases = {
        "too short": ({k: v[:50] for k, v in good.items()}, "too short"),
        "not exciting": (dict(good, q=np.tile(good["q"][:1], (len(good["t"]), 1)), qdot=0 * good["qdot"]),
                         "do not excite"),
        "nan": (dict(good, u=np.where(np.arange(len(good["t"]))[:, None] == 300, np.nan, good["u"])),
                "not finite.*row 300"),
        "joints": (dict(good, q=good["q"][:, :1], qdot=good["qdot"][:, :1], u=good["u"][:, :1]),
                   "1 joints, the task's robot has 2"),
    }
    for name, (arrays, msg) in cases.items():
        p = _write(tmp_path / f"{name}.npz", **arrays)
        with pytest.raises(ArgumentError, match=msg):
            identify(task.robot, [load_log(p, n)])
    # the command line: one line, exit 2
    p = _write(tmp_path / "short.npz", **cases["too short"][0])
    r = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), "identify", "planar2_wall", p],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "too short" in r.stderr


def test_excitation_respects_limits_and_clearance():
    from hybridgen.symbolic.manifold import NumericTask
    task = load_task("ur5_table")
    ex = design_excitation(task, duration=8.0, period=4.0, candidates=6, refine=4, samples=120)
    t = np.linspace(0, ex.duration, 4001)
    Q, Qd, Qdd = ex(t)
    r = task.robot
    lo, hi = r.position_limits()
    assert np.all(Q >= lo) and np.all(Q <= hi)
    assert np.all(np.abs(Qd) <= r.velocity_limits() * 0.8 * 1.01)
    res = excitation_result(task, ex)
    assert np.all(np.abs(res.u) <= r.effort_limits() * 0.8 * 1.01)
    F = np.array(NumericTask(task).s.map(len(t))(Q.T))[task.nz:]
    assert F.min() >= 0.05 * 0.95                      # clear of the table (sampled finer than the design)
    assert np.allclose(Qd[[0, -1]], 0, atol=1e-12) and np.allclose(Q[0], Q[-1])     # at rest at both ends
    # derivatives consistent with the positions
    assert np.allclose(np.gradient(Q, t, axis=0)[5:-5], Qd[5:-5], atol=1e-3)


def test_rewrite_identified_round_trip():
    import tomllib
    text = PLANAR2 + "[robot.identified]\narmature = [1.0, 2.0]\n\n[gains]\nK1 = 3\n"
    out = rewrite_identified(text, {"armature": [0.125, 0.25], "viscous": [1.0, 1.5]}, comment="test")
    data = tomllib.loads(out)
    assert data["robot"]["identified"] == {"armature": [0.125, 0.25], "viscous": [1.0, 1.5]}
    assert data["gains"] == {"K1": 3} and out.count("[robot.identified]") == 1


# ----------------------------------------------------------------------------- a user's MJCF
mujoco = pytest.importorskip("mujoco")


def test_user_mjcf_joint_map_kinematics_and_dynamics_report(tmp_path):
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.user import dynamics_report, user_scene
    task = load_task("planar3_circle")
    xml = build_mjcf(task.robot, armature=0.1, damping=1.0).replace('name="joint', 'name="arm_j')
    p = tmp_path / "arm.xml"
    p.write_text(xml)
    jm = {f"joint{i}": f"arm_j{i}" for i in (1, 2, 3)}
    scene = user_scene(task, str(p), joint_map=jm)
    assert scene.kinematics_error < 1e-9 and scene.mjcf_joints == ["arm_j1", "arm_j2", "arm_j3"]
    _, fig = dynamics_report(task, scene.model, scene.mjcf_joints, samples=10)
    assert np.allclose(fig["dM"], 0.1, rtol=1e-9)                  # armature: exactly the diagonal
    # against a controller that has identified the same terms: no difference
    ident = task.robot.with_identified(armature=0.1, viscous=1.0)
    import dataclasses
    _, fig = dynamics_report(dataclasses.replace(task, robot=ident), scene.model, scene.mjcf_joints, samples=10)
    assert fig["dM"].max() < 1e-9 and fig["dh"].max() < 1e-9
    # unmatched names: one line listing the MJCF's joints
    from hybridgen.errors import MujocoModelError
    with pytest.raises(MujocoModelError, match="no joint matches joint1.*arm_j1"):
        user_scene(task, str(p))


def test_user_mjcf_with_wrong_kinematics_refused(tmp_path):
    from hybridgen.errors import MujocoModelError
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.user import user_scene
    task = load_task("planar3_circle")
    xml = build_mjcf(task.robot)
    a = xml.index('<body name="joint2" pos="')
    b = xml.index('"', a + len('<body name="joint2" pos="'))
    wrong = xml[:a] + '<body name="joint2" pos="0.75 0 0' + xml[b:]     # link 1 shorter than the URDF's
    p = tmp_path / "wrong.xml"
    p.write_text(wrong)
    with pytest.raises(MujocoModelError, match=r"tool point is .* m from the controller model's"):
        user_scene(task, str(p))
    r = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), "simulate", "planar3_circle", "--mjcf",
                        str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "needs --plant mujoco" in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), "simulate", "planar3_circle", "--plant",
                        "mujoco", "--mjcf", str(p), "--build-dir", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("error:") == 1 and "tool point is" in r.stderr, r.stderr


def test_identified_model_laws_match_the_oracle(tmp_path):
    # a task with [robot.identified]: the generated laws (armature and friction compensated) against the
    # numpy + Pinocchio oracle (Model.armature, friction added by hand)
    from hybridgen import interface
    from hybridgen.codegen import generate
    from hybridgen.oracle.geometry import TaskGeometry
    from hybridgen.oracle.laws import ORACLE
    from hybridgen.symbolic.manifold import NumericTask
    from conftest import bare, relerr
    from helpers import admissible_states
    from test_oracle_laws import random_gains
    p = tmp_path / "p2id.toml"
    p.write_text(PLANAR2 + "[robot.identified]\narmature = [0.3, 0.1]\nviscous = [1.0, 0.5]\ncoulomb = [0.2, 0.4]\n")
    task = load_task(str(p))
    generate(task, str(tmp_path / "pkg"), laws=("ctc", "vsc", "rc", "osc"))
    pkg = rt.load(str(tmp_path / "pkg"))
    nt, oracle = NumericTask(task), TaskGeometry(task)
    rng = np.random.default_rng(5)
    for law in ("ctc", "vsc", "rc", "osc"):
        decl = interface.law(law)
        c_gains, gains = random_gains(decl, task.nz, task.m, rng)
        ctrl = pkg.controller(law, bare(pkg, **c_gains))
        for t, q, qdot in admissible_states(nt, rng, 4):
            ref = dict(pkg.references(t))
            lam = ref["lamd"] + rng.normal(size=task.m)
            ctrl.reset(q, qdot, lam, None)
            x = ORACLE[law][1](oracle, q=q, qdot=qdot, lam=lam, sigma0=None, **gains)
            out = ORACLE[law][0](oracle, q=q, qdot=qdot, lam=lam, x=x, dt=1e-3,
                                 **{f: ref[f] for f in ("z1d", "z1d_dot", "z1d_ddot", "lamd", "lamd_dot")}, **gains,
                                 **{k: c_gains[k] for k in interface.LAW_FRICTION_INPUTS})
            assert relerr(out["u"], ctrl.step(q, qdot, lam, ref, dt=1e-3)) < 1e-9, law


def test_excite_identify_write_on_a_users_mjcf(tmp_path):
    # the command line end to end: a user's MJCF with rotor inertia and damping (joints renamed), excite on it,
    # identify --write into a copy of the task; the task file then carries the plant's armature and damping
    import shutil
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.spec.task import find_task
    task_file = tmp_path / "planar3_circle.toml"
    shutil.copy(find_task("planar3_circle"), task_file)
    xml = tmp_path / "arm.xml"
    xml.write_text(build_mjcf(load_task("planar3_circle").robot, armature=0.05, damping=0.5)
                   .replace('name="joint', 'name="j'))
    cli = [sys.executable, os.path.join(ROOT, "cli.py")]
    log = tmp_path / "excite.npz"
    r = subprocess.run(cli + ["excite", str(task_file), "--plant", "mujoco", "--mjcf", str(xml), "--joint-map",
                              "joint1=j1,joint2=j2,joint3=j3", "--duration", "5", "--period", "2.5", "--out",
                              str(log)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "kinematics check" in r.stderr and "max|dM|" in r.stderr
    r = subprocess.run(cli + ["identify", str(task_file), str(log), "--write"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    robot = load_task(str(task_file)).robot
    assert np.allclose(robot.armature, 0.05, rtol=0.01) and np.allclose(robot.viscous, 0.5, rtol=0.01)
    assert np.all(robot.coulomb < 1e-3)


def test_identified_table_changes_the_reuse_hash(tmp_path):
    from hybridgen.codegen.reuse import source_hash
    from hybridgen.design.identify import write_identified
    p = tmp_path / "p2id.toml"
    p.write_text(PLANAR2)
    h0 = source_hash(str(p))
    write_identified(str(p), {"armature": [0.1, 0.1]})
    assert source_hash(str(p)) != h0 and np.allclose(load_task(str(p)).robot.armature, 0.1)


def test_user_mjcf_extra_joints_welded_and_actuators_bypassed(tmp_path):
    # a Panda MJCF with its finger joint and a position servo and a motor: the finger is welded at 0 (the task's
    # URDF locks it there), the actuators are gone, and the dynamics differ from the model by the armature only
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.user import dynamics_report, user_scene
    full = Robot.from_example("panda", lock=["panda_finger_joint2"])
    xml = build_mjcf(full, armature=0.1).replace(
        "</mujoco>", '<actuator><position joint="panda_joint1" kp="100"/><motor joint="panda_joint2"/></actuator>'
                     '\n</mujoco>')
    p = tmp_path / "panda.xml"
    p.write_text(xml)
    task = load_task("panda_plane")
    scene = user_scene(task, str(p))
    assert scene.removed_joints == ["panda_finger_joint1"] and scene.actuators == 2 and scene.model.nu == 0
    assert scene.model.nv == 7 and scene.kinematics_error < 1e-9
    _, fig = dynamics_report(task, scene.model, scene.mjcf_joints, samples=8)
    assert np.allclose(fig["dM"], 0.1, rtol=1e-9) and fig["dh"].max() < 1e-9


def test_identified_inertial_parameters_replace_the_bodies(rng):
    r0 = Robot.from_example("ur3")
    pi = r0.inertial_parameters()
    pi[:, :] *= 1.25                                       # every body 25 % heavier, same centre of mass
    r1 = r0.with_identified(inertial=pi.reshape(-1))
    assert np.allclose(r1.inertial_parameters(), pi)
    q = ca.SX.sym("q", 6)
    D0, D1 = (ca.Function("D", [q], [r.symbolic().crba(q)]) for r in (r0, r1))
    qq = r0.random_q(rng)
    assert np.allclose(np.array(D1(qq)), 1.25 * np.array(D0(qq)), rtol=1e-12, atol=1e-14)
    bad = pi.copy()
    bad[2, 0] = -1.0
    with pytest.raises(Exception, match="mass of the body of joint 'elbow_joint' must be positive"):
        r0.with_identified(inertial=bad.reshape(-1))
