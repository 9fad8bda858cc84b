"""Acceptance of issue 21 on five tasks for arms and surfaces not shipped before, as a user runs them.

    python bench/user_tasks.py [--markdown] [--json out/user_tasks.json] [--write] [TASK ...]

For each task (default: the three new examples and the two test-only tasks of issue 21):

1. ``hybridgen check TASK``: passes, or fails in one clear line;
2. ``hybridgen tune TASK --write`` on a copy of the task (``--write``: on the task itself), timed,
   with its progress lines on stderr (the default time budget, 240 s, is part of the run);
3. the tuned variable-structure law, 5 s, on the ``standard-mismatch`` plant (the task's
   ``[simulation]`` integrator and substeps, as tune wrote them), held to tune's bounds: RMS motion
   error after 1 s per coordinate 2e-3 (m or rad), RMS force error after 1 s 0.5 N, RMS torque rate
   1e3 N m/s, the peak torque of every joint within its effort limit, the run complete;
4. the same on MuJoCo with surface friction 0.3 (``--plant mujoco --friction 0.3``: a stiff contact,
   the controller fed the period average of the contact force), held to the same motion, torque and
   completion bounds (no contact lost) and to the force bounds of ``bench/real_contact.py``: the
   mean force error after 1 s within tune's 0.5 N and the RMS of its 10 ms moving average below
   2 N.  MuJoCo's contact micro-bounces while the tool slides (README, "On a real contact"), so the
   raw RMS force error and the torque rate there are reported, not held to tune's bounds.

Prints one row per task and plant: the tune time, every figure against its bound, PASS or FAIL
(with the figures that failed).

``--no-tune`` skips step 2 and runs the tasks' current gains (e.g. after a ``--write`` run).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

#: (arm and surface, task file)
TASKS = (
    ("UR10 on a ball", "examples/tasks/ur10_ball.toml"),
    ("UR3 on a vertical wall", "examples/tasks/ur3_wall.toml"),
    ("TIAGo arm (light wrist) on a table", "examples/tasks/tiago_table.toml"),
    ("Panda on a ball", "tests/tasks/panda_sphere.toml"),
    ("UR5, heading through 180 deg", "tests/tasks/ur5_heading_pi.toml"),
)
BOUNDS = {"rms_motion": 2e-3, "rms_force": 0.5, "rms_torque_rate": 1e3, "torque_ratio": 1.0}


def _cli(*args, stream=False):
    """``python cli.py ARGS``: (exit code, stdout, stderr, seconds); ``stream``: stderr passes through."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), *args], cwd=ROOT, text=True,
                       stdout=subprocess.PIPE, stderr=None if stream else subprocess.PIPE)
    return p.returncode, p.stdout, p.stderr or "", time.perf_counter() - t0


#: MuJoCo: the force bounds of bench/real_contact.py (mean error, RMS of the 10 ms average)
MUJOCO_BOUNDS = {"rms_motion": 2e-3, "mean_force": 0.5, "force_10ms": 2.0, "torque_ratio": 1.0}


def figures(res, limits) -> dict:
    """Tune's figures of one run: worst coordinate's RMS motion error, RMS force error, RMS torque
    rate, peak torque over the effort limit (after 1 s where the figures are RMS), and the mean force
    error and the RMS of its 10 ms moving average after 1 s (worst constraint)."""
    import numpy as np
    after = res.t >= 1.0
    e = res.e[after]
    m = res.metrics
    lim = np.asarray(limits, dtype=float)
    peak = np.max(np.abs(res.u), axis=0) if res.u.size else np.zeros(lim.size)
    full = res.steps == int(round(5.0 / res.dt))
    err = res.lam - res.lamd
    w = max(1, int(round(0.010 / res.dt)))
    ma = [np.convolve(err[:, j], np.ones(w) / w, mode="valid")[res.t[w - 1:] >= 1.0] for j in range(err.shape[1])]
    mean = err[after].mean(axis=0) if after.any() else np.full(err.shape[1], np.nan)
    return {"rms_motion": float(np.max(np.sqrt(np.mean(e ** 2, axis=0)))) if e.size else float("nan"),
            "rms_force": m["rms_force"], "rms_torque_rate": m["rms_torque_rate"],
            "torque_ratio": float(np.max(np.where(np.isfinite(lim), peak / lim, 0.0))),
            "mean_force": float(np.max(np.abs(mean))),
            "force_10ms": float(max(np.sqrt(np.mean(c ** 2)) if c.size else np.nan for c in ma)),
            "complete": bool(full and res.status == 0), "status": res.message,
            "substeps": res.substeps, "integrator": res.integrator}


def verdict(f, bounds) -> tuple[bool, list]:
    """(PASS, names of the failed criteria)."""
    bad = [k for k, b in bounds.items() if not f[k] <= b]
    if not f["complete"]:
        bad.append("incomplete: " + f["status"])
    return not bad, bad


def run_task(path: str, write: bool, work: str, do_tune: bool = True) -> dict:
    """check, tune --write (timed), then the tuned VSC on the mismatched plant and on MuJoCo."""
    from hybridgen.codegen import generate
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    from hybridgen.runtime import load
    from hybridgen.symbolic.task import load_task
    src = os.path.join(ROOT, path)
    target = src if write else os.path.join(work, os.path.basename(path))
    if not write:
        shutil.copy(src, target)
    rc, out, err, _ = _cli("check", target)
    check = "pass" if rc == 0 else (err.strip().splitlines() or ["?"])[-1]
    row = {"task": path, "check": check}
    if rc != 0:
        return row
    name = os.path.splitext(os.path.basename(target))[0]
    if do_tune:
        print(f"== {name}: tune --write", file=sys.stderr, flush=True)
        rc, out, err, secs = _cli("tune", target, "--write", "--out", os.path.join(work, "tune"),
                                  "--build-dir", os.path.join(work, "pk"), stream=True)
        row.update(tune_s=secs, tune_rc=rc, tune_tail=out.strip().splitlines()[-1] if out.strip() else "")
        if rc != 0:
            return row
    else:
        row.update(tune_s=float("nan"), tune_rc=0)
    task = load_task(target)
    folder = os.path.join(work, "tuned", task.name)
    generate(task, folder)
    pkg = load(folder)
    limits = task.robot.effort_limits()
    runs = {}
    r = pkg.simulate("vsc", 5.0, plant="standard-mismatch")
    runs["standard-mismatch"] = figures(r, limits)
    xml = build_mjcf(task, friction=0.3)
    r = simulate_mujoco(pkg, xml, "vsc", 5.0)
    runs["mujoco, friction 0.3"] = figures(r, limits)
    for plant, f in runs.items():
        f["pass"], f["failed"] = verdict(f, MUJOCO_BOUNDS if plant.startswith("mujoco") else BOUNDS)
    row["runs"] = runs
    return row


def table(rows, markdown: bool) -> str:
    """The acceptance table (text or Markdown)."""
    head = ["task", "check", "tune (s)", "plant", "substeps", "RMS motion, worst coord. (m or rad) / 2e-3",
            "RMS force error (N) / 0.5", "mean force error (N) / 0.5", "10 ms force RMS (N) / 2",
            "RMS torque rate (N m/s) / 1e3", "peak torque / limit", "verdict"]
    lines = []
    for row in rows:
        base = [row["task"], row["check"] if row["check"] == "pass" else "FAIL: " + row["check"]]
        if "runs" not in row:
            why = row.get("tune_tail", "") if "tune_s" in row else ""
            lines.append(base + [f"{row.get('tune_s', float('nan')):.0f}"] + ["-"] * 8 +
                         [f"FAIL ({'tune: ' + why if why else 'check'})"])
            continue
        for plant, f in row["runs"].items():
            sub = f"{f['integrator']} {f['substeps']}"
            note = " (reported)" if plant.startswith("mujoco") else ""
            lines.append(base + [f"{row['tune_s']:.0f}", plant, sub, f"{f['rms_motion']:.2e}",
                                 f"{f['rms_force']:.2e}{note}", f"{f['mean_force']:.2e}",
                                 f"{f['force_10ms']:.2e}", f"{f['rms_torque_rate']:.2e}{note}",
                                 f"{f['torque_ratio']:.2f}",
                                 "PASS" if f["pass"] else "FAIL (" + ", ".join(f["failed"]) + ")"])
    if markdown:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(cells) + " |" for cells in lines]
        return "\n".join(out)
    widths = [max(len(str(c)) for c in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:{w}s}}" for w in widths)
    return "\n".join([fmt.format(*head)] + [fmt.format(*map(str, cells)) for cells in lines])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", help="task files (default: the five of issue 21)")
    ap.add_argument("--write", action="store_true", help="tune --write the task files themselves (not copies)")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    ap.add_argument("--no-tune", action="store_true", help="run the tasks' current gains (no tune)")
    ap.add_argument("--json", default=None, help="write the rows as JSON")
    args = ap.parse_args(argv)
    paths = args.tasks or [p for _, p in TASKS]
    work = tempfile.mkdtemp(prefix="hybridgen-user-tasks-")
    rows = []
    try:
        for p in paths:
            rows.append(run_task(p, args.write, work, do_tune=not args.no_tune))
            print(table(rows[-1:], False), file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(table(rows, args.markdown))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    ok = all("runs" in r and all(f["pass"] for f in r["runs"].values()) for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
