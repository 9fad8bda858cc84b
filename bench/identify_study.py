"""Acceptance of issue 24: a plant with rotor inertia and joint damping the controller's URDF lacks,
excite -> identify --write -> regenerate, and every law's errors before and after.

    .venv/bin/python bench/identify_study.py [--tasks panda_plane,ur5_table] [--duration 3] [--json FILE]

For each task:

1. the plant: the project's MJCF of the task's robot (``build_mjcf``) with armature 0.1 kg m^2 and
   damping 1 N m s/rad per joint, loaded as a *user's* MJCF (``hybridgen.mujoco.user.user_scene``: tool
   point and surface from the task, kinematics check), frictionless stiff contact (solref 0.002);
   the dynamics report of the MJCF against the controller's model;
2. before: every law of the shipped package (shipped gains) on it;
3. ``excite`` on it (the designed trajectory tracked by a joint PD, logged), ``identify`` from the
   log, ``--write`` into a copy of the task file, regenerate the package;
4. after: every law of the regenerated package on the same plant.

Then the noiseless identification of the project's own nominal plant (planar2_wall, period 2e-4 s)
and the refusal of bad logs.  Every acceptance figure is printed PASS/FAIL.  About 6-10 minutes on
2 cores (two package generations of the 6-7 DoF arms).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from hybridgen.codegen import generate  # noqa: E402
from hybridgen.design.identify import (design_excitation, excitation_result, identify, load_log,  # noqa: E402
                                       run_excitation, write_identified)
from hybridgen.errors import ArgumentError  # noqa: E402
from hybridgen.interface import LAWS  # noqa: E402
from hybridgen.mujoco.mjcf import build_mjcf  # noqa: E402
from hybridgen.mujoco.plant import simulate_mujoco  # noqa: E402
from hybridgen.mujoco.user import dynamics_report, user_scene  # noqa: E402
from hybridgen.runtime import load  # noqa: E402
from hybridgen.spec.task import find_task  # noqa: E402
from hybridgen.symbolic.task import load_task  # noqa: E402

ARMATURE, DAMPING = 0.1, 1.0
#: acceptance: motion-error reduction factor per law (others are reported)
FACTORS = {"ctc": 10.0, "rc": 5.0, "osc": 5.0}


def say(*a):
    print(*a, flush=True)


def run_laws(pkg, model, duration):
    out = {}
    for d in LAWS:
        try:
            res = simulate_mujoco(pkg, model, d.name, duration)
        except Exception as exc:  # a law missing from the package, or a failure: reported
            out[d.name] = {"status": f"error: {exc}"}
            continue
        e = res.z1 - res.z1d
        after = res.t >= min(1.0, res.t[-1] / 2) if res.steps else np.zeros(0, bool)
        worst = float(np.max(np.sqrt(np.mean(e[after] ** 2, axis=0)))) if after.any() else float("nan")
        met = res.metrics
        out[d.name] = {"status": res.message if not res.success else "ok", "rms_motion": met["rms_motion"],
                       "rms_motion_worst": worst, "rms_force": met["rms_force"]}
    return out


def study_task(name, work, duration):
    say(f"== {name}")
    t0 = time.time()
    src = find_task(name)
    path = os.path.join(work, f"{name}.toml")
    shutil.copy(src, path)
    task = load_task(path)
    xml = os.path.join(work, f"{name}_arm.xml")
    with open(xml, "w") as fh:
        fh.write(build_mjcf(task.robot, armature=ARMATURE, damping=DAMPING))
    scene = user_scene(task, xml)
    say(scene.summary())
    lines, _ = dynamics_report(task, scene.model, scene.mjcf_joints)
    say("\n".join(lines))
    pkg0 = load(os.path.join(ROOT, "generated", name))
    before = run_laws(pkg0, scene.model, duration)
    ex = design_excitation(task, say=say)
    log = run_excitation(task, ex, mujoco_model=scene.model)
    lp = os.path.join(work, f"{name}_excite.npz")
    log.export(lp)
    idn = identify(task.robot, [load_log(lp, task.n)])
    say("\n".join(idn.lines(task.robot.joint_names)))
    write_identified(path, idn.table(), comment="identified by bench/identify_study.py")
    task1 = load_task(path)
    folder = os.path.join(work, f"pkg_{name}")
    generate(task1, folder)
    pkg1 = load(folder)
    after = run_laws(pkg1, scene.model, duration)
    arm_err = float(np.max(np.abs(idn.armature - ARMATURE) / ARMATURE))
    damp_err = float(np.max(np.abs(idn.viscous - DAMPING) / DAMPING))
    say(f"{name}: {time.time() - t0:.0f} s")
    return {"task": name, "armature": idn.armature.tolist(), "viscous": idn.viscous.tolist(),
            "coulomb": idn.coulomb.tolist(), "armature_err": arm_err, "viscous_err": damp_err,
            "residual_rms": idn.residual_rms.tolist(), "condition": ex.condition, "before": before, "after": after}


def nominal_identification():
    """Noiseless log of the project's own nominal plant (planar2_wall): parameters to 1e-6 relative."""
    task = load_task("planar2_wall")
    pkg = load(os.path.join(ROOT, "generated", "planar2_wall"))
    ex = design_excitation(task, duration=4.0, period=2.0, ramp=0.5, dt=2e-4)
    log = run_excitation(task, ex, pkg=pkg, plant="nominal", substeps=1)
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "nominal.npz")
        log.export(p)
        lg = load_log(p, task.n)
    idn = identify(task.robot, [lg])
    pi0 = task.robot.inertial_parameters()
    inertial = float(np.max(np.abs(idn.inertial - pi0)) / np.max(np.abs(pi0)))
    scale = float(np.max(np.abs(pi0)))
    fric = float(max(np.max(idn.armature), np.max(idn.viscous), np.max(idn.coulomb))) / scale
    return {"inertial_rel": inertial, "armature_friction_rel": fric}


def bad_logs(work):
    """Each bad log refused with one ArgumentError line."""
    task = load_task("planar2_wall")
    ex = design_excitation(task, duration=4.0, period=2.0, ramp=0.5, candidates=8, refine=0)
    good = excitation_result(task, ex)
    cases = {}
    base = {k: good.arrays[k] for k in ("t", "q", "qdot", "u")}
    variants = {
        "too short": {k: v[:50] for k, v in base.items()},
        "not exciting": dict(base, q=np.tile(base["q"][:1], (len(base["t"]), 1)), qdot=0 * base["qdot"]),
        "NaN": dict(base, q=np.where(np.arange(len(base["t"]))[:, None] == 700, np.nan, base["q"])),
        "wrong joint count": dict(base, q=base["q"][:, :1], qdot=base["qdot"][:, :1], u=base["u"][:, :1]),
    }
    for what, arrays in variants.items():
        p = os.path.join(work, f"bad_{what.replace(' ', '_')}.npz")
        np.savez(p, **arrays)
        try:
            identify(task.robot, [load_log(p, task.n)])
            cases[what] = "ACCEPTED"
        except ArgumentError as exc:
            cases[what] = str(exc)
    return cases


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default="panda_plane,ur5_table")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds per closed-loop run")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    results, verdicts = [], []
    with tempfile.TemporaryDirectory() as work:
        for name in args.tasks.split(","):
            results.append(study_task(name.strip(), work, args.duration))
        nominal = nominal_identification()
        bad = bad_logs(work)
    say("")
    say("| task | law | RMS motion before (worst coord.) | after | ratio | RMS force before N | after N |")
    say("|---|---|---|---|---|---|---|")
    for r in results:
        for law in r["before"]:
            b, a = r["before"][law], r["after"].get(law, {})
            if "rms_motion" not in b or "rms_motion" not in a:
                say(f"| {r['task']} | {law} | {b.get('status')} | {a.get('status')} | | | |")
                continue
            ratio = b["rms_motion_worst"] / max(a["rms_motion_worst"], 1e-300)
            flag = "" if b["status"] == "ok" and a["status"] == "ok" else f" ({b['status']} / {a['status']})"
            say(f"| {r['task']} | {law} | {b['rms_motion_worst']:.3g} | {a['rms_motion_worst']:.3g} | {ratio:.1f}x | "
                f"{b['rms_force']:.3g} | {a['rms_force']:.3g} |{flag}")
    say("")
    for r in results:
        verdicts.append((f"{r['task']}: armature recovered within 10 % (worst {r['armature_err']:.2%})",
                         r["armature_err"] <= 0.10))
        verdicts.append((f"{r['task']}: damping recovered within 10 % (worst {r['viscous_err']:.2%})",
                         r["viscous_err"] <= 0.10))
        for law, f in FACTORS.items():
            b, a = r["before"].get(law, {}), r["after"].get(law, {})
            if "rms_motion_worst" not in b or "rms_motion_worst" not in a:
                verdicts.append((f"{r['task']}: {law} ran before and after", False))
                continue
            ratio = b["rms_motion_worst"] / max(a["rms_motion_worst"], 1e-300)
            verdicts.append((f"{r['task']}: {law} RMS motion error falls >= {f:g}x ({ratio:.1f}x)",
                             ratio >= f and a["status"] == "ok"))
    verdicts.append((f"nominal plant, noiseless log: inertial parameters to 1e-6 relative "
                     f"({nominal['inertial_rel']:.1e}), armature/friction ({nominal['armature_friction_rel']:.1e})",
                     nominal["inertial_rel"] <= 1e-6 and nominal["armature_friction_rel"] <= 1e-6))
    for what, msg in bad.items():
        verdicts.append((f"bad log ({what}) refused: {msg}", msg != "ACCEPTED"))
    for text, ok in verdicts:
        say(f"{'PASS' if ok else 'FAIL'}  {text}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"results": results, "nominal": nominal, "bad_logs": bad,
                       "verdicts": [[t, bool(ok)] for t, ok in verdicts]}, fh, indent=1)
    return 0 if all(ok for _, ok in verdicts) else 1


if __name__ == "__main__":
    sys.exit(main())
