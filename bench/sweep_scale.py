"""Sweep throughput and its scaling: the local process pool and a Dask LocalCluster of 1, 2, 4 workers.

    python bench/sweep_scale.py [--n 2000] [--task planar2_wall] [--duration 3] [--workers 1,2,4]
                                [--integrator rk4] [--address tcp://...]

Every row runs the same Monte-Carlo sweep (``--n`` plants of the standard box, each one C call per
law) and reports the wall time, the throughput in plant-seconds simulated per wall second
(``n x laws x duration / wall``) and the scaling efficiency (throughput / (workers x the
1-worker throughput of the same executor)); every row is the best of ``--repeat`` runs, the
rows interleaved (the machine is shared: bursts of load only add time).  The Dask clusters are started by the bench itself,
on the loopback interface only (``LocalCluster(host="127.0.0.1")``, one single-threaded worker
process each, no dashboard); their start-up is timed apart.  Every Dask result is checked equal
to the local pool's for the same seed.  ``CPU`` is the CPU time the sweep used in this process and its workers (``os.times``, children
reaped when the pool or the cluster closes, so the Dask rows include the workers' start-up and
shut-down): plant-seconds per CPU second is the executor's overhead, independent of the load of a
shared machine, while the wall-time efficiency is bounded by the cores the sweep actually got.
``--address`` adds a row for an existing scheduler.
Needs ``hybridgen[cluster]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (pool workers, Dask nannies and workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _equal(a, b, laws) -> bool:
    return all(np.array_equal(a.metrics[law][k], b.metrics[law][k]) for law in laws for k in a.metrics[law])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=2000, help="number of random plants (default 2000)")
    p.add_argument("--task", default="planar2_wall", help="task (default planar2_wall)")
    p.add_argument("--duration", type=float, default=3.0, help="seconds per run (default 3)")
    p.add_argument("--laws", default="ctc,vsc", help="laws, comma-separated (default ctc,vsc)")
    p.add_argument("--workers", default="1,2,4", help="worker counts, comma-separated (default 1,2,4)")
    p.add_argument("--repeat", type=int, default=2, help="interleaved repeats, the best kept (default 2)")
    p.add_argument("--address", default=None, help="also run on this Dask scheduler")
    args = p.parse_args(argv)
    from distributed import Client, LocalCluster

    from hybridgen.codegen import generate
    from hybridgen.runtime import load
    from hybridgen.study.sweep import DaskExecutor, LocalExecutor, sweep
    from hybridgen.symbolic.task import load_task
    from harness import machine
    laws = tuple(args.laws.split(","))
    counts = [int(w) for w in args.workers.split(",")]
    folder = os.path.join(tempfile.mkdtemp(prefix="sweep_scale_"), os.path.basename(args.task).split(".")[0])
    generate(load_task(args.task), folder)
    load(folder)
    work = args.n * len(laws) * args.duration                   # plant-seconds of one sweep
    print(f"machine: {machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the start")
    print(f"{args.task}: {args.n} plants x {len(laws)} laws ({', '.join(laws)}), {args.duration:g} s each "
          f"= {work:g} plant-seconds per sweep")
    local_ref = None
    best, starts, cpu, equal = {}, {}, {}, True
    configs = [(kind, w) for w in counts for kind in ("local pool", "Dask LocalCluster")]
    for rep in range(args.repeat):                          # interleaved repeats: bursts of load hit every row
        for kind, w in configs:
            c0 = _cpu()
            if kind == "local pool":
                t0 = time.perf_counter()
                res = sweep(folder, args.n, laws=laws, duration=args.duration, seed=0, executor=LocalExecutor(w))
                dt = time.perf_counter() - t0
                local_ref = local_ref or res
            else:
                t0 = time.perf_counter()
                cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None)
                client = Client(cluster)
                starts[w] = min(starts.get(w, float("inf")), time.perf_counter() - t0)
                ex = DaskExecutor(client=client, chunk=max(10, args.n // (8 * w)))
                t0 = time.perf_counter()
                res = sweep(folder, args.n, laws=laws, duration=args.duration, seed=0, executor=ex)
                dt = time.perf_counter() - t0
                client.close()
                cluster.close()
                equal &= local_ref is None or _equal(local_ref, res, laws)
            cpu[(kind, w)] = min(cpu.get((kind, w), float("inf")), _cpu() - c0)
            best[(kind, w)] = min(best.get((kind, w), float("inf")), dt)
            print(f"  {kind} {w}: {dt:.1f} s", file=sys.stderr, flush=True)
    rows = [(kind, w, best[(kind, w)], starts.get(w) if kind != "local pool" else None, cpu[(kind, w)])
            for kind in ("local pool", "Dask LocalCluster") for w in counts]
    if args.address:
        client = Client(args.address)
        nw = len(client.scheduler_info().get("workers", {}))
        t0 = time.perf_counter()
        res = sweep(folder, args.n, laws=laws, duration=args.duration, seed=0, executor=DaskExecutor(client=client))
        rows.append((f"Dask {args.address}", nw, time.perf_counter() - t0, None, float("nan")))
        equal &= _equal(local_ref, res, laws)
        client.close()
    base = {}
    for name, w, t, _, _ in rows:
        if w == min(counts) and name not in base:
            base[name] = work / t / w
    head = (f"{'executor':22s} {'workers':>7s} {'wall (s)':>9s} {'plant-s / wall s':>16s} {'runs/s':>8s} "
            f"{'efficiency':>10s} {'CPU (s)':>8s} {'plant-s / CPU s':>15s} {'start-up (s)':>12s}")
    print(head)
    print("-" * len(head))
    for name, w, t, start, c in rows:
        thr = work / t
        eff = thr / (w * base[name]) if name in base else float("nan")
        print(f"{name:22s} {w:7d} {t:9.1f} {thr:16.0f} {args.n * len(laws) / t:8.0f} {eff:10.2f} {c:8.1f} "
              f"{work / c:15.0f} {'' if start is None else f'{start:.1f}':>12s}")
    print(f"Dask results equal to the local pool's: {equal}; load average {os.getloadavg()[0]:.1f} at the end")
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
