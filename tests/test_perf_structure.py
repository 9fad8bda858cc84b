"""Issue 14.4: the structure-exploiting symbolic recursions, checked by operation counts and numerics.

No timing here (bench/run.py measures time): the scalar operation counts of the generated
kernels are deterministic, and each restructured piece is compared with the plain formula
it replaces at random states.
"""

import casadi as ca
import numpy as np
import pytest

from hybridgen.bench import op_counts
from hybridgen.codegen.pipeline import build_kernels
from hybridgen.symbolic.dynamics import BodyInertia
from hybridgen.symbolic.linalg import qr_solve
from hybridgen.symbolic.projection import TaskModel
from hybridgen.symbolic.task import load_task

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
