"""Projection operators and the decoupled dynamics (28), (29) at random admissible states."""

import numpy as np
import pinocchio as pin
import pytest

from hybridgen.symbolic.task import task_names
from conftest import relerr
from helpers import admissible_states, kkt, numeric_task, pin_dynamics

TASKS = task_names()
TOL = 1e-9


@pytest.fixture(scope="module")
def ops_cache():
    return {}


def ops_of(name, cache):
    if name not in cache:
        nt = numeric_task(name)
        cache[name] = (nt, nt.model.operators())
    return cache[name]


@pytest.mark.parametrize("name", TASKS)
def test_operator_identities(name, rng, ops_cache):
    nt, ops = ops_of(name, ops_cache)
    n, m, nz = nt.task.n, nt.task.m, nt.task.nz
    for t, q, qdot in admissible_states(nt, rng, 20):
        P, Pt, J, D, Q1, Q1inv, Q2, Q, Qinv, mq, A, S = (np.array(ops[k](q)) for k in
                                                         ("P", "Ptilde", "J", "D", "Q1", "Q1inv", "Q2", "Q",
                                                          "Qinv", "m", "A", "S"))
        assert np.max(np.abs(np.array(ops["F"](q)))) < 1e-10
        DinvJT = np.linalg.solve(D, J.T)
        assert relerr(P @ P, P) < TOL
        assert relerr(P @ qdot, qdot) < TOL
        assert np.max(np.abs(P @ DinvJT)) < TOL * max(1, np.abs(DinvJT).max())
        assert np.max(np.abs(J @ P)) < TOL * max(1, np.abs(J).max())
        assert relerr(P + Pt, np.eye(n)) < TOL
        assert relerr(Q1inv @ Q1, np.eye(nz)) < TOL
        assert relerr(Q @ Qinv, np.eye(n)) < TOL
        assert relerr(Qinv @ Q, np.eye(n)) < TOL
        assert relerr(Q1 @ Q1inv, P) < TOL
        assert relerr(Q2 @ J, Pt) < TOL
        assert relerr(A, J @ DinvJT) < TOL
        assert relerr(mq, np.eye(nz)) < TOL  # Q1 = first n - m columns of S^-1
        assert relerr(S @ Q, np.block([[np.eye(nz), S[:nz] @ Q2], [np.zeros((m, nz)), np.eye(m)]])) < TOL


@pytest.mark.parametrize("name", TASKS)
def test_decoupled_dynamics_match_pinocchio_kkt(name, rng, ops_cache):
    nt, ops = ops_of(name, ops_cache)
    robot = nt.task.robot
    for t, q, qdot in admissible_states(nt, rng, 20):
        u = rng.normal(scale=10.0, size=nt.task.n)
        D, c = pin_dynamics(robot, q, qdot)
        J = np.array(ops["J"](q))
        Jdq = np.array(ops["Jdot_qdot"](q, qdot)).ravel()
        qdd_ref, lam_ref = kkt(D, c, J, Jdq, u)
        S1 = np.array(ops["S1"](q))
        z1dd_ref = S1 @ qdd_ref + np.array(ops["S1dot_qdot"](q, qdot)).ravel()
        z1dd, lam, qddot, u1, u2 = (np.array(v).ravel() for v in ops["decoupled"](q, qdot, u))
        assert relerr(z1dd, z1dd_ref) < TOL, "(28)"
        assert relerr(lam, lam_ref) < TOL, "(29)"
        assert relerr(qddot, qdd_ref) < TOL


def test_plane_jacobian_matches_pinocchio_frame_jacobian(rng):
    nt = numeric_task("ur5_table")
    robot = nt.task.robot
    m, d = robot.model, robot.model.createData()
    fid = robot.frame_id("tool0")
    for t, q, qdot in admissible_states(nt, rng, 10):
        pin.computeJointJacobians(m, d, robot.pin_q(q))
        pin.updateFramePlacements(m, d)
        Jf = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        # plane normal +z: F = z - 0.25, J = e_z^T J_linear
        assert relerr(np.array(nt.J(q)).ravel(), Jf[2]) < 1e-12
        # Jdot qdot: the frame's classical acceleration along z at zero joint acceleration
        pq, pv = robot.pin_q(q), robot.pin_v(qdot)
        pin.forwardKinematics(m, d, pq, pv, np.zeros(m.nv))
        pin.updateFramePlacements(m, d)
        acc = pin.getFrameClassicalAcceleration(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        jdq = np.array(nt.model.operators()["Jdot_qdot"](q, qdot)).ravel()
        assert relerr(jdq, [acc.linear[2]]) < 1e-10


@pytest.mark.parametrize("name", TASKS)
def test_chain_rule_derivatives_equal_differentiating_the_kinematics(name, rng):
    """F, J, Jdot q', s1, S1, S1dot q': geometric chain rule (default) == AD through the forward kinematics."""
    import casadi as ca
    from hybridgen.symbolic.projection import TaskModel
    nt = numeric_task(name)
    A, B = TaskModel(nt.task, derivatives="ad"), TaskModel(nt.task, derivatives="chain")
    keys = ("F", "J", "Jdot_qdot", "s1", "S1", "S1dot_qdot")
    fa = ca.Function("a", [A.q, A.qdot], [getattr(A, k) for k in keys])
    fb = ca.Function("b", [B.q, B.qdot], [getattr(B, k) for k in keys])
    for _ in range(20):
        q = nt.task.q_guess + 0.3 * rng.normal(size=nt.task.n)  # also off the manifold
        qdot = rng.normal(size=nt.task.n)
        for k, x, y in zip(keys, fa(q, qdot), fb(q, qdot)):
            assert relerr(np.array(y), np.array(x)) < 1e-12, k
