"""Shared test helpers: random admissible states and an independent Pinocchio KKT solve."""

from functools import lru_cache

import numpy as np
import pinocchio as pin

from hybridgen.symbolic.consistency import NumericTask, project
from hybridgen.symbolic.task import load_task


@lru_cache(maxsize=None)
def numeric_task(name):
    return NumericTask(load_task(name))


def admissible_states(nt, rng, count):
    """Random states on the manifold near the desired trajectory with admissible velocities."""
    task = nt.task
    out = []
    q = task.q_guess
    for _ in range(count):
        t = rng.uniform(0, task.settings.duration)
        z1d = nt.references(t)[0]
        q = project(nt, z1d + 0.02 * rng.normal(size=task.nz), q)
        Q1 = np.array(nt.Q1(q))
        qdot = Q1 @ rng.normal(size=task.nz)
        out.append((t, q, qdot))
    return out


def pin_dynamics(robot, q, qdot):
    """D(q) and c(q, qdot) computed by Pinocchio, in hybridgen's joint order."""
    m, d = robot.model, robot.model.createData()
    pq, pv = robot.pin_q(q), robot.pin_v(qdot)
    idx = [m.joints[j.index].idx_v for j in robot.joints]
    M = pin.crba(m, d, pq)
    M = np.triu(M) + np.triu(M, 1).T
    return M[np.ix_(idx, idx)], pin.nle(m, d, pq, pv)[idx]


def kkt(D, c, J, Jdq, u):
    """Constrained forward dynamics [D -J^T; J 0][qddot; lam] = [u - c; -Jdot qdot]."""
    n, m = D.shape[0], J.shape[0]
    K = np.block([[D, -J.T], [J, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([u - c, -Jdq]))
    return sol[:n], sol[n:]


def wall_slip(q, qdot):
    """planar2_wall's tool point: Pinocchio's translational Jacobian ``Jp`` (3 x n) and the slip
    velocity ``v_t = v - n (n . v)`` along its wall (normal ``n = -x``)."""
    task = load_task("planar2_wall")
    model = task.robot.model
    data = model.createData()
    Jp = pin.computeFrameJacobian(model, data, q, model.getFrameId(task.frame),
                                  pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    normal = np.array([-1.0, 0.0, 0.0])
    v = Jp @ qdot
    return Jp, v - normal * (normal @ v)
