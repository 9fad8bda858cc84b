"""Study of issue 22: impact peak and settling time against approach speed and contact stiffness.

    python bench/phases.py [--task ur5_table] [--speeds 2.5,5,10,20] [--no-mujoco]

Every law of the package runs the whole cycle (``--start free``, docs/phases.md) with the task's gains,
a 5 mm clearance and a HYBRID phase of 0.5 s, at each approach speed (mm/s) on

* the project's compliant plant, contact stiffness k in 1e4, 1e5, 1e6 N/m, damping c = 2 sqrt(k m_eff)
  (critical for the effective mass along the normal), friction 0.3, period-average force sensing,
  10 RK4 substeps (40 at 1e6 N/m);
* MuJoCo, contact time constant 20, 5 and 2 ms (solref (tc, 1): the softest to the stiffest), friction 0.3,
  period-average force sensing.

Printed (and written to bench/phases.md, bench/phases.json): the impact peak over |lamd| and the settling
time (|lam - lamd| within 10 % of lamd on a 20 ms average, from the first touch), hybridgen.study.phases.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

STIFFNESS = (1e4, 1e5, 1e6)
CONTACT_TIMES = (0.02, 0.005, 0.002)


def run(pkg, law, plant, speed, level, xml_of=None, m_eff=1.0):
    """cycle_metrics of one run (or the error status)."""
    from hybridgen.study.phases import cycle_metrics, torque_limits
    phase = {"approach_speed": speed, "clearance": 0.005, "search_distance": 0.005, "retract_distance": 0.005}
    if plant == "compliant":
        k = level
        pp = {"contact_stiffness": k, "contact_damping": 2 * np.sqrt(k * m_eff), "surface_mu": 0.3,
              "sensor_average": 1}
        res = pkg.simulate(law, 0.5, plant=pp, start="free", phase=phase, substeps=40 if k >= 1e6 else 10)
    else:
        from hybridgen.mujoco.plant import simulate_mujoco
        res = simulate_mujoco(pkg, xml_of(level), law, 0.5, start="free", phase=phase, friction=0.3)
    m = cycle_metrics(res, contact_rows=pkg.spec["contact_rows"], u_max=torque_limits(pkg))
    m.update(status=int(res.status), message=res.message)
    return m


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="ur5_table")
    ap.add_argument("--speeds", default="2.5,5,10,20", help="approach speeds in mm/s")
    ap.add_argument("--no-mujoco", action="store_true")
    ap.add_argument("--out", default=os.path.join(ROOT, "bench", "phases"))
    args = ap.parse_args(argv)
    from hybridgen.runtime import load
    from hybridgen.symbolic.phases import effective_mass
    from hybridgen.symbolic.projection import TaskModel
    from hybridgen.symbolic.task import load_task
    task = load_task(args.task)
    pkg = load(os.path.join(ROOT, "generated", args.task))
    m_eff = float(np.max(effective_mass(TaskModel(task), pkg.q0)[np.asarray(pkg.spec["contact_rows"], bool)]))
    speeds = [float(s) / 1000 for s in args.speeds.split(",")]
    plants = [("compliant", STIFFNESS)] + ([] if args.no_mujoco else [("mujoco", CONTACT_TIMES)])
    xml_cache = {}

    def xml_of(tc):
        if tc not in xml_cache:
            from hybridgen.mujoco.mjcf import build_mjcf
            xml_cache[tc] = build_mjcf(task, friction=0.3, solref=(tc, 1.0))
        return xml_cache[tc]

    rows, t0 = [], time.time()
    for plant, levels in plants:
        for level in levels:
            for law in pkg.laws:
                for v in speeds:
                    try:
                        m = run(pkg, law, plant, v, level, xml_of, m_eff)
                    except Exception as exc:  # a law that fails a run is a result of the study
                        m = {"status": -1, "message": f"{type(exc).__name__}: {exc}"}
                    rows.append({"plant": plant, "level": level, "law": law, "speed": v, **m})
                    print(f"{plant:9s} {level:8g} {law:12s} v={1000 * v:5.1f} mm/s impact "
                          f"{m.get('impact_ratio', float('nan')):6.2f} lamd settle "
                          f"{1000 * m.get('settling_time', float('nan')):7.0f} ms  status {m['status']}", flush=True)
    print(f"{len(rows)} runs in {time.time() - t0:.0f} s")
    lamd = next((r["lamd"] for r in rows if "lamd" in r), float("nan"))
    head = ("| plant | contact | law | " + " | ".join(f"{1000 * v:g} mm/s" for v in speeds) + " |\n|---|---|---|" +
            "---|" * len(speeds))
    lines = [f"# Impact and settling against approach speed and contact stiffness ({args.task})", "",
             f"`python bench/phases.py --task {args.task}`: every law, whole cycle (`--start free`), 5 mm clearance, "
             f"HYBRID 0.5 s, friction 0.3, period-average force sensing; m_eff = {m_eff:.2f} kg along the normal, "
             f"mean |lamd| = {lamd:.1f} N.  Cells: impact peak / |lamd|, settling time to 10 % of lamd (20 ms "
             "average) from the first touch; `F` a run that did not end in DONE (its status in phases.json), "
             "`inf` a force error that never settled before RELEASE.", "", head]
    for plant, levels in plants:
        for level in levels:
            for law in pkg.laws:
                cells = []
                for v in speeds:
                    key = (plant, level, law, v)
                    r = next(x for x in rows if (x["plant"], x["level"], x["law"], x["speed"]) == key)
                    ok = r["status"] == 0 and "DONE" in r.get("phases", [])
                    st = r.get("settling_time", float("nan"))
                    cells.append(f"{r['impact_ratio']:.2f} / {'inf' if st == float('inf') else f'{1000 * st:.0f} ms'}"
                                 if ok else "F")
                what = f"k = {level:g} N/m" if plant == "compliant" else f"tc = {1000 * level:g} ms"
                lines.append(f"| {plant} | {what} | {law} | " + " | ".join(cells) + " |")
    with open(args.out + ".md", "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(args.out + ".json", "w") as fh:
        json.dump(rows, fh, indent=1, default=float)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
