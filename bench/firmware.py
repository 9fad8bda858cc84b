"""Firmware cost on the chip: instructions counted on an emulated Cortex-M, cycles estimated.

    python bench/firmware.py [--tasks panda_plane ...] [--laws vsc ...] [--json FILE] [--work DIR]

For every generated package (``generated/``; the float variant regenerated like
``bench/embedded.py``) and law, on both boards of :data:`hybridgen.firmware.BOARDS`:

* **insn/step**: guest instructions per ``<p>_law_step`` (the whole call: wrapper, kernel,
  libm), counted by QEMU's TCG plugin on the bare-metal image over 1000 periods against the
  package's plant (:func:`hybridgen.firmware.firmware`), mean over the periods: a
  measurement, exact and deterministic;
* **stack**: the law step's painted high-water mark on the target (bytes);
* **text**: the image's code + read-only data, with every law's kernels (``<p>_law_step``
  dispatches to all of them, so ``--gc-sections`` cannot drop any) and, **1-law text**, with
  the other laws' kernels stubbed out (``hybridgen firmware --only-law``);
* **CPI (est.)**: cycles per instruction of the law's kernel (``<p>_kern_<law>``, the bulk of
  the step) from LLVM's scheduling model of the core: ``llvm-mca -mtriple=thumbv7em-none-eabihf
  -mcpu=cortex-m7|cortex-m4 -iterations=1`` on GCC's assembly of the kernel (the same
  ``-O2`` code as the image).  The model is an in-order pipeline with the core's latencies and
  issue width and perfect memory (tightly coupled memory, no cache misses, no wait states,
  no branch penalties); calls (the libm functions) are left out of the block, IT blocks are
  flattened (both arms issue) and the few instructions the model lacks (``vcmp.f64`` on the
  M7) are dropped;
* **cycles/step (est.)** = insn/step x CPI: the libm calls and the wrapper are assumed to run
  at the kernel's CPI.  **us/step** at the board's typical clock (Cortex-M7 600 MHz, e.g.
  i.MX RT1060 / STM32H7 class; Cortex-M4F 168 MHz, STM32F4 class) and the share of a 1 kHz
  (1000 us) and a 4 kHz (250 us) control period.  These are estimates, not timings.

The Cortex-M7 runs the double package (FPv5-D16), the Cortex-M4F the float package
(FPv4-SP-D16).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "bench"))

from hybridgen import firmware as fw  # noqa: E402
import embedded as emb  # noqa: E402

VARIANTS = (("mps2-an500", "double"), ("mps2-an386", "float"))
COND = ("eq", "ne", "cs", "hs", "cc", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt", "gt", "le", "al")
PERIODS_US = (1000.0, 250.0)   # 1 kHz, 4 kHz


def kernel_asm(folder: str, board: str, out: str) -> str:
    """GCC's assembly of the package's kernels for the board (the image's flags, ``-S``)."""
    P = json.load(open(os.path.join(folder, "spec.json")))["prefix"]
    path = os.path.join(out, f"{P}_kernels-{board}.s")
    if not os.path.isfile(path):
        subprocess.run([fw.ARM_CC, *fw.BOARDS[board].cflags, *fw.CFLAGS, "-S",
                        os.path.join(folder, f"{P}_kernels.c"), "-o", path], check=True, capture_output=True)
    return path


def function_body(asm: str, name: str) -> list[str]:
    """The instructions of one function of a GCC assembly file (labels and directives removed)."""
    lines = open(asm).read().splitlines()
    i = lines.index(name + ":")
    body = []
    for ln in lines[i + 1:]:
        if ln.startswith("\t.size"):
            break
        if re.match(r"^\t[a-z]", ln) and not ln.startswith("\t."):
            body.append(ln.strip())
    return body


def for_mca(body: list[str]) -> tuple[list[str], int]:
    """GCC output made readable for llvm-mca: calls removed, IT blocks flattened, vcmpe -> vcmp."""
    out, pending, calls = [], 0, 0
    for ln in body:
        f = ln.split(None, 1)
        m = f[0]
        if m in ("bl", "blx"):
            calls += 1
            continue
        if re.fullmatch(r"it[te]{0,3}", m):
            pending = len(m) - 1
            continue
        if pending:
            base, dot, rest = m.partition(".")
            if base[-2:] in COND:
                base = base[:-2]
            m = base + dot + rest
            pending -= 1
        if m.startswith("vcmpe"):
            m = "vcmp" + m[5:]
        out.append("\t" + m + ("\t" + f[1] if len(f) > 1 else ""))
    return out, calls


def mca(lines: list[str], cpu: str) -> dict:
    """llvm-mca's cycles for one pass of a block; drops instructions its model lacks (counted)."""
    dropped = {}
    while True:
        src = "\t.syntax unified\n\t.thumb\n" + "\n".join(lines) + "\n"
        p = subprocess.run(["llvm-mca", "-mtriple=thumbv7em-none-eabihf", f"-mcpu={cpu}", "-iterations=1"],
                           input=src, capture_output=True, text=True)
        if p.returncode == 0:
            break
        m = re.search(r"note: instruction:\s*(\S+)", p.stderr)
        if not m:
            raise RuntimeError(f"llvm-mca failed: {p.stderr[:1500]}")
        n0 = len(lines)
        lines = [ln for ln in lines if ln.split()[0] != m.group(1)]
        dropped[m.group(1)] = n0 - len(lines)
    cycles = int(re.search(r"Total Cycles:\s+(\d+)", p.stdout).group(1))
    insns = int(re.search(r"Instructions:\s+(\d+)", p.stdout).group(1))
    return {"cycles": cycles, "instructions": insns, "cpi": cycles / insns, "dropped": dropped}


def measure(task: str, law: str, board: str, real: str, work: str) -> dict:
    """One row: the firmware's counts (QEMU) and the cycle estimate (llvm-mca)."""
    dbl = os.path.join(ROOT, "generated", task)
    folder = dbl if real == "double" else emb.package_folder(task, "float", work)
    wd = os.path.join(work, f"{task}-{real}")
    r = fw.firmware(folder, law, board, run=True, workdir=wd, double_folder=dbl if real == "float" else None)
    one = fw.firmware(folder, law, board, run=False, workdir=wd, only_law=True)
    b = fw.BOARDS[board]
    body = function_body(kernel_asm(folder, board, wd), f"{r['package']}_kern_{law}")
    lines, calls = for_mca(body)
    est = mca(lines, b.cpu)
    cycles = r["instructions_per_step"] * est["cpi"]
    us = cycles / b.clock_hz * 1e6
    return {**{k: r[k] for k in ("board", "cpu", "law", "real", "package", "steps", "passed", "max_rel_diff_vs_host",
                                 "tolerance", "instructions_per_step", "instructions_per_step_max", "stack_bytes",
                                 "image_stack_bytes", "text_bytes", "data_bytes", "bss_bytes")},
            "text_bytes_one_law": one["text_bytes"], "kernel_instructions": len(body), "kernel_calls": calls,
            "mca": est, "cycles_per_step_estimate": round(cycles), "clock_mhz": b.clock_hz / 1e6,
            "us_per_step_estimate": us, "share_1khz": us / PERIODS_US[0], "share_4khz": us / PERIODS_US[1]}


def table(rows: list[dict]) -> str:
    """The README table (every number of a row from :func:`measure`)."""
    head = ("task", "law", "core (real)", "insn/step", "stack B", "text B", "1-law text B", "CPI est.",
            "cycles est.", "us est. @MHz", "1 kHz", "4 kHz")
    lines = []
    for r in rows:
        lines.append((r["package"], r["law"], f"{r['cpu']} ({r['real']})", f"{r['instructions_per_step']:.0f}",
                      str(r["stack_bytes"]), str(r["text_bytes"]), str(r["text_bytes_one_law"]),
                      f"{r['mca']['cpi']:.2f}", f"{r['cycles_per_step_estimate']}",
                      f"{r['us_per_step_estimate']:.1f} @{r['clock_mhz']:.0f}", f"{100 * r['share_1khz']:.1f} %",
                      f"{100 * r['share_4khz']:.1f} %"))
    w = [max(len(h), *(len(ln[i]) for ln in lines)) for i, h in enumerate(head)]
    fmt = "  ".join("{:<%d}" % x if i < 3 else "{:>%d}" % x for i, x in enumerate(w))
    out = [fmt.format(*head), fmt.format(*("-" * x for x in w))] + [fmt.format(*ln) for ln in lines]
    out.append("insn/step: counted on the emulated core (QEMU plugin, mean of 1000 periods); stack: painted, on the "
               "target; CPI, cycles, us and the period shares: estimates (llvm-mca scheduling model x count)")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="*", default=None, help="default: every package of generated/")
    ap.add_argument("--laws", nargs="*", default=None, help="default: every law of each package")
    ap.add_argument("--json", help="write the rows to this JSON file")
    ap.add_argument("--work", help="build folder (default: a temporary folder, removed)")
    args = ap.parse_args(argv)
    missing = fw.missing_tools(run=True) + ([("llvm-mca", "llvm")] if not shutil.which("llvm-mca") else [])
    if missing:
        print(f"missing {', '.join(t for t, _ in missing)}: apt-get install --no-install-recommends "
              f"{' '.join(sorted(set(d for _, d in missing)))}", file=sys.stderr)
        return 2
    work = args.work or tempfile.mkdtemp(prefix="hybridgen-firmware-")
    os.makedirs(work, exist_ok=True)
    rows = []
    try:
        for task in args.tasks or emb.packages():
            laws = [x["name"] for x in json.load(open(os.path.join(ROOT, "generated", task, "spec.json")))["laws"]]
            for board, real in VARIANTS:
                for law in args.laws or laws:
                    rows.append(measure(task, law, board, real, work))
                    print(f"  {task} {law} {board}: {rows[-1]['instructions_per_step']:.0f} insn/step",
                          file=sys.stderr, flush=True)
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    print(table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, sort_keys=True)
    bad = [r for r in rows if not r["passed"]]
    for r in bad:
        print(f"FAIL {r['package']} {r['law']} {r['board']}: {r['max_rel_diff_vs_host']:.3g} > {r['tolerance']:.3g}",
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
