"""The control-period pass along the desired trajectory against the joint limits (``hybridgen check``).

:func:`check_limits` follows the desired trajectory at the control period (after the
coarse pass of :func:`hybridgen.symbolic.trajectory_check.check_task`): the joint motion
``q(t)``, ``q'(t)``, ``q''(t)`` and the nominal torque (inverse dynamics of the desired
motion and force, :func:`desired_motion`) against the URDF's position (with a margin),
velocity and effort limits; non-finite values and singularities of ``S`` between two
control instants are bracketed.  Failures name the joint, the time and the margin
(:class:`~hybridgen.errors.LimitError`).  Its steps, in order: the references at every
instant (:func:`_sample`), the start (:func:`_check_start`), Newton along the trajectory
(:func:`_follow`), non-finite values (:func:`_check_finite`), the conditioning of ``S``
(:func:`_check_conditioning`) and the joint limits (:func:`_check_joint_limits`); each
records its failures, and the earliest one is reported (:func:`_report`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ConvergenceError, HybridgenError, LimitError, SingularityError
from hybridgen.symbolic import manifold
from hybridgen.symbolic.manifold import (BRACKET_STEPS, COND_LIMIT, LIMIT_MARGIN, NumericTask, initial_state,
                                         limit_box, project, start_configuration)

__all__ = ["check_limits", "desired_motion", "LimitReport", "LimitError", "LIMIT_SAMPLES"]

#: Most samples of the control-period pass of :func:`check_limits` (longer tasks: evenly spaced).
LIMIT_SAMPLES = 200_001


@dataclass
class LimitReport:
    """Result of :func:`check_limits`: the desired joint motion at the control period against the limits.

    ``position_margin[j]`` is the smallest distance of joint j to its position limits (start
    included), ``velocity_ratio[j]`` and ``effort_ratio[j]`` the largest ``|q'| / limit`` and
    ``|u| / limit`` of the nominal motion (0 where the URDF gives no limit).
    """

    task: str
    joints: list
    times: np.ndarray
    q: np.ndarray = field(repr=False)
    qdot: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    position_margin: np.ndarray
    velocity_ratio: np.ndarray
    effort_ratio: np.ndarray
    cond_S: float
    ok: bool
    message: str
    q0: np.ndarray | None = None
    #: the error class of the failure (None when ``ok``)
    error: type | None = field(repr=False, default=None)

    def lines(self) -> list:
        """Summary lines (worst joint of each limit)."""
        out = [f"  control-period pass: {len(self.times)} instants, cond S max {self.cond_S:.3e}"]
        if len(self.joints):
            j = int(np.argmin(self.position_margin))
            out.append(f"  position  smallest margin {self.position_margin[j]:.4g} ({self.joints[j]})"
                       if np.isfinite(self.position_margin[j]) else "  position  no finite limits")
            j = int(np.argmax(self.velocity_ratio))
            out.append(f"  velocity  largest |qdot| / limit {self.velocity_ratio[j]:.3f} ({self.joints[j]})"
                       if self.velocity_ratio[j] > 0 else "  velocity  no limits")
            j = int(np.argmax(self.effort_ratio))
            out.append(f"  effort    largest |u| / limit {self.effort_ratio[j]:.3f} ({self.joints[j]}, nominal "
                       f"inverse dynamics of the desired motion and force)" if self.effort_ratio[j] > 0
                       else "  effort    no limits")
        return out


def check_limits(task, *, nt: NumericTask | None = None, duration: float | None = None,
                 margin: float = LIMIT_MARGIN, cond_limit: float = COND_LIMIT, samples: int | None = None,
                 raise_on_fail: bool = True) -> LimitReport:
    """Follow the desired trajectory at the control period against the joint limits of the URDF.

    At every control instant ``t_k = k dt`` (at most :data:`LIMIT_SAMPLES`, or ``samples``)
    the configuration on ``s(q) = [z1d(t); 0]`` is found by Newton from the extrapolation
    of the two previous instants; then, batched over the instants, ``q' = S^-1 [z1d'; 0]``,
    ``q'' = S^-1 ([z1d''; 0] - [S1dot q'; Jdot q'])`` and the nominal torque
    ``u = D q'' + c - J^T lamd`` (one Newton-Euler pass, the desired force).  Refused, at
    the earliest time:

    * the start ``q0`` (with ``initial.z1_offset``) or ``q(t)`` closer than ``margin`` to a
      position limit; ``|q'|`` above a velocity limit; ``|u|`` above an effort limit
      (crossing times interpolated between the two instants around it);
    * a non-finite ``S``, ``q'`` or ``u`` (the first non-finite time is bisected between
      the last finite instant and the first non-finite one);
    * ``S`` singular: ``cond S > cond_limit`` at an instant, a sign change of ``det S``
      between two instants (bisected), or a local minimum of the reciprocal condition
      between instants below ``1 / cond_limit`` (golden-section search around every local
      minimum that comes within a factor 1000 of it).

    Raises
    ------
    LimitError, SingularityError, ConvergenceError
        Unless ``raise_on_fail=False`` (then the report says what failed).
    """
    nt = nt or NumericTask(task)
    p = _sample(task, nt, duration, samples, margin, cond_limit)
    start = _check_start(p)
    if start is None:
        return _report(p, None, None, None, np.inf, None, raise_on_fail)
    q_start, q0 = start
    Q, S = _follow(p, q_start)
    if not len(Q):
        return _report(p, Q, None, None, np.inf, q0, raise_on_fail)
    k = len(Q)
    times = p.times[:k]
    Qd, _, U = desired_motion(nt, Q, S, (p.Zd[:k], p.Zdd[:k], p.L[:k]))
    finite = _check_finite(p, times, Q, S, Qd, U)
    condS = _check_conditioning(p, times, Q, S, finite)
    _check_joint_limits(p, times, Q, Qd, U, finite)
    return _report(p, Q, Qd, U, condS, q0, raise_on_fail)


def _unit(robot, k: int, kind: str) -> str:
    prismatic = robot.joints[k].kind == "prismatic"
    return {"pos": "m" if prismatic else "rad", "vel": "m/s" if prismatic else "rad/s",
            "eff": "N" if prismatic else "N m"}[kind]


def _cross_time(t0: float, t1: float, v0: float, v1: float, level: float) -> float:
    """Time where the linear interpolation of ``v`` between two samples crosses ``level``."""
    if not (np.isfinite(v0) and np.isfinite(v1)) or v1 == v0:
        return t1
    return float(t0 + (t1 - t0) * np.clip((level - v0) / (v1 - v0), 0.0, 1.0))


def desired_motion(nt: NumericTask, Q, S, Z):
    """Desired ``q'``, ``q''`` and the nominal torque along configurations on the manifold (batched).

    ``q' = S^-1 [z1d'; 0]``, ``q'' = S^-1 ([z1d''; 0] - [S1dot q'; Jdot q'])`` and
    ``u = D q'' + c - J^T lamd`` (one Newton-Euler pass, the desired force).

    Parameters
    ----------
    nt : NumericTask
        The task.
    Q : numpy.ndarray
        Configurations on the manifold, (N, n).
    S : numpy.ndarray
        ``S`` at each of them, (N, n, n).
    Z : tuple of numpy.ndarray
        ``(z1d', z1d'', lamd)`` at the same instants, (N, nz), (N, nz), (N, m).

    Returns
    -------
    Qd, Qdd, U : numpy.ndarray
        ``q'``, ``q''`` and ``u``, (N, n) each; NaN rows where ``S`` or an input is not finite.
    """
    task = nt.task
    n, nz, N = task.n, task.nz, Q.shape[0]
    drift, torque = nt.trajectory_functions()
    Zd, Zdd, L = Z
    with np.errstate(all="ignore"):
        rhs = np.concatenate([Zd, np.zeros((N, task.m))], axis=1)
        ok = np.all(np.isfinite(S), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
        Sg = np.where(ok[:, None, None], S, np.eye(n))
        try:
            Qd = np.linalg.solve(Sg, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            Qd = np.array([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(Sg, rhs)])
        Qd[~ok] = np.nan
        D = np.array(drift.map(N)(Q.T, np.nan_to_num(Qd).T)).T.reshape(N, n)
        rhs2 = np.concatenate([Zdd - D[:, :nz], -D[:, nz:]], axis=1)
        try:
            Qdd = np.linalg.solve(Sg, np.nan_to_num(rhs2)[..., None])[..., 0]
        except np.linalg.LinAlgError:
            Qdd = np.array([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(Sg, np.nan_to_num(rhs2))])
        Qdd[~ok | ~np.all(np.isfinite(rhs2), axis=1)] = np.nan
        U = np.array(torque.map(N)(Q.T, np.nan_to_num(Qd).T, np.nan_to_num(Qdd).T, L.T)).T.reshape(N, n)
        U[~np.all(np.isfinite(Qd), axis=1) | ~np.all(np.isfinite(Qdd), axis=1)] = np.nan
    return Qd, Qdd, U


def _at(nt: NumericTask, t: float, guess):
    """Projected ``q``, ``S``, ``q'``, ``u`` at one instant (used by the bracketing)."""
    z, zd, zdd, lam, _ = nt.references(t)
    q = project(nt, z, guess)
    S = np.array(nt.S(q))
    Qd, _, U = desired_motion(nt, q[None], S[None], (zd[None], zdd[None], lam[None]))
    return q, S, Qd[0], U[0]


def _rcond(S) -> float:
    if not np.all(np.isfinite(S)):
        return 0.0
    sv = np.linalg.svd(S, compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


class _Failure(NamedTuple):
    time: float
    error: type
    message: str


@dataclass
class _Pass:
    """What the steps of :func:`check_limits` share: the task, its instants and references, the limits, the
    failures found so far."""

    task: object
    nt: NumericTask
    margin: float
    cond_limit: float
    times: np.ndarray
    Z: np.ndarray
    Zd: np.ndarray
    Zdd: np.ndarray
    L: np.ndarray
    fails: list = field(default_factory=list)

    @property
    def robot(self):
        return self.task.robot

    @property
    def names(self):
        return self.task.robot.joint_names

    def fail(self, time: float, error: type, message: str) -> None:
        self.fails.append(_Failure(float(time), error, message))


def _sample(task, nt: NumericTask, duration, samples, margin: float, cond_limit: float) -> _Pass:
    """Step 1: the control instants (at most :data:`LIMIT_SAMPLES`) and the references at each of them."""
    s = task.settings
    T = s.duration if duration is None else float(duration)
    N = max(2, samples or min(int(round(T / s.period)) + 1, LIMIT_SAMPLES))
    times = np.linspace(0.0, T, N)
    t_ = ca.SX.sym("t")
    refs = ca.Function("refs_all", [t_], list(task.references(t_)))
    with np.errstate(all="ignore"):
        Z, Zd, Zdd, L, _ = (np.array(v, dtype=float).T for v in refs.map(N)(ca.DM(times).T))
    return _Pass(task, nt, margin, cond_limit, times, Z, Zd, Zdd, L)


def _check_start(p: _Pass):
    """Step 2: the start configuration and the initial state (with the initial motion error) inside the
    position limits shrunk by the margin.  Returns ``(q_start, q0)``, or None when there is no start."""
    nt, robot, names, margin = p.nt, p.robot, p.names, p.margin
    try:
        q_start = start_configuration(nt)
        q0, _ = initial_state(nt)
    except (SingularityError, ConvergenceError, ConstraintError) as exc:
        p.fail(0.0, type(exc), f"the start configuration: {exc}")
        return None
    lo, hi = robot.position_limits()
    lo_m, hi_m, _, _ = limit_box(robot, margin)
    for what, qq in (("the start configuration q0", q0), ("the configuration at z1d(0)", q_start)):
        bad = [k for k in range(p.task.n) if not lo_m[k] - 1e-12 <= qq[k] <= hi_m[k] + 1e-12]
        if bad:
            parts = [f"joint {names[k]!r} at {qq[k]:.4g} {_unit(robot, k, 'pos')} (limits [{lo[k]:.4g}, "
                     f"{hi[k]:.4g}], margin {margin:g})" for k in bad]
            p.fail(0.0, LimitError, f"{what} = {np.round(qq, 4).tolist()} violates the position limits of "
                   f"{'; '.join(parts)} at t = 0 s; give initial.q_guess near an admissible configuration "
                   f"or set initial.ik = \"limits\"")
            break
    return q_start, q0


def _follow(p: _Pass, q_start):
    """Step 3: the configuration on ``s(q) = [z1d(t_k); 0]`` at every instant, by Newton from the
    extrapolation of the two previous instants (a full projection when that fails).  Returns ``(Q, S)``,
    cut at the first instant where no configuration is found."""
    task, nt, times = p.task, p.nt, p.times
    N, n, m = times.size, task.n, task.m
    sS = nt.residual_and_jacobian()
    Q = np.empty((N, n))
    S = np.empty((N, n, n))
    q = q_start
    stop = N
    for k in range(N):
        target = np.concatenate([p.Z[k], np.zeros(m)])
        guess = q if k < 2 else 2.0 * Q[k - 1] - Q[k - 2]
        tol = 1e-12 * max(1.0, float(np.linalg.norm(target)))
        qq, done = guess.copy(), False
        for _ in range(8):
            r, Sk = (np.array(v) for v in sS(qq))
            r = nt.residual(r, target)
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(Sk))):
                break
            if np.linalg.norm(r) < tol:
                done = True
                break
            try:
                qq = qq - np.linalg.solve(Sk, r)
            except np.linalg.LinAlgError:
                break
        if not done:
            try:
                qq = project(nt, p.Z[k], q)
                Sk = np.array(nt.S(qq))
            except (SingularityError, ConvergenceError, ConstraintError) as exc:
                tk = float(times[k])
                where = f"between t = {times[k - 1]:.6g} s and t = {tk:.6g} s" if k else f"at t = {tk:.6g} s"
                p.fail(tk, type(exc), f"{where} on the desired trajectory (control period "
                       f"{task.settings.period:g} s): {str(exc).replace(f'task {task.name!r}: ', '', 1)}")
                stop = k
                break
        Q[k], S[k], q = qq, Sk, qq
    return Q[:stop], S[:stop]


def _check_finite(p: _Pass, times, Q, S, Qd, U) -> np.ndarray:
    """Step 4: ``S``, ``q'`` and ``u`` finite; the first non-finite time is bisected between the last finite
    instant and the first non-finite one.  Returns the mask of finite instants."""
    finite = np.all(np.isfinite(S), axis=(1, 2)) & np.all(np.isfinite(Qd), axis=1) & np.all(np.isfinite(U), axis=1)
    if finite.all():
        return finite
    k = int(np.argmin(finite))
    t0, t1, qg = (float(times[k - 1]), float(times[k]), Q[k - 1]) if k else (0.0, 0.0, Q[0])
    for _ in range(BRACKET_STEPS if k else 0):
        tm = 0.5 * (t0 + t1)
        try:
            qm, Sm, qdm, um = _at(p.nt, tm, qg)
            good = np.all(np.isfinite(Sm)) and np.all(np.isfinite(qdm)) and np.all(np.isfinite(um))
        except HybridgenError:
            good, qm = False, qg
        t0, t1, qg = (tm, t1, qm) if good else (t0, tm, qg)
    what = "S = [S1; J]" if not np.all(np.isfinite(S[k])) else \
        "the joint velocity S^-1 [z1d'; 0]" if not np.all(np.isfinite(Qd[k])) else "the nominal torque"
    p.fail(t1, SingularityError, f"{what} is not finite near t = {t1:.6g} s (first non-finite control "
           f"instant t = {times[k]:.6g} s) at q = {np.round(Q[k], 4).tolist()}: a constraint, "
           f"coordinate or reference is not differentiable there, or S is singular")
    return finite


def _check_conditioning(p: _Pass, times, Q, S, finite) -> float:
    """Step 5: ``S`` well conditioned at the instants, no sign change of ``det S`` between two of them
    (bisected) and no local minimum of the reciprocal condition below ``1 / cond_limit`` between them
    (golden-section search around every local minimum within a factor 1000 of it).  Returns the largest
    condition number at the instants."""
    nt, cond_limit = p.nt, p.cond_limit
    with np.errstate(all="ignore"):
        Sf = np.where(np.isfinite(S), S, 0.0)
        sv = np.linalg.svd(Sf, compute_uv=False)
        rc = np.where(finite, sv[:, -1] / np.maximum(sv[:, 0], 1e-300), 0.0)
        det = np.sign(np.linalg.det(Sf)) * finite
    condS = float(1.0 / max(np.min(rc[finite]), 1e-300)) if finite.any() else np.inf
    bad = np.flatnonzero(finite & (rc < 1.0 / cond_limit))
    if bad.size:
        k = int(bad[0])
        p.fail(times[k], SingularityError, f"S = [S1; J] is singular at t = {times[k]:.6g} s (cond "
               f"{1 / max(rc[k], 1e-300):.3e} > {cond_limit:.0e}) at q = {np.round(Q[k], 4).tolist()} "
               f"(control-period pass): bad choice of s1 or a workspace singularity")
    flips = np.flatnonzero((det[1:] * det[:-1]) < 0)
    if flips.size:
        k = int(flips[0]) + 1
        t_star, q_star = manifold.bracket_sign_change(nt, float(times[k - 1]), float(times[k]), Q[k - 1], det[k - 1])
        p.fail(t_star, SingularityError, f"S = [S1; J] is singular between the control instants t = "
               f"{times[k - 1]:.6g} s and t = {times[k]:.6g} s: det S changes sign, near t = {t_star:.6g} s "
               f"at q = {np.round(q_star, 4).tolist()} (bad choice of s1 or a workspace singularity)")
    if rc.size >= 3:
        inner = np.flatnonzero((rc[1:-1] <= rc[:-2]) & (rc[1:-1] <= rc[2:]) & finite[1:-1] &
                               (rc[1:-1] < 1e3 / cond_limit)) + 1
        for k in inner[:20]:
            best = _rcond_minimum(nt, float(times[k - 1]), float(times[k + 1]), (float(rc[k]), float(times[k]), Q[k]))
            if best[0] < 1.0 / cond_limit:
                p.fail(best[1], SingularityError, f"S = [S1; J] is singular between the control instants "
                       f"t = {times[k - 1]:.6g} s and t = {times[k + 1]:.6g} s: its condition number "
                       f"peaks at {1 / max(best[0], 1e-300):.3e} > {cond_limit:.0e} near t = {best[1]:.6g} s "
                       f"at q = {np.round(best[2], 4).tolist()} (a singularity the samples straddle)")
                break
    return condS


def _rcond_minimum(nt: NumericTask, a: float, b: float, best):
    """Golden-section search of ``[a, b]`` for the smallest reciprocal condition of ``S`` on the trajectory;
    ``best = (rcond, t, q)`` at the local minimum between the two instants.  Returns the smallest found."""
    qg = best[2]
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    for _ in range(40):
        c, d = b - g * (b - a), a + g * (b - a)
        try:
            qc, Sc = _at(nt, c, qg)[:2]
            qd_, Sd = _at(nt, d, qg)[:2]
        except HybridgenError:
            break
        rcc, rcd = _rcond(Sc), _rcond(Sd)
        best = min(best, (rcc, c, qc), (rcd, d, qd_), key=lambda x: x[0])
        if rcc < rcd:
            b = d
        else:
            a = c
        if b - a < 1e-12:
            break
    return best


def _check_joint_limits(p: _Pass, times, Q, Qd, U, finite) -> None:
    """Step 6: the position (with the margin), velocity and effort limits at the finite instants; the
    crossing time of the first violation is interpolated between the two instants around it."""
    robot, names, margin = p.robot, p.names, p.margin
    lo, hi = robot.position_limits()
    vmax, umax = robot.velocity_limits(), robot.effort_limits()
    lo_m, hi_m, _, _ = limit_box(robot, margin)

    def first(mask, kind, values, limit_lo, limit_hi, what):
        if not mask.any():
            return
        k, j = np.argwhere(mask)[np.argmin(np.argwhere(mask)[:, 0])]
        v = float(values[k, j])
        level = limit_hi[j] if v > limit_hi[j] else limit_lo[j]
        tc = _cross_time(float(times[k - 1]), float(times[k]), float(values[k - 1, j]), v, level) if k else 0.0
        unit = _unit(robot, j, kind)
        if kind == "pos":
            detail = (f"q = {v:.4g} {unit} at t = {times[k]:.6g} s, limits [{lo[j]:.4g}, {hi[j]:.4g}] {unit} with a "
                      f"margin of {margin:g} {unit} (beyond it by {abs(v - level):.3g} {unit})")
        else:
            detail = (f"|{what}| = {abs(v):.4g} {unit} at t = {times[k]:.6g} s, limit {limit_hi[j]:.4g} {unit} "
                      f"(exceeded by {abs(v) - limit_hi[j]:.3g} {unit}, margin {limit_hi[j] - abs(v):.3g} {unit})")
        label = {"pos": "position", "vel": "velocity", "eff": "effort"}[kind]
        p.fail(tc, LimitError, f"joint {names[j]!r} leaves its {label} limit near t = {tc:.6g} s "
               f"(between control instants): {detail}" if k else
               f"joint {names[j]!r} violates its {label} limit at t = 0 s: {detail}")

    with np.errstate(invalid="ignore"):
        first(finite[:, None] & ((Q < lo_m[None] - 1e-12) | (Q > hi_m[None] + 1e-12)), "pos", Q, lo_m, hi_m, "q")
        first(finite[:, None] & (np.abs(Qd) > vmax[None] * (1 + 1e-12)), "vel", Qd, -vmax, vmax, "qdot")
        first(finite[:, None] & (np.abs(U) > umax[None] * (1 + 1e-12)), "eff", U, -umax, umax,
              "u (nominal torque of the desired motion and force)")


def _report(p: _Pass, Q, Qd, U, condS: float, q0, raise_on_fail: bool) -> LimitReport:
    """Step 7: the :class:`LimitReport` (margins and ratios of the instants followed); the earliest failure,
    raised when ``raise_on_fail``."""
    task, robot, n = p.task, p.robot, p.task.n
    lo, hi = robot.position_limits()
    vmax, umax = robot.velocity_limits(), robot.effort_limits()
    pm = np.full(n, np.inf)
    if Q is not None and len(Q):
        allq = Q if q0 is None else np.vstack([Q, q0])
        with np.errstate(invalid="ignore"):
            pm = np.nanmin(np.minimum(allq - lo, hi - allq), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        vr = np.nanmax(np.abs(Qd) / vmax, axis=0) if Qd is not None and len(Qd) else np.zeros(n)
        er = np.nanmax(np.abs(U) / umax, axis=0) if U is not None and len(U) else np.zeros(n)
    if p.fails:
        _, err, msg = min(p.fails, key=lambda f: f.time)
        ok = False
    else:
        err, msg, ok = None, (f"J full rank, S well conditioned and the joint limits kept (position margin "
                              f"{p.margin:g}, velocity, effort) along the whole desired trajectory at the "
                              f"control period"), True
    rep = LimitReport(task.name, p.names, p.times[:0 if Q is None else len(Q)], Q, Qd, U, pm, vr, er, condS, ok,
                      msg, q0, err)
    if not ok and raise_on_fail:
        raise err(f"task {task.name!r}: {msg}")
    return rep
