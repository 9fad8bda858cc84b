"""Robustness and chattering studies on a generated package (runtime side: numpy + ctypes).

* :func:`sweep` -- Monte-Carlo over random plant mismatches, both laws, all cores.
* The jobs of a sweep (:func:`run_sweep_job`: one C call per law on a generated package) run
  through :class:`hybridgen.study.jobs.Runner`, on a local process pool (the default) or a
  Dask cluster; the executors are re-exported here from :mod:`hybridgen.study.jobs`.
* :func:`chattering_study` -- the VSC law's chattering against tracking, for pure ``sgn``
  and boundary layers, and the ``As`` / ``K`` trade-off the paper describes (large
  ``|As|``, small ``K``: fast reaching with little chattering).

Chattering is measured as the total variation of the torques per second,
``sum_k |u_k+1 - u_k|_1 / T`` (N·m/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybridgen.interface import NOISE_SEEDS, UNCERTAINTY_BOX, plant_param
from hybridgen import interface
from hybridgen.runtime import load
from hybridgen.study.jobs import DaskExecutor, LocalExecutor, make_executor, package_blob, remote_package, run_jobs

__all__ = ["SWEEP_RANGES", "sweep", "SweepResult", "chattering_study", "run_sweep_job", "LocalExecutor",
           "DaskExecutor", "make_executor", "run_jobs", "package_blob", "remote_package"]

#: plant parameter -> (low, high): the standard uncertainty box of the declaration
SWEEP_RANGES = UNCERTAINTY_BOX
METRICS = ("rms_motion", "rms_force", "chattering", "peak_torque")
#: units of :data:`METRICS` (table headers)
METRIC_UNITS = {"rms_motion": "m, rad", "rms_force": "N", "chattering": "N m/s", "peak_torque": "N m"}


def run_sweep_job(job, pkg):
    """One job of a sweep on a loaded package (the job function of :class:`hybridgen.study.jobs.Runner`).

    Parameters
    ----------
    job : tuple
        ``(plant, laws, duration[, params[, requirements]])``; ``params`` is one gain dict for every
        law or ``{law: gains}``; ``requirements`` the bounds of the runs' verdict over the package's.
    pkg : hybridgen.runtime.package.Package
        The package.

    Returns
    -------
    dict
        ``{law: metrics + status + verdict}`` (one C call per law; ``verdict`` True for PASS,
        ``failed_criteria`` the criteria it fails, :func:`hybridgen.study.verdict.judge` with the
        job's ``requirements``, the optional fifth entry).
    """
    from hybridgen.study.verdict import judge
    plant, laws, duration = job[:3]
    params = job[3] if len(job) > 3 else None
    requirements = job[4] if len(job) > 4 else None
    out = {}
    for law in laws:
        p = params.get(law) if isinstance(params, dict) and law in params else params
        r = pkg.simulate(law, duration, plant=plant, params=pkg.params(**p) if isinstance(p, dict) else p)
        m = r.metrics
        m["status"] = r.status
        v = judge(r, requirements)
        m["verdict"] = v.passed
        m["failed_criteria"] = v.failed_criteria
        m["substeps"] = r.substeps          # what the plant integration used ('auto': chosen per plant)
        out[law] = m
    return out


def sample_plants(n: int, nq: int, seed: int = 0, ranges: dict | None = None) -> list[dict]:
    """``n`` random plants drawn uniformly from the box ``ranges`` (default the standard box).

    Joint-sized parameters get one draw per joint; integer parameters (the noise seed)
    are numbered ``1..n`` so that every run has its own reproducible noise.
    """
    ranges = dict(SWEEP_RANGES, **(ranges or {}))
    rng = np.random.default_rng(seed)
    plants = []
    for k in range(n):
        p = {}
        for name, (lo, hi) in ranges.items():
            f = plant_param(name)
            p[name] = rng.uniform(lo, hi, size=nq).tolist() if f.shape == ("n",) else float(rng.uniform(lo, hi))
        p.update({name: k + 1 for name in NOISE_SEEDS})
        plants.append(p)
    return plants


@dataclass
class SweepResult:
    """Per-run metrics of both laws (``metrics[law][name]`` arrays of length n)."""

    task: str
    plants: list
    metrics: dict
    ranges: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Median and 95th percentile of every metric, per law."""
        out = {}
        for law, ms in self.metrics.items():
            out[law] = {name: {"median": float(np.median(ms[name])), "p95": float(np.percentile(ms[name], 95))}
                        for name in METRICS}
            out[law]["stopped"] = int(np.sum(np.asarray(ms["status"]) != 0))
            out[law]["failed"] = self.failed(law)
            out[law]["failed_criteria"] = self.failed_criteria(law)
            if "substeps" in ms:           # the plant substeps the runs used (fewest, most)
                out[law]["substeps"] = [int(np.min(ms["substeps"])), int(np.max(ms["substeps"]))]
        return out

    def failed(self, law: str) -> int:
        """Runs of ``law`` that FAIL their verdict (:mod:`hybridgen.study.verdict`; a stopped run fails)."""
        ms = self.metrics[law]
        if "verdict" not in ms:
            return int(np.sum(np.asarray(ms["status"]) != 0))
        return int(np.sum(~np.asarray(ms["verdict"], dtype=bool)))

    def failed_criteria(self, law: str) -> dict:
        """Criterion -> number of runs of ``law`` that fail it."""
        out = {}
        for crit in self.metrics[law].get("failed_criteria", []):
            for c in crit:
                out[c] = out.get(c, 0) + 1
        return out

    def verdict_lines(self, shown: int = 5) -> list:
        """One line per law: ``PASS`` (every run passes) or ``FAIL`` with the runs and criteria that fail, then
        the first ``shown`` failing runs (index into :attr:`plants`) with their criteria."""
        lines = []
        for law in self.metrics:
            n, bad = len(self.plants), self.failed(law)
            crit = ", ".join(f"{k} in {v}" for k, v in self.failed_criteria(law).items())
            lines.append(f"{self.task} {law} on {n} random plants: " + (
                "PASS" if not bad else f"FAIL: {bad} of {n} runs fail" + (f" ({crit})" if crit else "")))
            runs = [(k, c) for k, (p, c) in enumerate(zip(self.metrics[law].get("verdict", []),
                                                         self.metrics[law].get("failed_criteria", []))) if not p]
            for k, c in runs[:shown]:
                lines.append(f"  {law} run {k} (plant {k}): FAIL: {', '.join(c)}")
            if len(runs) > shown:
                lines.append(f"  {law}: {len(runs) - shown} more runs FAIL (every run's verdict is in the JSON)")
        return lines

    @property
    def passed(self) -> bool:
        """True when every run of every law passes its verdict."""
        return all(self.failed(law) == 0 for law in self.metrics)

    def table(self) -> str:
        """Median and 95th percentile of every metric, per law, as a text table."""
        s = self.summary()
        head = f"{'law':5s} {'metric (unit)':24s} {'median':>11s} {'95th pct':>11s}"
        sub = [int(v) for ms in self.metrics.values() for v in np.atleast_1d(ms.get("substeps", []))]
        used = f" (plant substeps {min(sub)}-{max(sub)})" if sub and min(sub) != max(sub) else (
            f" (plant substeps {sub[0]})" if sub else "")
        lines = [f"{self.task}: {len(self.plants)} random plants{used}", head, "-" * len(head)]
        for law, d in s.items():
            for name in METRICS:
                label = f"{name} ({METRIC_UNITS[name]})"
                lines.append(f"{law:5s} {label:24s} {d[name]['median']:11.3e} {d[name]['p95']:11.3e}")
            lines.append(f"{law:5s} {'failed runs':24s} {d['failed']:11d}  (verdict FAIL; {d['stopped']} stopped)")
        return "\n".join(lines)

    def plot(self, path: str) -> str:
        """Histogram figure of the motion and force errors of both laws; returns ``path``."""
        from hybridgen.study.plots import pyplot
        plt = pyplot()
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
        for i, name in enumerate(("rms_motion", "rms_force")):
            data = [np.asarray(self.metrics[law][name]) for law in self.metrics]
            ax[i].boxplot(data, tick_labels=list(self.metrics), whis=(5, 95))
            ax[i].set_yscale("log")
            ax[i].set_title(f"{name} (after 1 s)")
            ax[i].grid(True, alpha=0.3)
        fig.suptitle(f"{self.task}: {len(self.plants)} random plant mismatches")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def sweep(folder: str, n: int = 200, *, laws=None, duration: float = 3.0, seed: int = 0,
          ranges: dict | None = None, workers: int | None = None, executor=None,
          params: dict | None = None, requirements: dict | None = None, progress=None) -> SweepResult:
    """Monte-Carlo robustness sweep over random plants, in parallel over all cores (or on ``executor``).

    ``executor``: None / ``"local"`` (process pool of ``workers``), ``"dask"``, a Dask scheduler
    address, or an executor object (:func:`make_executor`); the results are equal for the
    same ``seed`` whichever runs them.  ``params``: run-time gains for every run (a dict of
    gain values, or ``{law: {gain: value}}``); ``requirements``: bounds of the runs' verdicts over the
    package's (:func:`hybridgen.study.verdict.judge`).  ``laws``: default the paper's laws
    (``LawDecl.paper`` of :data:`hybridgen.interface.LAWS`).  ``progress``: called with the
    plants done (a :class:`hybridgen.study.progress.Progress` writes a line with an ETA).
    """
    pkg = load(folder)
    laws = tuple(laws) if laws else tuple(d.name for d in interface.LAWS if d.paper and d.name in pkg.laws)
    # the standard box, its rotor inertia capped by the package's joint inertia, then the given ranges
    ranges = dict(interface.uncertainty_box(pkg.spec.get("joint_inertia")), **(ranges or {}))
    plants = sample_plants(n, pkg.nq, seed, ranges)
    jobs = [(p, tuple(laws), duration, params, requirements) for p in plants]
    results = run_jobs(pkg.folder, jobs, executor, workers, fn=run_sweep_job, progress=progress)
    metrics = {law: {name: (np.array([r[law][name] for r in results]) if name != "failed_criteria" else
                            [r[law][name] for r in results]) for name in results[0][law]}
               for law in laws}
    return SweepResult(pkg.prefix, plants, metrics, ranges)


def chattering_study(folder: str, *, plant: str = "standard-mismatch", duration: float = 3.0,
                     phis=(0.0, 0.002, 0.01, 0.05), trade=((-30.0, 2.0), (-30.0, 0.5), (-100.0, 0.5),
                                                          (-10.0, 5.0))) -> list[dict]:
    """VSC chattering vs tracking: boundary layers ``phi``, then ``(As, K)`` pairs (phi = 0)."""
    pkg = load(folder)
    rows = []
    for phi in phis:
        r = pkg.simulate(interface.DESIGN_LAW, duration, plant=plant, params=pkg.params(phi1=phi, phi2=phi))
        rows.append(dict(kind="boundary layer", As=None, K=None, phi=phi, status=r.status, **r.metrics))
    for As, K in trade:
        r = pkg.simulate(interface.DESIGN_LAW, duration, plant=plant,
                         params=pkg.params(As1=As * np.eye(pkg.nz), As2=As * np.eye(pkg.nlam), Ks1=K, Ks2=K))
        rows.append(dict(kind="As/K", As=As, K=K, phi=0.0, status=r.status, **r.metrics))
    return rows


def chattering_table(rows) -> str:
    """The rows of :func:`chattering_study` as a text table."""
    head = f"{'variant':16s} {'As':>6s} {'K':>5s} {'phi':>6s} {'rms e':>10s} {'rms lam':>10s} {'chatter (N m/s)':>16s}"
    lines = [head, "-" * len(head)]
    for r in rows:
        As = "" if r["As"] is None else f"{r['As']:g}"
        K = "" if r["K"] is None else f"{r['K']:g}"
        lines.append(f"{r['kind']:16s} {As:>6s} {K:>5s} {r['phi']:6g} {r['rms_motion']:10.3e} {r['rms_force']:10.3e} "
                     f"{r['chattering']:16.3e}")
    return "\n".join(lines)
