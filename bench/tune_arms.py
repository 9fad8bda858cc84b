"""Acceptance of ``hybridgen tune`` (issue 11.3): tune one task per shipped robot family, then a
200-plant sweep over the standard uncertainty box with the variable-structure law.

    python bench/tune_arms.py [--n 200] [--markdown] [--json out/tune_arms.json] [TASK ...]

Prints one row per arm (median and 95th percentile of every figure, the worst run, failed
runs) and the time of each tune (design + generation + the validation sweeps).  The bounds:
0 failed runs, RMS motion error after 1 s <= 2e-3 per coordinate, RMS force error <= 0.5 N,
RMS torque rate <= 1e3 N m/s, peak torque of every joint within its effort limit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

#: one task per robot family: (arm, task)
ARMS = (
    ("planar 2-link", "planar2_wall"),
    ("Panda", "panda_plane"),
    ("UR5", "ur5_table"),
    ("Kinova Jaco2", "examples/tasks/kinova_plane.toml"),
    ("Unitree Z1", "examples/tasks/z1_tilted_plane.toml"),
    ("xArm7", "examples/tasks/xarm_plane.toml"),
    ("SO-ARM101", "examples/tasks/so_arm_plane.toml"),
)


def main(argv=None) -> int:
    from hybridgen.design.tune import Requirements, tune
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", help="tasks (default: one per robot family)")
    ap.add_argument("--n", type=int, default=200, help="plants of the acceptance sweep (default 200)")
    ap.add_argument("--build-dir", default=os.path.join(ROOT, "out", "packages"), help="package folder")
    ap.add_argument("--markdown", action="store_true", help="print the table in Markdown")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    arms = [(t, t) for t in args.tasks] if args.tasks else ARMS
    rows = []
    for arm, task in arms:
        path = os.path.join(ROOT, task) if task.endswith(".toml") and not os.path.isabs(task) else task
        t0 = time.perf_counter()
        d, v, hist = tune(path, req=Requirements(), n=args.n, build_dir=args.build_dir,
                          progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True))
        dt = time.perf_counter() - t0
        s = v.summary()
        rows.append({"arm": arm, "task": d.task, "n": s["n"], "failed": s["failed"], "rounds": len(hist),
                     "substeps": v.substeps, "integrator": v.integrator, "time": dt, "ok": v.ok,
                     **{k: s[k] for k in ("rms_motion", "rms_force", "rms_torque_rate", "torque_ratio")}})
        print(v.table(), file=sys.stderr)
    print(table(rows, markdown=args.markdown))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0 if all(r["ok"] for r in rows) else 1


def table(rows, markdown: bool = False) -> str:
    """One row per arm: median / 95th percentile of every figure, failed runs, tune time."""
    cols = ("rms_motion", "rms_force", "rms_torque_rate", "torque_ratio")
    if markdown:
        out = ["| arm | task | plants | failed | RMS motion error, worst coordinate (m or rad) | RMS force error (N) "
               "| RMS torque rate (N m/s) | peak torque / effort limit | tune (s) |",
               "|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            cells = [f"{r[c]['median']:.2e} / {r[c]['p95']:.2e}" for c in cols]
            cells[3] = "n/a (no limits)" if r["torque_ratio"]["max"] == 0 else \
                f"{r['torque_ratio']['median']:.2f} / {r['torque_ratio']['p95']:.2f}"
            out.append(f"| {r['arm']} | `{r['task']}` | {r['n']} | {r['failed']} | " + " | ".join(cells) +
                       f" | {r['time']:.0f} |")
        out.append("")
        out.append("Each cell: median / 95th percentile over the plants; bounds 2e-3, 0.5, 1e3 and 1.")
        return "\n".join(out)
    head = (f"{'task':18s} {'n':>4s} {'fail':>4s} {'motion med':>10s} {'p95':>9s} {'force med':>9s} {'p95':>9s} "
            f"{'rate med':>9s} {'p95':>9s} {'torque med':>10s} {'p95':>6s} {'time s':>6s}  ok")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['task']:18s} {r['n']:4d} {r['failed']:4d} {r['rms_motion']['median']:10.2e} "
                     f"{r['rms_motion']['p95']:9.2e} {r['rms_force']['median']:9.2e} {r['rms_force']['p95']:9.2e} "
                     f"{r['rms_torque_rate']['median']:9.2e} {r['rms_torque_rate']['p95']:9.2e} "
                     f"{r['torque_ratio']['median']:10.2f} {r['torque_ratio']['p95']:6.2f} {r['time']:6.0f}  "
                     f"{'yes' if r['ok'] else 'NO'}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
