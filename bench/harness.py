"""Benchmarks: generated C against the runtime, CasADi's VM and numpy + Pinocchio.

Every figure of a report is measured in the same run, side by side.  ``hybridgen
bench`` runs the quick version; ``python bench/run.py`` the full one (more repeats,
the scaling study on planar chains).  C times are the best of a few runs of the median
of repeats (:func:`c_law_times`); the other times are medians of repeats.

This module is part of the source checkout, not of the installed package: the scripts of
``bench/`` import it as ``harness`` (``bench/`` is their ``sys.path[0]``), the tests put
``bench/`` on ``sys.path``, and ``hybridgen bench`` / ``hybridgen compare`` load it from the
checkout next to the ``hybridgen`` package (``hybridgen.cli``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
import tempfile
import time

import numpy as np

__all__ = ["bench_task", "planar_chain_task", "machine", "format_table", "fma_study", "schedule_study",
           "c_law_times", "harness_exe", "op_counts", "op_costs", "cost_model", "OP_CLASSES"]


def machine() -> str:
    """One line describing this machine: CPU, cores, OS, compiler, CasADi, Pinocchio and numpy versions."""
    cpu = ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    return f"{cpu or platform.processor()} ({os.cpu_count()} cores), {platform.system()} {platform.release()}"


def _median_time(fn, n: int, repeats: int) -> float:
    """Median over ``repeats`` of the mean time of ``n`` calls, in seconds."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n)
    return float(np.median(out))


def c_law_times(folder: str, spec: dict, *, repeats: int = 11, calls: int = 20000, cflags=("-O2",),
                runs: int = 3) -> dict:
    """ns per call of each law in a C harness loop.

    The harness runs ``runs`` times; each run times ``repeats`` blocks of ``calls`` calls
    of every law, interleaved.  ``median`` is the best run's median block, ``min`` the
    fastest block.  (On this shared machine, bursts of load slow a process by up to 1.7x
    for seconds at a time, longer than one run; they only add time, so the best of a few
    runs measures the code.)
    """
    P = spec["prefix"]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        exe = harness_exe(folder, spec, os.path.join(tmp, "harness"), cflags=cflags, repeats=repeats, calls=calls)
        for _ in range(max(1, runs)):
            res = json.loads(subprocess.run([exe], check=True, capture_output=True, text=True).stdout)
            if res["status"] != 0:
                raise RuntimeError(f"benchmark harness of {P}: a law returned status {res['status']}")
            for i, law in enumerate(spec["laws"]):
                o = out.setdefault(law["name"], {"median": math.inf, "min": math.inf})
                o["median"] = min(o["median"], res[str(i)][0])
                o["min"] = min(o["min"], res[str(i)][1])
    return out


def harness_exe(folder: str, spec: dict, exe: str, *, cc: str | None = None, cflags=("-O2",), repeats: int = 11,
                 calls: int = 20000) -> str:
    """Compile the timing harness (``templates/bench_harness.c.j2``) of a package into ``exe``; returns ``exe``."""
    import jinja2

    from hybridgen.codegen.templates import template_dir
    P = spec["prefix"]
    src = exe + ".c"
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(template_dir()), undefined=jinja2.StrictUndefined,
                             keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)  # as the generator's
    with open(src, "w") as fh:
        fh.write(env.get_template("bench_harness.c.j2").render(repeats=repeats, calls=calls, **spec))
    cc = cc or os.environ.get("CC") or shutil.which("cc") or "gcc"
    subprocess.run([cc, *cflags, "-std=c99", "-I", folder, src, os.path.join(folder, f"{P}.c"),
                    os.path.join(folder, f"{P}_kernels.c"), "-lm", "-o", exe], check=True, capture_output=True)
    return exe


def _m7_fp_ops(folder: str, prefix: str, contract: str, kernel: str = "ctc") -> dict | None:
    """Floating-point instructions of kernel ``<p>_kern_<kernel>`` for a Cortex-M7 (fpv5-d16, double)."""
    cc, objdump = shutil.which("arm-none-eabi-gcc"), shutil.which("arm-none-eabi-objdump")
    if not cc or not objdump:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        obj = os.path.join(tmp, "k.o")
        subprocess.run([cc, "-O2", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16", "-std=c99",
                        f"-ffp-contract={contract}", "-ffunction-sections", "-c",
                        os.path.join(folder, f"{prefix}_kernels.c"), "-o", obj], check=True, capture_output=True)
        dis = subprocess.run([objdump, "-d", f"--section=.text.{prefix}_kern_{kernel}", obj], check=True,
                             capture_output=True, text=True).stdout
    out = {"fused": 0, "chained": 0, "mul": 0, "add": 0, "div": 0, "sqrt": 0, "other_fp": 0, "instructions": 0}
    for line in dis.splitlines():
        parts = line.split("\t")
        if len(parts) < 3 or not parts[0].strip().endswith(":"):
            continue
        op = parts[2].split()[0] if parts[2].split() else ""
        out["instructions"] += 1
        if not op.startswith("v"):
            continue
        base = op.split(".")[0]
        if base in ("vfma", "vfms", "vfnma", "vfnms"):
            out["fused"] += 1
        elif base in ("vmla", "vmls", "vnmla", "vnmls"):       # multiply-accumulate, rounded twice
            out["chained"] += 1
        elif base in ("vmul", "vnmul"):
            out["mul"] += 1
        elif base in ("vadd", "vsub"):
            out["add"] += 1
        elif base == "vdiv":
            out["div"] += 1
        elif base == "vsqrt":
            out["sqrt"] += 1
        elif base not in ("vldr", "vstr", "vmov", "vpush", "vpop", "vldmia", "vstmia", "vldmdb", "vstmdb"):
            out["other_fp"] += 1
    out["arith"] = out["fused"] + out["chained"] + out["mul"] + out["add"] + out["div"] + out["sqrt"]
    return out


def _alternate(exes: dict, spec: dict, rounds: int) -> dict:
    """Run the harness executables ``exes`` (name -> path) alternately ``rounds`` times.

    Returns ``{name: {law: [median ns of each round]}}``.
    """
    times = {c: {law["name"]: [] for law in spec["laws"]} for c in exes}
    for _ in range(rounds):
        for c, exe in exes.items():
            res = json.loads(subprocess.run([exe], check=True, capture_output=True, text=True).stdout)
            for i, law in enumerate(spec["laws"]):
                times[c][law["name"]].append(res[str(i)][0])
    return times


def fma_study(folder: str, spec: dict, *, rounds: int = 7, calls: int = 20000, log=print) -> dict:
    """Floating-point contraction (``-ffp-contract=fast``) against none, measured side by side.

    * host: ns per call of every law with ``-O2 -march=native`` (the only host flags that
      give an FMA on x86-64), the two builds run alternately ``rounds`` times (medians);
    * accuracy: the torques of both builds at the harness's 64 states, max relative
      difference (to ``max(1, |u|)``); and on an emulated ARMv7 with VFPv4 (qemu-arm),
      contracted, against the host's uncontracted build -- the tolerance of the qemu test;
    * Cortex-M7 (fpv5-d16 has VFMA.F64): floating-point instructions of the CTC kernel.
    """
    P = spec["prefix"]
    out = {"task": P}
    with tempfile.TemporaryDirectory() as tmp:
        exes = {c: harness_exe(folder, spec, os.path.join(tmp, f"h_{c}"), cflags=("-O2", "-march=native",
                                                                                    f"-ffp-contract={c}"),
                                repeats=5, calls=calls) for c in ("off", "fast")}
        times = _alternate(exes, spec, rounds)
        out["host_ns"] = {c: {k: float(np.median(v)) for k, v in t.items()} for c, t in times.items()}
        # continuous laws only: the VSC's sgn(sigma) at sigma = 0 (its reset state) flips on rounding
        cont = [i for i, law in enumerate(spec["laws"]) if law["name"].startswith("ctc")]

        def dump(cmd):
            u = np.array(subprocess.run(cmd + ["dump"], check=True, capture_output=True, text=True).stdout.split(),
                         dtype=float)
            return u.reshape(len(spec["laws"]), -1)[cont]

        def rel(a, b):
            return float(np.max(np.abs(a - b) / np.maximum(1, np.abs(b))))
        dumps = {c: dump([exe]) for c, exe in exes.items()}
        out["host_max_rel_diff"] = rel(dumps["fast"], dumps["off"])
        arm_cc, qemu = shutil.which("arm-linux-gnueabihf-gcc"), shutil.which("qemu-arm")
        if arm_cc and qemu:
            base = harness_exe(folder, spec, os.path.join(tmp, "h_base"), cflags=("-O2",), repeats=1, calls=1)
            arm = harness_exe(folder, spec, os.path.join(tmp, "h_arm"), cc=arm_cc,
                               cflags=("-O2", "-mfpu=vfpv4", "-ffp-contract=fast"), repeats=1, calls=1)
            out["armv7_vfpv4_fast_vs_host_max_rel_diff"] = rel(dump([qemu, "-L", "/usr/arm-linux-gnueabihf", arm]),
                                                               dump([base]))
    m7 = {c: _m7_fp_ops(folder, P, c) for c in ("off", "fast")}
    if m7["off"]:
        out["m7_ctc_fp_ops"] = m7
    ns = out["host_ns"]
    log(f"  {P}: host -march=native: ctc {ns['off']['ctc']:.0f} ns -> {ns['fast']['ctc']:.0f} ns with contraction "
        f"({ns['off']['ctc'] / ns['fast']['ctc']:.3f}x), vsc {ns['off']['vsc']:.0f} -> {ns['fast']['vsc']:.0f} ns; "
        f"max rel diff {out['host_max_rel_diff']:.1e}"
        + (f", ARMv7 VFPv4 contracted vs host {out['armv7_vfpv4_fast_vs_host_max_rel_diff']:.1e}"
           if "armv7_vfpv4_fast_vs_host_max_rel_diff" in out else ""))
    if m7["off"]:
        a, b = m7["off"], m7["fast"]
        log(f"  {P}: Cortex-M7 ctc kernel: {a['arith']} FP arithmetic instructions ({a['chained']} chained "
            f"multiply-accumulate, {a['mul']} mul, {a['add']} add/sub) -> {b['arith']} with contraction "
            f"({b['fused']} fused, {b['chained']} chained, {b['mul']} mul, {b['add']} add/sub); "
            f"{a['instructions']} -> {b['instructions']} instructions")
    return out


def schedule_study(task_name: str, folder: str, spec: dict, *, rounds: int = 7, calls: int = 20000,
                   log=print) -> dict:
    """The statement scheduling of the kernels (:mod:`hybridgen.codegen.schedule`) against CasADi's order.

    The package in ``folder`` (scheduled, as generated) and a copy whose kernels are
    written in CasADi's order run the same timing harness at ``-O2``, alternately
    ``rounds`` times; each figure is the best round's median.  (Bursts of load on this
    shared machine slow one process by up to 1.7x for several seconds; they only add time,
    so the best of alternating rounds compares the code, not the bursts.)  Their torques
    at the harness's 64 states are compared bitwise.
    """
    from hybridgen.codegen.pipeline import build_kernels
    from hybridgen.symbolic.task import load_task
    P = spec["prefix"]
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "casadi_order")
        shutil.copytree(folder, raw, ignore=shutil.ignore_patterns("build"))
        ctx, _ = build_kernels(load_task(task_name))
        ctx.generate_c(raw, spec["real"], schedule=False)
        exes = {"casadi": harness_exe(raw, spec, os.path.join(tmp, "h_casadi"), repeats=5, calls=calls),
                "scheduled": harness_exe(folder, spec, os.path.join(tmp, "h_sched"), repeats=5, calls=calls)}
        times = _alternate(exes, spec, rounds)
        dumps = {c: subprocess.run([exe, "dump"], check=True, capture_output=True, text=True).stdout
                 for c, exe in exes.items()}
    ns = {c: {k: float(np.min(v)) for k, v in t.items()} for c, t in times.items()}
    out = {"task": P, "ns": ns, "bitwise_equal": dumps["casadi"] == dumps["scheduled"]}
    log(f"  {P}: " + ", ".join(f"{k} {ns['casadi'][k]:.0f} -> {ns['scheduled'][k]:.0f} ns "
                               f"({ns['casadi'][k] / ns['scheduled'][k]:.2f}x)" for k in ns["casadi"])
        + f"; torques bitwise equal: {'yes' if out['bitwise_equal'] else 'NO'}")
    return out


#: operation classes of a CasADi SX kernel (casadi OP_* names, lower case, without OP_)
OP_CLASSES = {"add/sub": ("add", "sub", "neg", "twice"), "mul": ("mul", "sq"), "div": ("div", "inv"),
              "sqrt": ("sqrt",), "sin/cos": ("sin", "cos"), "atan2": ("atan2",),
              "fabs/fmin/fmax/cmp": ("fabs", "fmin", "fmax", "le", "lt", "eq", "ne", "not", "sign", "if_else_zero")}
#: the classes counted as scalar flops
FLOP_CLASSES = ("add/sub", "mul", "div")


def op_counts(f) -> dict:
    """Operations of a CasADi Function by class (:data:`OP_CLASSES`), and ``flops`` (add/sub/neg, mul, div)."""
    import casadi as ca
    names = {getattr(ca, n): n[3:].lower() for n in dir(ca) if n.startswith("OP_")}
    raw = {}
    for k in range(f.n_instructions()):
        op = names.get(f.instruction_id(k), "?")
        raw[op] = raw.get(op, 0) + 1
    out = {c: sum(raw.get(o, 0) for o in ops) for c, ops in OP_CLASSES.items()}
    out["flops"] = sum(out[c] for c in FLOP_CLASSES)
    return out


_OPCOST_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
#define N 4000000
volatile double sink, one = 1.0;
/* eight independent chains in registers: the throughput of the operation, not its latency */
#define CHAINS(E) do { double x0 = one, x1 = one + .1, x2 = one + .2, x3 = one + .3, x4 = one + .4, \
  x5 = one + .5, x6 = one + .6, x7 = one + .7, c = one + 1e-9; int i_; \
  for (i_ = 0; i_ < n; ++i_) { x0 = E(x0); x1 = E(x1); x2 = E(x2); x3 = E(x3); x4 = E(x4); x5 = E(x5); \
                               x6 = E(x6); x7 = E(x7); } \
  sink = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7; (void)c; } while (0)
#define ADD(x) ((x) + c)
#define MUL(x) ((x) * c)
#define DIV(x) (c / (x))
#define SQRT(x) sqrt((x) * c)
#define SINCOS(x) (sin(x) + cos(x))
#define ATAN2(x) (atan2((x), c) + 0.5)
int main(void) {
  const char* names[] = {"add/sub", "mul", "div", "sqrt", "sin/cos", "atan2"};
  int op, r, n;
  for (op = 0; op < 6; ++op) {
    double best = 1e9, t;
    n = op >= 4 ? N / 40 : N;
    for (r = 0; r < 5; ++r) {
      t = now();
      switch (op) {
        case 0: CHAINS(ADD); break;
        case 1: CHAINS(MUL); break;
        case 2: CHAINS(DIV); break;
        case 3: CHAINS(SQRT); break;
        case 4: CHAINS(SINCOS); break;
        default: CHAINS(ATAN2); break;
      }
      t = (now() - t) / ((double)n * 8) * 1e9;
      if (t < best) best = t;
    }
    printf("%s %.4f\n", names[op], best);
  }
  return 0;
}
"""


def op_costs() -> dict:
    """Measured ns per scalar double operation of each class on this machine (throughput: eight
    independent chains, scalar code, ``-O2``; ``sqrt`` includes a multiply, ``sin/cos`` is one
    sin plus one cos plus an add, ``atan2`` includes an add).  Best of 5."""
    cc = os.environ.get("CC") or shutil.which("cc") or "gcc"
    with tempfile.TemporaryDirectory() as tmp:
        src, exe = os.path.join(tmp, "opcost.c"), os.path.join(tmp, "opcost")
        with open(src, "w") as fh:
            fh.write(_OPCOST_C)
        subprocess.run([cc, "-O2", "-std=c99", "-fno-tree-vectorize", src, "-lm", "-o", exe], check=True,
                       capture_output=True)
        text = subprocess.run([exe], check=True, capture_output=True, text=True).stdout
    out = {}
    for line in text.splitlines():
        name, v = line.rsplit(" ", 1)
        out[name] = float(v)
    # a sin and a cos of one argument: the kernels call them in pairs (glibc's sincos)
    out["sin/cos"] /= 2
    out["fabs/fmin/fmax/cmp"] = out["add/sub"]
    return out


def cost_model(counts: dict, costs: dict) -> float:
    """Time in ns of the operations ``counts`` (:func:`op_counts`) at the costs ``costs`` (:func:`op_costs`)."""
    return sum(counts.get(c, 0) * costs[c] for c in costs)


def bench_task(task, *, out_root: str, quick: bool = True, laws=("ctc", "vsc"), log=print) -> dict:
    """All figures of one task; returns a JSON-able dict."""
    from hybridgen import interface
    from hybridgen.codegen import generate, written_functions
    from hybridgen.spec.gains import Gains
    from hybridgen.runtime.integrate import rk4_zoh
    from hybridgen.runtime import build, load
    folder = os.path.join(out_root, task.name)
    t0 = time.perf_counter()
    generate(task, folder, check=False)
    t_gen = time.perf_counter() - t0
    lib_dir = os.path.join(folder, "build")
    if os.path.isdir(lib_dir):
        shutil.rmtree(lib_dir)
    t0 = time.perf_counter()
    build(folder)
    t_cc = time.perf_counter() - t0
    pkg = load(folder)
    spec = pkg.spec
    src_bytes = sum(os.path.getsize(os.path.join(folder, f)) for f in os.listdir(folder) if f.endswith((".c", ".h")))
    log(f"{task.name}: generate {t_gen:.2f} s, compile {t_cc:.2f} s")
    c_times = c_law_times(folder, spec, repeats=5 if quick else 15, calls=5000 if quick else 20000)
    # the CasADi VM runs each function as written (one graph), not the kernels that read a shared model
    fns = written_functions(task)
    ref = pkg.references(0.3)
    q, qdot = pkg.q0, pkg.qdot0
    lam = ref["lamd"]
    gains = interface.field_values(spec["params"], interface.GAINS)
    try:
        from hybridgen.oracle.reference import ReferenceLaws
        refimpl = ReferenceLaws(task)
        g = Gains(**gains)
    except ImportError:  # pragma: no cover - reference implementation not available
        refimpl = None
    n_py = 200 if quick else 1000
    rep = 3 if quick else 7
    out = {"task": task.name, "n": task.n, "m": task.m, "generate_s": t_gen, "compile_s": t_cc,
           "source_bytes": src_bytes, "laws": {}}
    for law in laws:
        ctl = pkg.controller(law)
        ctl.reset(q, qdot, lam)
        rt = _median_time(lambda: ctl.step(q, qdot, lam, ref, 1e-3), n_py, rep)
        f = fns[law]
        nx = f.numel_in("x")
        args = dict(q=q, qdot=qdot, lam=lam, x=np.zeros(nx) if law != "vsc" else ctl.x, dt=1e-3, **ref, **gains)
        pos = [args[k] for k in f.name_in()]
        vm = _median_time(lambda: f(*pos), n_py, rep)
        entry = {"c_ns": c_times[law]["median"], "c_ns_min": c_times[law]["min"], "runtime_us": rt * 1e6,
                 "casadi_vm_us": vm * 1e6, "instructions": int(f.n_instructions())}
        if refimpl is not None:   # any law, through the oracle's registry (hybridgen.oracle.laws.ORACLE)
            x = ctl.x
            call = lambda: refimpl.step(law, q, qdot, lam, ref, x, 1e-3, g)
            entry["numpy_pinocchio_us"] = _median_time(call, n_py // 2, rep) * 1e6
        out["laws"][law] = entry
        log(f"  {law}: C {entry['c_ns']:.0f} ns, runtime {entry['runtime_us']:.1f} us, CasADi VM "
            f"{entry['casadi_vm_us']:.1f} us" + (f", numpy+Pinocchio {entry['numpy_pinocchio_us']:.1f} us"
                                                 if "numpy_pinocchio_us" in entry else ""))
    # simulation throughput: C loop vs a Python loop of the same CasADi model (ZOH + RK4, one substep)
    steps = 2000 if quick else 10000
    t0 = time.perf_counter()
    res = pkg.simulate("ctc", steps * spec["period"], substeps=1)
    t_c = time.perf_counter() - t0
    if not res.success:
        raise RuntimeError(res.message)
    plant = pkg.plant_params("nominal")
    from hybridgen.interface import PLANT_KERNEL_PARAMS
    pv = [np.array(getattr(plant, k)[:]) for k in PLANT_KERNEL_PARAMS]
    fl, fp, fr = fns["ctc"], fns["plant"], fns["refs"]
    dt = spec["period"]
    n_py_steps = 100 if quick else 500

    def accel(qq, vv, u):
        return np.array(fp(qq, vv, u, 0.0, *pv)[0]).ravel()  # surface_shift = 0

    def python_loop():
        qq, vv = q.copy(), qdot.copy()
        for k in range(n_py_steps):
            r = fr(k * dt)
            a = dict(q=qq, qdot=vv, lam=lam, x=np.zeros(0), dt=dt, z1d=r[0], z1d_dot=r[1], z1d_ddot=r[2], lamd=r[3],
                     lamd_dot=r[4], **gains)
            u = fl(*[a[kk] for kk in fl.name_in()])[0]
            qq, vv = rk4_zoh(accel, qq, vv, u, dt)
    t0 = time.perf_counter()
    python_loop()
    t_py = time.perf_counter() - t0
    out["sim_steps_per_s_c"] = steps / t_c
    out["sim_steps_per_s_python"] = n_py_steps / t_py
    out["kernels"] = {k["short"]: k["instructions"] for k in spec["kernels"]}
    out["kernel_ops"] = {name: op_counts(f) for name, f in fns.items() if name in laws or name == "ctc_desired"}
    log(f"  simulation: C {out['sim_steps_per_s_c']:.0f} steps/s, Python {out['sim_steps_per_s_python']:.0f} steps/s")
    return out


def planar_chain_task(n: int):
    """A wall task for an n-link planar chain (scaling study).

    Links of length ``L = 2 / n``; the first ``n - 2`` joints (task coordinates) hold
    the base of the chain straight at 1.2 rad, the last two press the tip on the wall
    ``x = x_base + 1.5 L`` while it slides along it: ``s1 = [y, q1, ..., q(n-2)]``.
    """
    import math

    from hybridgen.symbolic.task import load_task
    L = 2.0 / n
    th = 1.2 if n > 2 else 0.0
    xb, yb = (n - 2) * L * math.cos(th), (n - 2) * L * math.sin(th)
    joints = [th] + [0.0] * (n - 3) if n > 2 else []
    q_guess = joints + [-th - 0.85, 1.7]
    data = {
        "name": f"planar{n}_chain", "frame": "tip",
        "robot": {"name": "planar", "n": n, "lengths": [L] * n, "masses": [2.0 / n] * n},
        "constraint": [{"type": "plane", "point": [xb + 1.5 * L, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}],
        "coordinate": [{"type": "position", "axis": "y"}] + [{"type": "joint", "joint": k} for k in range(n - 2)],
        "reference": {"z1d": [f"{yb!r} + {0.2 * L!r}*sin(t)"] + [repr(v) for v in joints], "lamd": ["10"]},
        "initial": {"q_guess": q_guess},
    }
    return load_task(data)


def format_table(results: list) -> str:
    """The per-law timing table of :func:`bench_task` results (one row per task and law)."""
    head = (f"{'task':18s} {'law':5s} {'C ns':>8s} {'runtime us':>11s} {'CasADi VM us':>13s} {'np+pin us':>10s} "
            f"{'np+pin/C':>9s} {'instr':>6s}")
    lines = [head, "-" * len(head)]
    for r in results:
        for law, e in r["laws"].items():
            npin = e.get("numpy_pinocchio_us", float("nan"))
            lines.append(f"{r['task']:18s} {law:5s} {e['c_ns']:8.0f} {e['runtime_us']:11.2f} {e['casadi_vm_us']:13.2f} "
                         f"{npin:10.1f} {npin * 1e3 / e['c_ns']:9.0f} {e['instructions']:6d}")
    lines.append("")
    head2 = f"{'task':18s} {'gen s':>6s} {'cc s':>6s} {'src kB':>7s} {'sim C steps/s':>14s} {'sim Py steps/s':>15s} {'ratio':>7s}"
    lines += [head2, "-" * len(head2)]
    for r in results:
        lines.append(f"{r['task']:18s} {r['generate_s']:6.2f} {r['compile_s']:6.2f} {r['source_bytes'] / 1e3:7.0f} "
                     f"{r['sim_steps_per_s_c']:14.0f} {r['sim_steps_per_s_python']:15.0f} "
                     f"{r['sim_steps_per_s_c'] / r['sim_steps_per_s_python']:7.0f}")
    return "\n".join(lines)
