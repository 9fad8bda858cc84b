"""Time of ``hybridgen tune`` per arm, side by side in one run, as ratios to planar2_wall (issue 25).

    python bench/tune_speed.py [--repeat 1] [--integrator rosenbrock] [--warm-only] [TASK ...]

Each tune is the CLI command (``python cli.py tune TASK``: design, generation, validation rounds
and the final 200-plant sweep), run as a subprocess on this machine with the tasks interleaved.
``cold``: a fresh ``--build-dir`` (the package is generated and compiled); ``warm``: the package of
the cold run is reused (the hash matches).  Prints the wall time of each, its ratio to
planar2_wall's, and the last lines of each tune (rounds, the final sweep, the bound check).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TASKS = ("planar2_wall", "examples/tasks/so_arm_plane.toml", "examples/tasks/xarm_plane.toml")


def run(task: str, build_dir: str, out: str, integrator: str) -> tuple[float, str, int]:
    """``(wall time, stdout, return code)`` of one ``hybridgen tune``."""
    path = os.path.join(ROOT, task) if task.endswith(".toml") else task
    cmd = [sys.executable, os.path.join(ROOT, "cli.py"), "tune", path, "--build-dir", build_dir, "--out", out,
           "--integrator", integrator]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    return time.perf_counter() - t0, p.stdout, p.returncode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", help="tasks (default planar2_wall, so_arm_plane, xarm_plane)")
    ap.add_argument("--repeat", type=int, default=1, help="warm runs per task (default 1; the best is kept)")
    ap.add_argument("--integrator", default="rosenbrock", choices=("rosenbrock", "rk4"))
    ap.add_argument("--warm-only", action="store_true", help="skip the cold runs")
    args = ap.parse_args(argv)
    tasks = args.tasks or TASKS
    root = tempfile.mkdtemp(prefix="tune_speed_")
    build, out = os.path.join(root, "packages"), os.path.join(root, "out")
    rows = {t: {} for t in tasks}
    ok = True
    phases = ([] if args.warm_only else ["cold"]) + ["warm"] * args.repeat
    for phase in phases:
        for t in tasks:                                       # interleaved: the load hits every task alike
            dt, text, rc = run(t, build, out, args.integrator)
            ok &= rc == 0
            rows[t][phase] = min(dt, rows[t].get(phase, float("inf")))
            rows[t]["text"] = text
            rows[t]["rc"] = rc
            print(f"  {phase} {t}: {dt:.1f} s (exit {rc})", file=sys.stderr, flush=True)
    base = rows[tasks[0]]
    head = f"{'task':34s} {'cold s':>7s} {'ratio':>6s} {'warm s':>7s} {'ratio':>6s}  final sweep"
    print(f"hybridgen tune --integrator {args.integrator}, times measured in one run (ratios to {tasks[0]})")
    print(head)
    print("-" * len(head))
    for t in tasks:
        r = rows[t]
        m = re.search(r"^(\S+): vsc on (\d+) random plants of the box \(([^)]*)\)", r["text"], re.M)
        fails = re.findall(r"^failed runs\s+(\d+)", r["text"], re.M)
        cells = []
        for phase in ("cold", "warm"):
            if phase in r:
                cells.append(f"{r[phase]:7.1f} {r[phase] / base[phase]:5.1f}x")
            else:
                cells.append(f"{'':7s} {'':6s}")
        what = f"{m.group(2)} plants ({m.group(3)}), failed {fails[-1] if fails else '?'}" if m else "?"
        print(f"{os.path.basename(t):34s} {' '.join(cells)}  {what}{'' if r['rc'] == 0 else ' EXIT ' + str(r['rc'])}")
    for t in tasks:
        rounds = re.findall(r"^round \d+: .*$", rows[t]["text"], re.M)
        print(f"{os.path.basename(t)}: " + "; ".join(rounds))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
