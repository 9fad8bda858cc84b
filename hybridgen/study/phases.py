"""Figures of a whole task cycle (``--start free``): impact, settling, bounces, release (numpy only).

A run through the phase supervisor (docs/phases.md) logs the phase of every step (``res.phase``, ids of
:data:`hybridgen.interface.PHASES`).  These functions read such a :class:`~hybridgen.runtime.SimResult`
(or anything with the arrays ``t``, ``lam``, ``lamd``, ``u``, ``F``, ``phase`` and ``dt``); forces are
those of the contact rows (``contact_rows``: the rows of plane, sphere and cylinder constraints; default
every row).  :func:`cycle_metrics` gathers them; the run verdict can use them as they are.

* **first touch**: the first step whose (period-average) contact force exceeds ``touch_ratio |lamd|``;
* **impact peak**: the largest (period-average) contact force in the ``impact_window`` (20 ms) after the
  touch: the impact of a stiff contact lasts a few milliseconds;
* **contact established**: the first time after the touch at which the ``window`` (10 ms) average of the
  force reaches ``ratio |lamd|`` (0.3); **contact kept**: the smallest such average from then to the start
  of RELEASE, relative to ``|lamd|`` (below ``ratio``: the tool bounced off);
* **settling time**: from the touch to the end of ENGAGE (its force reference is a ramp, not the task's), or
  later to the last time before RELEASE at which the ``settle_window`` (20 ms)
  average of ``|lam - lamd|`` exceeds ``band |lamd|`` (MuJoCo's stiff sliding contact micro-bounces: its
  10 ms force error reaches 2 N on a run started on the surface, docs/real-contact.md; over 20 ms it stays
  below 10 % of lamd);
* **bounces**: the times the ``window`` (10 ms) average of the force falls below ``ratio |lamd|`` (0.3)
  between the touch and RELEASE: losses of the contact, counted as runs, with a 10 % hysteresis: a fall
  counts once the average has been above ``1.1 ratio |lamd|`` (a ramp-up that wavers by a few hundredths
  of a newton around ``ratio |lamd|`` while ENGAGE raises the force is not a loss of contact);
* **torque step after RELEASE**: the largest change of a torque between two periods from RELEASE on,
  relative to ``u_max`` (or to the largest torque of the run where ``u_max`` is 0);
* **retract**: the final residual ``F`` of the contact rows (the distance to the surface).
"""

from __future__ import annotations

import numpy as np

from hybridgen import interface

__all__ = ["phase_spans", "first_touch", "moving_average", "impact_peak", "contact_kept", "settling_time",
           "bounces", "established", "release_torque_step", "retract_distance", "hybrid_errors", "cycle_metrics",
           "cycle_summary",
           "parse_phase_overrides", "torque_limits"]

_ID = {name: value for value, name, _ in interface.PHASES}
#: the gain of the laws' torque limits (the one whose default is the URDF effort limits)
_LIMIT_GAIN = next(f.name for f in interface.GAINS if f.setting == "effort_limits")


def _rows(res, contact_rows):
    m = np.asarray(res.lam).reshape(len(res.t), -1).shape[1]
    rows = np.ones(m, dtype=bool) if contact_rows is None else np.asarray(contact_rows, dtype=bool)
    return rows


def _force(res, contact_rows=None):
    lam = np.asarray(res.lam, dtype=float).reshape(len(res.t), -1)
    lamd = np.asarray(res.lamd, dtype=float).reshape(len(res.t), -1)
    rows = _rows(res, contact_rows)
    return lam[:, rows], lamd[:, rows]


def phase_spans(res) -> list:
    """``(phase name, t_start, t_end)`` of every run of equal phase in the log, in order."""
    ph = np.asarray(res.phase)
    names = {v: n for n, v in _ID.items()}
    out, k0 = [], 0
    for k in range(1, len(ph) + 1):
        if k == len(ph) or ph[k] != ph[k0]:
            out.append((names.get(int(ph[k0]), str(ph[k0])), float(res.t[k0]), float(res.t[k - 1] + res.dt)))
            k0 = k
    return out


def _first(res, name):
    idx = np.nonzero(np.asarray(res.phase) == _ID[name])[0]
    return int(idx[0]) if idx.size else None


def _lamd_scale(res, contact_rows=None) -> float:
    """``|lamd|`` of the task in the hybrid phase (its mean), the scale of the force figures."""
    _, lamd = _force(res, contact_rows)
    h = np.asarray(res.phase) == _ID["HYBRID"]
    return float(np.mean(np.abs(lamd[h]))) if h.any() else float(np.max(np.abs(lamd)))


def first_touch(res, touch_ratio: float = 0.01, contact_rows=None):
    """Index of the first step whose contact force exceeds ``touch_ratio |lamd|`` (None: no touch)."""
    lam, _ = _force(res, contact_rows)
    idx = np.nonzero(np.max(lam, axis=1) > touch_ratio * _lamd_scale(res, contact_rows))[0]
    return int(idx[0]) if idx.size else None


def moving_average(x, n: int) -> np.ndarray:
    """Trailing moving average of ``x`` (rows: steps) over ``n`` steps; row k averages rows k-n+1..k."""
    x = np.asarray(x, dtype=float)
    n = max(1, int(n))
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    out = np.full_like(x, np.nan)
    out[n - 1:] = (c[n:] - c[:-n]) / n
    return out


def _window_steps(res, window):
    return max(1, int(round(window / res.dt)))


def impact_peak(res, impact_window: float = 0.02, contact_rows=None) -> float:
    """Largest contact force in the ``impact_window`` after the first touch (N; NaN: no touch)."""
    k = first_touch(res, contact_rows=contact_rows)
    if k is None:
        return float("nan")
    lam, _ = _force(res, contact_rows)
    return float(np.max(lam[k:k + _window_steps(res, impact_window)]))


def _until_release(res):
    k = _first(res, "RELEASE")
    return len(res.t) if k is None else k


def established(res, ratio: float = 0.3, window: float = 0.01, contact_rows=None):
    """Index of the first step after the touch whose ``window`` average force reaches ``ratio |lamd|`` (None: never)."""
    k = first_touch(res, contact_rows=contact_rows)
    if k is None:
        return None
    lam, _ = _force(res, contact_rows)
    avg = np.min(moving_average(lam, _window_steps(res, window)), axis=1)
    idx = np.nonzero(avg[k:] >= ratio * _lamd_scale(res, contact_rows))[0]
    return int(k + idx[0]) if idx.size else None


def contact_kept(res, window: float = 0.01, contact_rows=None) -> float:
    """Smallest ``window`` average of the contact force from the contact's establishment (:func:`established`)
    to RELEASE, over ``|lamd|`` (NaN: never established)."""
    k = established(res, window=window, contact_rows=contact_rows)
    if k is None:
        return float("nan")
    lam, _ = _force(res, contact_rows)
    avg = moving_average(lam, _window_steps(res, window))[k:_until_release(res)]
    return float(np.min(avg) / _lamd_scale(res, contact_rows)) if avg.size else float("nan")


def settling_time(res, band: float = 0.1, window: float = 0.02, contact_rows=None) -> float:
    """Time from the touch until the ``window`` average of ``|lam - lamd|`` stays within ``band |lamd|``
    up to RELEASE (s; NaN: no touch; inf: never settles)."""
    k = first_touch(res, contact_rows=contact_rows)
    if k is None:
        return float("nan")
    n = _window_steps(res, window)
    lam, lamd = _force(res, contact_rows)
    err = np.max(np.abs(moving_average(lam - lamd, n)), axis=1)
    end = _until_release(res)
    # the ENGAGE ramp (its lamd is not the task's yet) counts as not settled
    h = _first(res, "HYBRID")
    start = max(k + n - 1, h if h is not None else k)
    seg = err[start:end]
    out = np.nonzero(~(seg <= band * _lamd_scale(res, contact_rows)))[0]
    if not seg.size:
        return float("nan")
    if out.size and out[-1] == seg.size - 1:
        return float("inf")
    return float((start - k + (out[-1] + 1 if out.size else 0)) * res.dt)


def bounces(res, ratio: float = 0.3, window: float = 0.01, contact_rows=None) -> int:
    """Times the ``window`` average of the contact force falls below ``ratio |lamd|`` between the
    contact's establishment (:func:`established`) and RELEASE, after it has been above ``1.1 ratio |lamd|``
    (first or again since the last fall: a hysteresis)."""
    k = established(res, ratio, window, contact_rows)
    if k is None:
        return 0
    n = _window_steps(res, window)
    lam, _ = _force(res, contact_rows)
    low = np.min(moving_average(lam, n)[k:_until_release(res)], axis=1)
    scale = _lamd_scale(res, contact_rows)
    count, armed = 0, False
    for v in low:                       # hysteresis: armed above 1.1 ratio |lamd|, a loss below ratio |lamd|
        if armed and v < ratio * scale:
            count, armed = count + 1, False
        elif not armed and v >= 1.1 * ratio * scale:
            armed = True
    return count


def release_torque_step(res, u_max=None) -> float:
    """Largest change of a torque between two periods from RELEASE to the end, over ``u_max``.

    ``u_max``: per joint; where it is 0 or None, the largest |u| of the run is the scale.
    """
    k = _first(res, "RELEASE")
    u = np.asarray(res.u, dtype=float)
    if k is None or k + 1 >= len(u):
        return float("nan")
    scale = np.max(np.abs(u), axis=0)
    if u_max is not None:
        um = np.broadcast_to(np.asarray(u_max, dtype=float), scale.shape)
        scale = np.where(um > 0, um, scale)
    du = np.abs(np.diff(u[k:], axis=0)) / np.maximum(scale, 1e-12)
    return float(np.max(du))


def retract_distance(res, contact_rows=None) -> float:
    """The smallest final constraint residual of the contact rows (m): how far the tool ended."""
    F = np.asarray(res.F, dtype=float).reshape(len(res.t), -1)
    return float(np.min(F[-1, _rows(res, contact_rows)]))


def hybrid_errors(res, skip: float = 1.0, contact_rows=None) -> dict:
    """RMS motion error (norm of z1 - z1d) and force error (norm of lam - lamd) in HYBRID after ``skip`` s of it.

    For a run started on the surface (no phases logged, or every step HYBRID) the whole run after ``skip``.
    """
    ph = np.asarray(getattr(res, "phase", np.full(len(res.t), _ID["HYBRID"])))
    idx = np.nonzero(ph == _ID["HYBRID"])[0]
    if not idx.size:
        return {"rms_motion": float("nan"), "rms_force": float("nan")}
    t0 = res.t[idx[0]]
    sel = idx[res.t[idx] >= t0 + skip] if res.t[idx[-1]] > t0 + skip else idx
    e = np.linalg.norm(np.asarray(res.z1)[sel] - np.asarray(res.z1d)[sel], axis=1)
    lam, lamd = _force(res, contact_rows)
    f = np.linalg.norm(lam[sel] - lamd[sel], axis=1)
    return {"rms_motion": float(np.sqrt(np.mean(e ** 2))), "rms_force": float(np.sqrt(np.mean(f ** 2)))}


def cycle_metrics(res, contact_rows=None, u_max=None) -> dict:
    """Every figure of this module for one ``--start free`` run (module docstring), as a dict.

    ``lamd`` is the mean ``|lamd|`` of HYBRID; ``impact_ratio`` the impact peak over it;
    ``t_touch`` the time of the first touch; ``t_established`` the time from it to the contact's
    establishment; ``phases`` the names of the phases in the order they ran.
    """
    k = first_touch(res, contact_rows=contact_rows)
    lamd = _lamd_scale(res, contact_rows)
    peak = impact_peak(res, contact_rows=contact_rows)
    ke = established(res, contact_rows=contact_rows)
    out = {"t_touch": float(res.t[k]) if k is not None else float("nan"), "lamd": lamd, "impact_peak": peak,
           "t_established": float(res.t[ke] - res.t[k]) if ke is not None else float("nan"),
           "impact_ratio": peak / lamd if lamd > 0 else float("nan"),
           "contact_kept": contact_kept(res, contact_rows=contact_rows),
           "settling_time": settling_time(res, contact_rows=contact_rows),
           "bounces": bounces(res, contact_rows=contact_rows),
           "release_torque_step": release_torque_step(res, u_max),
           "retract_distance": retract_distance(res, contact_rows),
           "final_force": float(np.max(_force(res, contact_rows)[0][-1])),
           "phases": [name for name, _, _ in phase_spans(res)]}
    out.update(hybrid_errors(res, contact_rows=contact_rows))
    return out


def torque_limits(pkg) -> np.ndarray:
    """The laws' torque limits of a package's default gains (the gain whose default is the URDF effort limits)."""
    return np.array(getattr(pkg.params(), _LIMIT_GAIN)[:pkg.nq], dtype=float)


def cycle_summary(res, pkg) -> str:
    """Lines printed by ``hybridgen simulate --start free``: the phases and the figures of the cycle."""
    limits = torque_limits(pkg)
    m = cycle_metrics(res, contact_rows=pkg.spec.get("contact_rows"), u_max=limits)
    scale = _LIMIT_GAIN if np.all(limits > 0) else f"the peak |u| (no {_LIMIT_GAIN})"
    spans = ", ".join(f"{name} {t0:.3f}-{t1:.3f} s" for name, t0, t1 in phase_spans(res))
    return "\n".join([
        f"phases: {spans}",
        f"first touch at {m['t_touch']:.3f} s; impact peak {m['impact_peak']:.3g} N = {m['impact_ratio']:.2f} lamd; "
        f"settling time (|lam - lamd| <= 10 % lamd) {m['settling_time']:.3f} s; bounces {m['bounces']}; "
        f"smallest 10 ms force {m['contact_kept']:.2f} lamd",
        f"after RELEASE: largest torque step {100 * m['release_torque_step']:.2g} % of {scale}, final force "
        f"{m['final_force']:.3g} N, tool {1000 * m['retract_distance']:.2f} mm from the surface"])


def parse_phase_overrides(pkg, items) -> dict:
    """``NAME=VALUE`` phase-parameter overrides of ``--phase`` (numbers), checked by the package.

    Raises :class:`hybridgen.errors.ArgumentError` naming the item for a malformed one, an unknown
    name or a value out of range.
    """
    from hybridgen.errors import ArgumentError, UnknownNameError
    known = [f["name"] for f in pkg.spec["phase_params"]]
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in known:
            raise ArgumentError(f"--phase {item!r}: expected NAME=VALUE with NAME one of {', '.join(known)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ArgumentError(f"--phase {item!r}: {name} must be a number, got {value!r}") from None
    try:
        pkg.phase_params(out)
    except UnknownNameError as exc:
        raise ArgumentError(f"--phase: {exc}") from None
    return out
