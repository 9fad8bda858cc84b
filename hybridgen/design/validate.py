"""Monte-Carlo validation of a gain design on the generated package (numpy + the runtime only).

Each run is one C call (:meth:`Package.simulate`); its figures are taken per coordinate and per
joint (the RMS motion error after 1 s of every task coordinate, the peak torque of every joint
against its effort limit), which the norms of :attr:`SimResult.metrics` do not give.  The runs
go through the project's one job runner, :class:`hybridgen.study.jobs.Runner` (a local process
pool or a Dask cluster with the package folder scattered once, as for
:func:`hybridgen.study.sweep.sweep`); :func:`runner` makes the one that keeps that pool (or the
scattered package) for every sweep of a design.

Sequential sweeps (``sequential=True``): a plant *misses* when its run fails or one of its
figures exceeds ``margin`` times its bound, and a sweep accepts the design only with zero misses
(every plant meets every bound).  Zero misses among ``n`` independent plants of the box bound the
miss rate ``p`` of the box by the one-sided Clopper-Pearson limit ``p < 1 - alpha^(1/n)`` at
confidence ``1 - alpha`` (:func:`miss_rate_bound`; 95 %: 5.8 % for 50 plants, 1.5 % for 200).
With an acceptance number of zero the first miss decides the sweep, so the runs stop there
(curtailed sampling: the same decision as the full sweep, with fewer runs).  Runs are taken in
chunks of :data:`CHUNK` plants in the order of the sample, so the stopping point, and with it the
result, does not depend on the number of workers.  Plants of an earlier sweep of the same gains
that met the bounds at a margin at most the new one (``prior``) count towards ``n``: they are
independent draws of the same box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hybridgen import interface
from hybridgen.interface import NOISE_SEEDS
from hybridgen.runtime import load
from hybridgen.study.jobs import Runner
from hybridgen.study.sweep import sample_plants

__all__ = ["Validation", "validate", "run_one", "runner", "FIGURES", "misses", "miss_rate_bound", "CHUNK"]

#: plants per job of a sequential sweep (fixed: the stopping point must not depend on the workers)
CHUNK = 5

#: per-run figures: name -> (label, unit)
FIGURES = {
    "rms_motion": ("RMS motion error after 1 s, worst coordinate", "m or rad"),
    "rms_force": ("RMS force error after 1 s", "N"),
    "rms_torque_rate": ("RMS torque rate", "N m/s"),
    "torque_ratio": ("peak |u| / effort limit, worst joint", "1"),
}


def run_one(job, pkg) -> dict:
    """One validation run on a loaded package (the job function of :func:`runner`).

    Parameters
    ----------
    job : tuple
        ``(plant, law, duration, gains, limits, substeps[, integrator[, requirements]])``.
    pkg : hybridgen.runtime.package.Package
        The package.

    Returns
    -------
    dict
        Per-run figures (:data:`FIGURES`), ``status``, the per-channel arrays ``rms_coord``
        and ``peak_joint``, and the run's verdict (``verdict`` True for PASS, ``failed_criteria``:
        :func:`hybridgen.study.verdict.judge` with the job's ``requirements``, its optional eighth entry).
    """
    from hybridgen.study.verdict import judge
    plant, law, duration, gains, limits, substeps = job[:6]
    integrator = job[6] if len(job) > 6 else None
    requirements = job[7] if len(job) > 7 else None
    r = pkg.simulate(law, duration, plant=plant, params=pkg.params(**gains), substeps=substeps,
                     integrator=integrator)
    m = r.metrics
    after = r.t >= 1.0 if r.t.size and r.t[-1] > 1.0 else np.ones(r.t.size, dtype=bool)
    e = r.e[after] if r.t.size else np.zeros((0, pkg.nz))
    rms_c = np.sqrt(np.mean(e ** 2, axis=0)) if e.size else np.full(pkg.nz, np.nan)
    peak_j = np.max(np.abs(r.u), axis=0) if r.u.size else np.full(pkg.nq, np.nan)
    lim = np.asarray(limits, dtype=float)
    ratio = np.where(np.isfinite(lim), peak_j / lim, 0.0)
    full = r.steps == int(round(duration / r.dt))
    ok = r.status == 0 and full and all(np.isfinite(v) for v in (m["rms_force"], m["rms_torque_rate"]))
    v = judge(r, requirements)
    return {"status": 0 if ok else (r.status or -1), "rms_motion": float(np.max(rms_c)) if rms_c.size else 0.0,
            "rms_force": m["rms_force"], "rms_torque_rate": m["rms_torque_rate"],
            "torque_ratio": float(np.max(ratio)), "rms_coord": rms_c.tolist(), "peak_joint": peak_j.tolist(),
            "verdict": v.passed, "failed_criteria": v.failed_criteria, "substeps": int(r.substeps)}


def misses(run: dict, thresholds: dict, margin: float = 1.0) -> bool:
    """True when a run failed or one of its figures exceeds ``margin`` times its bound."""
    return run["status"] != 0 or any(not run[k] <= margin * b for k, b in thresholds.items())


def miss_rate_bound(n: int, misses: int = 0, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper limit of the miss rate after ``misses`` in ``n`` plants.

    For zero misses it is ``1 - (1 - confidence)^(1/n)`` (exact); otherwise the ``confidence``
    quantile of ``Beta(misses + 1, n - misses)``, by bisection on the binomial tail.
    """
    if n <= 0:
        return 1.0
    alpha = 1.0 - confidence
    if misses == 0:
        return 1.0 - alpha ** (1.0 / n)
    if misses >= n:
        return 1.0
    from math import comb

    def tail(p):                              # P(X <= misses | p)
        return sum(comb(n, k) * p ** k * (1 - p) ** (n - k) for k in range(misses + 1))
    lo, hi = misses / n, 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if tail(mid) > alpha else (lo, mid)
    return hi


def runner(folder: str, executor=None, workers: int | None = None):
    """The :class:`hybridgen.study.jobs.Runner` of the validation runs (:func:`run_one`) of one package.

    Parameters
    ----------
    folder : str
        The generated and built package.
    executor : LocalExecutor, DaskExecutor, str or None
        Where the runs go (default: a local process pool).
    workers : int, optional
        Processes of the local pool.

    Returns
    -------
    hybridgen.study.jobs.Runner
        Keep it for every sweep of a design (a context manager).
    """
    return Runner(folder, run_one, executor, workers)


@dataclass
class Validation:
    """Per-run figures of a validation sweep and the thresholds they are held to."""

    task: str
    law: str
    plants: list
    runs: list
    thresholds: dict
    coord_names: list = field(default_factory=list)
    joint_names: list = field(default_factory=list)
    substeps: int | str = 1         # plant substeps per period ('auto': chosen per plant, see used_substeps)
    integrator: str = "rk4"
    planned: int = 0                # plants the sweep was to run (0: len(runs))
    reused: int = 0                 # runs of an earlier sweep of the same gains counted in (prior)
    margin: float = 1.0             # the figures held to margin x bound when the sweep is sequential
    sequential: bool = False

    @property
    def used_substeps(self) -> tuple:
        """``(fewest, most)`` plant substeps the runs used (``substeps`` where the runs do not say)."""
        got = [int(r["substeps"]) for r in self.runs if "substeps" in r]
        if not got:
            k = 1 if self.substeps == "auto" else int(self.substeps)
            return k, k
        return min(got), max(got)

    @property
    def stopped(self) -> bool:
        """True when a sequential sweep stopped at a miss before its planned plants."""
        return self.sequential and len(self.runs) < (self.planned or len(self.runs))

    def values(self, name: str) -> np.ndarray:
        """Per-run values of figure ``name`` (NaN for failed runs)."""
        return np.array([r[name] if r["status"] == 0 else np.nan for r in self.runs], dtype=float)

    @property
    def failed(self) -> int:
        """Number of runs that did not complete with status 0."""
        return sum(1 for r in self.runs if r["status"] != 0)

    @property
    def verdict_failed(self) -> int:
        """Runs that FAIL their verdict (:mod:`hybridgen.study.verdict`; every criterion, not only the bounds of
        the design)."""
        return sum(1 for r in self.runs if not r.get("verdict", r["status"] == 0))

    def verdict_criteria(self) -> dict:
        """Criterion -> number of runs that fail it."""
        out = {}
        for r in self.runs:
            for c in r.get("failed_criteria", []):
                out[c] = out.get(c, 0) + 1
        return out

    def verdict_line(self) -> str:
        """``PASS`` (every run passes its verdict) or ``FAIL: k of n runs fail (criterion in j, ...)``."""
        bad = self.verdict_failed
        if not bad:
            return f"PASS: every one of the {len(self.runs)} runs passes its verdict"
        crit = ", ".join(f"{k} in {v}" for k, v in self.verdict_criteria().items())
        return f"FAIL: {bad} of {len(self.runs)} runs fail their verdict ({crit})"

    def summary(self) -> dict:
        """Median, 95th percentile and maximum of every figure; failed runs."""
        out = {}
        for k in FIGURES:
            v = self.values(k)
            v = v[np.isfinite(v)]
            out[k] = {"median": float(np.median(v)) if v.size else float("nan"),
                      "p95": float(np.percentile(v, 95)) if v.size else float("nan"),
                      "max": float(np.max(v)) if v.size else float("nan"), "limit": self.thresholds[k]}
        out["failed"] = self.failed
        out["verdict_failed"] = self.verdict_failed
        out["verdict_criteria"] = self.verdict_criteria()
        out["n"] = len(self.runs)
        out["planned"] = self.planned or len(self.runs)
        out["reused"] = self.reused
        out["stopped"] = self.stopped
        out["integrator"] = self.integrator
        out["substeps"] = self.substeps
        out["substeps_used"] = list(self.used_substeps)
        out["misses"] = sum(1 for r in self.runs if misses(r, self.thresholds, self.margin))
        out["miss_rate_bound_95"] = miss_rate_bound(len(self.runs), out["misses"])
        return out

    def failures(self, margin: float = 1.0) -> list:
        """Names of the bounds (times ``margin``) the sweep misses: ``failed``, ``motion``, ``force``,
        ``torque_rate``, ``torque``."""
        s = self.summary()
        out = ["failed"] if s["failed"] else []
        for k, tag in (("rms_motion", "motion"), ("rms_force", "force"), ("rms_torque_rate", "torque_rate"),
                       ("torque_ratio", "torque")):
            if not s[k]["max"] <= margin * s[k]["limit"]:
                out.append(tag)
        return out

    @property
    def ok(self) -> bool:
        """Every run completed and met every bound."""
        return not self.failures()

    def worst_motion_channels(self, limit: float) -> list:
        """Coordinates whose RMS error exceeds ``limit`` in some run."""
        rc = np.array([r["rms_coord"] for r in self.runs if r["status"] == 0])
        if not rc.size:
            return list(range(len(self.coord_names) or 1))
        return [int(i) for i in np.flatnonzero(np.nanmax(rc, axis=0) > limit)] or [int(np.argmax(np.nanmax(rc, 0)))]

    def table(self) -> str:
        """Median, 95th percentile and maximum of every figure against its bound."""
        s = self.summary()
        head = f"{'figure (unit)':30s} {'median':>10s} {'95th pct':>10s} {'max':>10s} {'bound':>10s}  met"
        used = self.used_substeps
        count = f"{used[0]}" if used[0] == used[1] else f"{used[0]}-{used[1]}"
        plant = f"{'RK4' if self.integrator == 'rk4' else self.integrator.capitalize()} plant, " \
            f"{'auto ' if self.substeps == 'auto' else ''}{count} substep{'s' if used[1] > 1 else ''}"
        extra = f"; {self.reused} of them from the last tuning round" if self.reused else ""
        if self.stopped:
            extra += f"; stopped at the first miss, {len(self.runs)} of {self.planned} plants run"
        elif not s["misses"]:
            extra += f"; miss rate < {100 * s['miss_rate_bound_95']:.2g} % at 95 %"
        lines = [f"{self.task}: {self.law} on {len(self.runs)} random plants of the box ({plant}{extra})", head,
                 "-" * len(head)]
        for k in FIGURES:
            d = s[k]
            label = f"{k} ({FIGURES[k][1]})"
            lines.append(f"{label:30s} {d['median']:10.3e} {d['p95']:10.3e} {d['max']:10.3e} {d['limit']:10.3e}  "
                         f"{'yes' if d['max'] <= d['limit'] else 'NO'}")
        lines.append(f"{'failed runs':30s} {s['failed']:10d} {'':10s} {'':10s} {0:10d}  "
                     f"{'yes' if not s['failed'] else 'NO'}")
        rc = np.array([r["rms_coord"] for r in self.runs if r["status"] == 0])
        if rc.size and self.coord_names:
            lines.append("worst RMS motion error per coordinate: " + ", ".join(
                f"{c} {v:.2e}" for c, v in zip(self.coord_names, np.nanmax(rc, axis=0))))
        return "\n".join(lines)

    def plot(self, path: str) -> str:
        """Box plots of every figure divided by its bound (1 = the bound); returns ``path``."""
        from hybridgen.study.plots import pyplot
        plt = pyplot()
        fig, ax = plt.subplots(1, 1, figsize=(7.5, 3.8))
        data = [self.values(k)[np.isfinite(self.values(k))] / self.thresholds[k] for k in FIGURES]
        ax.boxplot(data, tick_labels=list(FIGURES), whis=(5, 95))
        ax.axhline(1.0, color="r", lw=1, ls="--", label="bound")
        ax.set_yscale("log")
        ax.set_ylabel("value / bound")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right")
        ax.set_title(f"{self.task}: {self.law} on {len(self.runs)} plants ({self.failed} failed)")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def validate(folder: str, n: int, gains: dict, *, box: dict, limits, req, seed: int = 0,
             law: str = interface.DESIGN_LAW,
             duration: float | None = None, executor=None, workers: int | None = None,
             substeps: int | None = None, integrator: str | None = None, sequential: bool = False,
             margin: float = 1.0, prior: Validation | None = None, runner: Runner | None = None,
             progress=None, budget=None) -> Validation:
    """Run ``law`` with ``gains`` on ``n`` random plants of ``box``; per-coordinate and per-joint figures.

    ``req`` gives the bounds (``motion_error``, ``force_error``, ``torque_rate``); ``limits`` the
    joint effort limits (``inf``: none); ``substeps`` the plant steps per control period (default the
    task's) and ``integrator`` the plant integrator (``rk4`` or ``rosenbrock``; default the plant's).
    ``sequential``: stop at the first plant that misses ``margin`` times a bound (module docstring);
    ``prior``: a sweep of the same gains whose runs count towards ``n`` when every one of them met the
    bounds at a margin at most ``margin``; ``runner``: the job runner of :func:`runner` to use (default: a
    new one); ``progress`` and ``budget``: as :meth:`hybridgen.study.jobs.Runner.run` (``progress`` counts
    the new runs).
    """
    pkg = load(folder)
    T = float(pkg.spec["duration"] if duration is None else duration)
    th = {"rms_motion": req.motion_error, "rms_force": req.force_error, "rms_torque_rate": req.torque_rate,
          "torque_ratio": 1.0}
    old_plants, old_runs = [], []
    if prior is not None and prior.margin <= margin and not any(misses(r, th, prior.margin) for r in prior.runs):
        old_plants, old_runs = list(prior.plants[:n]), list(prior.runs[:n])
    plants = sample_plants(n - len(old_runs), pkg.nq, seed, box)
    for k, p in enumerate(plants):                           # noise seeds distinct from the prior plants'
        p.update({name: len(old_runs) + k + 1 for name in NOISE_SEEDS})
    g = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
    sub = pkg.spec.get("substeps", 1) if substeps is None else substeps
    sub = sub if sub == "auto" else int(sub)
    integrator = integrator or pkg.spec.get("integrator")
    verdict = dict(getattr(req, "verdict", None) or {}, motion_error=req.motion_error, force_error=req.force_error,
                   torque_rate=req.torque_rate)
    jobs = [(p, law, T, g, list(np.asarray(limits, dtype=float)), sub, integrator, verdict) for p in plants]
    stop = (lambda r: misses(r, th, margin)) if sequential else None
    chunk = CHUNK if sequential else None
    if runner is None:
        with Runner(pkg.folder, run_one, executor, workers) as own:
            runs = own.run(jobs, stop, chunk, progress, budget)
    else:
        runs = runner.run(jobs, stop, chunk, progress, budget)
    coords = [c.get("label", f"z1[{k}]") for k, c in enumerate(pkg.spec.get("coordinates", []))]
    return Validation(pkg.prefix, law, old_plants + plants[:len(runs)], old_runs + runs, th, coords,
                      list(pkg.spec.get("joints", [])), sub, integrator or "rk4", planned=n, reused=len(old_runs),
                      margin=margin, sequential=sequential)
