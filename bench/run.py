#!/usr/bin/env python3
"""Full benchmark: every example task (C / runtime / CasADi VM / numpy+Pinocchio, simulation,
codegen and compile time) and the scaling study on planar chains n = 2..12.

    python bench/run.py [--json bench/results.json] [--quick] [--no-scaling]

Everything printed is measured side by side in this one run; the targets of the
performance issue are checked at the end (PASS/FAIL lines).
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hybridgen.bench import bench_task, c_law_times, format_table, machine, planar_chain_task  # noqa: E402
from hybridgen.symbolic.task import load_task, task_names  # noqa: E402


def scaling(out_root, quick):
    from hybridgen.codegen import generate
    from hybridgen.runtime import build, load
    rows = []
    for n in range(2, 13):
        task = planar_chain_task(n)
        folder = os.path.join(out_root, task.name)
        t0 = time.perf_counter()
        generate(task, folder, check=False)
        tg = time.perf_counter() - t0
        t0 = time.perf_counter()
        build(folder, force=True)
        tc = time.perf_counter() - t0
        pkg = load(folder)
        ct = c_law_times(folder, pkg.spec, repeats=5 if quick else 11, calls=5000 if quick else 20000)
        ins = {k["short"]: k["instructions"] for k in pkg.spec["kernels"]}
        rows.append({"n": n, "ctc_ns": ct["ctc"]["median"], "vsc_ns": ct["vsc"]["median"], "generate_s": tg,
                     "compile_s": tc, "ctc_instructions": ins["ctc"], "vsc_instructions": ins["vsc"],
                     "plant_instructions": ins["plant"]})
        print(f"  n = {n:2d}: ctc {rows[-1]['ctc_ns']:7.0f} ns ({ins['ctc']} instr), vsc {rows[-1]['vsc_ns']:7.0f} ns, "
              f"generate {tg:.2f} s, compile {tc:.2f} s", flush=True)
    return rows


def plot_scaling(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = [r["n"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot(n, [r["ctc_ns"] for r in rows], "o-", label="ctc")
    ax[0].plot(n, [r["vsc_ns"] for r in rows], "s-", label="vsc")
    ax[0].set_xlabel("joints n"), ax[0].set_ylabel("ns per call (C, -O2)"), ax[0].legend(), ax[0].grid(alpha=.3)
    ax[1].plot(n, [r["ctc_instructions"] for r in rows], "o-", label="ctc")
    ax[1].plot(n, [r["plant_instructions"] for r in rows], "^-", label="plant")
    ax[1].set_xlabel("joints n"), ax[1].set_ylabel("CasADi instructions"), ax[1].legend(), ax[1].grid(alpha=.3)
    fig.suptitle("planar chains: cost of the generated laws")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default=os.path.join("bench", "results.json"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-scaling", action="store_true")
    ap.add_argument("--build-dir", default=os.path.join("out", "bench"))
    args = ap.parse_args()
    print(f"machine: {machine()}")
    results = [bench_task(load_task(n), out_root=args.build_dir, quick=args.quick, log=print) for n in task_names()]
    print()
    print(format_table(results))
    out = {"machine": machine(), "results": results}
    if not args.no_scaling:
        print("\nscaling on planar chains:")
        out["scaling"] = scaling(args.build_dir, args.quick)
        plot_scaling(out["scaling"], os.path.join("bench", "scaling.png"))
        print("  table and figure: bench/scaling.png")
    by = {r["task"]: r for r in results}
    checks = []
    p, u = by["panda_plane"], by["ur5_table"]
    pc = p["laws"]["ctc"]
    checks.append(("panda_plane CTC in C <= 1.0 us", pc["c_ns"] <= 1000, f"{pc['c_ns']:.0f} ns"))
    if "numpy_pinocchio_us" in pc:
        ratio = pc["numpy_pinocchio_us"] * 1e3 / pc["c_ns"]
        checks.append(("panda_plane CTC >= 100x faster than numpy+Pinocchio", ratio >= 100, f"{ratio:.0f}x"))
    checks.append(("ur5_table CTC in C <= 0.5 us", u["laws"]["ctc"]["c_ns"] <= 500, f"{u['laws']['ctc']['c_ns']:.0f} ns"))
    for r in results:
        q = r["laws"]["vsc"]["c_ns"] / r["laws"]["ctc"]["c_ns"]
        checks.append((f"{r['task']} VSC within 1.3x of CTC", q <= 1.3, f"{q:.2f}x"))
    checks.append(("panda_plane C simulation >= 100000 steps/s", p["sim_steps_per_s_c"] >= 1e5,
                   f"{p['sim_steps_per_s_c']:.0f} steps/s"))
    sr = p["sim_steps_per_s_c"] / p["sim_steps_per_s_python"]
    checks.append(("panda_plane C simulation >= 50x Python loop", sr >= 50, f"{sr:.0f}x"))
    gc = p["generate_s"] + p["compile_s"]
    checks.append(("panda_plane generate + compile < 15 s", gc < 15, f"{gc:.1f} s"))
    print("\ntargets:")
    for name, ok, val in checks:
        print(f"  {'PASS' if ok else 'FAIL'}  {name}: {val}")
    # hand-written Pinocchio C++ law against the generated C, same binary (bench/pinocchio_baseline.py)
    print("\nPinocchio C++ baseline (bench/pinocchio/, interleaved in one binary):")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import pinocchio_baseline as pcpp
    try:
        base = pcpp.run_baseline(quick=args.quick, log=print)
    except pcpp.ToolchainMissing as exc:
        print(f"  skipped: {exc}")
    else:
        print(pcpp.format_table(base))
        for t, r in base.items():
            print(f"  {t}: generated C {r['c_ns']:.0f} ns, Pinocchio C++ {r['pin_ns']:.0f} ns per call: "
                  f"C {r['ratio']:.2f}x faster (max rel diff {r['max_rel_err']:.1e})")
        out["pinocchio_cpp"] = {t: {k: v for k, v in r.items() if k != "output"} for t, r in base.items()}
    out["checks"] = [{"check": c, "pass": bool(ok), "value": v} for c, ok, v in checks]
    with open(args.json, "w") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
