"""From free space into contact and out again: the phase supervisor of the generated C (docs/phases.md).

Held to independent references: the plant's free-space dynamics and finite differences of the task
coordinates (the free-space control realises the commanded accelerations), the plant's inverse inertia
and the residual's Jacobian (the approach speed's impact bound), law_reset + law_step of the runtime
(bumpless transfer at the first touch), Pinocchio's gravity (the safe output of a FAULT), and the
acceptance figures of issue 22 on the compliant plant for every shipped task.
"""

import os

import numpy as np
import pinocchio as pin
import pytest

from conftest import ROOT, bare
from hybridgen import cli, interface
from hybridgen.runtime import load
from hybridgen.study.phases import cycle_metrics, hybrid_errors, phase_spans, torque_limits
from hybridgen.study.verdict import judge
from hybridgen.symbolic.task import load_task

PH = {name: v for v, name, _ in interface.PHASES}
SHIPPED = ("planar2_wall", "planar3_circle", "ur5_table", "ur5_table_normal", "panda_plane")
#: the compliant frictional contact read by a period-average force sensor; 10 RK4 substeps (the axis rows of
#: ur5_table_normal are 1e5 N m/rad springs on the wrist)
COMPLIANT = {"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_mu": 0.3, "sensor_average": 1}
FREE_SPACE = {"contact_stiffness": 1e5, "contact_damping": 1e3}


def pkg_of(name):
    return load(os.path.join(ROOT, "generated", name))


@pytest.fixture(scope="module")
def ur5():
    return pkg_of("ur5_table")


def _second_differences(pkg, q, qdot, qddot, h=1e-4):
    """(z1', z1'', F', F'') along q(t) = q + t q' + t^2/2 q'' by central differences of the coordinates."""
    zero = np.zeros(pkg.nq)
    vals = [pkg.coordinates(q + s * h * qdot + 0.5 * (s * h) ** 2 * qddot, zero) for s in (-1, 0, 1)]
    z = [np.asarray(v[0]) for v in vals]
    F = [np.asarray(v[2]) for v in vals]
    return ((z[2] - z[0]) / (2 * h), (z[2] - 2 * z[1] + z[0]) / h ** 2,
            (F[2] - F[0]) / (2 * h), (F[2] - 2 * F[1] + F[0]) / h ** 2)


@pytest.mark.parametrize("name", ["ur5_table", "planar3_circle"])
def test_free_space_control_realises_the_commanded_accelerations(name):
    """FREE at its start: z1'' = -K1 z1' and F'' = -Kd_free F' on the plant (no contact)."""
    pkg = pkg_of(name)
    rng = np.random.default_rng(3)
    p = bare(pkg)
    ctrl = pkg.task_controller("vsc", p)
    q = pkg.free_start()
    qdot = 0.05 * rng.standard_normal(pkg.nq)
    ctrl.reset(q, qdot)
    u = ctrl.step(q, qdot, np.zeros(pkg.nlam), 1e-3)
    assert ctrl.status == 0 and ctrl.phase == PH["FREE"]
    qddot, lam = pkg.plant(q, qdot, u, FREE_SPACE)
    assert np.all(lam == 0)                                   # the tool is in free space
    z1_dot, z1_ddot, F_dot, F_ddot = _second_differences(pkg, q, qdot, qddot)
    K1 = np.array(p.K1[:pkg.nz])
    Kd = float(ctrl.phase_params.Kd_free[0])
    np.testing.assert_allclose(z1_ddot, -K1 * z1_dot, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(F_ddot, -Kd * F_dot, rtol=1e-4, atol=1e-5)


def test_approach_defaults_follow_the_impact_bound(ur5):
    """approach_speed = min(0.05, 0.5 |lamd(0)| / sqrt(k m_eff)), m_eff = 1 / (J D^-1 J^T) at q0."""
    pkg = ur5
    ph = pkg.phase_params()
    q0, zero = pkg.q0, np.zeros(pkg.nq)
    a0 = pkg.plant(q0, zero, zero, FREE_SPACE)[0]
    Dinv = np.column_stack([pkg.plant(q0, zero, e, FREE_SPACE)[0] - a0 for e in np.eye(pkg.nq)])
    h = 1e-6
    J = np.column_stack([(pkg.coordinates(q0 + h * e, zero)[2] - pkg.coordinates(q0 - h * e, zero)[2]) / (2 * h)
                         for e in np.eye(pkg.nq)])
    m_eff = 1.0 / (J @ Dinv @ J.T).item()
    lamd0 = abs(float(pkg.references(0.0)["lamd"][0]))
    assert ph.approach_speed[0] == pytest.approx(min(0.05, 0.5 * lamd0 / np.sqrt(1e6 * m_eff)), rel=1e-5)
    assert ph.contact_threshold[0] == pytest.approx(0.1 * lamd0)
    assert ph.search_distance[0] == ph.clearance[0] == ph.retract_distance[0] == pytest.approx(0.01)
    assert ph.retract_speed[0] == pytest.approx(min(0.05, 4 * ph.approach_speed[0]))


def test_the_first_touch_starts_the_law_from_the_measured_state(ur5):
    """ENGAGE's first step is law_reset at the measured (q, q', lam) and law_step on the effective reference."""
    pkg, dt = ur5, 1e-3
    p = pkg.params()
    ctrl = pkg.task_controller("vsc", p)
    q = pkg.free_start()
    zero, lam0 = np.zeros(pkg.nq), np.zeros(pkg.nlam)
    ctrl.reset(q, zero)
    for _ in range(200):                                      # FREE lasts 0.1 s here, then APPROACH
        ctrl.step(q, zero, lam0, dt)
    assert ctrl.phase == PH["APPROACH"]
    rng = np.random.default_rng(1)
    q1, qd1 = pkg.q0, 0.01 * rng.standard_normal(pkg.nq)
    lam = np.array([2.0 * ctrl.phase_params.contact_threshold[0]])
    ctrl.step(q1, qd1, lam, dt)                               # one period above the threshold is not a touch
    assert ctrl.phase == PH["APPROACH"]
    u = ctrl.step(q1, qd1, lam, dt)
    assert ctrl.phase == PH["ENGAGE"] and ctrl.flags & interface.flag("TOUCHED")
    ref = ctrl.ref
    np.testing.assert_allclose(ref["lamd"], lam, atol=1e-12)   # the force ramp starts at the touch force
    np.testing.assert_allclose(ref["z1d_dot"], 0, atol=1e-12)  # and the motion reference at rest
    law = pkg.controller("vsc", p)
    law.reset(q1, qd1, lam)
    np.testing.assert_allclose(u, law.step(q1, qd1, lam, ref, dt), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.array(ctrl.task.law.x[:law.x.size]), law.x, rtol=1e-12, atol=1e-12)


def test_unexpected_contact_in_free_is_a_latched_fault_until_reset(ur5):
    pkg = ur5
    ctrl = pkg.task_controller("vsc")
    zero = np.zeros(pkg.nq)
    ctrl.reset(pkg.q0, zero)
    lam = pkg.references(0.0)["lamd"]
    ctrl.step(pkg.q0, zero, lam, 1e-3)
    assert ctrl.status == 0 and ctrl.phase == PH["FREE"]
    ctrl.step(pkg.q0, zero, lam, 1e-3)
    assert ctrl.status == interface.status_code("PHASE_UNEXPECTED") and ctrl.phase == PH["FAULT"]
    ctrl.step(pkg.q0, zero, 0 * lam, 1e-3)
    assert ctrl.status == interface.status_code("PHASE_UNEXPECTED")       # latched
    ctrl.reset(pkg.free_start(), zero)
    ctrl.step(pkg.free_start(), zero, 0 * lam, 1e-3)
    assert ctrl.status == 0 and ctrl.phase == PH["FREE"]
    assert "unexpected contact" in pkg.status_string(interface.status_code("PHASE_UNEXPECTED"))


def test_a_missed_surface_ends_in_fault_and_the_tool_stops():
    pkg = pkg_of("planar2_wall")
    p = pkg.params()
    res = pkg.simulate("vsc", 1.0, params=p, plant=dict(COMPLIANT, surface_move=0.03), start="free")
    assert res.status == interface.status_code("PHASE_MISSED"), res.message
    assert "search_distance" in res.message
    spans = phase_spans(res)
    assert [s[0] for s in spans] == ["FREE", "APPROACH", "FAULT"]
    assert np.all(res.lam == 0)                               # it never touched
    ph = pkg.phase_params()
    # the tool stops where the guarded move's target passed search_distance beyond the surface: no push on
    fault = np.flatnonzero(res.phase == PH["FAULT"])
    assert fault.size and np.all(res.status_log[fault] == res.status)
    F_fault = res.F[fault[0], 0]
    assert F_fault > -ph.search_distance[0] - 0.005
    assert np.min(res.F[fault]) > F_fault - 1e-3 and abs(res.F[-1, 0] - F_fault) < 1e-3
    assert np.max(np.abs(res.qdot[-1])) < 1e-3                # at rest
    z1_fault = res.z1[fault[0]]
    np.testing.assert_allclose(res.z1[-1], z1_fault, atol=1e-3)
    v = judge(res)                                            # the verdict: FAIL, the run stopped in FAULT
    assert not v.passed and {"stopped", "cycle_incomplete"} <= set(v.failed_criteria), v.line()


def test_an_unexpected_contact_gives_the_safe_output(ur5):
    """FAULT after a contact in FREE: u = g(q) - safe_damping q' (Pinocchio's gravity), clipped at u_max."""
    pkg = ur5
    p = pkg.params()
    ctrl = pkg.task_controller("vsc", p)
    rng = np.random.default_rng(5)
    q, qdot = pkg.q0, 0.1 * rng.standard_normal(pkg.nq)
    ctrl.reset(q, qdot)
    ctrl.step(q, qdot, pkg.references(0.0)["lamd"], 1e-3)
    u = ctrl.step(q, qdot, pkg.references(0.0)["lamd"], 1e-3)
    assert ctrl.status == interface.status_code("PHASE_UNEXPECTED")
    task = load_task("ur5_table")
    model, data = task.robot.model, task.robot.model.createData()
    g = pin.computeGeneralizedGravity(model, data, q) - np.asarray(p.safe_damping[:pkg.nq]) * qdot
    limit = torque_limits(pkg)
    np.testing.assert_allclose(u, np.where(limit > 0, np.clip(g, -limit, limit), g), atol=1e-9)


@pytest.mark.parametrize("name", SHIPPED)
def test_whole_cycle_on_the_compliant_plant_meets_the_acceptance_figures(name):
    """Issue 22's figures, VSC with the shipped gains, --start free against a run started on the surface."""
    pkg = pkg_of(name)
    free = pkg.simulate("vsc", 1.0, plant=COMPLIANT, start="free", substeps=10)
    surf = pkg.simulate("vsc", 1.0, plant=COMPLIANT, substeps=10)
    rows = pkg.spec["contact_rows"]
    m = cycle_metrics(free, contact_rows=rows, u_max=torque_limits(pkg))
    assert free.status == 0, free.message
    assert m["phases"] == ["FREE", "APPROACH", "ENGAGE", "HYBRID", "RELEASE", "RETRACT", "DONE"]
    assert m["impact_ratio"] <= 2.0
    assert m["bounces"] == 0 and m["contact_kept"] >= 0.3
    assert m["settling_time"] <= 0.2
    s = hybrid_errors(surf, skip=0.5, contact_rows=rows)
    h = hybrid_errors(free, skip=0.5, contact_rows=rows)
    assert h["rms_motion"] <= 1.5 * s["rms_motion"] and h["rms_force"] <= 1.5 * s["rms_force"], (h, s)
    assert m["release_torque_step"] <= 0.1
    assert m["final_force"] == 0 and m["retract_distance"] >= pkg.phase_params().retract_distance[0] - 1e-4
    # the log's reference is the effective one: lamd zero in free space, the task's in HYBRID
    hyb = free.phase == PH["HYBRID"]
    np.testing.assert_allclose(free.lamd[free.phase <= PH["APPROACH"]], 0)
    contact = np.asarray(rows, dtype=bool)
    assert np.all(free.lamd[hyb][:, contact] > 0)
    # the verdict of a cycle: its own figures (as measured above) and the others over the HYBRID phase only
    # (the clearance of the free phases is no gap)
    v = {c.criterion: c for c in judge(free).checks}
    assert {"impact_ratio", "settling_time", "bounces", "release_torque_step", "cycle_incomplete"} <= set(v)
    assert v["impact_ratio"].value == m["impact_ratio"] and v["bounces"].value == m["bounces"]
    assert v["cycle_incomplete"].value == 0 and all(v[k].passed for k in ("impact_ratio", "bounces",
                                                                          "release_torque_step"))
    assert v["gap"].value == np.max(np.abs(free.F[hyb])) < 0.5 * pkg.phase_params().clearance[0]
    assert "impact_ratio" not in {c.criterion for c in judge(surf).checks}


def test_phase_overrides_and_bad_values_on_the_command_line(tmp_path, capsys):
    out = str(tmp_path / "run.npz")
    args = ["simulate", os.path.join(ROOT, "generated", "planar2_wall"), "--law", "vsc", "--duration", "0.3",
            "--start", "free", "--plant", "compliant-friction", "--out", out]
    # four times the default approach speed: the tool bounces once, which the verdict counts (FAIL, exit 3)
    assert cli.main(args + ["--phase", "approach_speed=0.02"]) == 3
    assert "bounces = 1 > 0" in capsys.readouterr().out
    assert cli.main(args + ["--phase", "approach_speed=0.02", "--require", "bounces=1"]) == 0
    text = capsys.readouterr().out
    assert "impact peak" in text and "phases: FREE" in text
    d = np.load(out)
    assert set(np.unique(d["phase"])) == set(PH[n] for n in ("FREE", "APPROACH", "ENGAGE", "HYBRID", "RELEASE",
                                                              "RETRACT", "DONE"))
    for bad in ("approach_speed=-1", "approach_speed=x", "nope=1", "approach_speed"):
        assert cli.main(args + ["--phase", bad]) == 2
        err = [e for e in capsys.readouterr().err.strip().splitlines() if not e.startswith("[hybridgen]")]
        assert len(err) == 1 and ("approach_speed" in err[0] or "NAME=VALUE" in err[0]), err


def test_task_file_approach_and_release_tables(tmp_path):
    from hybridgen.errors import TaskError
    from hybridgen.spec.task import find_task
    text = open(find_task("planar2_wall")).read()
    path = tmp_path / "t.toml"
    path.write_text(text + "\n[approach]\nspeed = 0.004\nclearance = 0.02\n[release]\ntime = 0.3\n")
    s = load_task(str(path)).settings
    assert (s.approach_speed, s.approach_clearance, s.release_time) == (0.004, 0.02, 0.3)
    path.write_text(text + "\n[approach]\nspeed = -1\n")
    with pytest.raises(TaskError, match=r"approach\.speed"):
        load_task(str(path))
    path.write_text(text + "\n[release]\nretract_sped = 1\n")
    with pytest.raises(TaskError, match=r"retract_sped"):
        load_task(str(path))


def test_whole_cycle_on_mujoco_with_a_stiff_frictional_contact():
    """The same supervisor against MuJoCo (2 ms contact, friction 0.3, period-average sensing), short HYBRID."""
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    pkg = pkg_of("planar2_wall")
    xml = build_mjcf(load_task("planar2_wall"), friction=0.3, solref=(0.002, 1.0))
    res = simulate_mujoco(pkg, xml, "vsc", 0.3, start="free", phase={"clearance": 0.004, "retract_distance": 0.004})
    m = cycle_metrics(res, contact_rows=pkg.spec["contact_rows"], u_max=torque_limits(pkg))
    assert res.status == 0, res.message
    assert m["phases"] == ["FREE", "APPROACH", "ENGAGE", "HYBRID", "RELEASE", "RETRACT", "DONE"]
    assert m["impact_ratio"] <= 2.0 and m["bounces"] == 0 and m["settling_time"] <= 0.2
    assert m["release_torque_step"] <= 0.1 and m["final_force"] == 0 and m["retract_distance"] >= 0.004 - 1e-4
    # MuJoCo's own distance of the tool to the surface agrees with the package's residual at the end
    assert abs(res.gap[-1, 0] - res.F[-1, 0]) < 1e-3


def test_bad_inputs_are_refused_with_the_outputs_and_the_state_untouched(ur5):
    """NULL pointers, NaN, a non-positive period, bad phase parameters, an unset task: a status, nothing written."""
    import ctypes as C
    pkg = ur5
    fn = pkg._fn
    p, ph, T = pkg.params(), pkg.phase_params(), pkg.Task()
    q, qd = pkg.free_start(), np.zeros(pkg.nq)
    lam = np.zeros(pkg.nlam)
    code = interface.status_code
    ctrl = pkg.task_controller("vsc")
    ctrl.reset(q, qd)
    before = bytes(ctrl.task)
    u = np.full(pkg.nq, 7.0)
    ref = pkg.Ref()

    def step(qq=q, lm=lam, dt=1e-3, phase=ph, uu=u):
        return fn["task_step"](C.byref(ctrl.params), C.byref(phase), C.byref(ctrl.task), qq.ctypes.data,
                               qd.ctypes.data, None if lm is None else lm.ctypes.data, dt,
                               None if uu is None else uu.ctypes.data, None, C.byref(ref))
    bad_q = q.copy()
    bad_q[0] = np.nan
    bad_ph = pkg.PhaseParams.from_buffer_copy(ph)
    bad_ph.approach_speed[0] = -1.0
    assert step(lm=None) == code("ERR_NULL")
    assert step(uu=None) == code("ERR_NULL")
    assert step(qq=bad_q) == code("ERR_NONFINITE")
    assert step(dt=0.0) == code("ERR_PERIOD")
    assert step(phase=bad_ph) == code("ERR_PARAM")
    assert np.all(u == 7.0) and bytes(ctrl.task) == before
    ctrl.task.phase = 99
    assert step() == code("ERR_PHASE") and np.all(u == 7.0)
    assert fn["check_phase"](C.byref(bad_ph)) == code("ERR_PARAM")
    assert fn["task_reset"](pkg.law_id("vsc"), C.byref(p), C.byref(ph), C.byref(T), q.ctypes.data,
                            qd.ctypes.data, None, float("nan")) == code("ERR_NONFINITE")
    assert fn["task_reset"](99, C.byref(p), C.byref(ph), C.byref(T), q.ctypes.data, qd.ctypes.data, None,
                            1.0) == code("ERR_LAW")
