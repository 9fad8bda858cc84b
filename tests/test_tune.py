"""hybridgen tune (issue 11.3): the uncertainty box, the designed gains against their bounds,
a small validation sweep and the --write round trip."""

import json
import os
import shutil
import tomllib

import numpy as np
import pytest

from conftest import ROOT
from hybridgen.errors import TaskError
from hybridgen import interface
from hybridgen.interface import UNCERTAINTY_BOX

TASK = os.path.join(ROOT, "hybridgen", "tasks", "planar2_wall.toml")


# --------------------------------------------------------------------------- --uncertainty
def test_uncertainty_parser():
    from hybridgen.design.tune import parse_uncertainty
    assert parse_uncertainty(None) == UNCERTAINTY_BOX
    box = parse_uncertainty("mass=0.9..1.2, payload=0..2,viscous=0.1..0.1,coulomb=0")
    assert box["mass_scale"] == (0.9, 1.2) and box["payload"] == (0.0, 2.0)
    assert box["viscous"] == (0.1, 0.1) and box["coulomb"] == (0.0, 0.0)
    assert box["lam_noise"] == UNCERTAINTY_BOX["lam_noise"]          # not named: the standard box
    assert parse_uncertainty("lam_noise=0..0.2")["lam_noise"] == (0.0, 0.2)


@pytest.mark.parametrize("text, words", [
    ("mass", "NAME=LOW..HIGH"),
    ("mass=1.5..0.8", "LOW must be <= HIGH"),
    ("mass=0..1", "must be > 0"),
    ("viscous=-1..1", "must be >= 0"),
    ("inertia=1..2", "unknown plant parameter"),
    ("payload=a..b", "two numbers"),
    ("payload=0..inf", "finite"),
    ("payload=0..1,payload=0..2", "twice"),
    ("payload=0..1,,", "empty entry"),
])
def test_uncertainty_errors(text, words):
    from hybridgen.design.tune import parse_uncertainty
    with pytest.raises(TaskError) as err:
        parse_uncertainty(text)
    assert str(err.value).startswith("--uncertainty: ") and words in str(err.value)
    assert "\n" not in str(err.value)


# --------------------------------------------------------------------------- the design
@pytest.fixture(scope="module")
def planar_design():
    from hybridgen.design.tune import design
    from hybridgen.symbolic.task import load_task
    task = load_task(TASK)
    return task, design(task)


def test_designed_gains_meet_their_bounds(planar_design):
    from hybridgen.design.tune import zoh_phase_margin
    from hybridgen.spec.gains import Gains
    task, d = planar_design
    g, b, dt = d.gains, d.bounds, task.settings.period
    # the reaching condition: K above the equivalent disturbance bound of every channel
    assert np.all(g["Ks1"] > b["d1"]) and np.all(g["Ks2"] > b["d2"])
    assert np.all(b["d1"] > 0)
    # the boundary layers: the sampled-loop condition the generator checks, with margin
    pairs = [("Ks1", "phi1", "As1")]
    pairs.append(("Ks2", "phi2", "As2"))
    for K, phi, As in pairs:
        a = np.abs(np.diag(g[As]))
        assert np.all(g[phi] > g[K] * dt / (2 - a * dt))
        assert np.all((a + g[K] / g[phi]) * dt <= 1.0)
    # the delayed force loop
    assert np.all((g["K3"] + np.abs(np.diag(g["As2"])) + g["Ks2"] / g["phi2"]) * dt < 1.0)
    # K1, K2: critically damped, stable with the phase margin at the control period (zero-order hold)
    assert np.allclose(g["K1"] ** 2, 4 * g["K2"], rtol=1e-3)
    for wn in np.sqrt(g["K2"]):
        pm, rho = zoh_phase_margin(float(wn), dt)
        assert rho < 1 and pm >= d.requirements.phase_margin
    assert zoh_phase_margin(2.5 / dt, dt)[1] > 1 or zoh_phase_margin(2.5 / dt, dt)[0] < 0
    Gains(**{k: g.get(k, getattr(task.gains, k)) for k in Gains.DEFAULTS}).validate("tune", period=dt)
    # the table names every designed gain with its bound
    assert set(d.gains) <= {r[0] for r in d.rows} and {"Ks1", "phi1", "K3"} <= set(d.gains)


def test_disturbance_grows_with_the_box(planar_design):
    from hybridgen.design.tune import design
    task, d = planar_design
    small = dict(UNCERTAINTY_BOX, mass_scale=(0.95, 1.05), payload=(0.0, 0.1), viscous=(0.0, 0.1), coulomb=(0, 0.04))
    d2 = design(task, box=small)
    assert np.all(d2.bounds["d1"] < d.bounds["d1"]) and np.all(d2.gains["Ks1"] < d.gains["Ks1"])


def test_validation_sweep_meets_the_acceptance(planar_design):
    from hybridgen.design.validate import validate
    task, d = planar_design
    v = validate(os.path.join(ROOT, "generated", "planar2_wall"), 12, d.gains, box=d.box, limits=d.bounds["umax"],
                 req=d.requirements, seed=3, workers=1)
    s = v.summary()
    assert v.ok, v.table()
    assert s["failed"] == 0 and s["n"] == 12
    assert s["rms_motion"]["max"] <= 2e-3 and s["rms_force"]["max"] <= 0.5
    assert s["rms_torque_rate"]["max"] <= 1e3
    assert "rms_motion" in v.table()


# --------------------------------------------------------------------------- sequential validation (issue 25)
def test_miss_rate_bound_is_the_clopper_pearson_limit():
    from math import comb
    from hybridgen.design.validate import miss_rate_bound
    # zero misses: the closed form, and the confidence it states: P(0 misses in n | p = bound) = alpha
    for n in (1, 50, 200):
        p = miss_rate_bound(n)
        assert abs((1 - p) ** n - 0.05) < 1e-12
    assert abs(miss_rate_bound(50) - 0.0582) < 1e-4 and abs(miss_rate_bound(200) - 0.0149) < 1e-4
    # k misses: the binomial tail at the limit is alpha (the definition of the one-sided upper limit)
    for n, k in ((50, 1), (200, 3), (20, 19)):
        p = miss_rate_bound(n, k)
        assert abs(sum(comb(n, j) * p ** j * (1 - p) ** (n - j) for j in range(k + 1)) - 0.05) < 1e-9
    assert miss_rate_bound(10, 10) == 1.0 and miss_rate_bound(0) == 1.0


def _strict(req, **kw):
    from dataclasses import replace
    return replace(req, **kw)


@pytest.mark.parametrize("workers", [1, 2])
def test_sequential_sweep_stops_at_the_first_miss_with_the_full_sweeps_runs(planar_design, workers):
    from hybridgen.design.validate import CHUNK, misses, validate
    task, d = planar_design
    folder = os.path.join(ROOT, "generated", "planar2_wall")
    # a bound that some plants miss: the median RMS motion error of a full sweep
    full = validate(folder, 20, d.gains, box=d.box, limits=d.bounds["umax"], req=d.requirements, seed=4, workers=1,
                    integrator="rosenbrock")
    bound = float(np.median(full.values("rms_motion")))
    req = _strict(d.requirements, motion_error=bound)
    first = next(k for k, r in enumerate(full.runs) if misses(r, {"rms_motion": bound}))
    seq = validate(folder, 20, d.gains, box=d.box, limits=d.bounds["umax"], req=req, seed=4, workers=workers,
                   integrator="rosenbrock", sequential=True)
    # stops at the end of the chunk that holds the first miss, whatever the number of workers ...
    assert len(seq.runs) == min(20, (first // CHUNK + 1) * CHUNK) < 20 and seq.stopped
    # ... with exactly the runs of the full sweep up to there (same plants, same figures)
    assert seq.plants == full.plants[:len(seq.runs)]
    for a, b in zip(seq.runs, full.runs):
        assert a["rms_motion"] == b["rms_motion"] and a["rms_force"] == b["rms_force"]
    assert seq.failures() == ["motion"] and "stopped at the first miss" in seq.table()
    # the decision is the full sweep's
    assert validate(folder, 20, d.gains, box=d.box, limits=d.bounds["umax"], req=req, seed=4, workers=1,
                    integrator="rosenbrock").failures() == ["motion"]


def test_prior_runs_count_towards_the_final_sweep(planar_design):
    from hybridgen.design.validate import validate
    from hybridgen.interface import NOISE_SEEDS
    task, d = planar_design
    folder = os.path.join(ROOT, "generated", "planar2_wall")
    kw = dict(box=d.box, limits=d.bounds["umax"], req=d.requirements, workers=1, integrator="rosenbrock")
    rnd = validate(folder, 6, d.gains, seed=11, sequential=True, margin=0.8, **kw)
    assert rnd.ok and not rnd.stopped
    final = validate(folder, 10, d.gains, seed=0, sequential=True, margin=1.0, prior=rnd, **kw)
    assert final.reused == 6 and len(final.runs) == 10 and final.runs[:6] == rnd.runs
    assert final.plants[:6] == rnd.plants
    # the new plants are fresh draws with their own noise seeds
    seeds = [p[name] for p in final.plants for name in NOISE_SEEDS]
    assert len(set(seeds)) == len(seeds)
    # a prior held to a looser margin than the sweep's does not count
    loose = validate(folder, 10, d.gains, seed=0, sequential=True, margin=0.5, prior=rnd, **kw)
    assert loose.reused == 0
    s = final.summary()
    assert s["reused"] == 6 and s["misses"] == 0 and abs(s["miss_rate_bound_95"] - (1 - 0.05 ** 0.1)) < 1e-12


# --------------------------------------------------------------------------- --write
def test_rewrite_gains_keeps_the_rest():
    from hybridgen.design.taskfile import rewrite_gains
    text = ("name = 'x'  # a comment\n[gains]   # defaults\nK1 = 20\nKs1 = [\n  1,\n  2,\n]  # old\n"
            "Kp_rc = 5  # someone else's gain\n\n[simulation]\nduration = 2.0\n")
    out = rewrite_gains(text, {"K1": 30.0, "Ks1": [3.5, 4.0], "phi1": [0.01, 0.02]}, comment="tuned")
    data = tomllib.loads(out)
    assert data["gains"] == {"K1": 30, "Ks1": [3.5, 4], "phi1": [0.01, 0.02], "Kp_rc": 5}
    assert "name = 'x'  # a comment\n[gains]   # defaults\n# tuned\n" in out
    assert "Kp_rc = 5  # someone else's gain" in out and out.endswith("[simulation]\nduration = 2.0\n")
    assert rewrite_gains(out, {"K1": 30.0, "Ks1": [3.5, 4.0], "phi1": [0.01, 0.02]}, comment="tuned") == out
    # no [gains] table: one is inserted before [simulation]
    out2 = rewrite_gains("name = 'x'\n[simulation]\nduration = 2.0\n", {"K3": 40.0})
    assert tomllib.loads(out2)["gains"] == {"K3": 40} and out2.index("[gains]") < out2.index("[simulation]")
    with pytest.raises(TaskError):
        rewrite_gains("name = 'x'\ngains.K1 = 3\n", {"K1": 1.0})


def test_tune_write_round_trip(tmp_path, capsys):
    from hybridgen.cli import main
    from hybridgen.spec.task import load_spec
    path = str(tmp_path / "planar2_wall.toml")
    shutil.copy(TASK, path)
    before = open(path).read()
    rc = main(["tune", path, "--n", "8", "--n-tune", "8", "--write", "--out", str(tmp_path / "out"),
               "--build-dir", str(tmp_path / "pk"), "--uncertainty", "mass=0.9..1.3,payload=0..0.5"])
    captured = capsys.readouterr()
    out = captured.out
    assert rc == 0, out
    # a progress line with the runs done for every sweep (stderr)
    assert "planar2_wall: round 1: 8/8 runs (100 %)" in captured.err
    assert "Ks1" in out and "phi1" in out and "> K dt/(2 - |As| dt)" in out and "failed runs" in out
    assert os.path.isfile(tmp_path / "out" / "planar2_wall_tune.png")
    after = open(path).read()
    written = tomllib.loads(after)["gains"]
    spec = load_spec(path)
    from hybridgen.design.tune import design
    from hybridgen.symbolic.task import load_task
    assert set(design(load_task(path)).gains) <= set(written)
    # every law's gains are designed (the baselines' too: compare on a new arm is fair)
    assert {g for d in interface.LAWS for g in d.gains} <= set(written)
    assert np.all(np.asarray(spec.gains.phi1) > 0)
    # the plant integration the validation ran is written too (so the task meets its bound as simulated)
    report = json.load(open(tmp_path / "out" / "planar2_wall_tune.json"))["validation"]
    sim = tomllib.loads(after)["simulation"]
    assert sim["integrator"] == report["integrator"] == "rosenbrock"
    assert sim["substeps"] == report["substeps"] == spec.settings.substeps
    assert spec.settings.integrator == "rosenbrock"
    # everything outside [gains] and those two keys is kept byte for byte
    drop = ('# designed by hybridgen tune (see README, Tuning)\n', 'integrator = "rosenbrock"\n',
            f'substeps = {sim["substeps"]}\n')
    strip = lambda s: s[:s.index("[gains]")] + s[s.index("[control]"):]  # noqa: E731
    tail = strip(after)
    for line in drop:
        tail = tail.replace(line, "", 1)
    assert tail == strip(before)


def test_tune_argument_errors(capsys):
    from hybridgen.cli import main
    assert main(["tune", TASK, "--uncertainty", "mass=2..1"]) == 2
    assert "--uncertainty: mass_scale: LOW must be <= HIGH" in capsys.readouterr().err
    assert main(["tune", "no_such_task"]) == 2
    assert main(["tune", os.path.join(ROOT, "generated", "planar2_wall")]) == 2
    assert "give the task, not a package folder" in capsys.readouterr().err
    assert main(["tune", TASK, "--n", "0"]) == 2


# --------------------------------------------------------------------------- progress and time budget
def test_progress_line_has_an_eta_and_the_budget_names_the_stage():
    from hybridgen.errors import BudgetError
    from hybridgen.study.progress import Budget, Progress
    now = [0.0]
    lines = []
    p = Progress("t: sweep", 10, lines.append, every=2.0, clock=lambda: now[0])
    for k in range(1, 11):
        now[0] = 1.0 * k
        p(k)
    # at most one line every 2 s, and always the last
    assert lines[0] == "t: sweep: 1/10 runs (10 %), 1 s elapsed, ETA 9 s"
    assert lines[-1] == "t: sweep: 10/10 runs (100 %), 10 s elapsed"
    assert len(lines) == 6
    b = Budget(5.0, clock=lambda: now[0])
    now[0] += 4.0
    b.check("round 1")
    now[0] += 2.0
    with pytest.raises(BudgetError, match=r"time budget of 5 s is spent \(round 2, after 6 s\)"):
        b.check("round 2")


def test_tune_out_of_time_fails_in_one_line(tmp_path, capsys):
    from hybridgen.cli import main
    rc = main(["tune", TASK, "--n", "8", "--n-tune", "8", "--time-budget", "0.01", "--out", str(tmp_path / "o"),
               "--build-dir", str(tmp_path / "pk")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert "time budget of 0 s is spent (before round 1" in err[-1] and "raise --time-budget" in err[-1]
