"""A verdict on every run: PASS or FAIL against stated requirements (numpy only; no CasADi).

The requirements are declared in :data:`hybridgen.interface.REQUIREMENTS` (name, unit, default
bound); this module gives each one its measurement from a run's log, a :class:`Criterion` of
:data:`CRITERIA`.  :func:`judge` measures every criterion on a
:class:`~hybridgen.runtime.result.SimResult` and compares it with its bound: the run passes when
every figure is within its bound (a NaN, from a run that produced non-finite values, is never
within).  The bounds are, in increasing precedence, the declared defaults (``hybridgen tune``'s
acceptance bounds and the safety limits), a task's ``[requirements]`` table (recorded in the
package's ``spec.json``) and the commands' ``--require NAME=VALUE`` (:func:`parse_requirements`).

>>> from hybridgen.runtime import load
>>> from hybridgen.study.verdict import judge
>>> pkg = load("generated/planar2_wall")
>>> v = judge(pkg.simulate("vsc", 3.0, plant="standard-mismatch"))
>>> v.passed, v.line()
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from hybridgen import interface
from hybridgen.errors import ArgumentError

__all__ = ["Criterion", "CRITERIA", "Check", "Verdict", "judge", "thresholds", "parse_requirements",
           "EXIT_FAIL", "summary_line"]

#: Exit status of a command with a run that FAILs its verdict (0: every run passes, 2: bad input).
EXIT_FAIL = 3

_SATURATION = interface.flag("SATURATED") | interface.flag("PLANT_SATURATED")


def _after(r) -> np.ndarray:
    """Steps after the first second (none for a run of at most 1 s: its errors are not judged)."""
    return r.t >= 1.0 if r.t.size else np.zeros(0, dtype=bool)


def _window(r) -> int:
    """Steps of the moving average of :data:`hybridgen.interface.FORCE_WINDOW`."""
    return max(1, int(round(interface.FORCE_WINDOW / r.dt))) if r.dt > 0 else 1


def _moving_average(a: np.ndarray, w: int) -> np.ndarray:
    """Trailing moving average of the rows of ``a`` over ``w`` steps (fewer at the start)."""
    if w <= 1 or len(a) == 0:
        return a
    c = np.cumsum(np.vstack([np.zeros((1, a.shape[1])), a]), axis=0)
    k = np.arange(1, len(a) + 1)
    lo = np.maximum(k - w, 0)
    return (c[k] - c[lo]) / (k - lo)[:, None]


def _force_error(r) -> np.ndarray:
    """Norm of the moving average of ``lam - lamd`` per step (N)."""
    if not r.t.size:
        return np.zeros(0)
    d = (r.lam - r.lamd).reshape(len(r.t), -1)
    return np.sqrt(np.sum(_moving_average(d, _window(r)) ** 2, axis=1))


def _rms(x: np.ndarray, axis=None):
    return np.sqrt(np.mean(x ** 2, axis=axis)) if x.size else np.nan


def _motion_error(r):
    e = r.e[_after(r)] if r.t.size else np.zeros((0, 0))
    return _rms(e, axis=0) if e.size else None


def _peak_motion_error(r):
    e = r.e[_after(r)] if r.t.size else np.zeros((0, 0))
    return np.max(np.abs(e), axis=0) if e.size else None


def _force_rms(r):
    f = _force_error(r)[_after(r)]
    return float(_rms(f)) if f.size else None


def _force_peak(r):
    f = _force_error(r)[_after(r)]
    return float(np.max(f)) if f.size else None


def _torque_rate(r):
    if len(r.u) < 2:
        return 0.0
    return float(_rms(np.linalg.norm(np.diff(r.u, axis=0), axis=1) / r.dt))


def _peak_torque_rate(r):
    w = min(_window(r), len(r.u) - 1)
    if w < 1:
        return 0.0
    return float(np.max(np.abs(r.u[w:] - r.u[:-w])) / (w * r.dt))


def _torque_ratio(r):
    lim = np.asarray(r.meta.get("effort_limits") or [], dtype=float)
    if lim.size != (r.u.shape[1] if r.u.ndim == 2 else 0) or not np.any(lim > 0) or not r.u.size:
        return None                                   # no effort limits: not judged
    peak = np.max(np.abs(r.u), axis=0)
    return float(np.max(peak[lim > 0] / lim[lim > 0]))


def _saturated_time(r):
    flags = np.asarray(r.flags if r.flags is not None else [], dtype=int)
    return float(np.mean((flags & _SATURATION) != 0)) if flags.size else 0.0


def _gap(r):
    value = float(np.max(np.abs(r.F))) if r.F.size else 0.0
    if "gap" in r.arrays and r.arrays["gap"].size:          # MuJoCo: the geometric distance tool - surface
        value = max(value, float(np.max(np.abs(r.arrays["gap"]))))
    return value


def _lift_off(r):
    rows = np.asarray(r.meta.get("contact_rows") or [], dtype=bool)
    if not r.t.size or rows.size != r.lam.reshape(len(r.t), -1).shape[1] or not rows.any():
        return None                                   # no contact rows: not judged
    lam, lamd = (x.reshape(len(r.t), -1)[:, rows] for x in (r.lam, r.lamd))
    pressing = lamd > 0
    if not pressing.any():
        return None
    # off the surface: the force's 10 ms average (FORCE_WINDOW, as the force errors) carries nothing, so a
    # stiff sliding contact's sub-period flicker (MuJoCo's) is not a lift-off, a 10 ms bounce is
    lam = _moving_average(lam, _window(r))
    return float(np.mean(np.any(pressing & ~(lam > 0), axis=1)))


def _stopped(r):
    finite = all(np.all(np.isfinite(r.arrays[k])) for k in ("q", "qdot", "u", "lam") if k in r.arrays)
    return 0.0 if r.status == 0 and finite else 1.0


@dataclass(frozen=True)
class Criterion:
    """One requirement of a run: its declaration and how it is measured.

    Attributes
    ----------
    name : str
        The name of the :data:`hybridgen.interface.REQUIREMENTS` entry (task-file key, ``--require``).
    unit : str
    doc : str
    default : float
        The default bound.
    per_coordinate : bool
        One figure (and one bound) per task coordinate.
    measure : callable
        ``measure(result)``: the figure (a float, an array of one per coordinate, or None when it does
        not apply to the run, e.g. torque against the effort limit of a robot without limits).
    """

    name: str
    unit: str
    doc: str
    default: float
    per_coordinate: bool
    measure: Callable = field(repr=False, compare=False)


def _cycle_only(r):
    return None                                       # measured by judge() from the cycle's figures


_MEASURES = {name: _cycle_only for name in interface.names(interface.CYCLE_REQUIREMENTS)}
_MEASURES |= {"motion_error": _motion_error, "peak_motion_error": _peak_motion_error, "force_error": _force_rms,
             "peak_force_error": _force_peak, "torque_rate": _torque_rate, "peak_torque_rate": _peak_torque_rate,
             "torque_ratio": _torque_ratio, "saturated_time": _saturated_time, "gap": _gap, "lift_off": _lift_off,
             "stopped": _stopped}

#: The criteria, in the order of :data:`hybridgen.interface.REQUIREMENTS`: name -> :class:`Criterion`.
CRITERIA = {f.name: Criterion(f.name, f.unit, f.doc, float(f.default), f.shape == ("nz",), _MEASURES[f.name])
            for f in interface.REQUIREMENTS}


@dataclass(frozen=True)
class Check:
    """One figure of a run against its bound."""

    criterion: str
    channel: str | None
    value: float
    threshold: float
    unit: str

    @property
    def passed(self) -> bool:
        """True when the figure is within its bound (never for NaN)."""
        return bool(self.value <= self.threshold)

    def text(self) -> str:
        """``motion_error[position y] = 7.3e-02 m > 2e-03 m`` (or ``<=`` when it passes)."""
        name = self.criterion + (f"[{self.channel}]" if self.channel else "")
        unit = "" if self.unit in ("", "1") else f" {self.unit}"
        if self.criterion == "stopped":
            return "the run stopped (status not OK or non-finite values)" if not self.passed else "completed"
        return f"{name} = {self.value:.3g}{unit} {'<=' if self.passed else '>'} {self.threshold:.3g}{unit}"

    def as_dict(self) -> dict:
        """JSON-able: criterion, channel, value, threshold, unit, passed."""
        v = self.value if math.isfinite(self.value) else None
        return {"criterion": self.criterion, "channel": self.channel, "value": v, "threshold": self.threshold,
                "unit": self.unit, "passed": self.passed}


@dataclass
class Verdict:
    """The checks of one run; :attr:`passed` when every one passes."""

    checks: list
    message: str = ""

    @property
    def passed(self) -> bool:
        """True when every check passes."""
        return all(c.passed for c in self.checks)

    @property
    def failures(self) -> list:
        """The checks that fail, in criterion order."""
        return [c for c in self.checks if not c.passed]

    @property
    def failed_criteria(self) -> list:
        """Names of the criteria with a failing check (each once)."""
        return list(dict.fromkeys(c.criterion for c in self.failures))

    def line(self, limit: int = 3) -> str:
        """``PASS`` or ``FAIL: <the first failing checks, value vs bound>``."""
        if self.passed:
            return "PASS"
        bad = sorted(self.failures, key=lambda c: c.criterion != "stopped")     # a stopped run says so first
        text = "; ".join(c.text() for c in bad[:limit]) + (f"; {len(bad) - limit} more" if len(bad) > limit else "")
        if any(c.criterion == "stopped" for c in bad) and self.message:
            text = text.replace("the run stopped (status not OK or non-finite values)", f"stopped: {self.message}")
        return f"FAIL: {text}"

    def as_dict(self) -> dict:
        """JSON-able: ``verdict`` (PASS / FAIL), ``passed``, ``failed`` (criteria) and every check."""
        return {"verdict": "PASS" if self.passed else "FAIL", "passed": self.passed,
                "failed": self.failed_criteria, "checks": [c.as_dict() for c in self.checks]}


def parse_requirements(items, where: str = "--require") -> dict:
    """``["motion_error=1e-3", "force_error=2"]`` -> ``{"motion_error": 1e-3, ...}`` (validated).

    A value is a number or a JSON list (one per coordinate for the per-coordinate criteria).
    Raises :class:`~hybridgen.errors.ArgumentError` naming ``where`` for a bad item.
    """
    import json
    out = {}
    for item in items or []:
        name, sep, text = (s.strip() for s in str(item).partition("="))
        if not sep:
            raise ArgumentError(f"{where}: expects NAME=VALUE (e.g. motion_error=1e-3), got {item!r}")
        if name not in CRITERIA:
            raise ArgumentError(f"{where}: unknown requirement {name!r}; known: {', '.join(CRITERIA)}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise ArgumentError(f"{where}: {name}: {text!r} is not a number or a JSON list") from None
        out[name] = _check_value(name, value, where)
    return out


def _check_value(name: str, value, where: str):
    c = CRITERIA[name]
    vals = value if isinstance(value, list) and c.per_coordinate else [value]
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or \
                (v == 0 and interface.REQUIREMENTS[list(CRITERIA).index(name)].rule == "positive"):
            rule = ">= 0" if interface.REQUIREMENTS[list(CRITERIA).index(name)].rule == "nonnegative" else "> 0"
            raise ArgumentError(f"{where}: {name}: expected a finite number {rule}"
                                f"{' (or one per coordinate)' if c.per_coordinate else ''}, got {value!r}")
    return [float(v) for v in value] if isinstance(value, list) else float(value)


def thresholds(*layers) -> dict:
    """The bounds: the declared defaults overridden by each dict of ``layers`` in turn (None: skipped)."""
    out = {name: c.default for name, c in CRITERIA.items()}
    for layer in layers:
        for k, v in (layer or {}).items():
            if k not in CRITERIA:
                raise ArgumentError(f"requirements: unknown requirement {k!r}; known: {', '.join(CRITERIA)}")
            out[k] = v
    return out


def judge(result, requirements: dict | None = None) -> Verdict:
    """The verdict of one run.

    A run through the phase supervisor (``--start free``: its ``phase`` log leaves HYBRID) is judged
    on the figures of its cycle (:data:`hybridgen.interface.CYCLE_REQUIREMENTS`: impact, settling,
    bounces, the torque step after RELEASE, ending in DONE) and on the other requirements over its
    HYBRID phase; any other run on the latter only.

    Parameters
    ----------
    result : hybridgen.runtime.result.SimResult
        The run (its ``meta`` gives the coordinate labels and units, the effort limits and the contact rows).
    requirements : dict, optional
        Bounds by criterion name over the defaults; default: the package's ``[requirements]``
        (``result.meta["requirements"]``).

    Returns
    -------
    Verdict
    """
    req = thresholds(result.meta.get("requirements"), requirements)
    coords = result.meta.get("coordinates") or []
    checks = []
    cycle = _cycle_figures(result)
    base = _hybrid_part(result) if cycle is not None else result
    for name, c in CRITERIA.items():
        if name in _CYCLE:
            value = cycle.get(name) if cycle is not None else None
        elif name == "stopped":
            value = c.measure(result)
        else:
            value = c.measure(base) if base is not None else None
        if value is None:
            continue
        if c.per_coordinate:
            value = np.atleast_1d(np.asarray(value, dtype=float))
            bound = np.broadcast_to(np.asarray(req[name], dtype=float), value.shape)
            for i, v in enumerate(value):
                label = coords[i]["label"] if i < len(coords) else f"z1[{i}]"
                unit = coords[i]["unit"] if i < len(coords) else c.unit
                checks.append(Check(name, label, float(v), float(bound[i]), unit))
        else:
            checks.append(Check(name, None, float(value), float(req[name]), c.unit))
    return Verdict(checks, message=result.message if result.status != 0 else "")


_CYCLE = frozenset(interface.names(interface.CYCLE_REQUIREMENTS))
_HYBRID = interface.phase_id("HYBRID")


def _phases(result):
    ph = result.arrays.get("phase") if isinstance(result.arrays, dict) else None
    return None if ph is None or not np.size(ph) else np.asarray(ph)


def _cycle_figures(result):
    """The cycle figures of a run through the phase supervisor (None for a run that stays in HYBRID)."""
    ph = _phases(result)
    if ph is None or np.all(ph == _HYBRID):
        return None
    from hybridgen.study.phases import cycle_metrics
    lim = np.asarray(result.meta.get("effort_limits") or [], dtype=float)
    u_max = lim if lim.size == result.u.shape[1] and np.all(lim > 0) else None
    rows = result.meta.get("contact_rows")
    m = cycle_metrics(result, contact_rows=np.asarray(rows, dtype=bool) if rows else None, u_max=u_max)
    done = bool(m["phases"]) and m["phases"][-1] == "DONE"
    touched = np.isfinite(m["t_touch"])
    return {"impact_ratio": m["impact_ratio"] if touched else None,
            "settling_time": m["settling_time"] if touched else None,
            "bounces": float(m["bounces"]) if touched else None,
            "release_torque_step": m["release_torque_step"] if "RELEASE" in m["phases"] else None,
            "cycle_incomplete": 0.0 if done else 1.0}


def _hybrid_part(result):
    """The HYBRID steps of a cycle run as a run of their own (time from the phase's start), or None."""
    ph = _phases(result)
    mask = ph == _HYBRID
    if not mask.any():
        return None
    import dataclasses
    arrays = {k: (v[mask] if hasattr(v, "__len__") and len(v) == len(mask) else v) for k, v in result.arrays.items()}
    arrays["t"] = arrays["t"] - arrays["t"][0]
    return dataclasses.replace(result, arrays=arrays, steps=int(mask.sum()),
                               status_log=None if result.status_log is None else np.asarray(result.status_log)[mask],
                               flags=None if result.flags is None else np.asarray(result.flags)[mask])


def summary_line(label: str, verdict: Verdict) -> str:
    """``<label>: PASS`` or ``<label>: FAIL: ...`` (one line of a command's verdicts)."""
    return f"{label}: {verdict.line()}"
