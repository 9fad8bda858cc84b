"""The generation pipeline: one model per generation, atomic packages, reuse by content hash."""

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from conftest import ROOT
from hybridgen import cli
from hybridgen.codegen import generate
from hybridgen.codegen.reuse import is_reuse_possible, source_hash
from hybridgen.symbolic import projection
from hybridgen.symbolic.task import load_task

TASK_FILE = os.path.join(ROOT, "hybridgen", "tasks", "planar2_wall.toml")


def test_each_model_is_built_once_per_generate(tmp_path, monkeypatch):
    built = []
    init = projection.TaskModel.__init__

    def counting(self, *a, **kw):
        built.append(1)
        init(self, *a, **kw)

    monkeypatch.setattr(projection.TaskModel, "__init__", counting)
    task = load_task("planar2_wall")
    generate(task, str(tmp_path / "pkg"))
    assert len(built) == 1


def test_a_failed_generate_leaves_nothing_behind_and_keeps_the_old_package(tmp_path, monkeypatch):
    from hybridgen.codegen import pipeline
    task = load_task("planar2_wall")
    out = tmp_path / "pkg"
    generate(task, str(out))
    before = {f: (out / f).read_bytes() for f in os.listdir(out)}

    def broken(*a, **kw):
        raise RuntimeError("template exploded")

    monkeypatch.setattr(pipeline, "_env", broken)
    with pytest.raises(RuntimeError):
        generate(task.with_gains(K1=7.0), str(out))
    assert {f: (out / f).read_bytes() for f in os.listdir(out)} == before   # old package intact
    assert sorted(os.listdir(tmp_path)) == ["pkg"]                           # no temporary folder left
    with pytest.raises(RuntimeError):
        generate(task, str(tmp_path / "fresh"))
    assert not (tmp_path / "fresh").exists()


def test_source_hash_follows_what_the_package_is_made_from(tmp_path):
    a = tmp_path / "a.toml"
    shutil.copy(TASK_FILE, a)
    h = source_hash(str(a))
    assert h == source_hash(str(a)) and h != source_hash(str(a), "float")
    a.write_text(a.read_text().replace("K1 = 20", "K1 = 21"))
    assert source_hash(str(a)) != h


def test_simulate_reuses_an_up_to_date_package_and_regenerates_a_stale_one(tmp_path, capsys):
    task = tmp_path / "planar2_wall.toml"
    shutil.copy(TASK_FILE, task)
    build = tmp_path / "b"
    args = ["simulate", str(task), "--law", "vsc", "--duration", "0.3", "--build-dir", str(build),
            "--out", str(tmp_path / "r.npz")]
    assert cli.main(args) == 0
    spec = json.loads((build / "planar2_wall" / "spec.json").read_text())
    assert spec["source_hash"] == source_hash(str(task))
    stamp = os.path.getmtime(build / "planar2_wall" / "spec.json")
    capsys.readouterr()
    assert cli.main(args) == 0
    assert "reusing" in capsys.readouterr().err
    assert os.path.getmtime(build / "planar2_wall" / "spec.json") == stamp
    task.write_text(task.read_text().replace("K1 = 20", "K1 = 21"))
    assert not is_reuse_possible(str(build / "planar2_wall"), source_hash(str(task)))
    assert cli.main(args) == 0
    assert "reusing" not in capsys.readouterr().err
    spec = json.loads((build / "planar2_wall" / "spec.json").read_text())
    assert spec["params"][0]["name"] == "K1" and spec["params"][0]["default"] == [21.0]


def test_simulate_runs_an_existing_package_as_it_is_float_included(tmp_path):
    pkg = tmp_path / "pf"
    assert cli.main(["generate", "planar2_wall", "--real", "float", "--out", str(pkg)]) == 0
    (pkg / "spec.json").write_text((pkg / "spec.json").read_text())      # untouched, but newer
    assert cli.main(["simulate", str(pkg), "--law", "vsc", "--duration", "0.5",
                     "--out", str(tmp_path / "f.npz")]) == 0
    import numpy as np
    data = np.load(tmp_path / "f.npz")
    assert int(data["status"]) == 0 and data["q"].shape[0] == 500


def test_cli_arguments_are_checked_before_any_work(tmp_path, capsys):
    build = tmp_path / "b"
    bad = [
        (["simulate", "planar2_wall", "--plant", "wobbly"], "--plant"),
        (["simulate", "planar2_wall", "--out", str(tmp_path / "missing" / "r.npz")], "--out"),
        (["simulate", "planar2_wall", "--out", str(tmp_path)], "--out"),
        (["simulate", "planar2_wall", "--duration", "-1"], "--duration"),
        (["simulate", "planar2_wall", "--duration", "nan"], "--duration"),
        (["sweep", "planar2_wall", "--n", "0"], "--n"),
        (["check", "planar2_wall", "--samples", "-3"], "--samples"),
        (["simulate", "no_such_task"], "no task file"),
    ]
    for args, key in bad:
        t0 = time.perf_counter()
        assert cli.main(args + ["--build-dir", str(build)] if args[0] != "check" else args) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and key in err[0] and "Traceback" not in err[0], (args, err)
        assert time.perf_counter() - t0 < 5, args          # refused before generating anything
    assert not build.exists()
    (tmp_path / "file").write_text("x")
    assert cli.main(["generate", "planar2_wall", "--out", str(tmp_path / "file" / "pkg")]) == 2
    assert "--out" in capsys.readouterr().err


def test_an_unknown_law_is_refused_before_generation(tmp_path, capsys):
    assert cli.main(["simulate", "planar2_wall", "--law", "nope", "--build-dir", str(tmp_path / "b")]) == 2
    assert "--law" in capsys.readouterr().err and not (tmp_path / "b").exists()


def test_version_flag():
    out = subprocess.run([sys.executable, "cli.py", "--version"], cwd=ROOT, capture_output=True, text=True)
    from hybridgen import __version__
    assert out.returncode == 0 and out.stdout.strip() == f"hybridgen {__version__}"


def test_every_command_and_option_has_help():
    import argparse
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, p in sub.choices.items():
        if not p.description and not any(c.dest == name and c.help for c in sub._choices_actions):
            missing.append(name)
        for action in p._actions:
            if not isinstance(action, argparse._HelpAction) and not (action.help or "").strip():
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, missing
