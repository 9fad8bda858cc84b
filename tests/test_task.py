"""Task files, references, consistent initial states, constraint / coordinate primitives, robot loading.

Constraint and coordinate expressions are held against numpy computations on Pinocchio's
frame placements (``pin.framesForwardKinematics``), which is an independent oracle for the
symbolic kinematics of :mod:`hybridgen.dynamics`.
"""

import math
import os

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hybridgen.errors import UnsupportedJointError

from hybridgen import cli
from hybridgen.symbolic.constraint import (CONSTRAINTS, AxisAlignment, Cylinder, Expression, FrameKinematics, Line, Plane,
                                  Point, Sphere, Stack, make_constraint, orthonormal_complement)
from hybridgen.symbolic.consistency import NumericTask, check_task, initial_state, project
from hybridgen.symbolic.coordinates import (COORDINATES, CylinderCoordinate, ExpressionCoordinate, JointCoordinate,
                                   Orientation, Position, SphereAngle, make_coordinate)
from hybridgen.errors import ConstraintError
from hybridgen.symbolic.robot import EXAMPLE_ROBOTS, Robot, example_robots_dir, load_robot, planar_arm
from hybridgen.spec.task import task_names
from hybridgen.symbolic.task import Task, load_task
from conftest import relerr

TASKS = task_names()
N_SAMPLES = 8  # random configurations per primitive


@pytest.fixture(scope="module")
def tasks():
    return {name: load_task(name) for name in TASKS}


@pytest.fixture(scope="module")
def numeric(tasks):
    return {name: NumericTask(t) for name, t in tasks.items()}


# --------------------------------------------------------------------------- shipped tasks
def test_shipped_tasks_exist():
    assert {"planar2_wall", "planar3_circle", "ur5_table", "ur5_table_normal", "panda_plane"} <= set(TASKS)


@pytest.mark.parametrize("name", TASKS)
def test_shipped_task_dimensions(name, tasks):
    task = tasks[name]
    assert isinstance(task, Task)
    assert task.name == name
    assert task.source.endswith(f"{name}.toml")
    assert task.n == task.robot.nq == len(task.robot.joint_names)
    assert task.m == sum(p.m for p in task.constraint.parts) >= 1
    assert task.nz == task.n - task.m == sum(c.size for c in task.coordinates) == len(task.coordinates)
    assert len(task.z1d) == task.nz and len(task.lamd) == task.m
    assert task.q_guess.shape == (task.n,) and task.z1_offset.shape == (task.nz,)
    g = task.gains
    assert g.K1.shape == g.K2.shape == g.Ks1.shape == g.phi1.shape == (task.nz,)
    assert g.K3.shape == g.Ks2.shape == g.phi2.shape == (task.m,)
    assert g.As1.shape == (task.nz, task.nz) and g.As2.shape == (task.m, task.m)
    task.robot.frame_id(task.frame)  # exists
    # the symbolic pieces have the announced sizes
    q = ca.SX.sym("q", task.n)
    kin = FrameKinematics(task.robot, q, task.frame)
    assert task.F(kin).shape == (task.m, 1)
    assert task.s1(kin).shape == (task.nz, 1)
    t = ca.SX.sym("t")
    z, zd, zdd, lam, lamd = task.references(t)
    assert z.shape == zd.shape == zdd.shape == (task.nz, 1)
    assert lam.shape == lamd.shape == (task.m, 1)


@pytest.mark.parametrize("name", TASKS)
def test_shipped_task_passes_check(name, tasks, numeric):
    task = tasks[name]
    rep = check_task(task, nt=numeric[name], samples=41)
    assert rep.ok, rep.message
    assert rep.message.startswith("J full rank")
    assert np.all(rep.rank_J == task.m) and np.all(rep.rank_S == task.n)
    assert np.all(np.isfinite(rep.cond_S)) and rep.cond_S.max() < 1e8
    assert rep.times[0] == 0.0 and rep.times[-1] == pytest.approx(task.settings.duration)
    # the sampled configurations are on the manifold and on the trajectory
    nt = numeric[name]
    for t, q in zip(rep.times[::10], rep.q[::10]):
        z1d = nt.references(float(t))[0]
        assert np.allclose(np.array(nt.s(q)).ravel(), np.concatenate([z1d, np.zeros(task.m)]), atol=1e-10)
    assert "OK" in rep.summary()


@pytest.mark.parametrize("name", TASKS)
def test_cli_check_shipped(name, capsys):
    assert cli.main(["check", name, "--samples", "21"]) == 0
    out, err = capsys.readouterr()
    assert f"task {name}" in out and "OK" in out
    assert err == ""


def test_cli_check_by_path(capsys, tasks):
    assert cli.main(["check", tasks["planar2_wall"].source, "--samples", "11"]) == 0
    assert "OK" in capsys.readouterr().out


def test_cli_tasks(capsys):
    assert cli.main(["tasks"]) == 0
    out = capsys.readouterr().out
    for name in TASKS:
        assert name in out
    assert "n=2 m=1" in out


def test_load_task_from_dict_equals_file(tasks):
    import tomllib
    with open(tasks["planar2_wall"].source, "rb") as fh:
        data = tomllib.load(fh)
    t = load_task(data)
    ref = tasks["planar2_wall"]
    assert (t.name, t.n, t.m, t.frame, t.z1d, t.lamd) == (ref.name, ref.n, ref.m, ref.frame, ref.z1d, ref.lamd)
    assert np.array_equal(t.q_guess, ref.q_guess) and t.settings == ref.settings
    assert t.source == "" and ref.source != ""


def test_task_defaults():
    """Optional sections fall back to documented defaults."""
    d = {"robot": {"name": "planar", "n": 2}, "frame": "tip",
         "constraint": {"type": "plane", "point": [1.2, 0, 0], "normal": [-1, 0, 0]},
         "coordinate": {"type": "position", "axis": "y"},
         "reference": {"z1d": ["0.1*t"], "lamd": ["5"]}}
    t = load_task(d)
    assert t.name == "task" and t.z1d == ["0.1*t"] and t.lamd == ["5"]
    assert t.spec is not None and t.spec.constraints[0].type == "plane" and t.spec.nz == 1
    assert np.array_equal(t.q_guess, [0.0, 0.0]) and np.array_equal(t.z1_offset, [0.0])
    assert t.settings.period == 1e-3 and t.settings.ctc_feedforward == "measured"
    assert t.settings.duration == 5.0 and t.settings.substeps == "auto" and t.settings.integrator == "rk4"
    assert t.gains.K1.tolist() == [20.0] and t.gains.As1.tolist() == [[-30.0]]


def test_settings_parsed():
    t = load_task({"robot": {"name": "planar", "n": 2},
                   "constraint": {"type": "plane", "point": [1.2, 0, 0], "normal": [-1, 0, 0]},
                   "coordinate": {"type": "position", "axis": "y"},
                   "reference": {"z1d": ["0"], "lamd": ["1"]},
                   "control": {"period": 2e-3, "ctc_feedforward": "desired"},
                   "simulation": {"duration": 2, "substeps": 4, "baumgarte_alpha": 0, "plant": "standard-mismatch",
                                  "vsc_start": "off"}})
    s = t.settings
    assert (s.period, s.ctc_feedforward, s.duration, s.substeps, s.baumgarte_alpha, s.plant, s.vsc_start) == \
        (2e-3, "desired", 2.0, 4, 0.0, "standard-mismatch", "off")
    assert isinstance(s.duration, float) and isinstance(s.substeps, int)


# --------------------------------------------------------------------------- references
def test_references_planar2_wall(tasks, numeric):
    task, nt = tasks["planar2_wall"], numeric["planar2_wall"]
    tsym = ca.SX.sym("t")
    f = ca.Function("refs", [tsym], list(task.references(tsym)))
    for t in (0.0, 0.3, 1.0, 2.5, -1.7, 4.9):
        analytic = [0.3 * math.sin(t), 0.3 * math.cos(t), -0.3 * math.sin(t),
                    10 + 2 * math.sin(2 * t), 4 * math.cos(2 * t)]
        for got, want in zip(f(t), analytic):
            assert float(got) == pytest.approx(want, abs=1e-14)
        for got, want in zip(nt.references(t), analytic):
            assert got.shape == (1,) and got[0] == pytest.approx(want, abs=1e-14)


def test_references_ur5_table(numeric):
    nt = numeric["ur5_table"]
    for t in (0.0, 0.7, 3.1):
        z, zd, zdd, lam, lamd = nt.references(t)
        assert relerr(z, [0.5 + 0.1 * math.cos(t), 0.1 + 0.1 * math.sin(t), 0, 0, -math.pi / 2]) < 1e-14
        assert relerr(zd, [-0.1 * math.sin(t), 0.1 * math.cos(t), 0, 0, 0]) < 1e-14
        assert relerr(zdd, [-0.1 * math.cos(t), -0.1 * math.sin(t), 0, 0, 0]) < 1e-14
        assert relerr(lam, [20 + 5 * math.sin(t)]) < 1e-14 and relerr(lamd, [5 * math.cos(t)]) < 1e-14


@pytest.mark.parametrize("name", TASKS)
def test_reference_derivatives_match_finite_differences(name, numeric):
    nt = numeric[name]
    h = 1e-5
    for t in (0.4, 2.2):
        z, zd, zdd, lam, lamd = nt.references(t)
        zp, zdp, _, lp, _ = nt.references(t + h)
        zm, zdm, _, lm, _ = nt.references(t - h)
        assert relerr(zd, (zp - zm) / (2 * h)) < 1e-8
        assert relerr(zdd, (zdp - zdm) / (2 * h)) < 1e-8
        assert relerr(lamd, (lp - lm) / (2 * h)) < 1e-8


# --------------------------------------------------------------------------- initial state
@pytest.mark.parametrize("name", TASKS)
def test_initial_state(name, tasks, numeric):
    task, nt = tasks[name], numeric[name]
    q0, qdot0 = initial_state(nt)
    z1d, z1d_dot = nt.references(0.0)[:2]
    target = np.concatenate([z1d + task.z1_offset, np.zeros(task.m)])
    assert np.max(np.abs(np.array(nt.s(q0)).ravel() - target)) < 1e-10
    J = np.array(nt.J(q0))
    S1 = np.array(nt.S(q0))[:task.nz]
    assert np.max(np.abs(J @ qdot0)) < 1e-10
    assert np.max(np.abs(S1 @ qdot0 - z1d_dot)) < 1e-10
    # without offset: on the trajectory itself
    q0b, _ = initial_state(nt, offset=np.zeros(task.nz))
    assert np.max(np.abs(np.array(nt.s(q0b)).ravel() - np.concatenate([z1d, np.zeros(task.m)]))) < 1e-10


def test_initial_state_later_time(tasks, numeric):
    task, nt = tasks["planar2_wall"], numeric["planar2_wall"]
    q0, qdot0 = initial_state(nt, t0=1.0, offset=[0.0])
    assert np.array(nt.s(q0)).ravel() == pytest.approx([0.3 * math.sin(1.0), 0.0], abs=1e-10)
    # the tip velocity is along the wall (vertical) with dy/dt = 0.3 cos(1)
    S = np.array(nt.S(q0))
    assert S @ qdot0 == pytest.approx([0.3 * math.cos(1.0), 0.0], abs=1e-10)
    # planar2: tip x = cos q1 + cos(q1 + q2) = 1.2 (the elbow configuration of q_guess is kept)
    assert math.cos(q0[0]) + math.cos(q0[0] + q0[1]) == pytest.approx(1.2, abs=1e-10)
    assert np.sign(q0[1]) == np.sign(task.q_guess[1])


def test_project_returns_guess_on_manifold(numeric):
    nt = numeric["planar2_wall"]
    q = project(nt, [0.2], [-0.9, 1.8])
    assert project(nt, [0.2], q) == pytest.approx(q, abs=0)


# --------------------------------------------------------------------------- primitives vs pinocchio
@pytest.fixture(scope="module")
def ur5():
    robot = Robot.from_example("ur5")
    q = ca.SX.sym("q", robot.nq)
    kin = FrameKinematics(robot, q, "tool0")
    data = robot.model.createData()

    def placement(qq, frame="tool0"):
        pin.framesForwardKinematics(robot.model, data, robot.pin_q(qq))
        M = data.oMf[robot.frame_id(frame)]
        return np.array(M.rotation), np.array(M.translation)

    def func(expr):
        return ca.Function("f", [q], [expr])

    return robot, kin, placement, func


def _configs(robot, rng):
    return [robot.random_q(rng) for _ in range(N_SAMPLES)]


def _val(f, qq):
    return np.array(f(qq), dtype=float).ravel()


def _check_constraint(ur5, rng, constraint, oracle, frame="tool0"):
    robot, kin, placement, func = ur5
    e = constraint.expr(kin)
    assert e.shape == (constraint.m, 1)
    f = func(e)
    for qq in _configs(robot, rng):
        R, p = placement(qq, frame)
        assert relerr(_val(f, qq), oracle(R, p)) < 1e-10


def test_plane_constraint(ur5, rng):
    n = np.array([0.3, -0.4, 1.2])
    n /= np.linalg.norm(n)
    p0 = np.array([0.1, 0.2, 0.25])
    _check_constraint(ur5, rng, Plane(point=list(p0), normal=[0.3, -0.4, 1.2]), lambda R, p: [n @ (p - p0)])


def test_plane_constraint_other_frame(ur5, rng):
    c = Plane(point=[0.0, 0.0, 0.3], normal=[0.0, 0.0, 1.0], frame="wrist_2_link")
    _check_constraint(ur5, rng, c, lambda R, p: [p[2] - 0.3], frame="wrist_2_link")


@pytest.mark.parametrize("inside", [False, True])
def test_sphere_constraint(ur5, rng, inside):
    c0, r = np.array([0.4, -0.1, 0.3]), 0.35
    sign = -1.0 if inside else 1.0
    _check_constraint(ur5, rng, Sphere(center=list(c0), radius=r, inside=inside),
                      lambda R, p: [sign * (np.sum((p - c0) ** 2) - r ** 2) / (2 * r)])


@pytest.mark.parametrize("inside", [False, True])
def test_cylinder_constraint(ur5, rng, inside):
    c0, a, r = np.array([0.4, 0.0, 0.0]), np.array([1.0, 1.0, 0.5]), 0.2
    a = a / np.linalg.norm(a)
    sign = -1.0 if inside else 1.0

    def oracle(R, p):
        d = p - c0
        dist = np.linalg.norm(d - (d @ a) * a)  # distance to the axis
        return [sign * (dist ** 2 - r ** 2) / (2 * r)]

    _check_constraint(ur5, rng, Cylinder(point=list(c0), axis=[1.0, 1.0, 0.5], radius=r, inside=inside), oracle)


def test_line_constraint(ur5, rng):
    p0, d = np.array([0.2, 0.1, 0.3]), np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    c = Line(point=list(p0), direction=[0.0, 2.0, 2.0])
    assert c.m == 2
    robot, kin, placement, func = ur5
    f = func(c.expr(kin))
    for qq in _configs(robot, rng):
        _, p = placement(qq)
        F = _val(f, qq)
        w = p - p0
        perp = w - (w @ d) * d
        # F holds the components of the offset from the line in an orthonormal basis of d's complement
        assert np.linalg.norm(F) == pytest.approx(np.linalg.norm(perp), abs=1e-10)
        e1, e2 = orthonormal_complement(d)
        assert relerr(F, [e1 @ w, e2 @ w]) < 1e-10
    # the basis of the complement is orthonormal and right-handed with d
    e1, e2 = orthonormal_complement(d)
    assert np.allclose(np.column_stack([e1, e2, d]).T @ np.column_stack([e1, e2, d]), np.eye(3))
    assert np.allclose(np.cross(e1, e2), d)


def test_point_constraint(ur5, rng):
    p0 = np.array([0.3, -0.2, 0.4])
    c = Point(point=list(p0))
    assert c.m == 3
    _check_constraint(ur5, rng, c, lambda R, p: p - p0)


def test_axis_alignment_constraint(ur5, rng):
    a = np.array([0.0, 0.0, 1.0])
    dirn = np.array([0.0, 0.0, -1.0])
    c = AxisAlignment(axis=list(a), direction=list(dirn))
    assert c.m == 2
    robot, kin, placement, func = ur5
    f = func(c.expr(kin))
    e1, e2 = orthonormal_complement(dirn)
    for qq in _configs(robot, rng):
        R, _ = placement(qq)
        aw = R @ a
        F = _val(f, qq)
        assert relerr(F, [e1 @ aw, e2 @ aw]) < 1e-10
        # |F| = sin of the angle between the tool axis and the direction
        assert np.linalg.norm(F) == pytest.approx(np.linalg.norm(np.cross(aw, dirn)), abs=1e-10)
    # F = 0 when the tool z axis points down: q = (0, -pi/2, pi/2, -pi/2, -pi/2, 0) for the UR5
    qdown = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
    R, _ = placement(qdown)
    assert np.allclose(R @ a, dirn, atol=1e-9)
    assert np.allclose(_val(f, qdown), 0.0, atol=1e-9)


def test_expression_constraint(ur5, rng):
    c = Expression(expressions=["x*y - z + r22", "q0 + q[5] + atan2(r10, r00)"])
    assert c.m == 2
    assert Expression(expressions="x").m == 1
    robot, kin, placement, func = ur5
    f = func(c.expr(kin))
    for qq in _configs(robot, rng):
        R, p = placement(qq)
        want = [p[0] * p[1] - p[2] + R[2, 2], qq[0] + qq[5] + math.atan2(R[1, 0], R[0, 0])]
        assert relerr(_val(f, qq), want) < 1e-10


def test_expression_constraint_must_be_scalar(ur5):
    robot, kin, placement, func = ur5
    with pytest.raises(ConstraintError, match="must be scalar"):
        Expression(expressions=["p"]).expr(kin)
    with pytest.raises(ConstraintError, match="at least one"):
        Expression(expressions=[])


def test_stack_constraint(ur5, rng):
    p0 = np.array([0.0, 0.0, 0.25])
    c0 = np.array([0.5, 0.1, 0.3])
    parts = [Plane(point=list(p0), normal=[0, 0, 1]), Sphere(center=list(c0), radius=0.5),
             AxisAlignment(axis=[0, 0, 1], direction=[0, 0, -1])]
    s = Stack(parts=parts)
    assert s.m == 4 and s.describe() == "plane + sphere + axisalignment"
    e1, e2 = orthonormal_complement(np.array([0.0, 0.0, -1.0]))
    _check_constraint(ur5, rng, s, lambda R, p: [p[2] - 0.25, (np.sum((p - c0) ** 2) - 0.25) / 1.0,
                                                 e1 @ R[:, 2], e2 @ R[:, 2]])
    with pytest.raises(ConstraintError):
        Stack(parts=[])


def test_make_constraint_registry():
    assert set(CONSTRAINTS) == {"plane", "sphere", "cylinder", "line", "point", "axis", "expression"}
    assert isinstance(make_constraint("axis", axis=[1, 0, 0]), AxisAlignment)
    with pytest.raises(ConstraintError, match="allowed keys"):
        make_constraint("sphere", centre=[0, 0, 0])


class _PointKin:
    """A fake kinematics whose placement is a free symbol (gradient w.r.t. the position)."""

    def __init__(self):
        self.p = ca.SX.sym("p", 3)
        self.R = ca.SX.sym("R", 3, 3)

    def placement(self, frame=None):
        return self.R, self.p


def _gradient(constraint):
    k = _PointKin()
    e = constraint.expr(k)
    return ca.Function("g", [k.p], [e, ca.jacobian(e, k.p)])


def _unit_vectors(rng, k):
    v = rng.normal(size=(k, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_plane_gradient_unit(rng):
    n = np.array([1.0, 2.0, -2.0]) / 3.0
    p0 = np.array([0.1, -0.3, 0.2])
    g = _gradient(Plane(point=list(p0), normal=[1.0, 2.0, -2.0]))
    for u in _unit_vectors(rng, 5):
        p = p0 + np.cross(n, u)  # on the plane
        F, G = (np.array(x).ravel() for x in g(p))
        assert abs(F[0]) < 1e-12
        assert np.allclose(G, n, atol=1e-12)  # unit normal towards the free side


@pytest.mark.parametrize("inside", [False, True])
def test_sphere_gradient_unit(rng, inside):
    c0, r = np.array([0.4, -0.1, 0.3]), 0.35
    g = _gradient(Sphere(center=list(c0), radius=r, inside=inside))
    for u in _unit_vectors(rng, 5):
        F, G = (np.array(x).ravel() for x in g(c0 + r * u))
        assert abs(F[0]) < 1e-12
        assert np.linalg.norm(G) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(G, -u if inside else u, atol=1e-12)  # points to the free side
    # off the surface the constraint is the signed distance to first order
    F = np.array(g(c0 + (r + 1e-4) * np.array([0, 0, 1.0]))[0]).item()
    assert F == pytest.approx(-1e-4 if inside else 1e-4, rel=1e-3)


@pytest.mark.parametrize("inside", [False, True])
def test_cylinder_gradient_unit(rng, inside):
    c0, r = np.array([1.4, 0.0, 0.0]), 0.3
    a = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    g = _gradient(Cylinder(point=list(c0), axis=[0.0, 1.0, 1.0], radius=r, inside=inside))
    for u in _unit_vectors(rng, 5):
        radial = u - (u @ a) * a
        radial /= np.linalg.norm(radial)
        p = c0 + 0.7 * (u @ a) * a + r * radial
        F, G = (np.array(x).ravel() for x in g(p))
        assert abs(F[0]) < 1e-12
        assert np.linalg.norm(G) == pytest.approx(1.0, abs=1e-12)
        assert np.allclose(G, -radial if inside else radial, atol=1e-12)
        assert abs(G @ a) < 1e-12  # no component along the axis


# --------------------------------------------------------------------------- coordinates vs pinocchio
def _check_coordinate(ur5, rng, coord, oracle, frame="tool0"):
    robot, kin, placement, func = ur5
    e = coord.expr(kin)
    assert e.shape == (1, 1)
    f = func(e)
    for qq in _configs(robot, rng):
        R, p = placement(qq, frame)
        assert relerr(_val(f, qq), [oracle(R, p, qq)]) < 1e-10


@pytest.mark.parametrize("axis, d", [("x", [1, 0, 0]), ("y", [0, 1, 0]), ("z", [0, 0, 1]),
                                     ([1.0, -1.0, 2.0], np.array([1.0, -1.0, 2.0]) / math.sqrt(6))])
def test_position_coordinate(ur5, rng, axis, d):
    o = np.array([0.1, 0.2, -0.3])
    _check_coordinate(ur5, rng, Position(axis=axis, origin=list(o)), lambda R, p, q: np.dot(d, p - o))


def test_position_coordinate_other_frame(ur5, rng):
    _check_coordinate(ur5, rng, Position(axis="z", frame="forearm_link"), lambda R, p, q: p[2],
                      frame="forearm_link")


def test_orientation_coordinates(ur5, rng):
    robot, kin, placement, func = ur5
    f = func(ca.vertcat(*[Orientation(angle=a).expr(kin) for a in ("roll", "pitch", "yaw")]))
    for qq in _configs(robot, rng):
        R, _ = placement(qq)
        rpy = _val(f, qq)
        assert relerr(rpy, pin.rpy.matrixToRpy(R)) < 1e-10
        # Z-Y-X convention: R = Rz(yaw) Ry(pitch) Rx(roll)
        roll, pitch, yaw = rpy
        Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        Ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
        Rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
        assert np.allclose(Rz @ Ry @ Rx, R, atol=1e-10)
        assert -math.pi / 2 <= pitch <= math.pi / 2


@pytest.mark.parametrize("angle", ["azimuth", "elevation"])
def test_sphere_angle_coordinate(ur5, rng, angle):
    c0 = np.array([0.3, 0.1, 0.2])

    def oracle(R, p, q):
        d = p - c0
        return math.atan2(d[1], d[0]) if angle == "azimuth" else math.asin(d[2] / np.linalg.norm(d))

    _check_coordinate(ur5, rng, SphereAngle(center=list(c0), angle=angle), oracle)


def test_sphere_angles_reconstruct_direction(ur5, rng):
    robot, kin, placement, func = ur5
    c0 = np.array([0.3, 0.1, 0.2])
    f = func(ca.vertcat(SphereAngle(center=list(c0), angle="azimuth").expr(kin),
                        SphereAngle(center=list(c0), angle="elevation").expr(kin)))
    for qq in _configs(robot, rng):
        _, p = placement(qq)
        az, el = _val(f, qq)
        d = p - c0
        u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        assert np.allclose(u * np.linalg.norm(d), d, atol=1e-10)


@pytest.mark.parametrize("reference", [None, [-1.0, 0.0, 0.0], [0.0, 0.3, 1.0]])
def test_cylinder_coordinates(ur5, rng, reference):
    """angle and height reconstruct the position: p = c + h a + rho (cos th e1 + sin th e2)."""
    c0 = np.array([0.4, -0.2, 0.1])
    a = np.array([0.2, 0.1, 1.0])
    a /= np.linalg.norm(a)
    ref = np.array([1.0, 0.0, 0.0]) if reference is None else np.asarray(reference, dtype=float)
    e1 = ref - (ref @ a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    kw = {} if reference is None else {"reference": reference}
    robot, kin, placement, func = ur5
    f = func(ca.vertcat(CylinderCoordinate(point=list(c0), axis=list(a), which="angle", **kw).expr(kin),
                        CylinderCoordinate(point=list(c0), axis=list(a), which="height", **kw).expr(kin)))
    for qq in _configs(robot, rng):
        _, p = placement(qq)
        th, h = _val(f, qq)
        d = p - c0
        assert h == pytest.approx(d @ a, abs=1e-10)
        rho = np.linalg.norm(d - (d @ a) * a)
        assert np.allclose(c0 + h * a + rho * (math.cos(th) * e1 + math.sin(th) * e2), p, atol=1e-10)
        assert -math.pi <= th <= math.pi


def test_cylinder_coordinate_default_reference_near_x_axis():
    c = CylinderCoordinate(axis=[1.0, 0.0, 0.0])
    assert np.allclose(c.basis[0], [0.0, 1.0, 0.0]) and np.allclose(c.basis[1], [0.0, 0.0, 1.0])
    with pytest.raises(ConstraintError, match="parallel"):
        CylinderCoordinate(axis=[0, 0, 1], reference=[0, 0, 2])
    with pytest.raises(ConstraintError, match="'angle' or 'height'"):
        CylinderCoordinate(which="radius")


@pytest.mark.parametrize("joint, k", [("elbow_joint", 2), (4, 4), ("shoulder_pan_joint", 0)])
def test_joint_coordinate(ur5, rng, joint, k):
    _check_coordinate(ur5, rng, JointCoordinate(joint=joint), lambda R, p, q: q[k])


def test_joint_coordinate_errors(ur5):
    robot, kin, placement, func = ur5
    with pytest.raises(ConstraintError, match="'knee'"):
        JointCoordinate(joint="knee").expr(kin)
    with pytest.raises(ConstraintError, match="out of range 0..5"):
        JointCoordinate(joint=6).expr(kin)


def test_expression_coordinate(ur5, rng):
    c = ExpressionCoordinate(expression="hypot(x, y) + 2*q1 - r22*p[2]")
    _check_coordinate(ur5, rng, c, lambda R, p, q: math.hypot(p[0], p[1]) + 2 * q[1] - R[2, 2] * p[2])
    robot, kin, placement, func = ur5
    with pytest.raises(ConstraintError, match="must be scalar"):
        ExpressionCoordinate(expression="[x, y]").expr(kin)


def test_make_coordinate_registry():
    assert set(COORDINATES) == {"position", "orientation", "sphere", "cylinder", "joint", "expression"}
    assert isinstance(make_coordinate("sphere", angle="elevation"), SphereAngle)
    with pytest.raises(ConstraintError, match="allowed keys"):
        make_coordinate("orientation", axis="x")
    with pytest.raises(ConstraintError, match="'roll', 'pitch' or 'yaw'"):
        make_coordinate("orientation", angle="spin")


def test_frame_kinematics_names(ur5, rng):
    robot, kin, placement, func = ur5
    names = kin.names()
    assert {"x", "y", "z", "p", "q", "r00", "r22", "q0", "q5"} <= set(names)
    assert "q6" not in names
    f = func(ca.vertcat(names["x"], names["y"], names["z"], names["r01"], names["r12"]))
    qq = robot.random_q(rng)
    R, p = placement(qq)
    assert relerr(_val(f, qq), [p[0], p[1], p[2], R[0, 1], R[1, 2]]) < 1e-10


# --------------------------------------------------------------------------- robot loading
@pytest.mark.parametrize("name", sorted(EXAMPLE_ROBOTS))
def test_example_robots_load(name):
    r = Robot.from_example(name)
    assert r.name == name
    assert r.nq == len(r.joints) >= 2
    assert all(j.kind in ("revolute", "prismatic") for j in r.joints)
    assert all(abs(np.linalg.norm(j.axis) - 1) < 1e-12 for j in r.joints)
    r.frame_id(r.tool_frame)
    assert r.model.nv == r.nq


def test_example_robot_sizes():
    sizes = {n: Robot.from_example(n).nq for n in ("ur3", "ur5", "ur10", "kinova", "xarm", "z1", "so_arm",
                                                    "double_pendulum", "tiago")}
    assert sizes == {"ur3": 6, "ur5": 6, "ur10": 6, "kinova": 6, "xarm": 7, "z1": 6, "so_arm": 5,
                     "double_pendulum": 2, "tiago": 7}
    assert Robot.from_example("tiago").joint_names == [f"arm_{i}_joint" for i in range(1, 8)]
    assert Robot.from_example("so101").name == "so_arm"  # alias
    kinova = Robot.from_example("kinova")
    assert sum(j.continuous for j in kinova.joints) == 3 and kinova.model.nq == 9


def test_panda_fingers_locked_by_default():
    r = Robot.from_example("panda")
    assert r.nq == 7
    assert r.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert r.tool_frame == "panda_hand_tcp"
    # the second finger mimics the first: refused unless locked
    with pytest.raises(UnsupportedJointError, match="panda_finger_joint2"):
        Robot.from_example("panda", lock=[])
    one = Robot.from_example("panda", lock=["panda_finger_joint2"])
    assert one.nq == 8 and "panda_finger_joint1" in one.joint_names


def _full_ur5_placement(q_full, frame="tool0"):
    full = Robot.from_example("ur5")
    data = full.model.createData()
    pin.framesForwardKinematics(full.model, data, full.pin_q(q_full))
    M = data.oMf[full.frame_id(frame)]
    return np.array(M.rotation), np.array(M.translation)


def _symbolic_placement(robot, qq, frame="tool0"):
    q = ca.SX.sym("q", robot.nq)
    R, p = robot.symbolic().frame_placement(frame, q)
    f = ca.Function("fk", [q], [R, p])
    R, p = f(qq)
    return np.array(R, dtype=float), np.array(p, dtype=float).ravel()


def _reduced_placement(robot, qq, frame="tool0"):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.pin_q(qq))
    M = data.oMf[robot.frame_id(frame)]
    return np.array(M.rotation), np.array(M.translation)


def test_joint_subset(rng):
    keep = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
    r = Robot.from_example("ur5", joints=keep)
    assert r.nq == 3 and r.joint_names == keep
    all_names = Robot.from_example("ur5").joint_names
    for _ in range(4):
        qq = r.random_q(rng)
        q_full = np.array([qq[keep.index(n)] if n in keep else 0.0 for n in all_names])
        R0, p0 = _full_ur5_placement(q_full)
        for R, p in (_reduced_placement(r, qq), _symbolic_placement(r, qq)):
            assert relerr(p, p0) < 1e-12 and relerr(R, R0) < 1e-12


def test_lock_at_value(rng):
    lock = {"elbow_joint": 0.7, "wrist_2_joint": -1.1}
    r = Robot.from_example("ur5", lock=lock)
    assert r.nq == 4 and "elbow_joint" not in r.joint_names and "wrist_2_joint" not in r.joint_names
    all_names = Robot.from_example("ur5").joint_names
    kept = r.joint_names
    for _ in range(4):
        qq = r.random_q(rng)
        q_full = np.array([lock[n] if n in lock else qq[kept.index(n)] for n in all_names])
        R0, p0 = _full_ur5_placement(q_full)
        for R, p in (_reduced_placement(r, qq), _symbolic_placement(r, qq)):
            assert relerr(p, p0) < 1e-12 and relerr(R, R0) < 1e-12
    # locked at 0 is not the same arm
    R0, p0 = _full_ur5_placement(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    Rz, pz = _reduced_placement(Robot.from_example("ur5", lock=["elbow_joint", "wrist_2_joint"]), np.zeros(4))
    assert relerr(pz, p0) < 1e-12 and relerr(_reduced_placement(r, np.zeros(4))[1], p0) > 1e-3


def test_lock_at_value_in_task_file():
    t = load_task({"robot": {"name": "ur5", "lock": {"elbow_joint": 1.5}}, "frame": "tool0",
                   "constraint": {"type": "plane", "point": [0, 0, 0.25]},
                   "coordinate": [{"type": "position", "axis": "x"}, {"type": "position", "axis": "y"},
                                  {"type": "joint", "joint": 2}, {"type": "joint", "joint": 3}],
                   "reference": {"z1d": ["0", "0", "0", "0"], "lamd": ["1"]}})
    assert t.n == 5 and "elbow_joint" not in t.robot.joint_names


def test_load_robot_specs(tmp_path):
    assert load_robot("ur5").name == "ur5"
    r = load_robot({"name": "planar", "n": 3, "lengths": [0.5, 0.4, 0.3], "gravity": 0.0})
    assert r.nq == 3 and r.tool_frame == "tip"
    q = ca.SX.sym("q", 3)
    _, p = r.symbolic().frame_placement("tip", q)
    assert np.allclose(np.array(ca.Function("p", [q], [p])([0, 0, 0])).ravel(), [1.2, 0, 0])
    assert load_robot(r) is r
    urdf = os.path.join(example_robots_dir(), EXAMPLE_ROBOTS["ur3"].urdf)
    r3 = load_robot(urdf)
    assert r3.nq == 6 and r3.name == "ur3_robot"


def test_planar_arm_tip():
    r = planar_arm(2, lengths=[1.0, 0.5])
    q = ca.SX.sym("q", 2)
    _, p = r.symbolic().frame_placement("tip", q)
    f = ca.Function("p", [q], [p])
    for q1, q2 in ((0.3, -0.4), (1.0, 2.0)):
        want = [math.cos(q1) + 0.5 * math.cos(q1 + q2), math.sin(q1) + 0.5 * math.sin(q1 + q2), 0.0]
        assert np.allclose(np.array(f([q1, q2])).ravel(), want, atol=1e-14)
