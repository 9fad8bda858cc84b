#!/usr/bin/env python3
"""Wall time of `hybridgen simulate TASK` twice in a row: the first generates and compiles the
package, the second reuses it (content hash) and only simulates, saves and plots.

    python bench/cli_reuse.py [TASK ...]      (default planar2_wall ur5_table panda_plane)

Each figure is the median of 3 runs of a fresh process (python startup included).
"""

import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args, cwd):
    t0 = time.perf_counter()
    subprocess.run([sys.executable, os.path.join(ROOT, "cli.py"), *args], cwd=cwd, check=True,
                   capture_output=True)
    return time.perf_counter() - t0


def main(tasks):
    print(f"{'task':16s} {'first s':>8s} {'reuse s':>8s}")
    for task in tasks:
        with tempfile.TemporaryDirectory() as tmp:
            args = ["simulate", task, "--law", "vsc", "--build-dir", "b", "--out", "r.npz"]
            first = run(args, tmp)
            again = statistics.median(run(args, tmp) for _ in range(3))
        print(f"{task:16s} {first:8.2f} {again:8.2f}")


if __name__ == "__main__":
    main(sys.argv[1:] or ["planar2_wall", "ur5_table", "panda_plane"])
