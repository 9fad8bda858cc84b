"""Beyond the ideal model, in the generated C: force sensor, force filter, contact supervision,
torque saturation with anti-windup, friction compensation, joint-limit flags.

Held to independent references: the discrete first-order filter in closed form, Pinocchio's
gravity torques and frame Jacobian, the plant's own log (delay, bias and averaging of the
sensor), and invariants of the saturated loop.
"""

import os

import numpy as np
import pinocchio as pin
import pytest

from conftest import ROOT, bare
from helpers import wall_slip
from hybridgen import interface
from hybridgen.runtime import load
from hybridgen.symbolic.task import load_task

LOST = interface.status_code("CONTACT_LOST")
FLAG = {name: v for v, name, _ in interface.FLAGS}


@pytest.fixture(scope="module")
def pkg():
    return load(os.path.join(ROOT, "generated", "planar2_wall"))


@pytest.fixture(scope="module")
def panda():
    return load(os.path.join(ROOT, "generated", "panda_plane"))


# ----------------------------------------------------------------------------- force filter
def test_force_filter_is_the_backward_euler_first_order_low_pass(pkg):
    fc, dt = 25.0, 1e-3
    ctrl = pkg.controller("vsc", bare(pkg, lam_cutoff=fc))
    ref = pkg.references(0.0)
    ctrl.reset(pkg.q0, pkg.qdot0, [0.0])
    w = 2 * np.pi * fc * dt
    a = w / (1 + w)
    for k in range(1, 40):
        ctrl.step(pkg.q0, pkg.qdot0, [10.0], ref, dt)
        assert ctrl.lam_f[0] == pytest.approx(10.0 * (1 - (1 - a) ** k), rel=1e-12)


def test_filter_off_passes_the_measurement_through(pkg):
    ref, dt = pkg.references(0.3), 1e-3
    outs = []
    for p in (bare(pkg), bare(pkg, lam_cutoff=0)):
        ctrl = pkg.controller("vsc", p)
        ctrl.reset(pkg.q0, pkg.qdot0, [9.0])
        outs.append([ctrl.step(pkg.q0, pkg.qdot0, [9.0 + k], ref, dt) for k in range(5)])
        assert ctrl.lam_f[0] == 13.0
    np.testing.assert_array_equal(outs[0], outs[1])


def test_the_law_sees_the_filtered_force(pkg):
    """A filtered step equals the unfiltered law fed the filtered value."""
    ref, dt = pkg.references(0.3), 1e-3
    filt = pkg.controller("vsc", bare(pkg, lam_cutoff=20))
    raw = pkg.controller("vsc", bare(pkg))
    for c in (filt, raw):
        c.reset(pkg.q0, pkg.qdot0, [10.0])
    for k in range(10):
        lam = [10.0 + 3 * np.sin(k)]
        u1 = filt.step(pkg.q0, pkg.qdot0, lam, ref, dt)
        u2 = raw.step(pkg.q0, pkg.qdot0, filt.lam_f, ref, dt)
        np.testing.assert_allclose(u1, u2, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- force sensor (plant)
def test_sensor_delay_bias_and_low_pass_in_the_simulation(pkg):
    """CTC does not read lam, so every run has the same trajectory: the sensor model is then
    checked against the measurement of the ideal sensor."""
    base = dict(contact_stiffness=1e5, contact_damping=1e3)
    p = bare(pkg)
    ideal = pkg.simulate("ctc", 0.2, params=p, plant=base)
    lamd0 = pkg.references(0.0)["lamd"]
    d = 3
    delayed = pkg.simulate("ctc", 0.2, params=p, plant=dict(base, sensor_delay=d))
    np.testing.assert_array_equal(delayed.q, ideal.q)
    np.testing.assert_array_equal(delayed.lam_meas[d:], ideal.lam_meas[:-d])
    np.testing.assert_array_equal(delayed.lam_meas[:d + 1], np.tile(lamd0, (d + 1, 1)))
    biased = pkg.simulate("ctc", 0.2, params=p, plant=dict(base, lam_bias=0.7))
    np.testing.assert_allclose(biased.lam_meas - ideal.lam_meas, 0.7, atol=1e-12)
    fc, dt = 40.0, ideal.dt
    lowp = pkg.simulate("ctc", 0.2, params=p, plant=dict(base, sensor_cutoff=fc))
    w = 2 * np.pi * fc * dt
    y = np.empty_like(ideal.lam_meas)
    y[0] = lamd0
    for k in range(1, len(y)):
        y[k] = y[k - 1] + w / (1 + w) * (ideal.lam_meas[k] - y[k - 1])
    np.testing.assert_allclose(lowp.lam_meas, y, rtol=1e-12, atol=1e-12)


def test_sensor_period_average(pkg):
    """With one RK4 step per period, the period average is the force at the period's start."""
    base = dict(contact_stiffness=1e5, contact_damping=1e3, sensor_average=1)
    res = pkg.simulate("ctc", 0.2, params=bare(pkg), plant=base, substeps=1)
    np.testing.assert_allclose(res.lam_meas[1:], res.lam[:-1], rtol=1e-12, atol=1e-12)


def test_out_of_range_sensor_parameters_are_refused(pkg):
    from hybridgen.errors import RuntimeStatusError
    for bad in (dict(sensor_delay=interface.plant_param("sensor_delay").maximum + 1), dict(sensor_average=2),
                dict(sensor_cutoff=-1.0)):
        with pytest.raises(RuntimeStatusError) as exc:
            pkg.plant(pkg.q0, pkg.qdot0, np.zeros(pkg.nq), bad)
        assert exc.value.code == interface.status_code("ERR_PARAM")


# ----------------------------------------------------------------------------- contact supervision
@pytest.mark.parametrize("law", ["ctc", "vsc"])
def test_contact_loss_is_reported_within_20_ms_with_the_safe_output(pkg, law):
    limit = 40.0
    p = pkg.params(lam_cutoff=30, lost_ratio=0.3, u_max=limit)
    res = pkg.simulate(law, 3.0, params=p, plant="contact-loss")
    t_move = interface.scenario("contact-loss")["surface_move_time"]
    assert res.status == LOST and res.steps == len(res.t)
    lost = res.t[res.status_log == LOST]
    assert lost.size and t_move < lost[0] <= t_move + 0.020, lost[:3]
    assert np.all(res.status_log[res.t >= lost[0]] == LOST)       # latched until reset
    assert np.all(res.status_log[res.t < lost[0]] == 0)
    assert np.all(np.isfinite(res.u)) and np.max(np.abs(res.u)) <= limit
    assert np.all(res.flags[res.t >= lost[0]] & FLAG["CONTACT_LOST"])
    # the safe output is the nominal gravity torque minus joint damping (Pinocchio's gravity)
    task = load_task("planar2_wall")
    model, data = task.robot.model, task.robot.model.createData()
    damping = np.asarray(p.safe_damping[:pkg.nq])
    for k in np.flatnonzero(res.status_log == LOST)[::200]:
        g = pin.computeGeneralizedGravity(model, data, res.q[k])
        np.testing.assert_allclose(res.u[k], np.clip(g - damping * res.qdot[k], -limit, limit), atol=1e-9)


def test_law_reset_clears_a_contact_loss(pkg):
    p = pkg.params(lam_cutoff=0, lost_ratio=0.5, lost_window=0.002)
    ctrl = pkg.controller("vsc", p)
    ref, dt = pkg.references(0.0), 1e-3
    ctrl.reset(pkg.q0, pkg.qdot0, ref["lamd"])
    ctrl.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, dt)
    assert ctrl.status == 0 and not ctrl.flags & FLAG["CONTACT_ARMED"]      # one period of force: not yet
    ctrl.step(pkg.q0, pkg.qdot0, [0.0], ref, dt)
    assert ctrl.status == 0 and not ctrl.flags & FLAG["CONTACT_ARMED"]      # a low force before: no loss
    for _ in range(2):                             # the force held for lost_window = 2 periods: armed
        ctrl.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, dt)
    assert ctrl.status == 0 and ctrl.flags & FLAG["CONTACT_ARMED"]
    statuses = []
    for _ in range(4):                             # zero force: lost after lost_window = 2 periods
        x = ctrl.x
        ctrl.step(pkg.q0, pkg.qdot0, [0.0], ref, dt)
        statuses.append(ctrl.status)
    assert statuses == [0, LOST, LOST, LOST]
    np.testing.assert_array_equal(ctrl.x, x)      # the law state is kept
    ctrl.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, dt)
    assert ctrl.status == LOST                     # latched: a force back does not clear it
    np.testing.assert_array_equal(ctrl.x, x)
    ctrl.reset(pkg.q0, pkg.qdot0, ref["lamd"])
    ctrl.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, dt)
    assert ctrl.status == 0 and not ctrl.flags & FLAG["CONTACT_LOST"]


def test_residual_supervision(pkg):
    ctrl = pkg.controller("ctc", pkg.params(lost_ratio=0, lost_residual=1e-3))
    ref = pkg.references(0.0)
    ctrl.reset(pkg.q0, pkg.qdot0, ref["lamd"])
    ctrl.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, 1e-3)
    assert ctrl.status == 0
    q = pkg.q0 + np.array([0.03, 0.0])               # the tip leaves the wall by more than 1 mm
    assert abs(pkg.coordinates(q, pkg.qdot0)[2][0]) > 1e-3
    ctrl.step(q, pkg.qdot0, ref["lamd"], ref, 1e-3)
    assert ctrl.status == LOST


@pytest.mark.parametrize("plant", ["nominal", "standard-mismatch", "compliant-friction", "force-sensor"])
@pytest.mark.parametrize("law", ["ctc", "vsc"])
def test_no_false_contact_loss_with_the_shipped_supervision(pkg, law, plant):
    res = pkg.simulate(law, 5.0, plant=plant)
    assert res.success, res.message
    window = float(pkg.params().lost_window[0])
    armed = res.flags[res.t >= window + 1e-9] & FLAG["CONTACT_ARMED"]
    assert np.all(armed) or law == "ctc"              # armed once the force has held for lost_window


# ----------------------------------------------------------------------------- saturation
def test_saturation_at_half_the_peak_torque_bounds_the_states_and_recovers(pkg):
    # a large initial reaching phase (sigma0 = 2): the peak torque is a transient, 3-6x the steady torques
    free = pkg.simulate("vsc", 8.0, params=bare(pkg), plant="nominal", sigma0=[2.0, 2.0])
    assert free.success
    limit = 0.5 * np.max(np.abs(free.u), axis=0)
    res = pkg.simulate("vsc", 8.0, params=bare(pkg, u_max=limit), plant="nominal", sigma0=[2.0, 2.0])
    assert res.success, res.message
    assert np.all(np.abs(res.u) <= limit * (1 + 1e-12))
    sat = (res.flags & FLAG["SATURATED"]) != 0
    assert sat[:100].mean() > 0.9 and not sat[-3000:].any()     # active at first, inactive at the end
    # anti-windup: the switching functions (hence the states) stay within their initial size
    assert np.all(np.isfinite(res.sigma)) and np.max(np.abs(res.sigma)) <= 1.1 * np.max(np.abs(free.sigma))
    last = np.flatnonzero(sat)[-1]
    after = res.t > res.t[last] + 1.0
    e = res.z1 - res.z1d
    assert np.sqrt(np.mean(e[after] ** 2)) < 1e-3                 # tracking recovered
    assert np.sqrt(np.mean((res.lam - res.lamd)[after] ** 2)) < 0.1


def test_urdf_effort_limits_are_the_default_torque_limits(panda):
    task = load_task("panda_plane")
    effort = task.robot.effort_limits()
    np.testing.assert_allclose(panda.params().u_max[:panda.nq], effort)
    np.testing.assert_allclose(panda.plant_params().torque_limit[:panda.nq], effort)
    ctrl = panda.controller("ctc")
    ref = panda.references(0.0)
    ctrl.reset(panda.q0, panda.qdot0, ref["lamd"])
    u = ctrl.step(panda.q0, 50 * np.ones(panda.nq), ref["lamd"], ref, 1e-3)   # absurd speed: huge torques
    assert np.all(np.abs(u) <= effort * (1 + 1e-12)) and ctrl.flags & FLAG["SATURATED"]


def test_joint_limit_flags_in_the_log(panda):
    task = load_task("panda_plane")
    lo, hi = task.robot.position_limits()
    res = panda.simulate("ctc", 0.01, plant="nominal")
    assert res.success and not np.any(res.flags & (FLAG["POSITION_LIMIT"] | FLAG["VELOCITY_LIMIT"]))
    q0 = panda.q0.copy()
    q0[3] = hi[3] + 0.01
    res = panda.simulate("ctc", 0.003, plant="nominal", q0=q0)
    assert res.flags[0] & FLAG["POSITION_LIMIT"]
    vel = task.robot.velocity_limits()
    qdot0 = np.zeros(panda.nq)
    qdot0[0] = 1.5 * vel[0]
    res = panda.simulate("ctc", 0.003, plant="nominal", qdot0=qdot0)
    assert res.flags[0] & FLAG["VELOCITY_LIMIT"]


# ----------------------------------------------------------------------------- friction compensation
def test_friction_compensation_torque_is_jacobian_transpose_of_the_slip_friction(pkg):
    """u(mu_hat) - u(0) = Jp^T mu_hat |lamd| v_t / sqrt(|v_t|^2 + eps^2) with Pinocchio's Jacobian."""
    rng = np.random.default_rng(3)
    ref = pkg.references(0.4)
    for _ in range(10):
        q = pkg.q0 + 0.05 * rng.standard_normal(2)
        qdot = rng.standard_normal(2)
        u = []
        for mu in (0.0, 0.3):
            c = pkg.controller("ctc", bare(pkg, mu_hat=mu, mu_slip_vel=1e-3))
            c.reset(q, qdot, ref["lamd"])
            u.append(c.step(q, qdot, ref["lamd"], ref, 1e-3))
        Jp, vt = wall_slip(q, qdot)
        f = 0.3 * abs(ref["lamd"][0]) * vt / np.sqrt(vt @ vt + 1e-6)
        np.testing.assert_allclose(u[1] - u[0], Jp.T @ f, rtol=1e-9, atol=1e-10)


def test_friction_compensation_cuts_the_ctc_motion_error_on_a_frictional_contact(pkg):
    plant = dict(contact_stiffness=1e5, contact_damping=1e3, surface_mu=0.3)
    without = pkg.simulate("ctc", 5.0, params=pkg.params(mu_hat=0), plant=plant)
    with_ = pkg.simulate("ctc", 5.0, params=pkg.params(mu_hat=0.3), plant=plant)
    assert without.success and with_.success
    assert with_.metrics["rms_motion"] * 5 <= without.metrics["rms_motion"], (with_.metrics, without.metrics)


# ----------------------------------------------------------------------------- MuJoCo, stiff frictional contact
@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table"])
def test_vsc_on_a_stiff_frictional_mujoco_contact_meets_the_real_contact_targets(name):
    """The acceptance of bench/real_contact.py (there on 5 s and panda_plane too), as a regression test."""
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    pkg = load(os.path.join(ROOT, "generated", name))
    xml = build_mjcf(load_task(name), friction=0.3, solref=(0.002, 1.0))
    res = simulate_mujoco(pkg, xml, "vsc", 3.0)
    assert res.status == 0, res.message                     # no divergence, no false contact loss
    after = res.t >= 1.0
    err = (res.lam - res.lamd)[after]
    assert np.max(np.sqrt(np.mean((res.z1 - res.z1d)[after] ** 2, axis=0))) <= 2e-3
    assert np.all(np.abs(err.mean(axis=0)) < 0.5)
    k = int(round(0.01 / res.dt))
    avg = np.array([np.convolve(err[:, i], np.ones(k) / k, mode="valid") for i in range(err.shape[1])]).T
    assert np.all(np.sqrt(np.mean(avg ** 2, axis=0)) < 2.0)
    assert np.max(res.gap[after]) < 1e-4                    # no lift-off
