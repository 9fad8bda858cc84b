"""The project's plant beyond the rigid model: compliant one-sided contact and surface friction.

Held to independent references: Pinocchio's mass matrix and frame Jacobian for the friction
torque, the Kelvin-Voigt law for the contact force, and MuJoCo as a second plant.
"""

import os

import numpy as np
import pinocchio as pin
import pytest

from conftest import ROOT
from helpers import wall_slip
from hybridgen.runtime import load
from hybridgen.symbolic.task import load_task

PKG = os.path.join(ROOT, "generated", "planar2_wall")


@pytest.fixture(scope="module")
def pkg():
    return load(PKG)


def _states(pkg, rng, n=20, spread=0.05):
    for _ in range(n):
        yield pkg.q0 + spread * rng.standard_normal(pkg.nq), 0.5 * rng.standard_normal(pkg.nq)


def test_compliant_contact_is_one_sided_kelvin_voigt(pkg):
    rng = np.random.default_rng(1)
    k, d = 2e4, 50.0
    pressed = free = 0
    for q, qdot in _states(pkg, rng):
        _, _, F = pkg.coordinates(q, qdot)
        Fdot = pkg.coordinates(q + 1e-7 * qdot, qdot)[2] - F
        Fdot /= 1e-7
        _, lam = pkg.plant(q, qdot, np.zeros(pkg.nq), dict(contact_stiffness=k, contact_damping=d))
        expect = max(0.0, -k * F[0] - d * Fdot[0]) if F[0] < 0 else 0.0
        assert lam[0] == pytest.approx(expect, rel=1e-6, abs=1e-6), (F, Fdot, lam)
        pressed += expect > 0
        free += F[0] > 0
    assert pressed and free           # both sides of the surface were exercised


def test_rigid_contact_pulls_compliant_contact_lets_go(pkg):
    q, qdot = pkg.q0, np.zeros(pkg.nq)
    task = load_task("planar2_wall")
    robot = task.robot
    fid = robot.model.getFrameId(task.frame)
    data = robot.model.createData()
    Jp = pin.computeFrameJacobian(robot.model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
    g = pin.computeGeneralizedGravity(robot.model, data, q)
    normal = np.array([-1.0, 0.0, 0.0])                      # the task's plane normal (free side)
    u = g + Jp.T @ (30.0 * normal)                           # hold the arm, pull the tool off the wall
    qddot_r, lam_r = pkg.plant(q, qdot, u)
    assert lam_r[0] < -20                                    # the rigid (two-sided) plant holds it on
    qddot_c, lam_c = pkg.plant(q, qdot, u, dict(contact_stiffness=1e5, contact_damping=100.0))
    assert lam_c[0] == 0.0                                   # one-sided: no pulling force
    assert normal @ (Jp @ qddot_c) > 1.0                     # the tool accelerates away from the surface


def test_surface_friction_matches_pinocchio_jacobian_transpose(pkg):
    task = load_task("planar2_wall")
    model = task.robot.model
    data = model.createData()
    mu, cv, eps, k = 0.3, 2.0, 1e-3, 5e4
    rng = np.random.default_rng(2)
    checked = 0
    for q, qdot in _states(pkg, rng):
        base = dict(contact_stiffness=k, contact_damping=10.0)
        qdd0, lam = pkg.plant(q, qdot, np.zeros(pkg.nq), base)
        qdd1, lam1 = pkg.plant(q, qdot, np.zeros(pkg.nq), dict(base, surface_mu=mu, surface_viscous=cv,
                                                                 surface_slip_vel=eps))
        assert np.allclose(lam1, lam)                        # friction does not change the normal force
        D = pin.crba(model, data, q)
        tau = D @ (qdd1 - qdd0)
        Jp, vt = wall_slip(q, qdot)
        f = -(mu * abs(lam[0]) * vt / np.sqrt(vt @ vt + eps ** 2) + cv * vt)
        assert np.allclose(tau, Jp.T @ f, atol=1e-8 * max(1.0, np.abs(tau).max())), (tau, Jp.T @ f)
        assert qdot @ tau <= 1e-12                           # friction dissipates
        checked += lam[0] > 0
    assert checked


def test_friction_free_defaults_leave_the_rigid_plant_unchanged(pkg):
    rng = np.random.default_rng(3)
    for q, qdot in _states(pkg, rng, n=5):
        u = rng.standard_normal(pkg.nq)
        a = pkg.plant(q, qdot, u)
        b = pkg.plant(q, qdot, u, dict(surface_mu=0.0, surface_viscous=0.0, contact_stiffness=0.0))
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_compliant_friction_scenario_shows_the_known_weakness_of_ctc(pkg):
    """Friction 0.3 on a stiff compliant wall: CTC drifts (cm), VSC keeps tracking (the issue's observation)."""
    ctc = pkg.simulate("ctc", 3.0, plant="compliant-friction", substeps=4)
    vsc = pkg.simulate("vsc", 3.0, plant="compliant-friction", substeps=4)
    assert ctc.success and vsc.success
    assert ctc.metrics["rms_motion"] > 5e-3 and vsc.metrics["rms_motion"] < 2e-3
    assert np.all(ctc.lam >= 0) and np.all(vsc.lam >= 0)     # one-sided


def test_compliant_plant_and_mujoco_agree_on_the_frictionless_closed_loop(pkg):
    """Two independent plants at the same contact stiffness: the VSC closed loop within a factor 2."""
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    task = load_task("planar2_wall")
    xml = build_mjcf(task, friction=0.0, solref=(0.002, 1.0))
    # pure sgn switching (no boundary layer): its force chattering, K3 K dt per sample, dominates the
    # force error on both plants, so the comparison is of the plants and not of sampling details
    gains = pkg.params(Ks1=2.0, Ks2=2.0, phi1=0.0, phi2=0.0)
    mj = simulate_mujoco(pkg, xml, "vsc", 3.0, params=gains, velocity="instantaneous")   # as the compliant plant
    after = mj.t > 1.0
    k = float(np.mean(mj.lam[after, 0]) / np.mean(-mj.gap[after]))      # MuJoCo's effective stiffness
    assert 1e5 < k < 1e9
    ours = pkg.simulate("vsc", 3.0, plant=dict(contact_stiffness=k, contact_damping=2 * np.sqrt(k)), substeps=8,
                        params=gains)
    assert ours.success and mj.success
    for key in ("rms_motion", "rms_force"):
        a, b = ours.metrics[key], mj.metrics[key]
        assert 0.5 < a / b < 2.0, (key, a, b)
