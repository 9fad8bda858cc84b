"""Sweeps past one machine: a 10 000-plant Monte-Carlo sweep, local process pool vs a Dask LocalCluster.

    python bench/sweep_scale.py [--n 10000] [--task planar2_wall] [--duration 3] [--address tcp://...]

Prints plants per second for each executor (each plant: one C call per law) and checks that
the Dask results equal the local ones for the same seed.  Needs ``hybridgen[cluster]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10_000, help="number of random plants (default 10000)")
    p.add_argument("--task", default="planar2_wall", help="task (default planar2_wall)")
    p.add_argument("--duration", type=float, default=3.0, help="seconds per run (default 3)")
    p.add_argument("--laws", default="ctc,vsc", help="laws, comma-separated (default ctc,vsc)")
    p.add_argument("--address", default=None, help="a Dask scheduler instead of a new LocalCluster")
    args = p.parse_args(argv)
    from hybridgen.codegen import generate
    from hybridgen.runtime import load
    from hybridgen.study.sweep import DaskExecutor, LocalExecutor, sweep
    from hybridgen.symbolic.task import load_task
    from harness import machine
    laws = tuple(args.laws.split(","))
    folder = os.path.join(tempfile.mkdtemp(prefix="sweep_scale_"), args.task)
    generate(load_task(args.task), folder)
    load(folder)
    cores = os.cpu_count() or 1
    print(f"machine: {machine()}")
    print(f"{args.task}: {args.n} plants x {len(laws)} laws ({', '.join(laws)}), {args.duration:g} s each")
    rows = []
    t0 = time.perf_counter()
    local = sweep(folder, args.n, laws=laws, duration=args.duration, seed=0, executor=LocalExecutor(cores))
    dt = time.perf_counter() - t0
    rows.append((f"local process pool ({cores} workers)", dt))
    t0 = time.perf_counter()
    ex = DaskExecutor(args.address, workers=cores, chunk=100)
    t_start = time.perf_counter() - t0
    t0 = time.perf_counter()
    remote = sweep(folder, args.n, laws=laws, duration=args.duration, seed=0, executor=ex)
    dt2 = time.perf_counter() - t0
    ex.close()
    rows.append((f"Dask {'cluster ' + args.address if args.address else f'LocalCluster ({cores} workers)'}", dt2))
    equal = all(np.array_equal(local.metrics[law][k], remote.metrics[law][k]) for law in laws
                for k in local.metrics[law])
    head = f"{'executor':40s} {'wall (s)':>9s} {'plants/s':>9s} {'runs/s':>9s}"
    print(head)
    print("-" * len(head))
    for name, t in rows:
        print(f"{name:40s} {t:9.1f} {args.n / t:9.0f} {args.n * len(laws) / t:9.0f}")
    print(f"Dask cluster start-up {t_start:.1f} s (not included); results equal to the local run: {equal}")
    s = local.summary()
    print("failed runs: " + ", ".join(f"{law} {s[law]['failed']}" for law in laws))
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
