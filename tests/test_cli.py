"""The command-line interface end to end (generate, build, simulate, sweep, chattering)."""

import json
import os

import pytest

import numpy as np

from hybridgen import cli
from conftest import ROOT

PLANAR_PKG = os.path.join(ROOT, "generated", "planar2_wall")


def test_generate_build_simulate(tmp_path, capsys):
    pkg = tmp_path / "pkg"
    assert cli.main(["generate", "planar2_wall", "--out", str(pkg)]) == 0
    assert (pkg / "planar2_wall.h").exists() and (pkg / "spec.json").exists()
    assert cli.main(["build", str(pkg)]) == 0
    assert (pkg / "build" / "libplanar2_wall.so").exists()
    out = tmp_path / "run.npz"
    rc = cli.main(["simulate", "planar2_wall", "--law", "vsc", "--plant", "standard-mismatch", "--duration", "2",
                   "--out", str(out), "--build-dir", str(tmp_path / "b")])
    assert rc == 0
    data = np.load(out)
    assert float(data["metric_rms_motion"]) > 0 and float(data["metric_rms_force"]) > 0
    assert str(data["plant"]) == "standard-mismatch" and str(data["law"]) == "vsc"
    assert data["q"].shape == (2000, 2) and (tmp_path / "run.png").exists()
    assert "planar2_wall" in capsys.readouterr().out


def test_bad_law_and_plant_fail_with_one_line(tmp_path, capsys):
    rc = cli.main(["simulate", "planar2_wall", "--law", "nope", "--build-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and err[-1].startswith("hybridgen: error:") and "nope" in err[-1]
    rc = cli.main(["simulate", "planar2_wall", "--plant", "wobbly", "--build-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and "wobbly" in err[-1] and "standard-mismatch" in err[-1]


def test_sweep_and_chattering(tmp_path, capsys):
    rc = cli.main(["sweep", "planar2_wall", "--n", "6", "--duration", "1.5", "--out", str(tmp_path / "s"),
                   "--build-dir", str(tmp_path / "b")])
    # the CTC misses the default requirements on random plants (its verdict FAILs: exit 3), the VSC passes
    assert rc == 3 and (tmp_path / "s" / "planar2_wall_sweep.png").exists()
    out = capsys.readouterr().out
    assert "vsc   rms_motion" in out and "95th pct" in out
    assert "planar2_wall vsc on 6 random plants: PASS" in out
    assert "planar2_wall ctc on 6 random plants: FAIL: 6 of 6 runs fail (motion_error in 6" in out
    assert "  ctc run 0 (plant 0): FAIL: motion_error" in out and "  ctc: 1 more runs FAIL" in out
    doc = json.loads((tmp_path / "s" / "planar2_wall_sweep.json").read_text())
    assert doc["summary"]["ctc"]["failed"] == 6 and doc["summary"]["vsc"]["failed"] == 0
    assert not doc["verdict"]["passed"] and all(r["passed"] for r in doc["verdict"]["runs"]["vsc"])
    assert cli.main(["chattering", "planar2_wall", "--duration", "1.5", "--build-dir", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "boundary layer" in out and "As/K" in out


def test_sweep_vsc_beats_ctc_on_random_plants():
    from hybridgen.study.sweep import sweep
    res = sweep(os.path.join(ROOT, "generated", "planar2_wall"), 8, duration=2.0, workers=2)
    s = res.summary()
    # every run completes; the CTC's runs FAIL their verdict (the motion error of the mismatch), the VSC's pass
    assert s["ctc"]["stopped"] == 0 and s["vsc"]["stopped"] == 0
    assert s["ctc"]["failed"] == 8 and s["vsc"]["failed"] == 0 and s["ctc"]["failed_criteria"]["motion_error"] == 8
    assert s["vsc"]["rms_motion"]["median"] * 10 < s["ctc"]["rms_motion"]["median"]


def test_simulate_with_runtime_gain_overrides(tmp_path, capsys):
    b = str(tmp_path / "b")
    args = ["simulate", "planar2_wall", "--law", "vsc", "--duration", "1.5", "--build-dir", b]
    assert cli.main(args + ["--set", "phi1=0.05", "--out", str(tmp_path / "a.npz")]) == 0
    assert cli.main(args + ["--out", str(tmp_path / "b.npz")]) == 0
    a, d = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    assert not np.allclose(a["u"], d["u"])  # the override reached the C parameter struct
    capsys.readouterr()
    assert cli.main(args + ["--set", "phi1=0.0001"]) == 2  # too thin for dt = 1 ms
    assert "too thin" in capsys.readouterr().err
    assert cli.main(args + ["--set", "K1"]) == 2


def test_simulate_on_the_mujoco_plant(tmp_path, capsys):
    pytest.importorskip("mujoco")
    out = tmp_path / "m.npz"
    args = ["simulate", "planar2_wall", "--law", "vsc", "--plant", "mujoco", "--friction", "0.3", "--duration", "1",
            "--build-dir", str(tmp_path / "b"), "--out", str(out)]
    # a bound the switching law cannot meet on MuJoCo's frictional contact: FAIL, exit 3
    assert cli.main(args + ["--require", "torque_rate=1"]) == 3
    assert "FAIL: torque_rate" in capsys.readouterr().out
    # the default requirements (tune's bounds): the period-average force and velocity, the physics step
    # of a sliding contact (hybridgen.mujoco.plant.default_substeps): PASS
    assert cli.main(args) == 0
    assert "verdict: PASS" in capsys.readouterr().out
    import numpy as np
    data = np.load(out)
    assert str(data["plant"]) == "mujoco" and int(data["status"]) == 0 and data["q"].shape[0] == 1000
    verdict = json.loads(str(data["verdict"]))
    assert bool(data["verdict_passed"]) and verdict["verdict"] == "PASS"
    assert {c["criterion"]: c["threshold"] for c in verdict["checks"]}["torque_rate"] == 1e3
    prov = json.loads(str(data["provenance"]))
    assert prov["mujoco_friction"] == 0.3 and prov["velocity_sampling"] == "average" and int(data["substeps"]) == 128
    capsys.readouterr()
    pkg = tmp_path / "b" / "planar2_wall"
    assert cli.main(["simulate", str(pkg), "--plant", "mujoco"]) == 2          # needs the task, not a package
    assert "--plant" in capsys.readouterr().err
    assert cli.main(["simulate", "planar2_wall", "--plant", "mujoco", "--friction", "-1"]) == 2


def test_runs_export_as_csv_and_json_with_joint_names_and_units(tmp_path):
    import csv
    import json
    build = str(tmp_path / "b")
    for ext in ("csv", "json"):
        assert cli.main(["simulate", "ur5_table", "--law", "vsc", "--duration", "0.2", "--build-dir", build,
                         "--out", str(tmp_path / f"r.{ext}")]) == 0
    spec = json.loads(open(os.path.join(build, "ur5_table", "spec.json")).read())
    lines = open(tmp_path / "r.csv").read().splitlines()
    assert lines[0].startswith("# hybridgen run: ") and lines[1].startswith("# verdict: ")
    run = json.loads(lines[0][len("# hybridgen run: "):])
    assert run["provenance"]["source_hash"] == spec["source_hash"] and run["provenance"]["substeps"] == 1
    assert run["provenance"]["gains"]["lam_cutoff"] == [30.0] and "surface_mu" in run["provenance"]["plant_params"]
    assert json.loads(lines[1][len("# verdict: "):])["verdict"] == "PASS"
    rows = list(csv.reader(line for line in lines if not line.startswith("#")))
    head = rows[0]
    assert len(rows) == 201 and head[0] == "t [s]"
    for j in spec["joints"]:
        assert f"q:{j} [rad]" in head and f"u:{j} [N m]" in head
    assert "z1:position x [m]" in head and "lam:plane [N]" in head and "lamd:plane [N]" in head
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["joints"] == spec["joints"] and doc["status"] == 0 and doc["metrics"]["rms_force"] >= 0
    assert doc["verdict"]["passed"] and doc["verdict"]["verdict"] == "PASS"
    assert doc["provenance"]["runtime"].startswith("hybridgen ") and doc["provenance"]["law"] == "vsc"
    cols = {c["name"]: c for c in doc["columns"]}
    assert cols["t"]["unit"] == "s" and len(cols["t"]["values"]) == 200
    assert [float(r[head.index("lam:plane [N]")]) for r in rows[1:4]] == cols["lam:plane"]["values"][:3]
    assert cli.main(["simulate", "ur5_table", "--build-dir", build, "--out", str(tmp_path / "r.txt")]) == 2


def test_compare_every_law_on_the_scenarios(tmp_path, capsys):
    out = tmp_path / "c"
    # the laws that miss the default requirements under the mismatch FAIL their verdict: exit 3
    assert cli.main(["compare", "planar2_wall", "--scenarios", "nominal,standard-mismatch,monte-carlo",
                     "--mc", "4", "--duration", "1.5", "--build-dir", str(tmp_path / "b"), "--out", str(out)]) == 3
    text = capsys.readouterr().out
    assert "planar2_wall nominal vsc: PASS" in text and "planar2_wall standard-mismatch vsc: PASS" in text
    assert "planar2_wall standard-mismatch ctc: FAIL: motion_error[position y] = " in text
    assert "planar2_wall monte-carlo ctc: FAIL: 4 of 4 runs fail" in text
    rows = json.loads((out / "compare.json").read_text())["rows"]
    assert {(r["scenario"], r["law"]): r["passed"] for r in rows}[("standard-mismatch", "ctc")] is False
    laws = [law["name"] for law in json.loads((tmp_path / "b" / "planar2_wall" / "spec.json").read_text())["laws"]]
    md = (out / "compare.md").read_text().splitlines()
    assert len(md) == 2 + 3 * len(laws)                     # header + one row per scenario and law
    for law in laws:
        assert sum(f"| {law} |" in line for line in md) == 3 and law in text
    assert (out / "planar2_wall_standard-mismatch_laws.png").is_file()
    assert (out / "planar2_wall_laws_summary.png").is_file()
    assert cli.main(["compare", "planar2_wall", "--scenarios", "nominal,windy", "--out", str(out)]) == 2


def test_mujoco_options_without_the_mujoco_plant_are_refused(tmp_path, capsys):
    for flag, value in (("--friction", "0.3"), ("--contact-time", "0.01"), ("--sampling", "instantaneous")):
        rc = cli.main(["simulate", "planar2_wall", flag, value, "--build-dir", str(tmp_path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith(f"hybridgen: error: {flag}: applies to the MuJoCo")


def test_set_reaches_the_plant_parameters(tmp_path, capsys):
    """--set surface_mu=0.3 (a plant parameter, README) changes the plant: the same run as the plant dict."""
    out = tmp_path / "r.npz"
    args = ["simulate", PLANAR_PKG, "--law", "vsc", "--duration", "1.2", "--out", str(out), "--set", "phi1=0.05"]
    assert cli.main(args + ["--set", "contact_stiffness=1e5", "--set", "contact_damping=1e3",
                            "--set", "surface_mu=0.3"]) == 0
    data = np.load(out)
    plant = json.loads(str(data["provenance"]))["plant_params"]
    assert plant["surface_mu"] == [0.3] and plant["contact_stiffness"] == [1e5]
    from hybridgen.runtime import load
    pkg = load(PLANAR_PKG)
    ref = pkg.simulate("vsc", 1.2, plant={"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_mu": 0.3},
                       params=pkg.params(phi1=0.05))
    np.testing.assert_array_equal(data["u"], ref.u)
    capsys.readouterr()
    for bad in ("surface_mu=-1", "sensor_delay=99", "mass_scale=[1,2,3]", "seed=1.5"):
        assert cli.main(["simulate", PLANAR_PKG, "--duration", "0.1", "--set", bad, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "--set: plant parameter" in err and bad.split("=")[0] in err


def test_tasks_lists_the_examples_and_robots_lists_joints_and_limits(capsys):
    from hybridgen.spec.task import example_names
    assert cli.main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert example_names() and all(f"{n} " in out for n in example_names())
    assert "planar2_wall" in out and "example" in out
    assert cli.main(["robots", "ur5"]) == 0
    out = capsys.readouterr().out
    from hybridgen.symbolic.robot import Robot
    r = Robot.from_example("ur5")
    for j, e in zip(r.joint_names, r.effort_limits()):
        assert j in out and f"{e:.4g} N m" in out
    assert "tool0" in out
    assert cli.main(["robots", "no_such_arm"]) == 2


def test_check_and_generate_say_the_ik_found_no_configuration(tmp_path, capsys):
    text = open(os.path.join(ROOT, "hybridgen", "tasks", "ur5_table.toml")).read()
    text = text.replace('"0.5 + 0.1*cos(t)"', '"3.0"').replace("q_guess = [0.0, -1.2, 1.6, -1.97, -1.5708, 0.0]",
                                                              'ik = "limits"')
    path = tmp_path / "far.toml"
    path.write_text(text)
    assert cli.main(["check", str(path)]) == 1
    out, err = capsys.readouterr()
    lines = [ln for ln in (out + err).splitlines() if ln.strip()]
    assert len(lines) == 1 and "the inverse kinematics found no configuration" in lines[0]
    assert "singular" not in lines[0]
    assert cli.main(["generate", str(path), "--out", str(tmp_path / "pkg")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("hybridgen: error")]
    assert len(err) == 1 and "inverse kinematics found no configuration" in err[0]
    assert not (tmp_path / "pkg").exists()
