"""Acceptance of issue 10 ("real contact"): the generated controllers on a stiff, frictional,
compliant contact read by a real force sensor, on MuJoCo and on the project's own plant.

    .venv/bin/python bench/real_contact.py [--quick] [--write] [--jobs 2]

Measures, side by side in one run (every target is printed PASS/FAIL):

1. MuJoCo acceptance: VSC, shipped gains (30 Hz force filter, contact supervision), stiff contact
   solref (0.002, 1), friction 0.3, elliptic cone, 5 s, period-average force sampling (and one row
   per task with the instantaneous sample); plus the physics-substep sweep that backs
   :func:`hybridgen.mujoco.plant.default_substeps`;
2. CTC friction compensation, mu_hat = 0 vs 0.3, on MuJoCo and on the ``compliant-friction`` plant;
3. the project's compliant plant against MuJoCo at the same stiffness (frictionless);
4. contact loss (``contact-loss`` scenario): detection delay, torque bound, log status;
5. torque saturation at half the peak torque with anti-windup, and the recovery;
6. the C cost of the wrapper stages (filter, supervision, saturation) in a compiled timing harness;
7. stability map: contact stiffness x force gain K3 on the compliant plant;
8. the figures ``docs/figures/real_contact_map.png`` and ``docs/figures/real_contact_mujoco.png``.

Writes ``bench/real_contact.md``, ``bench/real_contact.json`` and the figures (a full run; with
``--quick``, a smoke test on fewer tasks and cells, only with ``--write``).  About 2-4 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

TASKS = ("planar2_wall", "ur5_table", "panda_plane")
#: the MuJoCo contact of the acceptance: solref (time constant s, damping ratio), sliding friction
SOLREF = (0.002, 1.0)
MU = 0.3
#: targets of issue 10
T_MOTION, T_MEAN_FORCE, T_MA_FORCE, T_GAP = 2e-3, 0.5, 2.0, 1e-4
T_FRICTION_RATIO, T_AGREE, T_DELAY, T_COST = 5.0, 2.0, 0.020, 1.3
#: planar2_wall has no URDF effort limits: the contact-loss runs use this torque limit (as tests/test_real_contact.py)
PLANAR_U_MAX = 40.0
LOST = 10          # interface.status_code("CONTACT_LOST")
FLAG_SATURATED, FLAG_LOST = 1, 2


# ============================================================================= helpers (worker side)
def pkg_of(task: str):
    from hybridgen.runtime import load
    return load(os.path.join(ROOT, "generated", task))


_MN: dict = {}


def normal_inertia(task: str) -> float:
    """Task-space inertia along the contact normal at q0, m_n = 1 / (J D^-1 J^T) (kg), J = dF/dq.

    D from MuJoCo's model of the task (the same inertials as the package), J by central differences
    of the package's residual F(q).
    """
    if task in _MN:
        return _MN[task]
    import mujoco
    from hybridgen.mujoco.layout import joint_addresses, mass_matrix
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.symbolic.task import load_task
    pkg = pkg_of(task)
    m = mujoco.MjModel.from_xml_string(build_mjcf(load_task(task)))
    d = mujoco.MjData(m)
    qa, va = joint_addresses(m, pkg.spec["joints"])
    d.qpos[qa] = pkg.q0
    mujoco.mj_forward(m, d)
    D = mass_matrix(m, d)[np.ix_(va, va)]
    J = np.zeros((pkg.nlam, pkg.nq))
    h = 1e-7
    for i in range(pkg.nq):
        e = np.zeros(pkg.nq)
        e[i] = h
        J[:, i] = (pkg.coordinates(pkg.q0 + e, pkg.qdot0)[2] - pkg.coordinates(pkg.q0 - e, pkg.qdot0)[2]) / (2 * h)
    _MN[task] = float(1.0 / (J @ np.linalg.solve(D, J.T))[0, 0])
    return _MN[task]


def substeps_for(k: float, c: float, m: float, dt: float = 1e-3, minimum: int = 8) -> int:
    """RK4 substeps of the project's plant that resolve a contact of stiffness k, damping c on mass m:
    h (c/m + sqrt(k/m)) <= 1/4 (the largest contact eigenvalue is below c/m + sqrt(k/m)), at least ``minimum``."""
    return max(minimum, int(math.ceil(4 * dt * (c / m + math.sqrt(k / m)))))


def motion_rms(res, t0: float = 1.0) -> np.ndarray:
    """Per-coordinate RMS of z1 - z1d for t >= t0."""
    after = res.t >= t0
    if not after.any():
        return np.full(res.z1.shape[1] if res.z1.ndim == 2 else 1, np.nan)
    e = (res.z1 - res.z1d)[after]
    return np.sqrt(np.mean(e ** 2, axis=0))


def force_stats(res, t0: float = 1.0, window: float = 0.010) -> tuple:
    """(mean force error, RMS of its ``window`` moving average) after t0, worst constraint (N)."""
    err = res.lam - res.lamd
    after = res.t >= t0
    if not after.any():
        return float("nan"), float("nan")
    mean = err[after].mean(axis=0)
    w = max(1, int(round(window / res.dt)))
    ma = []
    for j in range(err.shape[1]):
        c = np.convolve(err[:, j], np.ones(w) / w, mode="valid")   # c[i]: mean of err[i:i+w]
        tt = res.t[w - 1:]
        ma.append(np.sqrt(np.mean(c[tt >= t0] ** 2)) if (tt >= t0).any() else np.nan)
    return float(mean[np.argmax(np.abs(mean))]), float(np.max(ma))


def finite_all(res) -> bool:
    return all(np.all(np.isfinite(v)) for v in res.arrays.values())


def run_job(name, *a, **kw):
    """Run job function ``name`` of this module; an exception becomes a row with ``error`` (the bench goes on)."""
    try:
        return globals()[name](*a, **kw)
    except Exception as exc:                          # noqa: BLE001 - reported in the tables
        return {"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-1500:], "args": repr(a)}


# ============================================================================= jobs
def job_mujoco(task, sampling="average", substeps=None, law="vsc", friction=MU, gains=None, duration=5.0,
               keep=False, cone="elliptic"):
    """One MuJoCo closed loop: the acceptance figures (and the arrays when ``keep``)."""
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import compile_model, default_substeps, simulate_mujoco
    from hybridgen.symbolic.task import load_task
    pkg = pkg_of(task)
    xml = build_mjcf(load_task(task), friction=friction, solref=SOLREF, cone=cone)
    n_sub = substeps or default_substeps(compile_model(xml), pkg.spec["period"])
    t0 = time.perf_counter()
    res = simulate_mujoco(pkg, xml, law, duration, sampling=sampling, substeps=n_sub,
                          params=pkg.params(**(gains or {})))
    wall = time.perf_counter() - t0
    rms = motion_rms(res)
    mean_f, ma_f = force_stats(res)
    after = res.t >= 1.0
    out = dict(task=task, law=law, sampling=sampling, substeps=n_sub, friction=friction, cone=cone, gains=gains or {},
               duration=duration, status=res.status, message=res.message, t_end=float(res.t[-1]) if res.t.size else 0,
               rms_motion=rms.tolist(), max_rms_motion=float(np.max(rms)), mean_force_err=mean_f,
               ma10_force_rms=ma_f, max_gap=float(np.max(res.gap[after])) if after.any() else float("nan"),
               lost_steps=int(np.sum(res.status_log == LOST)), wall=wall,
               first_lost_t=float(res.t[np.argmax(res.status_log == LOST)]) if np.any(res.status_log == LOST) else None,
               metrics={k: v for k, v in res.metrics.items()},
               zero_inst=float(np.mean(res.lam_inst[after] == 0)) if after.any() else float("nan"))
    if after.any():
        out["k_eff"] = float(np.mean(res.lam[after, 0]) / np.mean(-res.gap[after, 0]))
    if keep:
        out["arrays"] = {k: getattr(res, k) for k in ("t", "lam", "lam_inst", "lam_f", "lamd", "z1", "z1d")}
        out["coordinates"] = [c["label"] for c in pkg.spec.get("coordinates", [])]
        out["coordinate_units"] = [c["unit"] for c in pkg.spec.get("coordinates", [])]
    return out


def job_project(task, law, plant, duration, gains=None, substeps=None, sigma0=None, tag=""):
    """One closed loop on the project's plant; ``plant`` a scenario name or a dict."""
    from hybridgen import interface
    pkg = pkg_of(task)
    params = dict(plant) if isinstance(plant, dict) else interface.scenario(plant, pkg.spec["robot"])
    m = normal_inertia(task)
    k, c = params.get("contact_stiffness", 0.0), params.get("contact_damping", 0.0)
    n_sub = substeps or (substeps_for(k, c, m, pkg.spec["period"]) if k > 0 else pkg.plant_substeps(plant))
    res = pkg.simulate(law, duration, plant=plant, params=pkg.params(**(gains or {})), substeps=n_sub,
                       sigma0=sigma0)
    rms = motion_rms(res)
    mean_f, ma_f = force_stats(res)
    after = res.t >= 1.0
    fe = res.lam - res.lamd
    return dict(task=task, law=law, plant=plant if isinstance(plant, str) else params, tag=tag, gains=gains or {},
                substeps=n_sub, status=res.status, message=res.message, steps=res.steps,
                t_end=float(res.t[-1]) if res.t.size else 0.0, rms_motion=rms.tolist(),
                max_rms_motion=float(np.max(rms)), mean_force_err=mean_f, ma10_force_rms=ma_f,
                rms_force=float(np.sqrt(np.mean(fe[after] ** 2))) if after.any() else float("nan"),
                min_lam_after=float(np.min(res.lam[after])) if after.any() else float("nan"),
                metrics=res.metrics, finite=finite_all(res), res=res)


def job_ctc_friction(task):
    """CTC with mu_hat 0 and 0.3 on MuJoCo (friction 0.3) and on the compliant-friction plant."""
    out = {"task": task}
    for mu_hat in (0.0, 0.3):
        mj = job_mujoco(task, law="ctc", gains={"mu_hat": mu_hat})
        pr = job_project(task, "ctc", "compliant-friction", 5.0, gains={"mu_hat": mu_hat})
        pr.pop("res")
        out[f"mujoco_{mu_hat}"] = mj
        out[f"project_{mu_hat}"] = pr
        out[f"pyramidal_{mu_hat}"] = job_mujoco(task, law="ctc", gains={"mu_hat": mu_hat}, cone="pyramidal")
    return out


def job_agree(task, duration=3.0):
    """Frictionless VSC closed loop, pure-sgn gains (tests/test_contact.py): MuJoCo, then the project's
    compliant plant at MuJoCo's effective stiffness with damping 2 sqrt(k m_n)."""
    gains = dict(Ks1=2.0, Ks2=2.0, phi1=0.0, phi2=0.0)
    mj = job_mujoco(task, friction=0.0, gains=gains, duration=duration)
    k = mj["k_eff"]
    m = normal_inertia(task)
    c = 2 * math.sqrt(k * m)
    pr = job_project(task, "vsc", dict(contact_stiffness=k, contact_damping=c), duration, gains=gains)
    pr.pop("res")
    return dict(task=task, k=k, c=c, m_n=m, mujoco=mj, project=pr,
                ratio_motion=pr["metrics"]["rms_motion"] / mj["metrics"]["rms_motion"],
                ratio_force=pr["metrics"]["rms_force"] / mj["metrics"]["rms_force"])


def job_contact_loss(task, law, duration=4.0):
    from hybridgen import interface
    pkg = pkg_of(task)
    gains = {} if np.any(np.asarray(pkg.params().u_max[:pkg.nq]) > 0) else {"u_max": PLANAR_U_MAX}
    r = job_project(task, law, "contact-loss", duration, gains=gains)
    res = r.pop("res")
    u_max = np.asarray(pkg.params(**gains).u_max[:pkg.nq])
    t_move = interface.scenario("contact-loss")["surface_move_time"]
    lost = np.flatnonzero(res.status_log == LOST)
    first = int(lost[0]) if lost.size else -1
    latched = bool(lost.size and np.all(res.status_log[first:] == LOST) and np.all(res.status_log[:first] == 0))
    flagged = bool(lost.size and np.all(res.flags[first:] & FLAG_LOST))
    r.update(u_max=u_max.tolist(), t_move=t_move,
             delay=float(res.t[first] - t_move) if lost.size else float("nan"),
             u_ratio=float(np.max(np.abs(res.u) / u_max)), log_latched=latched, flags_lost=flagged,
             status_is_lost=res.status == LOST, nan=not r["finite"])
    return r


def job_saturation(task, duration=8.0, rule="half"):
    """VSC from a large reaching phase (sigma0 = 2), unsaturated vs u_max = half the per-joint peak |u|
    (``rule="half"``) or, ``rule="feasible"``, max(half the peak, 1.25 x the largest |u| after 2 s: the
    torque the tracking itself needs)."""
    pkg = pkg_of(task)
    off = dict(lam_cutoff=0, lost_ratio=0, lost_residual=0, mu_hat=0, u_max=0)
    plant = {"torque_limit": 0.0}                    # no plant clipping: only the law's u_max acts
    s0 = 2.0 * np.ones(pkg.nsigma)
    free = pkg.simulate("vsc", duration, params=pkg.params(**off), plant=plant, sigma0=s0)
    peak = np.max(np.abs(free.u), axis=0)
    limit = 0.5 * peak
    steady = np.max(np.abs(free.u[free.t >= 2.0]), axis=0)
    if rule == "feasible":
        limit = np.maximum(limit, 1.25 * steady)
    res = pkg.simulate("vsc", duration, params=pkg.params(**dict(off, u_max=limit)), plant=plant, sigma0=s0)
    sat = (res.flags & FLAG_SATURATED) != 0
    last = int(np.flatnonzero(sat)[-1]) if sat.any() else -1
    t_last = float(res.t[last]) if sat.any() else 0.0
    after = res.t > t_last + 1.0
    e = (res.z1 - res.z1d)[after]
    rec = np.sqrt(np.mean(e ** 2, axis=0)) if after.any() else np.full(pkg.nz, np.nan)
    fe = (res.lam - res.lamd)[after]
    return dict(task=task, rule=rule, free_status=free.status, status=res.status, message=res.message,
                peak=peak.tolist(), steady=steady.tolist(),
                limit=limit.tolist(), u_ratio=float(np.max(np.abs(res.u) / np.where(limit > 0, limit, np.inf))),
                sigma_free=float(np.max(np.abs(free.sigma))), sigma_sat=float(np.max(np.abs(res.sigma))),
                sat_fraction_first_100=float(sat[:100].mean()), t_last_sat=t_last,
                recovered_rms_motion=float(np.max(rec)), recovered_rms_force=float(np.sqrt(np.mean(fe ** 2)))
                if after.any() else float("nan"), free_max_rms_motion=float(np.max(motion_rms(free))),
                finite=finite_all(res))


def job_map_cell(task, law, k, K3, zeta, cutoff):
    """One cell of the stability map: compliant plant (k, c = 2 zeta sqrt(k m_n)), 3 s."""
    m = normal_inertia(task)
    c = 2 * zeta * math.sqrt(k * m)
    gains = {"K3": K3} if law == "vsc" else {}
    if cutoff is not None:
        gains["lam_cutoff"] = cutoff
    r = job_project(task, law, dict(contact_stiffness=k, contact_damping=c), 3.0, gains=gains)
    r.pop("res")
    lift = not (r["min_lam_after"] > 0)
    if r["status"] != 0:
        cls = "diverged" if r["status"] != LOST else "lost"
    elif lift:
        cls = "lift-off"
    elif not (r["rms_force"] < 1.0):
        cls = "force"
    else:
        cls = "stable"
    return dict(task=task, law=law, k=k, K3=K3 if law == "vsc" else None, c=c, m_n=m, cutoff=cutoff,
                substeps=r["substeps"], status=r["status"], rms_force=r["rms_force"], min_lam=r["min_lam_after"],
                max_rms_motion=r["max_rms_motion"], cls=cls, t_end=r["t_end"])


HARNESS_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "%(P)s.h"
#define NS 64
#define NSET 3
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static double urand(unsigned long long* s) {
  *s = *s * 6364136223846793005ULL + 1442695040888963407ULL;
  return (double)(*s >> 11) / 9007199254740992.0;
}
static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}
int main(void) {
  static const double q0[%(NQ)d] = { %(q0)s };
  static %(P)s_real q[NS][%(NQ)d], qdot[NS][%(NQ)d];
  %(P)s_real u[%(NQ)d], lam[%(NLAM)d], sigma[%(NSIGMA)d];
  %(P)s_params p[NSET];
  %(P)s_ref ref;
  %(P)s_state s;
  static double times[NSET][%(R)d];
  double acc = 0;
  unsigned long long seed = 12345;
  int i, k, r, j, set, status = 0, sat = 0;
  /* 0: shipped defaults (filter, supervision, u_max on); 1: wrapper off; 2: shipped + mu_hat = 0.3 */
  %(P)s_default_params(&p[0]);
  p[1] = p[0];
  for (k = 0; k < %(NLAM)d; ++k) { p[1].lam_cutoff[k] = 0; p[1].lost_ratio[k] = 0; }
  for (k = 0; k < %(NQ)d; ++k) p[1].u_max[k] = 0;
  status |= %(P)s_set_params(&p[1]);
  p[2] = p[0];
  p[2].mu_hat[0] = 0.3;
  status |= %(P)s_set_params(&p[2]);
  %(P)s_references(0.3, &ref);
  for (i = 0; i < NS; ++i)
    for (k = 0; k < %(NQ)d; ++k) {
      q[i][k] = q0[k] + 0.05 * (urand(&seed) - 0.5);
      qdot[i][k] = 0.2 * (urand(&seed) - 0.5);
    }
  for (k = 0; k < %(NLAM)d; ++k) lam[k] = ref.lamd[k];
  /* repeats outermost, the settings interleaved (order rotated): machine noise hits all alike */
  for (r = 0; r < %(R)d; ++r) {
    for (j = 0; j < NSET; ++j) {
      double t0;
      set = (r + j) %% NSET;
      status |= %(P)s_law_reset(%(PU)s_LAW_VSC, &p[set], &s, q[0], qdot[0], lam, 0);
      t0 = now();
      for (i = 0; i < %(CALLS)d; ++i) {
        status |= %(P)s_law_step(&p[set], &s, q[i %% NS], qdot[i %% NS], lam, &ref, 1e-3, u, sigma);
        sat |= s.flags & %(PU)s_FLAG_SATURATED;
        acc += u[0];
      }
      times[set][r] = (now() - t0) / %(CALLS)d * 1e9;
    }
  }
  printf("{");
  for (set = 0; set < NSET; ++set) {
    qsort(times[set], %(R)d, sizeof(double), cmp);
    printf("%%s\"%%d\": [%%.2f, %%.2f]", set ? ", " : "", set, times[set][%(R)d / 2], times[set][0]);
  }
  printf(", \"status\": %%d, \"saturated\": %%d, \"checksum\": %%.6e}\n", status, sat, acc);
  return 0;
}
"""


def job_compile_harness(task, tmp, repeats, calls):
    """Compile the wrapper-cost harness of ``task`` (cc -O2, the package sources) into ``tmp``."""
    pkg = pkg_of(task)
    folder, P = pkg.folder, pkg.prefix
    src = os.path.join(tmp, f"cost_{P}.c")
    exe = os.path.join(tmp, f"cost_{P}")
    with open(src, "w") as fh:
        fh.write(HARNESS_C % dict(P=P, PU=P.upper(), NQ=pkg.nq, NLAM=pkg.nlam, NSIGMA=max(pkg.nsigma, 1),
                                  q0=", ".join(repr(float(x)) for x in pkg.q0), R=repeats, CALLS=calls))
    cc = os.environ.get("CC") or shutil.which("cc") or "gcc"
    cmd = [cc, "-O2", "-std=c99", "-I", folder, src, os.path.join(folder, f"{P}.c"),
           os.path.join(folder, f"{P}_kernels.c"), "-lm", "-o", exe]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    shown = [os.path.relpath(c, ROOT) if c.startswith(ROOT) else c.replace(tmp, "$TMP") for c in cmd]
    return dict(task=task, exe=exe, cmd=" ".join(shown),
                compile_s=time.perf_counter() - t0)


# ============================================================================= report helpers
def pf(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def md_table(head, rows) -> str:
    """A Markdown table (a ``|`` inside a cell, as in ``|u|``, escaped)."""
    def cell(c):
        return str(c).replace("|", "\\|")
    lines = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def e(x, fmt=".2e"):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def strip(obj):
    """JSON-safe copy (numpy to lists, NaN to None, no arrays/SimResults)."""
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if k not in ("arrays", "res", "trace")}
    if isinstance(obj, (list, tuple)):
        return [strip(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strip(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


# ============================================================================= figures
def figure_map(cells, tasks, ks, K3s, cutoffs, dt, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    classes = ["stable", "force", "lift-off", "lost", "diverged"]
    colors = ["#4caf50", "#ffc107", "#ff7043", "#b71c1c", "#212121"]
    labels = ["stable", "force error RMS >= 1 N", "lift-off (lam = 0)", "contact lost (status 10)", "diverged"]
    cmap = ListedColormap(colors)
    ncol = len(cutoffs)
    fig = plt.figure(figsize=(5.6 * ncol, 5.2 * len(tasks) + 0.6))
    gs = fig.add_gridspec(2 * len(tasks), ncol, height_ratios=[8, 1.1] * len(tasks), hspace=0.62, wspace=0.25)
    ke = np.sqrt(ks[:-1] * ks[1:]) if len(ks) > 1 else ks
    kedges = np.concatenate([[ks[0] ** 2 / ke[0]], ke, [ks[-1] ** 2 / ke[-1]]]) if len(ks) > 1 else \
        np.array([ks[0] / 3, ks[0] * 3])
    Ke = np.sqrt(K3s[:-1] * K3s[1:]) if len(K3s) > 1 else K3s
    Kedges = np.concatenate([[K3s[0] ** 2 / Ke[0]], Ke, [K3s[-1] ** 2 / Ke[-1]]]) if len(K3s) > 1 else \
        np.array([K3s[0] / 3, K3s[0] * 3])
    for ti, task in enumerate(tasks):
        m_n = next(c["m_n"] for c in cells if c["task"] == task)
        for ci, cut in enumerate(cutoffs):
            ax = fig.add_subplot(gs[2 * ti, ci])
            grid = np.zeros((len(K3s), len(ks)))
            txt = {}
            for c in cells:
                if c["task"] == task and c["law"] == "vsc" and c["cutoff"] == cut:
                    i, j = int(np.argmin(np.abs(np.log(K3s / c["K3"])))), int(np.argmin(np.abs(np.log(ks / c["k"]))))
                    grid[i, j] = classes.index(c["cls"])
                    txt[i, j] = c["rms_force"]
            ax.pcolormesh(kedges, Kedges, grid, cmap=cmap, vmin=-0.5, vmax=len(classes) - 0.5, shading="flat",
                          edgecolors="white", linewidth=0.5)
            sym = {"lift-off": "L", "lost": "X", "diverged": "D"}
            for (i, j), v in txt.items():
                label = sym.get(classes[int(grid[i, j])]) or (f"{v:.1g}" if v < 10 else f"{v:.0f}")
                ax.text(ks[j], K3s[i], label, ha="center", va="center", fontsize=6.5,
                        color="white" if grid[i, j] >= 3 else "black")
            kk = np.logspace(math.log10(kedges[0]), math.log10(kedges[-1]), 50)
            ax.plot(kk, np.sqrt(kk / m_n), "b--", lw=1.2, label="K3 = sqrt(k / m_n) (contact bandwidth)")
            ax.plot(kk, 0.5 * np.sqrt(kk / m_n), "b-", lw=1.5, label="K3 = 0.5 sqrt(k / m_n)")
            ax.axhline(0.5 / dt, color="m", ls=":", lw=1.8, label="K3 = 0.5 / dt")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlim(kedges[0], kedges[-1])
            ax.set_ylim(Kedges[0], Kedges[-1])
            ax.set_xlabel("contact stiffness k (N/m)")
            ax.set_ylabel("VSC force gain K3 (1/s)")
            ax.set_title(f"{task}: VSC, " + (f"force filter {cut:g} Hz (shipped)" if cut else "force filter off")
                         + f"\nm_n = {m_n:.2f} kg, c = 2 sqrt(k m_n); cell: force error RMS after 1 s (N)", fontsize=9)
            ax.legend(loc="lower right", fontsize=6.5, framealpha=0.85)
            # the CTC row (K3 is not used by its feed-forward force loop)
            ax2 = fig.add_subplot(gs[2 * ti + 1, ci])
            row = np.zeros((1, len(ks)))
            for c in cells:
                if c["task"] == task and c["law"] == "ctc" and c["cutoff"] == cut:
                    j = int(np.argmin(np.abs(np.log(ks / c["k"]))))
                    row[0, j] = classes.index(c["cls"])
                    v = c["rms_force"]
                    label = {"lift-off": "L", "lost": "X", "diverged": "D"}.get(c["cls"]) or \
                        (f"{v:.1g}" if v < 10 else f"{v:.0f}")
                    ax2.text(ks[j], 0.5, label, ha="center", va="center", fontsize=6.5,
                             color="white" if row[0, j] >= 3 else "black")
            ax2.pcolormesh(kedges, [0, 1], row, cmap=cmap, vmin=-0.5, vmax=len(classes) - 0.5, shading="flat",
                           edgecolors="white", linewidth=0.5)
            ax2.set_xscale("log")
            ax2.set_xlim(kedges[0], kedges[-1])
            ax2.set_yticks([0.5])
            ax2.set_yticklabels(["CTC\n(no K3)"], fontsize=8)
            ax2.set_xlabel("contact stiffness k (N/m)", fontsize=8)
    fig.legend(handles=[Patch(color=c, label=lab) for c, lab in zip(colors, labels)], loc="upper center",
               ncol=len(classes), fontsize=8, bbox_to_anchor=(0.5, 1.0))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def figure_mujoco(run, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    a = run["arrays"]
    t = a["t"]
    fig, (ax1, ax3, ax2) = plt.subplots(3, 1, figsize=(10, 10.5))
    w = t <= 2.0
    ax1.plot(t[w], a["lam_inst"][w, 0], color="0.7", lw=0.6, label="instantaneous sample (last substep)")
    ax1.plot(t[w], a["lam"][w, 0], color="C0", lw=0.9, label="period average (fed to the controller)")
    ax1.plot(t[w], a["lam_f"][w, 0], color="C3", lw=1.4, label="filtered lam_f (30 Hz, the law's input)")
    ax1.plot(t[w], a["lamd"][w, 0], "k--", lw=1.2, label="desired lamd")
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("contact force (N)")
    ax1.set_title(f"{run['task']}, VSC on MuJoCo: solref {SOLREF}, friction {run['friction']}, elliptic cone, "
                  f"{run['substeps']} substeps, average sampling")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    z = (t >= 1.0) & (t <= 1.05)
    ax3.plot(t[z], a["lam_inst"][z, 0], ".", color="0.5", ms=4, label="instantaneous sample (last substep)")
    ax3.step(t[z], a["lam"][z, 0], where="post", color="C0", lw=1.0, label="period average over [t, t + dt]")
    ax3.plot(t[z], a["lam_f"][z, 0], color="C3", lw=1.6, label="filtered lam_f (30 Hz)")
    ax3.plot(t[z], a["lamd"][z, 0], "k--", lw=1.2, label="desired lamd")
    ax3.set_xlabel("time (s)")
    ax3.set_ylabel("contact force (N)")
    ax3.set_title("zoom 1.00-1.05 s: the tool micro-bounces while it slides (most substeps read zero force)",
                  fontsize=9)
    ax3.legend(loc="upper right", fontsize=8)
    ax3.grid(alpha=0.3)
    e_ = a["z1"] - a["z1d"]
    labels = run.get("coordinates") or [f"z{i}" for i in range(e_.shape[1])]
    units = run.get("coordinate_units") or [""] * e_.shape[1]
    for i in range(e_.shape[1]):
        ax2.plot(t, e_[:, i], lw=0.9, label=f"{labels[i]} ({units[i]})")
    ax2.axhline(T_MOTION, color="k", ls=":", lw=0.8, label=f"+/- {T_MOTION:g} (RMS target after 1 s)")
    ax2.axhline(-T_MOTION, color="k", ls=":", lw=0.8)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("motion error z1 - z1d (m or rad)")
    ax2.set_ylim(-0.012, 0.012)
    ax2.legend(loc="upper right", fontsize=7, ncol=2)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ============================================================================= main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke test: fewer tasks, cells and repeats")
    ap.add_argument("--write", action="store_true", help="with --quick: write the outputs anyway")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    args = ap.parse_args(argv)
    quick = args.quick
    write = args.write or not quick
    tasks = ("planar2_wall",) if quick else TASKS
    map_tasks = ("planar2_wall",) if quick else ("planar2_wall", "ur5_table")
    ks = np.logspace(3, 7, 3 if quick else 9)
    K3s = np.logspace(0, 3, 4 if quick else 10)
    cutoffs = (30.0, 0.0)           # the shipped 30 Hz force filter, and the filter off
    zeta = 1.0                      # contact damping ratio of the map: c = 2 zeta sqrt(k m_n)
    repeats, calls = (5, 2000) if quick else (31, 20000)
    cost_tasks = ("planar2_wall",) if quick else ("panda_plane", "ur5_table")
    t_start = time.perf_counter()
    date = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    command = ".venv/bin/python bench/real_contact.py" + (" --quick" if quick else "")

    # build (if stale) and load every package in this process before the workers fork
    for t in set(tasks) | set(map_tasks) | set(cost_tasks):
        pkg_of(t)
        normal_inertia(t)
    from harness import machine
    tmp = tempfile.mkdtemp(prefix="real_contact_")
    futs = {}
    with cf.ProcessPoolExecutor(args.jobs) as ex:
        def sub(key, fn, *a, **kw):
            futs[key] = ex.submit(run_job, fn.__name__, *a, **kw)
        # the slow compilations first, so they overlap the simulations
        for t in cost_tasks:
            sub(("cc", t), job_compile_harness, t, tmp, repeats, calls)
        for t in tasks:
            for s in ("average", "instantaneous"):
                sub(("mj", t, s), job_mujoco, t, s, keep=(t == "panda_plane" and s == "average"))
            sub(("mj", t, "instantaneous-nosup"), job_mujoco, t, "instantaneous", gains={"lost_ratio": 0.0})
            for n in (2, 4, 8, 16):
                sub(("sub", t, n), job_mujoco, t, "average", substeps=n)
            sub(("fric", t), job_ctc_friction, t)
            sub(("agree", t), job_agree, t)
            for law in ("ctc", "vsc"):
                sub(("loss", t, law), job_contact_loss, t, law)
            for rule in ("half", "feasible"):
                sub(("sat", t, rule), job_saturation, t, rule=rule)
        for t in map_tasks:
            for cut in cutoffs:
                for k in ks:
                    sub(("map", t, "ctc", float(k), None, cut), job_map_cell, t, "ctc", float(k), None, zeta, cut)
                    for K3 in K3s:
                        sub(("map", t, "vsc", float(k), float(K3), cut), job_map_cell, t, "vsc", float(k), float(K3),
                            zeta, cut)
        done = 0
        for f in cf.as_completed(futs.values()):
            done += 1
            if done % 50 == 0 or done == len(futs):
                print(f"  {done}/{len(futs)} jobs, {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
    R = {k: f.result() for k, f in futs.items()}
    errors = [(k, v) for k, v in R.items() if isinstance(v, dict) and "error" in v]
    for k, v in errors:
        print(f"ERROR in job {k}: {v['error']}\n{v.get('trace', '')}", file=sys.stderr)

    # the C cost harnesses, run one after the other once the pool is idle
    cost = []
    for t in cost_tasks:
        c = R[("cc", t)]
        if "error" in c:
            cost.append(dict(task=t, error=c["error"]))
            continue
        out = json.loads(subprocess.run([c["exe"]], check=True, capture_output=True, text=True).stdout)
        on, off, fric = (out[str(i)] for i in range(3))
        cost.append(dict(task=t, on_ns=on[0], off_ns=off[0], fric_ns=fric[0], on_min=on[1], off_min=off[1],
                         fric_min=fric[1], ratio=on[0] / off[0], ratio_fric=fric[0] / off[0], status=out["status"],
                         saturated=out["saturated"], cmd=c["cmd"], compile_s=c["compile_s"], repeats=repeats,
                         calls=calls))
    shutil.rmtree(tmp, ignore_errors=True)

    sections, fails = [], []

    def need(ok, what):
        if not ok:
            fails.append(what)
        return pf(ok)

    # ---------------------------------------------------------------- 1. MuJoCo acceptance
    rows = []
    for t in tasks:
        for s in ("average", "instantaneous", "instantaneous-nosup"):
            r = R[("mj", t, s)]
            if "error" in r:
                rows.append([t, s, "ERROR: " + r["error"]] + [""] * 7)
                fails.append(f"mujoco {t} {s}: error")
                continue
            tag = f"MuJoCo {t} {s}"
            checks = [r["status"] == 0, r["max_rms_motion"] <= T_MOTION, abs(r["mean_force_err"]) < T_MEAN_FORCE,
                      r["ma10_force_rms"] < T_MA_FORCE, r["max_gap"] < T_GAP, r["lost_steps"] == 0]
            names = ["status", "motion", "mean force", "10 ms force", "gap", "lost steps"]
            if s == "average":
                verdicts = [need(c, f"{tag}: {n}") for c, n in zip(checks, names)]
            else:                                    # reported, not an acceptance point
                verdicts = [pf(c) for c in checks]
            when = (f" (t = {r['first_lost_t']:.3f} s)" if r["first_lost_t"] is not None else
                    f" (t = {r['t_end']:.3f} s)" if r["status"] else "")
            label = "instantaneous, supervision off" if s == "instantaneous-nosup" else s
            rows.append([f"`{t}`", label, r["substeps"], f"{r['status']} {verdicts[0]}{when}",
                         f"{e(r['max_rms_motion'])} {verdicts[1]}", f"{e(r['mean_force_err'], '+.3f')} {verdicts[2]}",
                         f"{e(r['ma10_force_rms'], '.3f')} {verdicts[3]}", f"{e(r['max_gap'])} {verdicts[4]}",
                         f"{r['lost_steps']} {verdicts[5]}", f"{100 * r['zero_inst']:.0f} %"])
    sections.append(("1. MuJoCo acceptance (VSC, shipped gains, solref (0.002, 1), friction 0.3, elliptic cone, 5 s)",
                     md_table(["task", "force sampling", "substeps", "status", "max RMS motion error after 1 s "
                               "(m or rad) <= 2e-3", "mean force error after 1 s (N) |.| < 0.5",
                               "RMS of 10 ms mean force error (N) < 2", "max gap after 1 s (m) < 1e-4",
                               "contact-lost steps = 0", "periods whose instantaneous sample is 0"], rows)
                     + "\n\nThe acceptance rows are the `average` ones (a force sensor averaging over the control "
                       "period); the `instantaneous` rows feed the controller MuJoCo's last-substep force (the 30 Hz "
                       "filter on) and are reported, not required; `supervision off` is the same with "
                       "lost_ratio = 0, to "
                       "separate a false contact-lost report from the control itself. Force errors use the "
                       "period-average true force; the last column is the share of the periods after 1 s whose last "
                       "physics step has exactly zero contact force (the tool micro-bounces while it slides)."))
    rows = []
    for t in tasks:
        for n in (2, 4, 8, 16):
            r = R[("sub", t, n)]
            if "error" in r:
                rows.append([f"`{t}`", n, "ERROR " + r["error"], "", "", "", ""])
                continue
            ok = (r["status"] == 0 and r["max_rms_motion"] <= T_MOTION and abs(r["mean_force_err"]) < T_MEAN_FORCE
                  and r["ma10_force_rms"] < T_MA_FORCE and r["max_gap"] < T_GAP and r["lost_steps"] == 0)
            rows.append([f"`{t}`", f"{n} (h = tc/{SOLREF[0] / (1e-3 / n):.0f})",
                         f"{r['status']}" + (f" from t = {r['first_lost_t']:.3f} s" if r["first_lost_t"] is not None
                                             else f" at t = {r['t_end']:.3f} s" if r["status"] else ""),
                         e(r["max_rms_motion"]), e(r["mean_force_err"], "+.3f"), e(r["ma10_force_rms"], ".3f"),
                         e(r["max_gap"]), pf(ok)])
    sections.append(("1b. MuJoCo physics substeps per 1 ms period (same runs, average sampling)",
                     md_table(["task", "substeps", "status", "max RMS motion", "mean force err (N)",
                               "10 ms force RMS (N)", "max gap (m)", "all targets"], rows)
                     + "\n\n`default_substeps` uses h = tc/32 (16 substeps here)."))

    # ---------------------------------------------------------------- 2. CTC friction compensation
    rows = []
    for t in tasks:
        r = R[("fric", t)]
        if "error" in r:
            rows.append([f"`{t}`", "ERROR " + r["error"], "", "", ""])
            fails.append(f"ctc friction {t}: error")
            continue
        for plant, key in (("MuJoCo, friction 0.3", "mujoco"), ("project `compliant-friction`", "project"),
                           ("MuJoCo, friction 0.3, pyramidal cone (reported, not required)", "pyramidal")):
            a, b = r[f"{key}_0.0"], r[f"{key}_0.3"]
            ratio = a["max_rms_motion"] / b["max_rms_motion"]
            st = f"{a['status']} / {b['status']}"
            ok = ratio >= T_FRICTION_RATIO and a["status"] == 0 and b["status"] == 0
            rows.append([f"`{t}`", plant, st, e(a["max_rms_motion"]), e(b["max_rms_motion"]),
                         f"{ratio:.1f}x " + (pf(ok) if key == "pyramidal" else need(ok, f"CTC friction {t} {key}"))])
    sections.append(("2. CTC friction compensation (max RMS motion error after 1 s, 5 s runs, shipped gains)",
                     md_table(["task", "plant", "status mu_hat 0 / 0.3", "mu_hat = 0", "mu_hat = 0.3",
                               "ratio >= 5x"], rows)))

    # ---------------------------------------------------------------- 3. two plants agree
    rows = []
    for t in tasks:
        r = R[("agree", t)]
        if "error" in r:
            rows.append([f"`{t}`", "ERROR " + r["error"]] + [""] * 8)
            fails.append(f"plants agree {t}: error")
            continue
        mj, pr = r["mujoco"]["metrics"], r["project"]["metrics"]
        ok_m = 1 / T_AGREE < r["ratio_motion"] < T_AGREE
        ok_f = 1 / T_AGREE < r["ratio_force"] < T_AGREE
        rows.append([f"`{t}`", f"{r['k']:.3g}", f"{r['m_n']:.3f}", f"{r['c']:.3g}",
                     f"{r['mujoco']['status']} / {r['project']['status']}", r["project"]["substeps"],
                     e(mj["rms_motion"]), e(pr["rms_motion"]),
                     f"{r['ratio_motion']:.2f} {need(ok_m, f'plants agree {t}: motion')}",
                     e(mj["rms_force"], ".3f"), e(pr["rms_force"], ".3f"),
                     f"{r['ratio_force']:.2f} {need(ok_f, f'plants agree {t}: force')}"])
    sections.append(("3. Project compliant plant vs MuJoCo at the same stiffness (frictionless, VSC pure sgn "
                     "Ks1 = Ks2 = 2, phi = 0, 3 s)",
                     md_table(["task", "k = MuJoCo's mean lam / mean penetration (N/m)", "m_n (kg)",
                               "c = 2 sqrt(k m_n) (N s/m)", "status MuJoCo / project", "project substeps",
                               "RMS motion MuJoCo", "RMS motion project", "ratio in (0.5, 2)", "RMS force MuJoCo (N)",
                               "RMS force project (N)", "ratio in (0.5, 2)"], rows)
                     + "\n\nRMS of the norm of the errors after 1 s (`SimResult.metrics`); the recipe of "
                       "`tests/test_contact.py` (there with c = 2 sqrt(k))."))

    # ---------------------------------------------------------------- 4. contact loss
    rows = []
    for t in tasks:
        for law in ("ctc", "vsc"):
            r = R[("loss", t, law)]
            if "error" in r:
                rows.append([f"`{t}`", law, "ERROR " + r["error"]] + [""] * 5)
                fails.append(f"contact loss {t} {law}: error")
                continue
            tag = f"contact loss {t} {law}"
            logged = r["status_is_lost"] and r["log_latched"] and r["flags_lost"]
            rows.append([f"`{t}`", law, r["substeps"],
                         f"{1e3 * r['delay']:.1f} ms {need(0 < r['delay'] <= T_DELAY, tag + ': delay')}",
                         f"{r['u_ratio']:.3f} {need(r['u_ratio'] <= 1 + 1e-12, tag + ': |u| / u_max')}",
                         f"{'yes' if r['nan'] else 'none'} {need(not r['nan'], tag + ': NaN')}",
                         f"{r['status']}, latched, flag {need(logged, tag + ': log')}",
                         ", ".join(f"{x:g}" for x in r["u_max"])])
    sections.append(("4. Contact loss (project plant `contact-loss`: k = 1e5 N/m, c = 1e3 N s/m, the surface moves "
                     "5 mm away at t = 2 s; shipped gains, 4 s)",
                     md_table(["task", "law", "substeps", "detection delay <= 20 ms", "max |u| / u_max <= 1",
                               "NaN", "status / log records CONTACT_LOST", "u_max (N m)"], rows)
                     + f"\n\n`planar2_wall` has no URDF effort limits: its runs use u_max = {PLANAR_U_MAX:g} N m; "
                       "the others the shipped default (the URDF effort limits). The log check: the run's status is "
                       "10, `status_log` is 0 before the first lost step and 10 from it on (latched), and the "
                       "CONTACT_LOST flag is set on every step from it on."))

    # ---------------------------------------------------------------- 5. saturation
    rows = []
    for rule in ("half", "feasible"):
        for t in tasks:
            r = R[("sat", t, rule)]
            if "error" in r:
                rows.append([f"`{t}`", rule, "ERROR " + r["error"]] + [""] * 7)
                fails.append(f"saturation {t} {rule}: error")
                continue
            tag = f"saturation ({rule} limit) {t}"
            rows.append([f"`{t}`", rule,
                         f"{r['free_status']} / {r['status']} "
                         f"{need(r['status'] == 0 and r['free_status'] == 0, tag + ': status')}",
                         ", ".join(f"{x:.3g}" for x in r["limit"]), ", ".join(f"{x:.3g}" for x in r["steady"]),
                         f"{r['u_ratio']:.3f} {need(r['u_ratio'] <= 1 + 1e-12, tag + ': |u| / limit')}",
                         f"{r['sigma_free']:.3g} / {r['sigma_sat']:.3g} "
                         f"{need(r['sigma_sat'] <= 1.1 * r['sigma_free'], tag + ': sigma bounded')}",
                         f"{100 * r['sat_fraction_first_100']:.0f} %", f"{r['t_last_sat']:.3f}",
                         f"{e(r['recovered_rms_motion'])} "
                         f"{need(r['recovered_rms_motion'] <= 1e-3, tag + ': recovery')}",
                         e(r["recovered_rms_force"], ".3f")])
    sections.append(("5. Saturation with anti-windup (VSC, rigid nominal plant without plant limits, sigma0 = 2, 8 s, "
                     "wrapper stages off but u_max)",
                     md_table(["task", "limit rule", "status free / saturated", "u_max (N m)",
                               "largest |u| after 2 s, free run (N m)", "max |u| / u_max <= 1",
                               "max |sigma| free / saturated (<= 1.1 free)", "saturated in first 100 ms",
                               "last saturated step (s)", "max RMS motion from 1 s after it <= 1e-3",
                               "RMS force error from 1 s after it (N)"], rows)
                     + "\n\n`half`: u_max = 0.5 x the per-joint peak |u| of the unsaturated run (the issue's rule). "
                       "Where a joint's peak is not a transient but the torque the tracking needs (a gravity "
                       "torque), that limit cannot hold the arm on its trajectory and nothing recovers: "
                       "`feasible` raises each joint's limit to at least 1.25 x its largest |u| after 2 s of the "
                       "unsaturated run. `n/a`: saturated until the end (no recovery window)."))

    # ---------------------------------------------------------------- 6. cost
    rows = []
    for c in cost:
        if "error" in c:
            rows.append([f"`{c['task']}`", "ERROR " + c["error"], "", "", "", ""])
            fails.append(f"cost {c['task']}: error")
            continue
        ok = c["ratio"] <= T_COST and c["status"] == 0
        rows.append([f"`{c['task']}`", f"{c['off_ns']:.0f} (min {c['off_min']:.0f})",
                     f"{c['on_ns']:.0f} (min {c['on_min']:.0f})",
                     f"{c['ratio']:.3f} {need(ok, 'cost ' + c['task'])}",
                     f"{c['fric_ns']:.0f} (min {c['fric_min']:.0f})", f"{c['ratio_fric']:.3f}"])
    cost_cmd = cost[0]["cmd"] if cost and "cmd" in cost[0] else ""
    sections.append(("6. C cost of the wrapper stages (VSC `law_step`, ns per call)",
                     md_table(["task", "wrapper off (lam_cutoff = lost_ratio = u_max = 0)",
                               "shipped (30 Hz filter, supervision, u_max = effort limits)", "ratio <= 1.3",
                               "shipped + mu_hat = 0.3 (friction compensation)", "ratio to off"], rows)
                     + f"\n\nMedian (and min) over {repeats} repeats of {calls} calls at 64 states near q0, the three "
                       f"settings interleaved in one binary built with `{cost_cmd}`."))

    # ---------------------------------------------------------------- 7. stability map
    cells = [R[k] for k in R if k[0] == "map" and "error" not in R[k]]
    map_text = []
    for t in map_tasks:
        m_n = normal_inertia(t)
        for cut in cutoffs:
            head = ["K3 (1/s) \\ k (N/m)"] + [f"{k:.0e}" for k in ks]
            body = []
            sym = {"stable": "ok", "force": "F", "lift-off": "L", "lost": "X", "diverged": "D"}
            for K3 in K3s[::-1]:
                line = [f"{K3:.3g}"]
                for k in ks:
                    c = next((c for c in cells if c["task"] == t and c["law"] == "vsc" and c["cutoff"] == cut
                              and np.isclose(c["k"], k) and np.isclose(c["K3"], K3)), None)
                    line.append("?" if c is None else (sym[c["cls"]] if c["cls"] != "stable" else
                                                       f"ok {c['rms_force']:.2g}"))
                body.append(line)
            line = ["CTC"]
            for k in ks:
                c = next((c for c in cells if c["task"] == t and c["law"] == "ctc" and c["cutoff"] == cut
                          and np.isclose(c["k"], k)), None)
                line.append("?" if c is None else (sym[c["cls"]] if c["cls"] != "stable" else
                                                   f"ok {c['rms_force']:.2g}"))
            body.append(line)
            body.append(["sqrt(k/m_n) (1/s)"] + [f"{math.sqrt(k / m_n):.3g}" for k in ks])
            body.append(["substeps"] + [str(next((c["substeps"] for c in cells if c["task"] == t and
                                                  np.isclose(c["k"], k)), "?")) for k in ks])
            map_text.append(f"**`{t}`, force filter {'%g Hz (shipped)' % cut if cut else 'off'}** "
                            f"(m_n = {m_n:.3f} kg)\n\n" + md_table(head, body))
    # the safe region K3 <= min(0.5 sqrt(k / m_n), 0.5 / dt) and the largest stable K3 per stiffness
    dt = pkg_of(map_tasks[0]).spec["period"]
    safe_rows, safe_check = [], []
    for t in map_tasks:
        m_n = normal_inertia(t)
        for cut in cutoffs:
            line = [f"`{t}`", f"{cut:g} Hz" if cut else "off"]
            inside = bad = 0
            for k in ks:
                w = math.sqrt(k / m_n)
                col = sorted((c for c in cells if c["task"] == t and c["law"] == "vsc" and c["cutoff"] == cut
                              and np.isclose(c["k"], k)), key=lambda c: c["K3"])
                best = None
                for c in col:
                    if c["cls"] != "stable":
                        break
                    best = c["K3"]
                line.append("none" if best is None else f"{best:.3g} ({best / w:.2g})")
                for c in col:
                    if c["K3"] <= min(0.5 * w, 0.5 / dt) * (1 + 1e-9):
                        inside += 1
                        bad += c["cls"] != "stable"
            ok = bad == 0
            line.append(f"{inside - bad}/{inside} {need(ok, f'stability map {t} filter {cut:g}: safe region')}")
            safe_rows.append(line)
            safe_check.append(dict(task=t, cutoff=cut, cells_in_region=inside, unstable_in_region=bad))
    map_text.append("**Largest stable K3 per stiffness** (every smaller K3 of the column stable), in 1/s and, "
                    "in brackets, as a multiple of the contact bandwidth sqrt(k / m_n); last column: stable cells "
                    "of the safe region K3 <= min(0.5 sqrt(k / m_n), 0.5 / dt)\n\n"
                    + md_table(["task", "force filter"] + [f"k = {k:.0e}" for k in ks] + ["safe region stable"],
                               safe_rows))
    sections.append(("7. Stability map (VSC, project compliant plant, c = 2 sqrt(k m_n), 3 s, shipped gains but K3)",
                     "\n\n".join(map_text)
                     + "\n\n`ok x`: stable, x = RMS force error after 1 s (N); `F`: status 0 but force error RMS "
                       ">= 1 N; `L`: lift-off (lam = 0 at some step after 1 s); `X`: contact lost (status 10); "
                       "`D`: diverged (error status). Substeps: h (c/m_n + sqrt(k/m_n)) <= 1/4, at least 8. "
                       "The CTC row does not depend on K3 (its force loop is feed-forward)."))

    # ---------------------------------------------------------------- write
    total = time.perf_counter() - t_start
    head = (f"# Real contact: acceptance of issue 10\n\nGenerated by `{command}` on {date} "
            f"({machine()}; {total:.0f} s). Every target is marked PASS/FAIL; "
            f"docs/real-contact.md explains the models and stages.\n")
    md = head + "\n" + "\n\n".join(f"## {title}\n\n{body}" for title, body in sections) + "\n"
    md += "\n## Summary\n\n" + (f"{len(fails)} target(s) FAIL:\n\n" + "\n".join(f"- {f}" for f in fails)
                                if fails else "Every target PASSES.") + "\n"
    if errors:
        md += "\nJobs that raised: " + ", ".join(str(k) for k, _ in errors) + "\n"
    print(md)
    if write:
        with open(os.path.join(ROOT, "bench", "real_contact.md"), "w") as fh:
            fh.write(md)
        doc = {"command": command, "date": date, "machine": machine(), "seconds": total, "fails": fails,
               "targets": dict(motion=T_MOTION, mean_force=T_MEAN_FORCE, ma10_force=T_MA_FORCE, gap=T_GAP,
                               friction_ratio=T_FRICTION_RATIO, agree=T_AGREE, delay=T_DELAY, cost=T_COST),
               "mujoco": [R[("mj", t, s)] for t in tasks for s in ("average", "instantaneous", "instantaneous-nosup")],
               "mujoco_substeps": [R[("sub", t, n)] for t in tasks for n in (2, 4, 8, 16)],
               "ctc_friction": [R[("fric", t)] for t in tasks], "agree": [R[("agree", t)] for t in tasks],
               "contact_loss": [R[("loss", t, law)] for t in tasks for law in ("ctc", "vsc")],
               "saturation": [R[("sat", t, rule)] for rule in ("half", "feasible") for t in tasks], "cost": cost,
               "map": {"tasks": list(map_tasks), "k": ks.tolist(), "K3": K3s.tolist(), "zeta": zeta,
                       "cutoffs": list(cutoffs), "m_n": {t: normal_inertia(t) for t in map_tasks}, "cells": cells,
                       "safe_region": "K3 <= min(0.5 sqrt(k / m_n), 0.5 / dt)", "safe_check": safe_check}}
        with open(os.path.join(ROOT, "bench", "real_contact.json"), "w") as fh:
            json.dump(strip(doc), fh, indent=1)
        figs = os.path.join(ROOT, "docs", "figures")
        os.makedirs(figs, exist_ok=True)
        figure_map(cells, map_tasks, ks, K3s, cutoffs, pkg_of(map_tasks[0]).spec["period"],
                   os.path.join(figs, "real_contact_map.png"))
        run = R.get(("mj", "panda_plane", "average"))
        if run and "arrays" in run:
            figure_mujoco(run, os.path.join(figs, "real_contact_mujoco.png"))
        print(f"wrote bench/real_contact.md, bench/real_contact.json, docs/figures/real_contact_*.png "
              f"({time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
    return 1 if fails or errors else 0


if __name__ == "__main__":
    sys.exit(main())
