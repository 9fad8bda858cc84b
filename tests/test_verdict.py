"""A verdict on every run (issue 21): criteria on a synthetic log against hand-computed values, deliberately
bad runs that FAIL with exit status 3, a good run that PASSes, the safe defaults of a user's task, and the joint
limit flags of the C law step."""

import json
import os

import numpy as np
import pytest

from conftest import ROOT
from hybridgen import cli, interface
from hybridgen.runtime import load
from hybridgen.runtime.result import SimResult
from hybridgen.study import verdict as V

PLANAR = os.path.join(ROOT, "generated", "planar2_wall")


# --------------------------------------------------------------------------- criteria on a synthetic log
def _synthetic(dt=1e-3, T=2.0):
    """A log whose figures are known in closed form (2 coordinates, 1 contact, 2 joints)."""
    t = np.arange(int(round(T / dt))) * dt
    n = t.size
    after = t >= 1.0
    e = np.zeros((n, 2))
    e[:, 0] = 3e-3                                        # RMS = peak = 3e-3 on coordinate 0
    e[:, 1] = 4e-3 * np.where(np.arange(n) % 2, 1.0, -1.0)  # RMS = peak = 4e-3 (square wave)
    z1d = np.zeros((n, 2))
    lamd = np.full((n, 1), 10.0)
    # force error: +-1 N alternating around 0.2 N: its 10 ms average (10 steps, even) is exactly 0.2 N
    lam = lamd + 0.2 + np.where(np.arange(n) % 2, 1.0, -1.0)[:, None]
    lam[100:140] = 0.0                                   # 40 steps of lift-off (before 1 s: not in the errors)
    u = np.zeros((n, 2))
    u[:, 0] = 5.0 * t                                    # torque rate 5 N m/s on joint 0
    u[1500:, 1] = 8.0                                    # a step of 8 N m at t = 1.5 s on joint 1
    F = np.zeros((n, 1))
    F[700] = -2.5e-3                                     # one bounce of 2.5 mm
    flags = np.zeros(n, dtype=np.intc)
    flags[:n // 4] = interface.flag("SATURATED")         # 25 % of the steps saturated
    meta = {"coordinates": [{"label": "x", "unit": "m"}, {"label": "yaw", "unit": "rad"}],
            "effort_limits": [10.0, 16.0], "contact_rows": [1], "requirements": {}}
    arrays = {"t": t, "z1": e + z1d, "z1d": z1d, "lam": lam, "lamd": lamd, "u": u, "F": F,
              "q": np.zeros((n, 2)), "qdot": np.zeros((n, 2))}
    return SimResult(law="vsc", task="synthetic", dt=dt, status=0, message="ok", steps=n, plant="nominal",
                     arrays=arrays, status_log=np.zeros(n, dtype=np.intc), flags=flags, meta=meta), after


def test_criteria_on_a_synthetic_log_equal_hand_computed_values():
    r, after = _synthetic()
    got = {c.name: c.measure(r) for c in V.CRITERIA.values()}
    np.testing.assert_allclose(got["motion_error"], [3e-3, 4e-3], rtol=1e-12)
    np.testing.assert_allclose(got["peak_motion_error"], [3e-3, 4e-3], rtol=1e-12)
    # the 10 ms average of the force error is 0.2 N after 1 s (the lift-off lies before)
    assert got["force_error"] == pytest.approx(0.2, rel=1e-9)
    assert got["peak_force_error"] == pytest.approx(0.2, rel=1e-9)
    # RMS of |du|/dt: 5 N m/s every step but the 8 N m step (8 / dt at one step of n - 1)
    n = r.t.size
    rates = np.full(n - 1, 5.0)
    rates[1499] = np.hypot(5.0, 8.0 / r.dt)
    assert got["torque_rate"] == pytest.approx(np.sqrt(np.mean(rates ** 2)), rel=1e-9)
    # over the 10-step window: the step gives 8 N m / 10 ms = 800 N m/s
    assert got["peak_torque_rate"] == pytest.approx(800.0, rel=1e-9)
    # peak |u|: joint 0 reaches 5 * 1.999 = 9.995 N m of 10, joint 1 8 of 16
    assert got["torque_ratio"] == pytest.approx(5.0 * r.t[-1] / 10.0, rel=1e-12)
    assert got["saturated_time"] == pytest.approx(0.25)
    assert got["gap"] == pytest.approx(2.5e-3)
    # lift-off: the steps whose trailing 10-step force average is zero (the last 31 of the 40 zero steps)
    assert got["lift_off"] == pytest.approx((40 - 9) / n)
    assert got["stopped"] == 0.0


def test_verdict_fails_on_the_criterion_that_misses_and_names_value_and_bound():
    r, _ = _synthetic()
    v = V.judge(r)                       # defaults: motion 2e-3 per coordinate, saturated time 0.1, gap 1e-3
    assert not v.passed
    assert v.failed_criteria == ["motion_error", "saturated_time", "gap"]
    line = v.line(limit=10)
    assert line.startswith("FAIL: motion_error[x] = 0.003 m > 0.002 m; motion_error[yaw] = 0.004 rad > 0.002 rad")
    assert "saturated_time = 0.25 > 0.1" in line and "gap = 0.0025 m > 0.001 m" in line
    # a task's [requirements] (meta) and the command line's bounds override the defaults, in that order
    r.meta["requirements"] = {"motion_error": [5e-3, 5e-3], "saturated_time": 0.5}
    v = V.judge(r, {"gap": 3e-3})
    assert v.passed and v.line() == "PASS"
    assert V.judge(r, {"motion_error": 3.5e-3, "gap": 3e-3}).failed_criteria == ["motion_error"]
    d = V.judge(r, {"gap": 3e-3}).as_dict()
    assert d["verdict"] == "PASS" and {c["criterion"] for c in d["checks"]} == \
        set(V.CRITERIA) - set(interface.names(interface.CYCLE_REQUIREMENTS))   # not a task cycle


def test_a_non_finite_or_stopped_run_fails_first_on_stopped():
    r, _ = _synthetic()
    r.arrays["u"][-5:] = np.nan
    r.status, r.message = interface.status_code("ERR_OUTPUT"), "stopped at step 1995: a computed output is not finite"
    v = V.judge(r)
    assert not v.passed and v.failed_criteria[-1] == "stopped"
    assert v.line().startswith("FAIL: stopped: stopped at step 1995")


def test_requirements_are_validated():
    got = V.parse_requirements(["motion_error=[1e-3]", "force_error=2"])
    assert got == {"motion_error": [1e-3], "force_error": 2.0}
    with pytest.raises(ValueError, match="unknown requirement 'speed'"):
        V.parse_requirements(["speed=1"])
    with pytest.raises(ValueError, match="force_error: expected a finite number > 0"):
        V.parse_requirements(["force_error=-1"])
    with pytest.raises(ValueError, match="expects NAME=VALUE"):
        V.parse_requirements(["force_error"])
    assert list(V.CRITERIA) == [f.name for f in interface.REQUIREMENTS]


def test_task_requirements_table_is_validated(tmp_path):
    from hybridgen.spec.task import load_spec
    path = _user_task(tmp_path, extra="[requirements]\nmotion_error = [1e-4]\nforce_error = 0.01\n")
    assert dict(load_spec(path).requirements) == {"motion_error": (1e-4,), "force_error": 0.01}
    for bad in ("force_error = -1", "speed = 1", "motion_error = [1e-3, 1e-3]", "gap = \"small\""):
        assert cli.main(["check", _user_task(tmp_path, extra=f"[requirements]\n{bad}\n")]) == 2


# --------------------------------------------------------------------------- deliberately bad runs: FAIL, exit 3
def _simulate(tmp_path, capsys, *extra, task="planar2_wall", duration="2"):
    out = tmp_path / "run.npz"
    rc = cli.main(["simulate", task, "--duration", duration, "--build-dir", os.path.join(ROOT, "out", "packages"),
                   "--out", str(out), *extra])
    cap = capsys.readouterr()
    data = np.load(out)
    return rc, cap.out, cap.err, json.loads(str(data["verdict"]))


@pytest.mark.parametrize("case, extra, criterion", [
    ("divergence (absurd gains)", ["--law", "ctc", "--set", "K1=1e7", "--set", "K2=1e13"], "stopped"),
    ("contact loss (the surface moves away)", ["--law", "vsc", "--plant", "contact-loss"], "stopped"),
    ("gap: the surface moves away, supervision off", ["--law", "vsc", "--plant", "contact-loss", "--set",
                                                      "lost_ratio=0"], "gap"),
    ("saturation (tiny u_max), supervision off", ["--law", "vsc", "--set", "u_max=8", "--set", "lost_ratio=0"],
     "saturated_time"),
    ("lift-off: the saturated arm leaves the wall", ["--law", "vsc", "--set", "u_max=8", "--set", "lost_ratio=0"],
     "lift_off"),
    ("a law that misses its force bound", ["--law", "ctc", "--plant", "standard-mismatch"], "force_error"),
])
def test_bad_runs_fail_with_exit_status_3(tmp_path, capsys, case, extra, criterion):
    rc, out, err, verdict = _simulate(tmp_path, capsys, *extra, duration="3")
    assert rc == 3, case
    assert verdict["verdict"] == "FAIL" and criterion in verdict["failed"], (case, verdict["failed"])
    assert "verdict: FAIL" in out and criterion in out.split("verdict:")[1]
    assert " ok" not in out.split("\n", 2)[2]                    # the table never says ok
    assert err.strip().splitlines()[-1].startswith("hybridgen: error: simulate planar2_wall")


def test_a_good_shipped_run_passes_with_exit_status_0(tmp_path, capsys):
    rc, out, err, verdict = _simulate(tmp_path, capsys, "--law", "vsc", "--plant", "standard-mismatch")
    assert rc == 0 and verdict["verdict"] == "PASS" and "verdict: PASS" in out
    assert all(c["passed"] for c in verdict["checks"])


# --------------------------------------------------------------------------- safe by default
def _user_task(tmp_path, gains="", lamd="10 + 2*sin(2*t)", period=None, extra=""):
    text = f'''name = "user_wall"
frame = "tip"
[robot]
name = "planar"
n = 2
lengths = [1.0, 1.0]
masses = [1.0, 1.0]
[[constraint]]
type = "plane"
point = [1.2, 0.0, 0.0]
normal = [-1.0, 0.0, 0.0]
[[coordinate]]
type = "position"
axis = "y"
[reference]
z1d = ["0.3*sin(t)"]
lamd = ["{lamd}"]
[initial]
q_guess = [-0.9, 1.8]
[gains]
{gains}
'''
    if period:
        text += f"[control]\nperiod = {period}\n[simulation]\nduration = 2.0\n"
    text += extra
    path = tmp_path / "user.toml"
    path.write_text(text)
    return str(path)


def test_safe_defaults_are_on_in_a_user_task_without_them(tmp_path):
    from hybridgen.symbolic.task import load_task
    g = load_task(_user_task(tmp_path)).gains
    assert g.lam_cutoff.tolist() == [30.0] and g.lost_ratio.tolist() == [0.3] and float(g.lost_window) == 0.01
    # derived from the period: a 100 Hz loop gets a 5 Hz filter and a 10-period (0.1 s) window
    g = load_task(_user_task(tmp_path, period=0.01)).gains
    assert g.lam_cutoff.tolist() == [5.0] and float(g.lost_window) == pytest.approx(0.1)
    # a desired force that reaches zero cannot be supervised by a ratio: supervision off on that row
    assert load_task(_user_task(tmp_path, lamd="10*sin(t)")).gains.lost_ratio.tolist() == [0.0]
    # explicit 0 switches a stage off
    g = load_task(_user_task(tmp_path, gains="lam_cutoff = 0\nlost_ratio = 0\nu_max = 0")).gains
    assert g.lam_cutoff.tolist() == [0.0] and g.lost_ratio.tolist() == [0.0] and g.u_max.tolist() == [0.0, 0.0]
    # a shipped arm: the torque saturation at the URDF effort limits
    from hybridgen.symbolic.robot import Robot
    t = load_task(os.path.join(ROOT, "examples", "tasks", "kinova_plane.toml"))
    np.testing.assert_array_equal(t.gains.u_max, Robot.from_example("kinova").effort_limits())
    assert t.gains.lam_cutoff.tolist() == [30.0] and t.gains.lost_ratio.tolist() == [0.3]


def test_safe_defaults_and_requirements_reach_the_generated_package(tmp_path, capsys):
    """A user's task without the safe gains, with a [requirements] table: one package of the VSC."""
    folder = tmp_path / "pkg"
    task = _user_task(tmp_path, extra="[requirements]\nmotion_error = [1e-3]\nforce_error = 0.1\n")
    assert cli.main(["generate", task, "--out", str(folder), "--laws", "vsc"]) == 0
    pkg = load(str(folder))
    p = {d["name"]: d["default"] for d in pkg.spec["params"]}
    assert p["lam_cutoff"] == [30.0] and p["lost_ratio"] == [0.3] and p["lost_window"] == [0.01]
    assert pkg.spec["requirements"] == {"motion_error": [1e-3], "force_error": 0.1}
    # the supervision is on: the contact loss is reported, and the run FAILs
    r = pkg.simulate("vsc", 3.0, plant="contact-loss", substeps=4)
    assert r.status == interface.status_code("CONTACT_LOST")
    assert "stopped" in V.judge(r).failed_criteria
    # the task's bounds are the verdict's: the untuned VSC misses 0.1 N on the mismatched plant (exit 3) ...
    args = ["simulate", str(folder), "--law", "vsc", "--plant", "standard-mismatch", "--duration", "1.5",
            "--out", str(tmp_path / "r.json")]
    assert cli.main(args) == 3
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["verdict"]["failed"] == ["force_error"]
    assert {c["criterion"]: c["threshold"] for c in doc["verdict"]["checks"]}["motion_error"] == 1e-3
    # ... and --require overrides them
    assert cli.main(args + ["--require", "force_error=0.5"]) == 0
    capsys.readouterr()


# --------------------------------------------------------------------------- joint-limit flags of the C law step
def test_law_step_sets_the_joint_limit_flags_against_the_urdf_limits():
    from hybridgen.symbolic.robot import Robot
    pkg = load(os.path.join(ROOT, "generated", "ur5_table"))
    robot = Robot.from_example("ur5")
    lo, hi = robot.position_limits()
    vmax = robot.velocity_limits()
    pos, vel = interface.flag("POSITION_LIMIT"), interface.flag("VELOCITY_LIMIT")
    ref = pkg.references(0.0)
    ctrl = pkg.controller("ctc")
    cases = []
    for j in (0, 5):
        for dq, dv in ((0.0, 0.0), (1e-3, 0.0), (-1e-3, 0.0), (0.0, 1e-3), (0.0, -1e-3)):
            q, qd = pkg.q0.copy(), pkg.qdot0.copy()
            if dq:
                q[j] = (hi[j] if dq > 0 else lo[j]) + dq
            if dv:
                qd[j] = np.sign(dv) * (vmax[j] + abs(dv))
            cases.append((q, qd))
    for q, qd in cases:
        ctrl.reset(q, qd, ref["lamd"])
        ctrl.step(q, qd, ref["lamd"], ref, dt=1e-3)
        want_pos = bool(np.any(q < lo) or np.any(q > hi))
        want_vel = bool(np.any(np.abs(qd) > vmax))
        assert bool(ctrl.flags & pos) == want_pos and bool(ctrl.flags & vel) == want_vel, (q, qd, ctrl.flags)
    assert any(bool(np.any(q > hi)) for q, _ in cases) and any(bool(np.any(np.abs(v) > vmax)) for _, v in cases)
