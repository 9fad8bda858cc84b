"""Benchmarks: generated C against the runtime, CasADi's VM and numpy + Pinocchio.

Every figure of a report is measured in the same run, side by side.  ``hybridgen
bench`` runs the quick version; ``python bench/run.py`` the full one (more repeats,
the scaling study on planar chains).  Times are medians of repeats.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import tempfile
import time

import numpy as np

__all__ = ["bench_task", "planar_chain_task", "machine", "format_table"]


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


def c_law_times(folder: str, spec: dict, *, repeats: int = 11, calls: int = 20000, cflags=("-O2",)) -> dict:
    """ns per call of each law in a C harness loop (median and min over repeats)."""
    from hybridgen.codegen.pipeline import _env
    text = _env().get_template("bench_harness.c.j2").render(repeats=repeats, calls=calls, **spec)
    P = spec["prefix"]
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "harness.c")
        with open(src, "w") as fh:
            fh.write(text)
        exe = os.path.join(tmp, "harness")
        cc = os.environ.get("CC") or shutil.which("cc") or "gcc"
        subprocess.run([cc, *cflags, "-std=c99", "-I", folder, src, os.path.join(folder, f"{P}.c"),
                        os.path.join(folder, f"{P}_kernels.c"), "-lm", "-o", exe], check=True, capture_output=True)
        res = json.loads(subprocess.run([exe], check=True, capture_output=True, text=True).stdout)
    if res["status"] != 0:
        raise RuntimeError(f"benchmark harness of {P}: a law returned status {res['status']}")
    return {law["name"]: {"median": res[str(i)][0], "min": res[str(i)][1]} for i, law in enumerate(spec["laws"])}


def bench_task(task, *, out_root: str, quick: bool = True, laws=("ctc", "vsc"), log=print) -> dict:
    """All figures of one task; returns a JSON-able dict."""
    from hybridgen.codegen import build_kernels, generate
    from hybridgen.spec.gains import Gains
    from hybridgen.runtime.integrate import rk4_zoh
    from hybridgen.symbolic.laws.base import LAW_INPUTS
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
    ctx, _ = build_kernels(task)
    fns = {f.name()[len(task.name) + 6:]: f for f in ctx.functions}
    ref = pkg.references(0.3)
    q, qdot = pkg.q0, pkg.qdot0
    lam = ref["lamd"]
    gains = {p["name"]: np.array(p["default"]) for p in spec["params"]}
    for k in ("As1", "As2"):
        s = int(round(np.sqrt(gains[k].size)))
        gains[k] = gains[k].reshape(s, s, order="F")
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
        pos = [args[k] for k in LAW_INPUTS]
        vm = _median_time(lambda: f(*pos), n_py, rep)
        entry = {"c_ns": c_times[law]["median"], "c_ns_min": c_times[law]["min"], "runtime_us": rt * 1e6,
                 "casadi_vm_us": vm * 1e6, "instructions": int(f.n_instructions())}
        if refimpl is not None:
            if law == "ctc":
                call = lambda: refimpl.ctc(q, qdot, ref, g)
            else:
                x = ctl.x
                call = lambda: refimpl.vsc_step(q, qdot, lam, ref, x, 1e-3, g)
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
    pv = [np.array(getattr(plant, k)[:]) for k in ("mass_scale", "payload", "viscous", "coulomb", "coulomb_vel",
                                                   "alpha", "beta")]
    fl, fp, fr = fns["ctc"], fns["plant"], fns["refs"]
    dt = spec["period"]
    n_py_steps = 100 if quick else 500

    def accel(qq, vv, u):
        return np.array(fp(qq, vv, u, *pv)[0]).ravel()

    def python_loop():
        qq, vv = q.copy(), qdot.copy()
        for k in range(n_py_steps):
            r = fr(k * dt)
            a = dict(q=qq, qdot=vv, lam=lam, x=np.zeros(0), dt=dt, z1d=r[0], z1d_dot=r[1], z1d_ddot=r[2], lamd=r[3],
                     lamd_dot=r[4], **gains)
            u = fl(*[a[kk] for kk in LAW_INPUTS])[0]
            qq, vv = rk4_zoh(accel, qq, vv, u, dt)
    t0 = time.perf_counter()
    python_loop()
    t_py = time.perf_counter() - t0
    out["sim_steps_per_s_c"] = steps / t_c
    out["sim_steps_per_s_python"] = n_py_steps / t_py
    out["kernels"] = {k["short"]: k["instructions"] for k in spec["kernels"]}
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
