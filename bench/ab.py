"""Two generated packages of the same task, timed side by side: ``python bench/ab.py A B``.

Both folders' ``<p>_law_step`` run the same timing harness (``templates/bench_harness.c.j2``,
``-O2``), in alternating rounds; each figure is the best round's median block (bursts of
load on a shared machine only add time).  The torques at the harness's 64 states are
compared as well.  For example, today's packages against those of an older commit::

    git worktree add /tmp/old <commit>
    python bench/ab.py /tmp/old/generated/ur5_table generated/ur5_table
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from harness import harness_exe  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="folder of the first package (the 'before')")
    ap.add_argument("b", help="folder of the second package of the same task (the 'after')")
    ap.add_argument("--rounds", type=int, default=9, help="alternating rounds (default 9)")
    args = ap.parse_args(argv)
    specs = []
    for folder in (args.a, args.b):
        try:
            with open(os.path.join(folder, "spec.json")) as fh:
                specs.append(json.load(fh))
        except (OSError, ValueError) as exc:
            print(f"ab.py: {folder}: not a generated package ({exc})", file=sys.stderr)
            return 2
    if specs[0]["prefix"] != specs[1]["prefix"]:
        print(f"ab.py: the packages are of different tasks ({specs[0]['prefix']}, {specs[1]['prefix']})",
              file=sys.stderr)
        return 2
    laws = [law["name"] for law in specs[1]["laws"] if law["name"] in {x["name"] for x in specs[0]["laws"]}]
    with tempfile.TemporaryDirectory() as tmp:
        exes = [harness_exe(f, s, os.path.join(tmp, f"h{k}"), repeats=5, calls=20000)
                for k, (f, s) in enumerate(zip((args.a, args.b), specs))]
        times = [{law: [] for law in laws} for _ in exes]
        for _ in range(max(1, args.rounds)):
            for k, exe in enumerate(exes):
                res = json.loads(subprocess.run([exe], check=True, capture_output=True, text=True).stdout)
                index = {law["name"]: i for i, law in enumerate(specs[k]["laws"])}
                for law in laws:
                    times[k][law].append(res[str(index[law])][0])
        dumps = [subprocess.run([exe, "dump"], check=True, capture_output=True, text=True).stdout.split()
                 for exe in exes]
    best = [{law: float(np.min(v)) for law, v in t.items()} for t in times]
    print(f"{specs[1]['prefix']}: ns per <p>_law_step call, -O2, best of {args.rounds} alternating rounds")
    for law in laws:
        print(f"  {law:12s} {best[0][law]:7.0f} -> {best[1][law]:7.0f}  ({best[0][law] / best[1][law]:.2f}x)")
    a, b = (np.array(d, dtype=float) for d in dumps)
    if a.shape == b.shape:
        print(f"  torques at the harness's states: max rel diff {np.max(np.abs(a - b) / np.maximum(1, np.abs(a))):.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
