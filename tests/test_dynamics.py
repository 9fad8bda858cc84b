"""Symbolic kinematics/dynamics held against Pinocchio's numeric algorithms."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hybridgen.symbolic.robot import EXAMPLE_ROBOTS, Robot, planar_arm
from conftest import relerr

ROBOTS = sorted(EXAMPLE_ROBOTS) + ["planar2", "planar5"]


def make(name):
    if name.startswith("planar"):
        return planar_arm(int(name[6:]), lengths=np.linspace(1.0, 0.5, int(name[6:])))
    return Robot.from_example(name)


@pytest.mark.parametrize("name", ROBOTS)
def test_against_pinocchio(name, rng):
    r = make(name)
    sm = r.symbolic()
    n = r.nq
    q, v, a = (ca.SX.sym(s, n) for s in "qva")
    fr = r.tool_frame
    R, p = sm.frame_placement(fr, q)
    f = ca.Function("f", [q, v, a], [sm.rnea(q, v, a), sm.crba(q), sm.nle(q, v),
                                     sm.gravity_torque(q), R, p, sm.frame_jacobian(fr, q)])
    m, d = r.model, r.model.createData()
    fid = r.frame_id(fr)
    idx = [m.joints[j.index].idx_v for j in r.joints]
    for _ in range(50):
        qq, vv, aa = r.random_q(rng), rng.normal(size=n), rng.normal(size=n)
        out = [np.array(x) for x in f(qq, vv, aa)]
        pq, pv, pa = r.pin_q(qq), r.pin_v(vv), r.pin_v(aa)
        tau = pin.rnea(m, d, pq, pv, pa)
        M = pin.crba(m, d, pq)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nle(m, d, pq, pv)
        g = pin.computeGeneralizedGravity(m, d, pq)
        pin.computeJointJacobians(m, d, pq)
        pin.updateFramePlacements(m, d)
        Jf = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)
        refs = [tau[idx], M[np.ix_(idx, idx)], nle[idx], g[idx], d.oMf[fid].rotation,
                d.oMf[fid].translation, Jf[:, idx]]
        for o, ref, what in zip(out, refs, ["rnea", "crba", "nle", "gravity", "R", "p", "J"]):
            assert relerr(o.reshape(ref.shape), ref) < 1e-10, (name, what)


def test_continuous_joints_use_angles():
    r = Robot.from_example("double_pendulum")
    assert all(j.continuous for j in r.joints)
    pq = r.pin_q([0.3, -1.2])
    assert pq.shape == (4,) and np.allclose(pq, [np.cos(0.3), np.sin(0.3), np.cos(-1.2), np.sin(-1.2)])


def test_prismatic_and_unaligned_joints(tmp_path, rng):
    urdf = tmp_path / "mixed.urdf"
    urdf.write_text("""<robot name="mixed">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.5"/><origin xyz="0.1 0.02 0.3"/>
    <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.01"/></inertial></link>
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
</robot>""")
    r = Robot.from_urdf(str(urdf))
    assert [j.kind for j in r.joints] == ["revolute", "prismatic", "revolute"]
    assert r.joints[2].continuous
    sm = r.symbolic()
    q, v, a = (ca.SX.sym(s, 3) for s in "qva")
    f = ca.Function("f", [q, v, a], [sm.rnea(q, v, a), sm.crba(q), sm.frame_placement("tool", q)[1]])
    m, d = r.model, r.model.createData()
    for _ in range(20):
        qq, vv, aa = r.random_q(rng), rng.normal(size=3), rng.normal(size=3)
        tau, M, p = (np.array(x) for x in f(qq, vv, aa))
        pq = r.pin_q(qq)
        assert relerr(tau.ravel(), pin.rnea(m, d, pq, vv, aa)) < 1e-10
        Mp = pin.crba(m, d, pq)
        assert relerr(M, np.triu(Mp) + np.triu(Mp, 1).T) < 1e-10
        pin.framesForwardKinematics(m, d, pq)
        assert relerr(p.ravel(), d.oMf[m.getFrameId("tool")].translation) < 1e-10
