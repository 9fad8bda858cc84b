"""Issue 14.4: the structure-exploiting symbolic recursions, checked by operation counts and numerics.

No timing here (bench/run.py measures time): the scalar operation counts of the generated
kernels are deterministic, and each restructured piece is compared with the plain formula
it replaces at random states.
"""

import os

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hybridgen.codegen.pipeline import build_kernels
from hybridgen.symbolic.dynamics import BodyInertia
from hybridgen.symbolic.linalg import qr_solve, snap_rotation, tree_sum
from hybridgen.symbolic.projection import TaskModel
from hybridgen.symbolic.robot import EXAMPLE_ROBOTS, Robot, example_robots_dir
from hybridgen.symbolic.task import load_task
from conftest import load_bench

op_counts = load_bench("harness").op_counts

#: scalar flops (add/sub/neg, mul, div) of the CTC kernel before issue 14.4 (bench/README.md)
FLOPS_BEFORE = {"panda_plane": 2322, "ur5_table": 1636}


@pytest.fixture(scope="module")
def kernels():
    out = {}
    for name in FLOPS_BEFORE:
        task = load_task(name)
        ctx, _ = build_kernels(task)
        out[name] = {f.name()[len(name) + 6:]: f for f in ctx.functions}
    return out


@pytest.mark.parametrize("name", list(FLOPS_BEFORE))
def test_ctc_kernel_has_a_fifth_fewer_flops(name, kernels):
    ops = op_counts(kernels[name]["ctc"])
    assert ops["flops"] <= 0.8 * FLOPS_BEFORE[name], ops
    # the transcendental calls are those of the task: one sin/cos pair per joint, one atan2
    assert ops["sin/cos"] == 2 * load_task(name).n and ops["atan2"] == 1, ops


def test_frame_drift_equals_automatic_differentiation():
    """frame_motion's closed-form drift (sum_k (w_{k-1} + w_k) x J_k qd_k) == d(J qd)/dq qd."""
    for name in ("panda_plane", "ur5_table", "planar3_circle"):
        task = load_task(name)
        chain, ad = TaskModel(task), TaskModel(task, derivatives="ad")
        f = ca.Function("f", [chain.q, chain.qdot], [chain.Jdot_qdot, chain.S1dot_qdot, chain.z1_dot, chain.S])
        g = ca.Function("g", [ad.q, ad.qdot], [ad.Jdot_qdot, ad.S1dot_qdot, ad.z1_dot, ad.S])
        rng = np.random.default_rng(3)
        for _ in range(20):
            q, qd = rng.normal(size=task.n), rng.normal(size=task.n)
            for a, b in zip(f(q, qd), g(q, qd)):
                a, b = np.array(a), np.array(b)
                assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b))), name


def test_bias_force_equals_spatial_form():
    """BodyInertia.bias_force(w, aw, acl) == I a + v x* (I v) with acl = av + w x v."""
    rng = np.random.default_rng(1)
    c = rng.normal(size=3)
    Ic = rng.normal(size=(3, 3))
    Y = BodyInertia.from_com(1.7, c, Ic @ Ic.T + np.eye(3))
    w, v, aw, av = (ca.DM(rng.normal(size=3)) for _ in range(4))
    n, f = Y.bias_force(w, aw, av + ca.cross(w, v))
    n1, f1 = Y.times(aw, av)
    n2, f2 = Y.times(w, v)
    n_ref = n1 + ca.cross(w, n2) + ca.cross(v, f2)
    f_ref = f1 + ca.cross(w, f2)
    assert np.allclose(np.array(ca.evalf(n)), np.array(ca.evalf(n_ref)), rtol=1e-13, atol=1e-13)
    assert np.allclose(np.array(ca.evalf(f)), np.array(ca.evalf(f_ref)), rtol=1e-13, atol=1e-13)


def test_qr_solve_eliminates_constant_rows():
    """A row e_j^T of S is eliminated first: same solution, rcond of the QR with column j last."""
    rng = np.random.default_rng(2)
    n, j = 6, 2
    A = ca.SX.sym("A", n, n)
    S = ca.vertcat(A[:3, :], ca.DM(np.eye(n)[j:j + 1, :]), A[4:, :])
    b = ca.SX.sym("b", n, 2)
    X, rc = qr_solve(S, b, return_rcond=True)
    Xd, _ = qr_solve(A, b, return_rcond=True)            # no constant row: plain Householder
    f = ca.Function("f", [A, b], [X, rc, S])
    dense = ca.Function("d", [A, b], [Xd])
    ops, ops_dense = op_counts(f), op_counts(dense)
    assert ops["flops"] < 0.75 * ops_dense["flops"]
    for _ in range(10):
        An, bn = rng.normal(size=(n, n)), rng.normal(size=(n, 2))
        x, r, Sn = (np.array(v) for v in f(An, bn))
        assert np.allclose(Sn @ x, bn, rtol=1e-12, atol=1e-12)
        perm = [k for k in range(n) if k != j] + [j]
        d = np.abs(np.diag(np.linalg.qr(Sn[:, perm])[1]))
        assert np.isclose(r.item(), d.min() / d.max(), rtol=1e-10)


def test_householder_solve_matches_numpy_and_its_rcond():
    """The latency-shaped Householder QR (pairwise sums, reciprocals) == numpy's solve; rcond from numpy's R."""
    rng = np.random.default_rng(4)
    for n in (1, 2, 5, 6, 7):
        A, b = ca.SX.sym("A", n, n), ca.SX.sym("b", n, 2)
        X, rc = qr_solve(A, b, return_rcond=True)
        f = ca.Function("f", [A, b], [X, rc])
        for _ in range(10):
            An, bn = rng.normal(size=(n, n)), rng.normal(size=(n, 2))
            x, r = (np.array(v) for v in f(An, bn))
            assert np.allclose(x, np.linalg.solve(An, bn), rtol=1e-10, atol=1e-10), n
            d = np.abs(np.diag(np.linalg.qr(An)[1]))
            assert np.isclose(r.item(), d.min() / d.max(), rtol=1e-10), n


def test_tree_sum_is_the_sum_with_logarithmic_depth():
    x = ca.SX.sym("x", 9)
    s = tree_sum([x[i] for i in range(9)] + [ca.SX(0)])
    f = ca.Function("f", [x], [s])
    v = np.arange(1.0, 10.0)
    assert float(f(v)) == v.sum()
    assert op_counts(f)["add/sub"] == 8                    # the structural zero is dropped
    depth, longest = {}, 0                                 # longest chain of additions (work slots are reused)
    for k in range(f.n_instructions()):
        out = f.instruction_output(k)
        if f.instruction_id(k) == ca.OP_ADD:
            depth[out[0]] = 1 + max(depth.get(i, 0) for i in f.instruction_input(k))
            longest = max(longest, depth[out[0]])
        elif out:
            depth[out[0]] = 0
    assert longest == 4                                    # ceil(log2 9), not 8
    assert float(ca.evalf(tree_sum([]))) == 0.0


def test_snap_rotation_cleans_rounded_quarter_turns_and_keeps_real_tilts():
    """The UR5's rpy 1.57079632679 becomes an exact quarter turn; a 1e-5 rad tilt keeps its entries."""
    quarter = pin.rpy.rpyToMatrix(0.0, 1.57079632679, 0.0)
    assert 1e-12 < abs(quarter[0, 0]) < 1e-9
    exact = snap_rotation(quarter)
    assert np.array_equal(exact, np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    tilt = pin.rpy.rpyToMatrix(2e-5, 0.0, 0.3)               # cos(2e-5) is within 1e-9 of 1, sin is not
    kept = snap_rotation(tilt)
    assert np.array_equal(kept, tilt)
    assert np.abs(kept.T @ kept - np.eye(3)).max() < 1e-15


def test_the_robot_model_is_the_snapped_urdf_and_the_ur5_tool_column_is_sparse():
    """Robot keeps the snapped Pinocchio model (within 1e-11 of the URDF), and with it the UR5's S has
    the structure of the arm: the last joint turns the tool about its own z axis, so the column of S
    of that joint is zero except in the yaw row (solved last, outside the QR)."""
    robot = Robot.from_example("ur5")
    raw = pin.buildModelFromUrdf(os.path.join(example_robots_dir(), EXAMPLE_ROBOTS["ur5"].urdf))
    for a, b in zip(robot.model.jointPlacements, raw.jointPlacements):
        assert np.abs(a.homogeneous - b.homogeneous).max() < 1e-11
    assert any(not np.array_equal(a.homogeneous, b.homogeneous)
               for a, b in zip(robot.model.jointPlacements, raw.jointPlacements))
    S = TaskModel(load_task("ur5_table")).S
    last = [i for i in range(S.shape[0]) if not S[i, S.shape[1] - 1].is_zero()]
    assert last == [4], last                                # rows x, y, r02, r12, yaw, F: yaw only
