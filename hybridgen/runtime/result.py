"""The result of a closed-loop simulation: log arrays, figures, provenance; saved as npz, csv or json.

:class:`SimResult` is what :meth:`hybridgen.runtime.Package.simulate` (and the MuJoCo plant,
:func:`hybridgen.mujoco.plant.simulate_mujoco`) return (numpy only).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from hybridgen.errors import ArgumentError

__all__ = ["SimResult"]


@dataclass
class SimResult:
    """Result of :meth:`Package.simulate` (arrays have one row per control step).

    ``status`` is 0 on success; ``message`` says where and why a run stopped;
    ``integrator`` and ``substeps`` the plant integration of the run.  The log
    arrays declared in :data:`hybridgen.interface.LOG_FIELDS` are in :attr:`arrays` and
    are also attributes (``res.q``, ``res.lam``...).  ``metrics`` (property) gives RMS
    motion and force errors after the first second, the largest constraint residual, a
    chattering measure and the peak torque.
    """

    law: str
    task: str
    dt: float
    status: int
    message: str
    steps: int
    plant: str
    arrays: dict = field(repr=False, default_factory=dict)
    status_log: np.ndarray = field(repr=False, default=None)
    flags: np.ndarray = field(repr=False, default=None)
    meta: dict = field(repr=False, default_factory=dict)
    integrator: str = "rk4"
    substeps: int = 1
    #: where the run comes from: task, source hash, generator and runtime versions, gains, plant
    #: parameters, integrator and substeps (JSON-able)
    provenance: dict = field(repr=False, default_factory=dict)
    #: the run's verdict (:meth:`hybridgen.study.verdict.Verdict.as_dict`) once judged, else None
    verdict: dict | None = field(repr=False, default=None)

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"SimResult has no attribute {name!r}")

    @property
    def success(self) -> bool:
        """True when the run completed with status 0."""
        return self.status == 0

    @property
    def e(self) -> np.ndarray:
        """Motion error ``z1 - z1d`` (steps x nz), an angle's entries wrapped to (-pi, pi]
        (the coordinates ``spec.json`` marks ``periodic``; the laws see the same error)."""
        e = self.z1 - self.z1d
        mask = np.array([bool(c.get("periodic", False)) for c in self.meta.get("coordinates") or []], dtype=bool)
        if mask.size == e.shape[-1] and mask.any():
            e = np.where(mask, np.pi - np.mod(np.pi - e, 2.0 * np.pi), e)
        return e

    @property
    def metrics(self) -> dict:
        """Figures of merit of the run (errors after the first second, when the run is longer).

        ``rms_motion``, ``peak_motion`` (norm of z1 - z1d), ``rms_force``, ``peak_force``
        (norm of lam - lamd), ``settling_motion`` (s: the last time the motion error is
        above 5 % of its initial value or 1e-4, whichever is larger), ``max_F`` (largest
        constraint residual), ``chattering`` (total variation of the torques per second,
        N m/s), ``rms_torque_rate`` (N m/s) and ``peak_torque``.
        """
        after = self.t >= 1.0 if self.t.size and self.t[-1] > 1.0 else np.ones_like(self.t, dtype=bool)
        en = np.linalg.norm(self.e, axis=1) if self.t.size else np.zeros(0)
        fn = np.linalg.norm(self.lam - self.lamd, axis=1) if self.t.size else np.zeros(0)
        du = np.abs(np.diff(self.u, axis=0)).sum(axis=1) if len(self.u) > 1 else np.zeros(1)
        rate = np.linalg.norm(np.diff(self.u, axis=0), axis=1) / self.dt if len(self.u) > 1 else np.zeros(1)
        T = max(self.t[-1] - self.t[0], self.dt) if self.t.size else self.dt
        nan = float("nan")
        band = max(0.05 * en[0], 1e-4) if en.size else 0.0
        above = np.nonzero(en > band)[0]
        return {
            "rms_motion": float(np.sqrt(np.mean(en[after] ** 2))) if en[after].size else nan,
            "peak_motion": float(np.max(en[after])) if en[after].size else nan,
            "rms_force": float(np.sqrt(np.mean(fn[after] ** 2))) if fn[after].size else nan,
            "peak_force": float(np.max(fn[after])) if fn[after].size else nan,
            "settling_motion": float(self.t[above[-1]] - self.t[0] + self.dt) if above.size else 0.0,
            "max_F": float(np.max(np.abs(self.F))) if self.F.size else nan,
            "chattering": float(du.sum() / T),
            "rms_torque_rate": float(np.sqrt(np.mean(rate ** 2))),
            "peak_torque": float(np.max(np.abs(self.u))) if self.u.size else nan,
        }

    def columns(self) -> list:
        """``(column name, unit, 1-D array)`` of every logged quantity, one column per entry.

        Joint quantities are named by joint (``q:panda_joint1``), task coordinates and
        forces by their labels (``z1:position x``, ``lam:plane``), with SI units; then the
        per-step ``status`` and ``flags`` (bits of :data:`hybridgen.interface.FLAGS`).
        """
        meta = self.meta
        entries = {"n": list(zip(meta.get("joints") or [], meta.get("joint_units") or [])),
                   "nz": [(c["label"], c["unit"]) for c in meta.get("coordinates", [])],
                   "m": [(c["label"], c["unit"]) for c in meta.get("constraints", [])]}

        def unit_of(name, unit):
            # the entry's unit (a joint's, a coordinate's, a constraint force's) as the field uses it
            if name == "u":
                return "N" if unit == "m" else "N m"
            return unit + "/s" if name in ("qdot", "z1_dot", "z1d_dot") else unit

        cols = []
        for f in meta.get("log_fields", [{"name": k, "shape": [], "unit": ""} for k in self.arrays]):
            a = self.arrays.get(f["name"])
            if a is None:
                continue
            a = a.reshape(len(a), -1)
            known = entries.get(f["shape"][0] if f["shape"] else None, [])
            for j in range(a.shape[1]):
                label, unit = known[j] if j < len(known) else (j, None)
                if f["name"] == "F" or unit is None:
                    unit = f["unit"]                      # F: the residual's own unit
                else:
                    unit = unit_of(f["name"], unit)
                cols.append((f["name"] if not f["shape"] else f"{f['name']}:{label}", unit, a[:, j]))
        # arrays beyond the declared log (the MuJoCo plant's lam_inst, gap): one column per entry
        declared = {f["name"] for f in meta.get("log_fields") or []}
        for name, a in self.arrays.items():
            if meta.get("log_fields") and name not in declared:
                a = a.reshape(len(a), -1)
                unit = "m" if name == "gap" else ("N" if name.startswith("lam") else "")
                cols += [(name if a.shape[1] == 1 else f"{name}:{j}", unit, a[:, j]) for j in range(a.shape[1])]
        # per step: the status and the flags (bits of hybridgen.interface.FLAGS)
        for name, a in (("status", self.status_log), ("flags", self.flags)):
            if a is not None and len(a) == self.steps:
                cols.append((name, "1", np.asarray(a)))
        return cols

    def header(self) -> dict:
        """What every output carries besides the log: task, law, plant, status, provenance and the verdict."""
        return {"task": self.task, "law": self.law, "plant": self.plant, "status": self.status,
                "message": self.message, "dt": self.dt, "steps": self.steps, "integrator": self.integrator,
                "substeps": self.substeps, "provenance": self.provenance, "verdict": self.verdict}

    def to_csv(self, path: str) -> str:
        """Write the log as CSV: ``#`` comment lines (provenance and verdict as JSON), a header row
        ``name [unit]``, then one row per control step."""
        import csv
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            head = self.header()
            fh.write("# hybridgen run: " + json.dumps({k: v for k, v in head.items() if k != "verdict"},
                                                      default=_jsonable) + "\n")
            fh.write("# verdict: " + json.dumps(head["verdict"], default=_jsonable) + "\n")
            w = csv.writer(fh)
            w.writerow([f"{name} [{unit}]" for name, unit, _ in cols])
            for k in range(self.steps):
                w.writerow([f"{c[k]:.17g}" for _, _, c in cols])
        return path

    def to_json(self, path: str) -> str:
        """Write the run as JSON: law, task, plant, status, metrics, joint names and every column with its unit."""
        doc = dict(self.header(), metrics=self.metrics, joints=self.meta.get("joints"),
                   columns=[{"name": n, "unit": u, "values": c.tolist()} for n, u, c in self.columns()])
        with open(path, "w") as fh:
            json.dump(doc, fh, default=_jsonable)
        return path

    def export(self, path: str) -> str:
        """Write the run in the format of the file extension: ``.npz``, ``.csv`` or ``.json``."""
        ext = os.path.splitext(path)[1].lower()
        writers = {".npz": self.save, ".csv": self.to_csv, ".json": self.to_json}
        if ext not in writers:
            raise ArgumentError(f"cannot write {path!r}: use a .npz, .csv or .json file name")
        return writers[ext](path)

    def save(self, path: str) -> str:
        """Write all arrays, the status, the metrics (``metric_<name>``), the provenance and the verdict
        (JSON strings ``provenance``, ``verdict``; ``verdict_passed``) to ``.npz``."""
        data = dict(self.arrays, status_log=self.status_log)
        if self.flags is not None:
            data["flags"] = self.flags
        data.update({f"metric_{k}": np.array(v) for k, v in self.metrics.items()})
        data.update(law=np.array(self.law), task=np.array(self.task), status=np.array(self.status),
                    message=np.array(self.message), plant=np.array(self.plant), dt=np.array(self.dt),
                    integrator=np.array(self.integrator), substeps=np.array(self.substeps),
                    provenance=np.array(json.dumps(self.provenance, default=_jsonable)),
                    verdict=np.array(json.dumps(self.verdict, default=_jsonable)))
        if self.verdict is not None:
            data["verdict_passed"] = np.array(bool(self.verdict.get("passed")))
        np.savez(path, **data)
        return path


def _jsonable(value):
    """numpy scalars and arrays for :func:`json.dumps`."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-able: {type(value).__name__}")
