"""Embedded build report: cross-compile every generated package for Cortex-M.

    python bench/embedded.py [--packages planar2_wall ur5_table] [--variants double float]

* ``double``: the package in ``generated/<task>/`` for a Cortex-M7 with a double-precision
  FPU (``-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb``);
* ``float``: the package regenerated with ``real="float"`` (into a temporary folder) for a
  Cortex-M4 with a single-precision FPU (``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 ...``).

Both with ``-std=c99 -Wall -Wextra -Werror -pedantic -O2 -fstack-usage -c`` (plus
``-fcallgraph-info=su`` for the worst-case stack of each entry point).  The table gives
code size (``arm-none-eabi-size``: text/data/bss of both objects), the largest single
stack frame (``.su`` files), the worst-case stack depth of ``<p>_ctc``, ``<p>_law_step`` and
``<p>_simulate`` (call graph x frame sizes, excluding libm/libgcc callees, whose frames
are not known at compile time), and the software double-precision helpers
(``__aeabi_d*``) the objects call: on a single-precision FPU these are emulated.

The functions are also used by ``tests/test_embedded.py``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GENERATED = os.path.join(ROOT, "generated")

ARM_CC = "arm-none-eabi-gcc"
TARGETS = {
    "double": ("cortex-m7", ["-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb"]),
    "float": ("cortex-m4", ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"]),
}
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-fstack-usage", "-c"]
FORBIDDEN = ("malloc", "calloc", "realloc", "free", "printf", "fprintf", "puts", "exit", "abort")
ENTRIES = ("ctc", "law_step", "simulate")


def packages() -> list[str]:
    """Names of the generated packages (folders of generated/ with a spec.json)."""
    return sorted(d for d in os.listdir(GENERATED) if os.path.isfile(os.path.join(GENERATED, d, "spec.json")))


def package_folder(name: str, real: str, workdir: str) -> str:
    """The package's sources: generated/<name> for double, a fresh float generation in workdir."""
    if real == "double":
        return os.path.join(GENERATED, name)
    folder = os.path.join(workdir, f"{name}-float")
    if not os.path.isfile(os.path.join(folder, "spec.json")):
        if ROOT not in sys.path:
            sys.path.insert(0, ROOT)
        try:
            from hybridgen.codegen import generate
            from hybridgen.symbolic.task import load_task
        except ImportError as exc:
            raise SystemExit(f"the float variant is generated with hybridgen ({exc}); run with the project's "
                             f"Python: .venv/bin/python bench/embedded.py, or --variants double") from None
        generate(load_task(name), folder, real="float", check=False)
    return folder


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def cross_compile(folder: str, prefix: str, real: str, outdir: str, jobs: int | None = None) -> dict:
    """Compile the two sources of a package for the variant's target; returns objects and logs.

    Raises ``RuntimeError`` with the compiler's message when a compilation fails.
    """
    os.makedirs(outdir, exist_ok=True)
    flags = TARGETS[real][1] + CFLAGS + ["-fcallgraph-info=su"]
    srcs = [f"{prefix}.c", f"{prefix}_kernels.c"]

    def one(src):
        obj = os.path.join(outdir, src[:-2] + ".o")
        cmd = [ARM_CC, *flags, os.path.join(folder, src), "-o", obj]
        proc = _run(cmd)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
        return obj

    with cf.ThreadPoolExecutor(max_workers=jobs or 2) as ex:
        objs = list(ex.map(one, srcs))
    return {"objects": objs, "su": [o[:-2] + ".su" for o in objs], "ci": [o[:-2] + ".ci" for o in objs]}


def code_size(objects: list[str]) -> dict:
    """text/data/bss summed over the objects (arm-none-eabi-size, Berkeley format)."""
    out = _run(["arm-none-eabi-size", *objects], check=True).stdout.splitlines()
    tot = {"text": 0, "data": 0, "bss": 0}
    for line in out[1:]:
        f = line.split()
        tot["text"] += int(f[0]); tot["data"] += int(f[1]); tot["bss"] += int(f[2])
    return tot


def undefined_symbols(objects: list[str], nm: str = "arm-none-eabi-nm") -> set[str]:
    """Symbols the objects reference but do not define (``nm -u``)."""
    out = _run([nm, "-u", *objects], check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip() and not ln.endswith(":") and len(ln.split()) >= 2}


def defined_symbols(objects: list[str], nm: str = "arm-none-eabi-nm") -> set[str]:
    """Global symbols the objects define (``nm -g --defined-only``)."""
    out = _run([nm, "-g", "--defined-only", *objects], check=True).stdout
    return {ln.split()[-1] for ln in out.splitlines() if ln.strip() and not ln.endswith(":") and len(ln.split()) >= 3}


def parse_su(paths: list[str]) -> list[tuple[str, int, str]]:
    """(function, bytes, qualifier) of every line of GCC ``.su`` files."""
    rows = []
    for p in paths:
        with open(p) as fh:
            for line in fh:
                loc, size, kind = line.rstrip("\n").split("\t")
                rows.append((loc.rsplit(":", 1)[-1], int(size), kind))
    return rows


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \((\w+)\)")


def parse_callgraph(paths: list[str]) -> tuple[dict, dict]:
    """Merge GCC ``-fcallgraph-info=su`` files: ({function: frame bytes or None}, {caller: {callees}})."""
    nodes, edges = {}, {}
    for p in paths:
        with open(p) as fh:
            for line in fh:
                m = _NODE.search(line)
                if m:
                    b = _BYTES.search(m.group(2))
                    size = int(b.group(1)) if b else None
                    if nodes.get(m.group(1)) is None:
                        nodes[m.group(1)] = size
                    continue
                m = _EDGE.search(line)
                if m:
                    edges.setdefault(m.group(1), set()).add(m.group(2))
    return nodes, edges


def worst_stack(nodes: dict, edges: dict, entry: str) -> tuple[int, list[str], set[str]]:
    """Deepest stack below ``entry``: (bytes, path, external callees whose frames are unknown).

    Raises ``RuntimeError`` on recursion (no static bound).
    """
    memo: dict = {}
    external: set = set()

    def visit(f, stack):
        if f in stack:
            raise RuntimeError(f"recursion through {f}: no static stack bound")
        if f in memo:
            return memo[f]
        own = nodes.get(f)
        if own is None:
            external.add(f)
            memo[f] = (0, [])
            return memo[f]
        best = (0, [])
        for g in sorted(edges.get(f, ())):
            d = visit(g, stack | {f})
            if d[0] > best[0]:
                best = d
        memo[f] = (own + best[0], [f.rsplit(":", 1)[-1]] + best[1])
        return memo[f]

    total, path = visit(entry, frozenset())
    return total, path, external


def reachable(edges: dict, entries) -> set[str]:
    """Every function reachable in the call graph from ``entries`` (included)."""
    seen, todo = set(), list(entries)
    while todo:
        f = todo.pop()
        if f not in seen:
            seen.add(f)
            todo.extend(edges.get(f, ()))
    return seen


def analyse(name: str, real: str, workdir: str, jobs: int = 2) -> dict:
    """Cross-compile one package variant; sizes, stack usage, undefined symbols."""
    folder = package_folder(name, real, workdir)
    outdir = os.path.join(workdir, f"{name}-{real}-{TARGETS[real][0]}")
    res = cross_compile(folder, name, real, outdir, jobs=jobs)
    su = parse_su(res["su"])
    nodes, edges = parse_callgraph(res["ci"])
    stacks = {}
    for e in ENTRIES:
        stacks[e] = worst_stack(nodes, edges, f"{name}_{e}")
    undef = undefined_symbols(res["objects"])
    big = max(su, key=lambda r: r[1])
    return {
        "package": name, "variant": real, "target": TARGETS[real][0], "folder": folder, **res,
        "size": code_size(res["objects"]), "su_rows": su, "max_frame": big[1], "max_frame_fn": big[0],
        "dynamic_frames": [r for r in su if r[2] != "static"], "stack": stacks, "undefined": undef,
        "callgraph": (nodes, edges),
        "forbidden": sorted(undef & set(FORBIDDEN)),
        "soft_double": sorted(s for s in undef if s.startswith("__aeabi_d") or s in ("__aeabi_f2d", "__aeabi_ul2d")),
        "libm": sorted(s for s in undef if not s.startswith("__aeabi") and not s.startswith(name + "_")
                       and s not in ("memcpy", "memset")),
    }


def analyse_all(names, variants, workdir: str, jobs: int | None = None) -> list[dict]:
    """:func:`analyse` for every (package, variant), compiling in parallel; rows in input order."""
    items = [(n, v) for n in names for v in variants]
    for n, v in items:          # generate the float packages first (CasADi, in this thread)
        package_folder(n, v, workdir)
    with cf.ThreadPoolExecutor(max_workers=jobs or os.cpu_count() or 2) as ex:
        return list(ex.map(lambda it: analyse(it[0], it[1], workdir, jobs=1), items))


def table(rows: list[dict]) -> str:
    head = ("package", "variant", "target", "text", "data", "bss", "max frame (function)",
            "stack ctc", "stack law_step", "stack simulate", "soft-double helpers", "libm calls")
    lines = []
    for r in rows:
        dbl = r["soft_double"]
        lines.append((r["package"], r["variant"], r["target"], str(r["size"]["text"]), str(r["size"]["data"]),
                      str(r["size"]["bss"]), f"{r['max_frame']} ({r['max_frame_fn']})",
                      *(str(r["stack"][e][0]) for e in ENTRIES), " ".join(d.replace("__aeabi_", "") for d in dbl) or "-",
                      " ".join(r["libm"]) or "-"))
    w = [max(len(h), *(len(ln[i]) for ln in lines)) for i, h in enumerate(head)]
    fmt = "  ".join("{:<%d}" % x if i in (0, 1, 2, 6, 10, 11) else "{:>%d}" % x for i, x in enumerate(w))
    out = [fmt.format(*head), fmt.format(*("-" * x for x in w))]
    out += [fmt.format(*ln) for ln in lines]
    out.append("sizes in bytes (both objects); stack = worst call path in bytes, libm/libgcc callees excluded;")
    out.append("soft-double helpers: libgcc double-precision routines the objects call (emulated on fpv4-sp);")
    out.append("libm calls: math functions the objects call (double versions unless named ...f).")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packages", nargs="*", default=None, help="default: every folder of generated/")
    ap.add_argument("--variants", nargs="*", default=list(TARGETS), choices=list(TARGETS))
    ap.add_argument("--keep", metavar="DIR", help="write objects, .su and .ci files here (default: a temp dir)")
    args = ap.parse_args(argv)
    missing = [t for t in (ARM_CC, "arm-none-eabi-size", "arm-none-eabi-nm") if not shutil.which(t)]
    if missing:
        print(f"missing {', '.join(missing)}: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi",
              file=sys.stderr)
        return 2
    names = args.packages or packages()
    work = args.keep or tempfile.mkdtemp(prefix="hybridgen-embedded-")
    os.makedirs(work, exist_ok=True)
    try:
        rows = analyse_all(names, args.variants, work)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print(table(rows))
    bad = [r for r in rows if r["forbidden"] or r["dynamic_frames"]]
    for r in bad:
        print(f"{r['package']}/{r['variant']}: forbidden {r['forbidden']} dynamic frames {r['dynamic_frames']}",
              file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
