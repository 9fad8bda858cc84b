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

from harness import (bench_task, c_law_times, cost_model, fma_study, format_table, machine,  # noqa: E402
                             op_costs, planar_chain_task, schedule_study)

#: scalar flops (add/sub/neg, mul, div) of the CTC kernels before issue 14.4 (bench/README.md)
CTC_FLOPS_BEFORE = {"panda_plane": 2322, "ur5_table": 1636}


def flop_table(results, costs):
    """Operations per kernel by class, and the op-cost model against the measured time."""
    classes = ["add/sub", "mul", "div", "sqrt", "sin/cos", "atan2", "fabs/fmin/fmax/cmp"]
    head = f"{'task':18s} {'kernel':12s} {'flops':>6s} " + " ".join(f"{c:>7s}" for c in classes[:6]) + \
        f" {'cmp':>5s} {'model ns':>9s} {'C ns':>6s} {'C/model':>8s}"
    lines = [head, "-" * len(head)]
    for r in results:
        for k, ops in r["kernel_ops"].items():
            model = cost_model(ops, costs)
            c_ns = r["laws"].get(k, {}).get("c_ns")
            tail = f" {model:9.0f} {c_ns:6.0f} {c_ns / model:8.2f}" if c_ns else f" {model:9.0f}"
            lines.append(f"{r['task']:18s} {k:12s} {ops['flops']:6d} " + " ".join(f"{ops[c]:7d}" for c in classes[:6])
                         + f" {ops[classes[6]]:5d}" + tail)
    return "\n".join(lines)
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
    # operation counts per kernel, and the distance to the machine's limit: each class of
    # operation at its measured cost on this machine (throughput), summed, against the time
    costs = op_costs()
    print("\ncost per operation on this machine (ns, throughput of independent scalar double ops):")
    print("  " + ", ".join(f"{k} {v:.3f}" for k, v in costs.items()))
    print("\noperations per kernel (CasADi instructions by class; flops = add/sub/neg + mul + div):")
    print(flop_table(results, costs))
    out["op_costs"] = costs
    studied = {}
    for t in ("panda_plane", "ur5_table"):
        folder = os.path.join(args.build_dir, t)
        with open(os.path.join(folder, "spec.json")) as fh:
            studied[t] = (folder, json.load(fh))
    rounds, calls = (3, 5000) if args.quick else (9, 20000)
    # floating-point contraction, side by side
    print("\nfloating-point contraction (-ffp-contract=fast against off):")
    out["fma"] = {t: fma_study(folder, spec, rounds=rounds, calls=calls, log=print)
                  for t, (folder, spec) in studied.items()}
    # statement scheduling of the kernels, side by side with CasADi's order
    print("\nstatement scheduling of the kernels (CasADi's order -> scheduled, -O2, same harness):")
    out["schedule"] = {t: schedule_study(t, folder, spec, rounds=rounds, calls=calls, log=print)
                       for t, (folder, spec) in studied.items()}
    checks = []
    p, u = by["panda_plane"], by["ur5_table"]
    pc = p["laws"]["ctc"]
    checks.append(("panda_plane CTC in C <= 0.40 us", pc["c_ns"] <= 400, f"{pc['c_ns']:.0f} ns"))
    if "numpy_pinocchio_us" in pc:
        ratio = pc["numpy_pinocchio_us"] * 1e3 / pc["c_ns"]
        checks.append(("panda_plane CTC >= 100x faster than numpy+Pinocchio", ratio >= 100, f"{ratio:.0f}x"))
    checks.append(("ur5_table CTC in C <= 0.30 us", u["laws"]["ctc"]["c_ns"] <= 300, f"{u['laws']['ctc']['c_ns']:.0f} ns"))
    for t, before in CTC_FLOPS_BEFORE.items():
        fl = by[t]["kernel_ops"]["ctc"]["flops"]
        checks.append((f"{t} CTC kernel >= 20 % fewer scalar flops than {before}", fl <= 0.8 * before,
                       f"{fl} flops ({100 * (1 - fl / before):.1f} % fewer)"))
    for r in results:
        q = r["laws"]["vsc"]["c_ns"] / r["laws"]["ctc"]["c_ns"]
        checks.append((f"{r['task']} VSC within 1.3x of CTC", q <= 1.3, f"{q:.2f}x"))
    checks.append(("panda_plane C simulation >= 100000 steps/s", p["sim_steps_per_s_c"] >= 1e5,
                   f"{p['sim_steps_per_s_c']:.0f} steps/s"))
    sr = p["sim_steps_per_s_c"] / p["sim_steps_per_s_python"]
    checks.append(("panda_plane C simulation >= 50x Python loop", sr >= 50, f"{sr:.0f}x"))
    gc = p["generate_s"] + p["compile_s"]
    checks.append(("panda_plane generate + compile < 15 s", gc < 15, f"{gc:.1f} s"))
    # hand-written Pinocchio C++ laws against the generated C, same binary (bench/pinocchio_baseline.py)
    print("\nPinocchio C++ baselines (bench/pinocchio/, interleaved in one binary; instructions by callgrind):")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import pinocchio_baseline as pcpp
    try:
        base = pcpp.run_baseline(quick=args.quick, log=print)
    except pcpp.ToolchainMissing as exc:
        print(f"  skipped: {exc}")
        checks.append(("panda_plane CTC >= 3.5x faster than the Pinocchio C++ baseline", False, "not run"))
    else:
        print(pcpp.format_table(base))
        out["pinocchio_cpp"] = {t: {k: v for k, v in r.items() if k != "output"} for t, r in base.items()}
        for t, r in base.items():  # the ratio against the strongest baseline (the expert one)
            s = r["strongest"]
            ir = f", {r['ir_ratio']:.2f}x fewer instructions" if "ir_ratio" in r else ""
            checks.append((f"{t} CTC faster than the strongest Pinocchio C++ baseline ({s}, same binary)",
                           r["ratio"] > 1.0, f"{r['ratio']:.2f}x ({r['c_ns']:.0f} ns vs {r[f'{s}_ns']:.0f} ns){ir}"))
        if "panda_plane" in base:  # the target of issue 14, against the baseline of its time
            r = base["panda_plane"]
            checks.append(("panda_plane CTC >= 3.5x faster than the issue-14 Pinocchio C++ baseline (rnea x2, LU)",
                           r["ratio_lu"] >= 3.5, f"{r['ratio_lu']:.2f}x ({r['c_ns']:.0f} ns vs {r['lu_ns']:.0f} ns)"))
    print("\ntargets:")
    for name, ok, val in checks:
        print(f"  {'PASS' if ok else 'FAIL'}  {name}: {val}")
    out["checks"] = [{"check": c, "pass": bool(ok), "value": v} for c, ok, v in checks]
    with open(args.json, "w") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
