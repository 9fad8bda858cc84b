"""Plant integrator accuracy per shipped arm: the Rosenbrock step with its automatic substeps
against RK4 with many substeps (the reference), under the standard uncertainty box's friction.

    python bench/integrator_accuracy.py [--plants 4] [--duration 3] [--markdown] [TASK ...]

For every arm: the gains ``hybridgen tune`` designs first (:func:`hybridgen.design.tune.design`),
the VSC law on the heaviest-friction corner of the box (viscous 1, coulomb 0.4, mass scale 0.8,
no payload) and on ``--plants`` random plants of the box, each run three times in C: RK4 at 4x the
substeps its stability needs (at least 8; the reference), RK4 at the substeps tune used before
(``h * rate <= 2.5``) and the Rosenbrock step at ``substeps_for(rate, dt, "rosenbrock")``.  Prints
the fastest friction mode, the substeps, the largest deviation from the reference of the task
coordinates (``max |z1 - z1_ref|``), of the contact force and of the validation figures (RMS
motion error, RMS force error, RMS torque rate, relative to their bounds), and the wall time of
each integrator (measured side by side, the ratio is what counts on a loaded machine).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

ARMS = ("planar2_wall", "panda_plane", "ur5_table", "examples/tasks/kinova_plane.toml",
        "examples/tasks/z1_tilted_plane.toml", "examples/tasks/xarm_plane.toml", "examples/tasks/so_arm_plane.toml")
#: the heaviest friction of the standard box on the lightest links: its fastest mode
CORNER = {"mass_scale": 0.8, "payload": 0.0, "viscous": 1.0, "coulomb": 0.4, "lam_noise": 0.0}
BOUNDS = {"rms_motion": 2e-3, "rms_force": 0.5, "rms_torque_rate": 1e3}


def package(task_path: str, build_dir: str):
    """``(task, loaded package)`` of a task, generated into ``build_dir`` unless up to date."""
    from hybridgen.codegen import generate
    from hybridgen.codegen.reuse import is_reuse_possible, source_hash
    from hybridgen.runtime import load
    from hybridgen.spec.task import find_task
    from hybridgen.symbolic.task import load_task
    path = find_task(task_path)
    task = load_task(path)
    folder = os.path.join(build_dir, task.name)
    digest = source_hash(path, "double")
    if not is_reuse_possible(folder, digest):
        generate(task, folder, real="double", source_hash=digest)
    return task, load(folder)


def compare(pkg, gains, plant, duration, sub_ref, runs):
    """Deviation of each ``(label, integrator, substeps)`` run from the RK4 reference at ``sub_ref``."""
    p = pkg.params(**gains)
    t0 = time.perf_counter()
    ref = pkg.simulate("vsc", duration, plant=plant, params=p, substeps=sub_ref, integrator="rk4")
    out = {"ref": {"time": time.perf_counter() - t0, "status": ref.status, "substeps": sub_ref}}
    mr = ref.metrics
    for label, integ, sub in runs:
        t0 = time.perf_counter()
        r = pkg.simulate("vsc", duration, plant=plant, params=p, substeps=sub, integrator=integ)
        dt = time.perf_counter() - t0
        row = {"time": dt, "status": r.status, "substeps": sub}
        if r.status == 0 and ref.status == 0:
            m = r.metrics
            row.update(dz1=float(np.max(np.abs(r.z1 - ref.z1))), dlam=float(np.max(np.abs(r.lam - ref.lam))),
                       **{f"d_{k}": abs(m[k] - mr[k]) / b for k, b in BOUNDS.items()})
        out[label] = row
    return out


def main(argv=None) -> int:
    from hybridgen.design.tune import design
    from hybridgen.runtime.integrate import substeps_for
    from hybridgen.study.sweep import sample_plants
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", help="tasks (default: the seven shipped arms)")
    ap.add_argument("--plants", type=int, default=4, help="random plants of the box besides the corner (default 4)")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds per run (default 3)")
    ap.add_argument("--build-dir", default=os.path.join(ROOT, "out", "packages"), help="package folder")
    ap.add_argument("--markdown", action="store_true", help="print the table in Markdown")
    args = ap.parse_args(argv)
    rows = []
    for t in args.tasks or ARMS:
        path = os.path.join(ROOT, t) if t.endswith(".toml") and not os.path.isabs(t) else t
        task, pkg = package(path, args.build_dir)
        d = design(task)
        dt = pkg.spec["period"]
        rate = d.bounds["stiff"]
        n_rk4 = substeps_for(rate, dt, "rk4")
        n_ros = substeps_for(rate, dt, "rosenbrock")
        sub_ref = max(8, 4 * n_rk4)
        plants = [dict(CORNER)] + sample_plants(args.plants, pkg.nq, 7)
        res = [compare(pkg, d.gains, p, args.duration, sub_ref, (("rk4", "rk4", n_rk4), ("ros", "rosenbrock", n_ros)))
               for p in plants]
        worst = {}
        for lab in ("rk4", "ros"):
            ok = all(r[lab]["status"] == 0 for r in res)
            worst[lab] = {k: max(r[lab].get(k, np.inf) for r in res) for k in
                          ("dz1", "dlam", "d_rms_motion", "d_rms_force", "d_rms_torque_rate")}
            worst[lab]["ok"] = ok
            worst[lab]["time"] = sum(r[lab]["time"] for r in res)
        rows.append(dict(task=task.name, rate=rate, n_rk4=n_rk4, n_ros=n_ros, sub_ref=sub_ref, plants=len(plants),
                         t_ref=sum(r["ref"]["time"] for r in res), **{f"{lab}_{k}": v for lab, w in worst.items()
                                                                        for k, v in w.items()}))
        print(line(rows[-1]), file=sys.stderr, flush=True)
    print(table(rows, args.markdown))
    return 0


def line(r) -> str:
    """One text row."""
    return (f"{r['task']:16s} {r['rate']:9.3g} {r['sub_ref']:5d} {r['n_rk4']:4d} {r['n_ros']:4d} "
            f"{r['ros_dz1']:9.2e} {r['ros_dlam']:9.2e} {r['ros_d_rms_motion']:8.1e} {r['ros_d_rms_force']:8.1e} "
            f"{r['ros_d_rms_torque_rate']:8.1e} {r['rk4_dz1']:9.2e} {r['t_ref']:7.2f} {r['rk4_time']:7.2f} "
            f"{r['ros_time']:7.2f} {r['rk4_time'] / r['ros_time']:6.1f}x")


def table(rows, markdown=False) -> str:
    """The accuracy and speed of the Rosenbrock step per arm."""
    if markdown:
        out = ["| task | fastest friction mode (1/s) | substeps: reference RK4 / RK4 / Rosenbrock | max \\|z1 - z1_ref\\| "
               "(m or rad) | max \\|lam - lam_ref\\| (N) | figures: max \\|diff\\| / bound (motion, force, torque rate) "
               "| RK4 max \\|z1 - z1_ref\\| | time RK4 / Rosenbrock |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            out.append(f"| `{r['task']}` | {r['rate']:.3g} | {r['sub_ref']} / {r['n_rk4']} / {r['n_ros']} | "
                       f"{r['ros_dz1']:.2e} | {r['ros_dlam']:.2e} | {r['ros_d_rms_motion']:.1e}, "
                       f"{r['ros_d_rms_force']:.1e}, {r['ros_d_rms_torque_rate']:.1e} | {r['rk4_dz1']:.1e} | "
                       f"{r['rk4_time'] / r['ros_time']:.1f}x |")
        return "\n".join(out)
    head = (f"{'task':16s} {'rate 1/s':>9s} {'ref':>5s} {'rk4':>4s} {'ros':>4s} {'ros dz1':>9s} {'ros dlam':>9s} "
            f"{'d motion':>8s} {'d force':>8s} {'d rate':>8s} {'rk4 dz1':>9s} {'t ref':>7s} {'t rk4':>7s} "
            f"{'t ros':>7s} {'rk4/ros':>7s}")
    return "\n".join([head, "-" * len(head)] + [line(r) for r in rows])


if __name__ == "__main__":
    sys.exit(main())
