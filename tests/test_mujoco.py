"""MuJoCo as an independent plant (hybridgen.mujoco): the MJCF's dynamics and geometry against
Pinocchio and the task, unsupported constraints refused, and closed loops against the rigid plant."""

import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")

import hybridgen.runtime as rt  # noqa: E402
from hybridgen.errors import ConstraintError, HybridgenError  # noqa: E402
from hybridgen.mujoco.layout import joint_addresses, mass_matrix, model_joints, model_surfaces  # noqa: E402
from hybridgen.mujoco.mjcf import MujocoConstraintError, build_mjcf, load_model  # noqa: E402
from hybridgen.mujoco.plant import simulate_mujoco  # noqa: E402
from hybridgen.symbolic.constraint import FrameKinematics  # noqa: E402
from hybridgen.symbolic.robot import EXAMPLE_ROBOTS, Robot, planar_arm  # noqa: E402
from hybridgen.symbolic.task import load_task  # noqa: E402
from conftest import ROOT  # noqa: E402

MIXED_URDF = """<robot name="mixed">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.5"/><origin xyz="0.1 0.02 0.3"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="{izz}"/></inertial></link>
  <link name="l2"><inertial><mass value="0.7"/><origin xyz="0 0.1 0.05"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <link name="l3"><inertial><mass value="0.4"/><origin xyz="0.05 0 0"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/></inertial></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0.3 0.4 0.866"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5" rpy="0.3 0.1 -0.2"/>
    <axis xyz="1 1 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/><origin xyz="0.2 0 0.1"/>
    <axis xyz="0 1 0"/></joint>
  <joint name="jt" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.1 0 0"/></joint>
</robot>"""

ROBOTS = sorted(EXAMPLE_ROBOTS) + ["planar3", "mixed"]


def make_robot(name, tmp_path):
    if name == "planar3":
        return planar_arm(3, lengths=[0.8, 0.6, 0.4], masses=[1.5, 1.0, 0.5])
    if name == "mixed":  # unaligned revolute, unaligned prismatic, continuous
        path = tmp_path / "mixed.urdf"
        path.write_text(MIXED_URDF.format(izz=0.015))
        return Robot.from_urdf(str(path))
    return Robot.from_example(name)


# ----------------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("name", ROBOTS)
def test_mjcf_dynamics_equal_pinocchio(name, tmp_path, rng):
    robot = make_robot(name, tmp_path)
    m = load_model(build_mjcf(robot, contacts=False))
    assert m.nv == robot.nq and m.nq == robot.nq  # one angle per continuous joint
    d = mujoco.MjData(m)
    qa, va = joint_addresses(m, robot.joint_names)
    pm, pd = robot.model, robot.model.createData()
    idx = [pm.joints[j.index].idx_v for j in robot.joints]
    worst = 0.0
    for _ in range(20):
        q, v = robot.random_q(rng), rng.normal(size=robot.nq)
        d.qpos[qa], d.qvel[va] = q, v
        mujoco.mj_forward(m, d)
        M = mass_matrix(m, d)[np.ix_(va, va)]
        pq, pv = robot.pin_q(q), robot.pin_v(v)
        Mp = pin.crba(pm, pd, pq)
        Mp = (np.triu(Mp) + np.triu(Mp, 1).T)[np.ix_(idx, idx)]
        bp = pin.nonLinearEffects(pm, pd, pq, pv)[idx]
        worst = max(worst, np.abs(M - Mp).max(), np.abs(d.qfrc_bias[va] - bp).max())
    assert worst < 1e-10, (name, worst)


def test_unphysical_inertia_is_refused(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(MIXED_URDF.format(izz=0.01))  # principal moments violate A + B >= C
    # refused by the Robot itself or, for a model that bypasses that check, by build_mjcf
    with pytest.raises(HybridgenError, match=r"'j1'.*(A \+ B >= C|triangle inequality)"):
        build_mjcf(Robot.from_urdf(str(path)))


def test_mjcf_keeps_no_meshes_and_pinocchio_gravity():
    robot = Robot.from_example("panda")
    xml = build_mjcf(robot)
    assert "mesh" not in xml and ".dae" not in xml and ".stl" not in xml
    m = load_model(xml)
    assert np.array_equal(m.opt.gravity, robot.model.gravity.linear)
    assert np.all(m.dof_armature == 0) and np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
    assert not np.any(m.jnt_limited)


# ----------------------------------------------------------------------------- geometry
def _F_function(task):
    q = ca.SX.sym("q", task.n)
    return ca.Function("F", [q], [task.F(FrameKinematics(task.robot, q, task.frame))])


def _check_distance(task, q0, rng, *, pkg=None, scale=0.01, count=30, tool_radius=0.005):
    """max |F(gap) - F(q)| over random configurations near q0 (F from the task; and the package's)."""
    m = load_model(build_mjcf(task, tool_radius=tool_radius))
    d = mujoco.MjData(m)
    qa, _ = joint_addresses(m, model_joints(m))
    surf = model_surfaces(m)
    F = _F_function(task)
    worst, seen = 0.0, []
    for _ in range(count):
        q = q0 + scale * rng.normal(size=task.n)
        d.qpos[qa] = q
        mujoco.mj_kinematics(m, d)
        gap = np.array([mujoco.mj_geomDistance(m, d, s.geom, s.tool_geom, 10.0, None) for s in surf])
        Fq = np.array(F(q)).ravel()
        if pkg is not None:
            Fq_pkg = pkg.coordinates(q, np.zeros(task.n))[2]
            assert np.allclose(Fq_pkg, Fq, atol=1e-12)
        worst = max(worst, np.abs(np.array([s.F(g) for s, g in zip(surf, gap)]) - Fq).max())
        if surf[0].kind == "plane":
            assert np.allclose(gap, Fq, atol=1e-12)  # a plane's distance is F itself
        seen.append(Fq)
    seen = np.abs(np.array(seen))
    assert seen.max() > 1e-3 and seen.min() < 2e-2  # near the surface, both sides sampled below
    return worst


@pytest.mark.parametrize("name", ["planar2_wall", "planar3_circle", "ur5_table", "panda_plane"])
def test_distance_is_F_on_shipped_tasks(name, rng):
    pkg = rt.load(f"generated/{name}")
    task = load_task(name)
    assert _check_distance(task, pkg.q0, rng, pkg=pkg) < 1e-12


def _spatial_task(kind, rng, robot="ur5"):
    """A task on a spatial arm whose surface (sphere or tilted cylinder) passes near the tool at q0."""
    r = Robot.from_example(robot)
    q0 = np.array([0.3, -1.2, 1.6, -1.9, -1.5, 0.4])
    m, d = r.model, r.model.createData()
    pin.framesForwardKinematics(m, d, r.pin_q(q0))
    p = d.oMf[r.frame_id(r.tool_frame)].translation.copy()
    R = 0.25
    axis = np.array([0.2, -0.5, 0.84])
    axis /= np.linalg.norm(axis)
    u = rng.normal(size=3)
    if kind == "cylinder":
        u -= np.dot(u, axis) * axis
    u /= np.linalg.norm(u)
    c = p - (R + 0.002) * u
    part = {"type": kind, "radius": R}
    part.update({"center": c.tolist()} if kind == "sphere" else {"point": c.tolist(), "axis": axis.tolist()})
    data = {"name": f"ur5_{kind}", "frame": r.tool_frame, "robot": {"name": robot}, "constraint": [part],
            "coordinate": [{"type": "joint", "joint": k} for k in range(5)],
            "reference": {"z1d": ["0"] * 5, "lamd": ["5"]}}
    return load_task(data), q0


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
def test_distance_is_F_on_spatial_sphere_and_cylinder(kind, rng):
    task, q0 = _spatial_task(kind, rng)
    assert _check_distance(task, q0, rng, scale=0.01) < 1e-12


def test_tool_radius_is_accounted_for(rng):
    task = load_task("planar3_circle")
    pkg = rt.load("generated/planar3_circle")
    for r in (0.001, 0.02):
        assert _check_distance(task, pkg.q0, rng, tool_radius=r, count=10) < 1e-12


# ----------------------------------------------------------------------------- refusals
def _wall(constraint):
    return {"name": "wall_x", "frame": "tip", "robot": {"name": "planar", "n": 2},
            "constraint": [constraint], "coordinate": [{"type": "position", "axis": "y"}],
            "reference": {"z1d": ["0"], "lamd": ["5"]}, "initial": {"q_guess": [-0.9, 1.8]}}


def test_expression_constraint_is_refused():
    task = load_task(_wall({"type": "expression", "expressions": ["1.2 - x"]}))
    with pytest.raises(MujocoConstraintError) as exc:
        build_mjcf(task)
    msg = str(exc.value)
    assert isinstance(exc.value, ConstraintError) and isinstance(exc.value, HybridgenError)
    assert "constraint[0]" in msg and "'expression'" in msg and "plane, sphere and cylinder" in msg


def test_non_contact_and_inside_constraints_are_refused():
    with pytest.raises(MujocoConstraintError, match=r"constraint\[1\] \(type = 'axis'\).*plane, sphere and cylinder"):
        build_mjcf(load_task("ur5_table_normal"))
    inside = load_task(_wall({"type": "sphere", "center": [0.5, 0.5, 0.0], "radius": 2.0, "inside": True}))
    with pytest.raises(MujocoConstraintError, match="inside"):
        build_mjcf(inside)


# ----------------------------------------------------------------------------- closed loop
STIFF = (0.002, 1.0)  # solref: 2 ms time constant, critically damped


@pytest.fixture(scope="module")
def wall():
    pkg = rt.load("generated/planar2_wall")
    return pkg, load_task("planar2_wall"), pkg.simulate("vsc", 3.0)


def test_closed_loop_frictionless_matches_rigid_plant(wall):
    pkg, task, rigid = wall
    assert rigid.success
    xml = build_mjcf(task, friction=0.0, solref=STIFF)
    # the rigid plant feeds the exact velocity: so does MuJoCo here (velocity="instantaneous"); the
    # default, the period-average velocity (the encoder difference), is held below
    for sampling in ("average", "instantaneous"):
        res = simulate_mujoco(pkg, xml, "vsc", 3.0, sampling=sampling, velocity="instantaneous")
        assert res.success, res.message
        assert res.steps == 3000 and res.plant == "mujoco"
        assert all(np.all(np.isfinite(v)) for v in res.arrays.values())
        mr, mm = rigid.metrics, res.metrics
        # The stiff contact lets the tool sink by a few micrometres (|F| ~ 4 um) where the rigid
        # plant has none; that compliance is the only modelling difference, so the trajectories
        # agree to ~20 um and the motion RMS (rigid 4.6 um, MuJoCo 6.8 um) within a factor 3,
        # the force RMS (both 0.10 N: the VSC's chattering) within 10 %.
        assert mm["max_F"] < 2e-5 and np.abs(res.gap).max() < 2e-5
        assert np.abs(res.z1 - rigid.z1).max() < 1e-4
        assert mm["rms_motion"] < 3 * mr["rms_motion"] + 1e-6, (mm, mr)
        assert mm["rms_force"] < 1.1 * mr["rms_force"] + 0.01, (mm, mr)
        # F logged is the package's F(q); the gap is MuJoCo's: equal for a plane
        assert np.allclose(res.F, res.gap, atol=1e-12)
    # the period-average velocity lags the state by half a period: the same trajectory to 0.1 mm, the
    # motion RMS within 10x the rigid plant's (VSC's boundary layer sees the lag), the force within 10 %
    res = simulate_mujoco(pkg, xml, "vsc", 3.0)
    assert res.success and res.provenance["velocity_sampling"] == "average"
    assert np.abs(res.z1 - rigid.z1).max() < 1e-4
    assert res.metrics["rms_motion"] < 10 * rigid.metrics["rms_motion"] + 1e-6
    assert res.metrics["rms_force"] < 1.1 * rigid.metrics["rms_force"] + 0.01


def test_closed_loop_with_friction_period_average(wall):
    pkg, task, rigid = wall
    res = simulate_mujoco(pkg, build_mjcf(task, friction=0.3, solref=STIFF), "vsc", 3.0)
    assert res.success, res.message
    after = res.t >= 1.0
    # MuJoCo's instantaneous contact force flickers while the tool slides with friction
    # (about half the substeps read zero); the period average is fed to the law
    assert np.mean(res.lam_inst[after] == 0) > 0.2
    assert np.allclose(res.lam_meas[1:], res.lam[:-1])
    m = res.metrics
    # friction (0.3 x ~10 N along the wall) is an unmodelled disturbance: tracking degrades from
    # micrometres to ~0.5 mm RMS, still a hundredth of the 5 cm initial error; the force is right on
    # average (measured |mean error| 0.01 N) and within 1 N averaged over 50 ms windows
    assert m["rms_motion"] < 3e-3 and np.abs(res.e[after]).max() < 1e-2
    assert m["max_F"] < 1e-3
    err = (res.lam - res.lamd)[after, 0]
    assert abs(err.mean()) < 0.5
    windows = err[: err.size // 50 * 50].reshape(-1, 50).mean(axis=1)
    assert np.abs(windows).max() < 1.0, np.abs(windows).max()


def test_friction_override_equals_built_friction(wall):
    pkg, task, _ = wall
    built = simulate_mujoco(pkg, build_mjcf(task, friction=0.3, solref=STIFF), "ctc", 0.3)
    model = load_model(build_mjcf(task, friction=0.0, solref=STIFF))
    over = simulate_mujoco(pkg, model, "ctc", 0.3, friction=0.3)
    assert built.success and over.success
    assert np.array_equal(built.q, over.q) and np.array_equal(built.lam, over.lam)
    assert model.pair_dim[0] == 1  # the caller's model is not changed


def test_mismatched_model_is_refused(wall):
    pkg, _, _ = wall
    other = build_mjcf(load_task("planar3_circle"))
    with pytest.raises(HybridgenError, match="joints"):
        simulate_mujoco(pkg, other, "vsc", 0.01)
    with pytest.raises(HybridgenError, match="sampling"):
        simulate_mujoco(pkg, build_mjcf(load_task("planar2_wall")), "vsc", 0.01, sampling="peak")


def test_plant_runs_without_casadi_and_pinocchio(tmp_path):
    # the MJCF is built once (with Pinocchio); the closed loop then needs only numpy, mujoco and the runtime
    xml = tmp_path / "wall.xml"
    xml.write_text(build_mjcf(load_task("planar2_wall"), friction=0.3))
    for name in ("casadi", "pinocchio"):
        (tmp_path / f"{name}.py").write_text(f"raise ImportError('{name} is not installed on this box')\n")
    code = ("import hybridgen.runtime as rt; from hybridgen.mujoco.plant import simulate_mujoco; "
            "pkg = rt.load('generated/planar2_wall'); "
            f"r = simulate_mujoco(pkg, {str(xml)!r}, 'vsc', 0.2); assert r.success, r.message; print(r.steps)")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.strip() == "200", out.stderr
