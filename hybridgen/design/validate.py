"""Monte-Carlo validation of a gain design on the generated package (numpy + the runtime only).

Each run is one C call (:meth:`Package.simulate`); its figures are taken per coordinate and per
joint (the RMS motion error after 1 s of every task coordinate, the peak torque of every joint
against its effort limit), which the norms of :attr:`SimResult.metrics` do not give.  The runs
go to a local process pool or, with a :class:`~hybridgen.study.sweep.DaskExecutor`, to its
cluster (the package folder scattered once, as :func:`hybridgen.study.sweep.sweep` does).
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from hybridgen import interface
from hybridgen.runtime import load
from hybridgen.study.sweep import sample_plants

__all__ = ["Validation", "validate", "run_one", "FIGURES"]

#: per-run figures: name -> (label, unit)
FIGURES = {
    "rms_motion": ("RMS motion error after 1 s, worst coordinate", "m or rad"),
    "rms_force": ("RMS force error after 1 s", "N"),
    "rms_torque_rate": ("RMS torque rate", "N m/s"),
    "torque_ratio": ("peak |u| / effort limit, worst joint", "1"),
}

_PKG = None


def _init(folder):
    global _PKG
    _PKG = load(folder)


def run_one(job, pkg=None) -> dict:
    """One run ``(plant, law, duration, gains, limits, substeps)`` -> per-run figures, ``status``, per-channel
    arrays."""
    plant, law, duration, gains, limits, substeps = job
    pkg = pkg or _PKG
    r = pkg.simulate(law, duration, plant=plant, params=pkg.params(**gains), substeps=substeps)
    m = r.metrics
    after = r.t >= 1.0 if r.t.size and r.t[-1] > 1.0 else np.ones(r.t.size, dtype=bool)
    e = r.e[after] if r.t.size else np.zeros((0, pkg.nz))
    rms_c = np.sqrt(np.mean(e ** 2, axis=0)) if e.size else np.full(pkg.nz, np.nan)
    peak_j = np.max(np.abs(r.u), axis=0) if r.u.size else np.full(pkg.nq, np.nan)
    lim = np.asarray(limits, dtype=float)
    ratio = np.where(np.isfinite(lim), peak_j / lim, 0.0)
    full = r.steps == int(round(duration / r.dt))
    ok = r.status == 0 and full and all(np.isfinite(v) for v in (m["rms_force"], m["rms_torque_rate"]))
    return {"status": 0 if ok else (r.status or -1), "rms_motion": float(np.max(rms_c)) if rms_c.size else 0.0,
            "rms_force": m["rms_force"], "rms_torque_rate": m["rms_torque_rate"],
            "torque_ratio": float(np.max(ratio)), "rms_coord": rms_c.tolist(), "peak_joint": peak_j.tolist()}


def _dask_chunk(blob, jobs):
    from hybridgen.study.sweep import remote_package
    pkg = remote_package(blob)
    return [run_one(j, pkg) for j in jobs]


def _run(folder: str, jobs: list, executor=None, workers: int | None = None) -> list:
    client = getattr(executor, "client", None)
    if client is not None:                                    # a DaskExecutor of hybridgen.study.sweep
        from hybridgen.study.sweep import package_blob
        blob = client.scatter(package_blob(folder), broadcast=True)
        chunk = getattr(executor, "chunk", 50)
        chunks = [jobs[k:k + chunk] for k in range(0, len(jobs), chunk)]
        out = []
        for part in client.gather(client.map(_dask_chunk, [blob] * len(chunks), chunks, pure=False)):
            out.extend(part)
        return out
    workers = workers or getattr(executor, "workers", None) or os.cpu_count() or 1
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(workers, initializer=_init, initargs=(folder,)) as ex:
            return list(ex.map(run_one, jobs, chunksize=max(1, len(jobs) // (4 * workers))))
    _init(folder)
    return [run_one(j) for j in jobs]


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
    substeps: int = 1

    def values(self, name: str) -> np.ndarray:
        """Per-run values of figure ``name`` (NaN for failed runs)."""
        return np.array([r[name] if r["status"] == 0 else np.nan for r in self.runs], dtype=float)

    @property
    def failed(self) -> int:
        """Number of runs that did not complete with status 0."""
        return sum(1 for r in self.runs if r["status"] != 0)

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
        out["n"] = len(self.runs)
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
        head = f"{'figure':16s} {'median':>10s} {'95th pct':>10s} {'max':>10s} {'bound':>10s}  ok"
        lines = [f"{self.task}: {self.law} on {len(self.runs)} random plants of the box (RK4 plant, {self.substeps} "
                 f"substep{'s' if self.substeps > 1 else ''})", head, "-" * len(head)]
        for k in FIGURES:
            d = s[k]
            lines.append(f"{k:16s} {d['median']:10.3e} {d['p95']:10.3e} {d['max']:10.3e} {d['limit']:10.3e}  "
                         f"{'yes' if d['max'] <= d['limit'] else 'NO'}")
        lines.append(f"{'failed runs':16s} {s['failed']:10d} {'':10s} {'':10s} {0:10d}  "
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
             substeps: int | None = None) -> Validation:
    """Run ``law`` with ``gains`` on ``n`` random plants of ``box``; per-coordinate and per-joint figures.

    ``req`` gives the bounds (``motion_error``, ``force_error``, ``torque_rate``); ``limits`` the
    joint effort limits (``inf``: none); ``substeps`` the RK4 plant steps per control period (default the task's).
    """
    pkg = load(folder)
    T = float(pkg.spec["duration"] if duration is None else duration)
    plants = sample_plants(n, pkg.nq, seed, box)
    g = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
    sub = int(pkg.spec["substeps"] if substeps is None else substeps)
    jobs = [(p, law, T, g, list(np.asarray(limits, dtype=float)), sub) for p in plants]
    runs = _run(pkg.folder, jobs, executor, workers)
    th = {"rms_motion": req.motion_error, "rms_force": req.force_error, "rms_torque_rate": req.torque_rate,
          "torque_ratio": 1.0}
    coords = [c.get("label", f"z1[{k}]") for k, c in enumerate(pkg.spec.get("coordinates", []))]
    return Validation(pkg.prefix, law, plants, runs, th, coords, list(pkg.spec.get("joints", [])), sub)
