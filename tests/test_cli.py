"""The command-line interface end to end (generate, build, simulate, sweep, chattering)."""

import os

import pytest

import numpy as np

from hybridgen import cli
from conftest import ROOT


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
    assert rc == 0 and (tmp_path / "s" / "planar2_wall_sweep.png").exists()
    out = capsys.readouterr().out
    assert "vsc   rms_motion" in out and "95th pct" in out
    assert cli.main(["chattering", "planar2_wall", "--duration", "1.5", "--build-dir", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "boundary layer" in out and "As/K" in out


def test_sweep_vsc_beats_ctc_on_random_plants():
    from hybridgen.study.sweep import sweep
    res = sweep(os.path.join(ROOT, "generated", "planar2_wall"), 8, duration=2.0, workers=2)
    s = res.summary()
    assert s["ctc"]["failed"] == 0 and s["vsc"]["failed"] == 0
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
    assert cli.main(["simulate", "planar2_wall", "--law", "vsc", "--plant", "mujoco", "--friction", "0.3",
                     "--duration", "1", "--build-dir", str(tmp_path / "b"), "--out", str(out)]) == 0
    import numpy as np
    data = np.load(out)
    assert str(data["plant"]) == "mujoco" and int(data["status"]) == 0 and data["q"].shape[0] == 1000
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
    rows = list(csv.reader(open(tmp_path / "r.csv")))
    head = rows[0]
    assert len(rows) == 201 and head[0] == "t [s]"
    for j in spec["joints"]:
        assert f"q:{j} [rad]" in head and f"u:{j} [N m]" in head
    assert "z1:position x [m]" in head and "lam:plane [N]" in head and "lamd:plane [N]" in head
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["joints"] == spec["joints"] and doc["status"] == 0 and doc["metrics"]["rms_force"] >= 0
    cols = {c["name"]: c for c in doc["columns"]}
    assert cols["t"]["unit"] == "s" and len(cols["t"]["values"]) == 200
    assert [float(r[head.index("lam:plane [N]")]) for r in rows[1:4]] == cols["lam:plane"]["values"][:3]
    assert cli.main(["simulate", "ur5_table", "--build-dir", build, "--out", str(tmp_path / "r.txt")]) == 2


def test_compare_every_law_on_the_scenarios(tmp_path, capsys):
    out = tmp_path / "c"
    assert cli.main(["compare", "planar2_wall", "--scenarios", "nominal,standard-mismatch,monte-carlo",
                     "--mc", "4", "--duration", "1.5", "--build-dir", str(tmp_path / "b"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    import json
    laws = [law["name"] for law in json.loads((tmp_path / "b" / "planar2_wall" / "spec.json").read_text())["laws"]]
    md = (out / "compare.md").read_text().splitlines()
    assert len(md) == 2 + 3 * len(laws)                     # header + one row per scenario and law
    for law in laws:
        assert sum(f"| {law} |" in line for line in md) == 3 and law in text
    assert (out / "planar2_wall_standard-mismatch_laws.png").is_file()
    assert (out / "planar2_wall_laws_summary.png").is_file()
    assert cli.main(["compare", "planar2_wall", "--scenarios", "nominal,windy", "--out", str(out)]) == 2
