"""Acceptance of issue 22 (docs/phases.md): the whole cycle from free space into contact and out again.

    python bench/phase_acceptance.py [--duration 2] [--mujoco-tasks panda_plane,ur5_table,kinova_plane,xarm_plane]

For every MuJoCo task (stiff contact: time constant 2 ms, friction 0.3, period-average force sensing) and
for every shipped task on the project's compliant plant (scenario compliant-friction, the sensor sampling
the period average; 10 plant substeps), the VSC law with the shipped gains is run with ``--start free`` and
``--duration``
of HYBRID, and a run started on the surface of the same duration for the comparison.  Every acceptance
figure is printed as a PASS/FAIL line (figures: hybridgen.study.phases):

* impact peak <= 2 lamd;
* no loss of contact: once established, the 10 ms average force never below 0.3 lamd until RELEASE;
* |lam - lamd| within 10 % of lamd (20 ms average) within 200 ms of the first touch;
* in HYBRID (after its first second) RMS motion and force errors within 1.5x of the surface-started run's
  (after its first second);
* after RELEASE no torque change above 10 % of u_max between two periods, the force back to zero and the
  tool at least the retract distance from the surface;
* a missed surface (the surface 3 cm further away than the task says) ends in FAULT, status PHASE_MISSED.

Exit status 1 if any line fails.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SHIPPED = ("planar2_wall", "planar3_circle", "ur5_table", "ur5_table_normal", "panda_plane")
COMPLIANT = {"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_mu": 0.3, "sensor_average": 1}
#: RK4 substeps of the compliant plant: ur5_table_normal's axis rows are springs of 1e5 N m/rad on the
#: wrist, unstable at one substep whichever way the run starts
SUBSTEPS = 10


def package(name: str):
    """The loaded package of a shipped task (generated/) or of an examples/ task (out/packages/, reused)."""
    from hybridgen.runtime import load
    if name in SHIPPED:
        return load(os.path.join(ROOT, "generated", name)), name
    path = os.path.join(ROOT, "examples", "tasks", f"{name}.toml")
    out = os.path.join(ROOT, "out", "packages", name)
    from hybridgen.codegen.reuse import is_reuse_possible, source_hash
    if not is_reuse_possible(out, source_hash(path, "double")):
        from hybridgen.codegen import generate
        from hybridgen.symbolic.task import load_task
        generate(load_task(path), out)
    return load(out), path


def runs(name: str, plant: str, duration: float):
    """(free run, surface run, package) of VSC on ``plant`` ('mujoco' or 'compliant')."""
    pkg, src = package(name)
    if plant == "mujoco":
        from hybridgen.mujoco.mjcf import build_mjcf
        from hybridgen.mujoco.plant import simulate_mujoco
        from hybridgen.symbolic.task import load_task
        xml = build_mjcf(load_task(src), friction=0.3, solref=(0.002, 1.0))
        free = simulate_mujoco(pkg, xml, "vsc", duration, start="free", sampling="average")
        surf = simulate_mujoco(pkg, xml, "vsc", duration, sampling="average")
    else:
        free = pkg.simulate("vsc", duration, plant=COMPLIANT, start="free", substeps=SUBSTEPS)
        surf = pkg.simulate("vsc", duration, plant=COMPLIANT, substeps=SUBSTEPS)
    return free, surf, pkg


def check(name: str, plant: str, duration: float) -> list:
    """``(ok, text)`` lines of every acceptance figure of one task on one plant."""
    from hybridgen.study.phases import cycle_metrics, hybrid_errors, torque_limits
    free, surf, pkg = runs(name, plant, duration)
    rows = pkg.spec["contact_rows"]
    u_max = torque_limits(pkg)
    ph = pkg.phase_params()
    m = cycle_metrics(free, contact_rows=rows, u_max=u_max)
    s = hybrid_errors(surf, contact_rows=rows)
    tag = f"{name:16s} {plant:9s}"
    d = float(ph.retract_distance[0])
    scale = "u_max" if np.all(u_max > 0) else "peak |u| (no u_max)"
    out = [
        (free.status == 0 and "DONE" in m["phases"], f"{tag} cycle: status {free.status} ({free.message}); phases "
         f"{' '.join(m['phases'])}"),
        (m["impact_ratio"] <= 2.0, f"{tag} impact peak {m['impact_peak']:.3g} N = {m['impact_ratio']:.2f} lamd "
         f"(<= 2)"),
        (m["bounces"] == 0 and m["contact_kept"] >= 0.3, f"{tag} contact kept: 10 ms average >= "
         f"{m['contact_kept']:.2f} lamd from {1000 * m['t_established']:.0f} ms after the touch to RELEASE, "
         f"{m['bounces']} losses (>= 0.3, 0)"),
        (m["settling_time"] <= 0.2, f"{tag} settling |lam - lamd| <= 10 % lamd: {1000 * m['settling_time']:.0f} ms "
         f"after the touch (<= 200)"),
        (m["rms_motion"] <= 1.5 * s["rms_motion"], f"{tag} hybrid RMS motion {m['rms_motion']:.3g} vs surface start "
         f"{s['rms_motion']:.3g} ({m['rms_motion'] / s['rms_motion']:.2f}x, <= 1.5x)"),
        (m["rms_force"] <= 1.5 * s["rms_force"], f"{tag} hybrid RMS force {m['rms_force']:.3g} N vs surface start "
         f"{s['rms_force']:.3g} N ({m['rms_force'] / s['rms_force']:.2f}x, <= 1.5x)"),
        (m["release_torque_step"] <= 0.1, f"{tag} after RELEASE largest torque step "
         f"{100 * m['release_torque_step']:.2g} % of {scale} (<= 10 %)"),
        (m["final_force"] <= 1e-6 * max(m["lamd"], 1) and m["retract_distance"] >= d - 1e-4,
         f"{tag} end: force {m['final_force']:.2g} N, tool {1000 * m['retract_distance']:.2f} mm from the surface "
         f"(retract {1000 * d:.1f} mm, 0.1 mm tolerance)"),
    ]
    return out


def check_missed(name: str) -> tuple:
    """The surface 3 cm further away than the task says: the approach must end in FAULT (PHASE_MISSED)."""
    from hybridgen import interface
    pkg, _ = package(name)
    res = pkg.simulate("vsc", 1.0, plant=dict(COMPLIANT, surface_move=0.03, surface_move_time=0.0), start="free",
                       substeps=SUBSTEPS)
    fault = interface.phase_id("FAULT")
    ok = res.status == interface.status_code("PHASE_MISSED") and res.phase[-1] == fault
    return ok, f"{name:16s} compliant missed surface: status {res.status} ({res.message}); last phase " \
               f"{pkg.phases[int(res.phase[-1])]}; largest |u| in FAULT {np.max(np.abs(res.u[res.phase == fault])):.3g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="HYBRID duration of every run (s)")
    ap.add_argument("--mujoco-tasks", default="panda_plane,ur5_table,kinova_plane,xarm_plane")
    ap.add_argument("--compliant-tasks", default=",".join(SHIPPED))
    ap.add_argument("--no-mujoco", action="store_true")
    args = ap.parse_args(argv)
    lines = []
    if not args.no_mujoco:
        for t in filter(None, args.mujoco_tasks.split(",")):
            lines += check(t, "mujoco", args.duration)
    for t in filter(None, args.compliant_tasks.split(",")):
        lines += check(t, "compliant", args.duration)
        lines.append(check_missed(t))
    for ok, text in lines:
        print(("PASS " if ok else "FAIL ") + text, flush=True)
    n_fail = sum(not ok for ok, _ in lines)
    print(f"{len(lines) - n_fail} PASS, {n_fail} FAIL")
    return 1 if n_fail else 0


if __name__ == "__main__":
    raise SystemExit(main())
