"""Consistent initial states and singularity checks along the desired trajectory.

* :func:`project` solves ``s(q) = [z1_target; 0]`` by damped Newton on ``S = ds/dq``.
* :func:`initial_state` gives ``q0`` on the manifold and the trajectory (plus an
  optional initial motion error) and ``q0' = Q1 m^-1 z1d'(0)``.
* :func:`check_task` samples the desired trajectory and reports rank and condition
  numbers of ``J``, ``A`` and ``S`` (``hybridgen check TASK``); between two samples it
  brackets a sign change of ``det S`` (a singularity the samples straddle).
* :func:`check_references` evaluates every reference and its derivatives at the control
  period over the whole duration (at most :data:`REFERENCE_SAMPLES` points) and refuses
  non-finite values, naming the key (``reference.lamd[0]``) and the time.
* :func:`check_limits` follows the desired trajectory at the control period (after the
  coarse pass of :func:`check_task`): the joint motion ``q(t)``, ``q'(t)``, ``q''(t)`` and
  the nominal torque (inverse dynamics of the desired motion and force) against the URDF's
  position (with a margin), velocity and effort limits; non-finite values and
  singularities of ``S`` between two control instants are bracketed.  Failures name the
  joint, the time and the margin (:class:`LimitError`).
* :func:`start_configuration` finds the start configuration without a hand-found guess:
  a limit-aware damped-least-squares inverse kinematics from several seeds, preferring the
  solution nearest ``initial.q_guess`` (or the middle of the joint ranges).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ConvergenceError, HybridgenError, SingularityError, TaskError
from hybridgen.symbolic import exact

__all__ = ["NumericTask", "project", "initial_state", "check_task", "check_references", "check_limits",
           "start_configuration", "ik", "CheckReport", "LimitReport", "LimitError", "REFERENCE_SAMPLES",
           "LIMIT_MARGIN"]

COND_LIMIT = 1e7  # consistent with the generated code's default RCOND_MIN of 1e-7
#: Most reference evaluations of :func:`check_references` (the control period, or finer than it
#: never; coarser only when duration / period exceeds it).
REFERENCE_SAMPLES = 200_001
#: Bisection steps locating a sign change of det S between two samples of :func:`check_task`.
BRACKET_STEPS = 30
#: Margin kept from the URDF joint position limits by the desired trajectory and the start (rad or m).
LIMIT_MARGIN = 0.02
#: Most samples of the control-period pass of :func:`check_limits` (longer tasks: evenly spaced).
LIMIT_SAMPLES = 200_001


class LimitError(HybridgenError, ValueError):
    """The start or the desired trajectory violates a joint position, velocity or effort limit."""


def check_references(task, *, samples: int | None = None, duration: float | None = None) -> None:
    """Refuse references (z1d, lamd) or derivatives that are not finite at some control instant.

    The references are evaluated at ``t = k * period`` for ``k = 0 .. duration / period``
    (evenly spaced, at most :data:`REFERENCE_SAMPLES` points).  CasADi computes in real
    arithmetic, so a complex value (``sqrt`` of a negative number, ``log`` of one) is a NaN.

    Raises
    ------
    TaskError
        ``reference.z1d[k]`` or ``reference.lamd[k]``, with the first time and the value.
    """
    s = task.settings
    T = s.duration if duration is None else float(duration)
    count = samples or min(int(round(T / s.period)) + 1, REFERENCE_SAMPLES)
    times = np.linspace(0.0, T, max(count, 2))
    t = ca.SX.sym("t")
    z, zd, zdd, lam, lamd = task.references(t)
    f = ca.Function("refs", [t], [ca.vertcat(z, zd, zdd), ca.vertcat(lam, lamd)])
    with np.errstate(all="ignore"):
        Z, L = (np.array(v, dtype=float) for v in f.map(times.size)(ca.DM(times).T))
    for key, values, count_ in (("z1d", Z, len(task.z1d)), ("lamd", L, len(task.lamd))):
        bad = ~np.isfinite(values)
        if not bad.any():
            continue
        row, col = np.argwhere(bad)[np.argmin(np.argwhere(bad)[:, 1])]
        k, order = row % count_, row // count_
        what = ["value", "first derivative", "second derivative"][order] if key == "z1d" else \
            ["value", "derivative"][order]
        raise TaskError(f"the reference {getattr(task, key)[k]!r} is not finite at t = {times[col]:.6g} s (its {what} "
                        f"is {values[row, col]}); a reference and its derivatives must be finite and real at every "
                        f"control instant in [0, {T:g}] s", f"reference.{key}[{k}]")


class NumericTask:
    """Numeric CasADi functions of a task (``s``, ``S``, ``J``, ``A``, references, ``Q1``)."""

    def __init__(self, task, model=None):
        from hybridgen.symbolic.projection import TaskModel
        self.task = task
        self.model = model or TaskModel(task)
        M = self.model
        q = M.q
        self.s = ca.Function("s", [q], [ca.vertcat(M.s1, M.F)])
        self.S = ca.Function("S", [q], [M.S])
        self.J = ca.Function("J", [q], [M.J])
        self.A = ca.Function("A", [q], [M.A])
        self.Q1 = ca.Function("Q1", [q], [M.Q1])
        t = ca.SX.sym("t")
        self.refs = ca.Function("refs", [t], list(task.references(t)))
        self._traj = None

    def trajectory_functions(self):
        """``(drift, torque)``: ``[S1dot q'; Jdot q'](q, q')`` and ``u = D q'' + c - J^T lam`` (q, q', q'', lam)."""
        if self._traj is None:
            M = self.model
            qdd, lam = ca.SX.sym("qdd", M.n), ca.SX.sym("lam", M.m)
            self._traj = (ca.Function("drift", [M.q, M.qdot], [ca.vertcat(M.S1dot_qdot, M.Jdot_qdot)]),
                          ca.Function("torque", [M.q, M.qdot, qdd, lam], [M.torque(qdd, lam)]))
        return self._traj

    def references(self, t: float):
        """``[z1d, z1d', z1d'', lamd, lamd']`` at time ``t`` as flat arrays."""
        return [np.array(v, dtype=float).reshape(-1) for v in self.refs(t)]


def project(nt: NumericTask, target_z1, q_guess, *, tol: float = 1e-12, max_iter: int = 60) -> np.ndarray:
    """Newton projection of ``q_guess`` onto ``s(q) = [target_z1; 0]``.

    Raises
    ------
    ConvergenceError
        When the residual does not fall below ``tol`` (message and ``.residual`` give it).
    SingularityError
        When ``S`` is singular at an iterate.
    """
    task = nt.task
    target = np.concatenate([np.asarray(target_z1, dtype=float).reshape(-1), np.zeros(task.m)])
    q = np.asarray(q_guess, dtype=float).reshape(-1).copy()

    def resid(qq):
        r = np.array(nt.s(qq)).reshape(-1) - target
        return r, exact.norm(r)

    r, nr = resid(q)
    for _ in range(max_iter):
        if nr < tol * max(1.0, exact.norm(target)):
            return q
        S = np.array(nt.S(q))
        if not np.all(np.isfinite(S)) or np.linalg.cond(S) > 1e14:
            J = np.array(nt.J(q))
            sJ = np.linalg.svd(J, compute_uv=False) if np.all(np.isfinite(J)) else np.zeros(1)
            if sJ.size < task.m or sJ[-1] <= 1e-12 * max(sJ[0], 1e-300):
                raise ConstraintError(f"task {task.name!r}: the constraint Jacobian J is rank-deficient at q = "
                                      f"{np.round(q, 4).tolist()} (rank {int(np.sum(sJ > 1e-12 * sJ[0]))} < m = "
                                      f"{task.m}): the constraint equations are dependent; remove the "
                                      f"redundant ones")
            raise SingularityError(f"task {task.name!r}: S = [S1; J] is singular at q = "
                                   f"{np.round(q, 4).tolist()} during the Newton projection; "
                                   f"choose another initial.q_guess or other coordinates s1")
        dq = exact.solve(S, r)
        step = 1.0
        while step > 1e-4:
            qn = q - step * dq
            rn, nrn = resid(qn)
            if nrn < nr:
                break
            step *= 0.5
        else:
            break
        q, r, nr = qn, rn, nrn
    if nr < tol * max(1.0, exact.norm(target)) * 1e3:
        return q
    raise ConvergenceError(f"task {task.name!r}: Newton projection onto s(q) = [z1; 0] did not converge "
                           f"(residual {nr:.3e} after {max_iter} iterations, from q_guess = "
                           f"{np.round(np.asarray(q_guess, dtype=float), 4).tolist()}); the target may be "
                           f"out of reach: change initial.q_guess or the reference", residual=nr)


def initial_state(nt: NumericTask, *, offset=None, q_guess=None, t0: float = 0.0):
    """Consistent ``(q0, qdot0)``: on the manifold, at ``z1d(t0) + offset``, with ``q0' = Q1 z1d'(t0)``.

    Without ``q_guess`` the projection starts from :func:`start_configuration` (the task's
    ``initial.q_guess``, or the limit-aware inverse kinematics when there is none or
    ``initial.ik = "limits"``).  The offset defaults to ``initial.z1_offset``, or to
    ``initial.z1 - z1d(0)`` when the task gives its start pose in task coordinates.
    """
    task = nt.task
    z1d, z1d_dot = nt.references(t0)[:2]
    off = start_offset(nt) if offset is None else np.asarray(offset, dtype=float)
    if q_guess is None:
        guess = start_configuration(nt) if t0 == 0.0 else task.q_guess
    else:
        guess = q_guess
    q0 = project(nt, z1d + off, guess)
    qdot0 = exact.matmul(np.array(nt.Q1(q0)), z1d_dot)  # m = S1 Q1 = I for this choice of Q1
    return q0, qdot0


def start_offset(nt: NumericTask) -> np.ndarray:
    """Initial motion error ``z1(0) - z1d(0)``: ``initial.z1 - z1d(0)`` or ``initial.z1_offset``."""
    task = nt.task
    z1 = getattr(task.spec, "z1_start", None) if task.spec is not None else None
    if z1 is not None:
        return np.asarray(z1, dtype=float) - nt.references(0.0)[0]
    return np.asarray(task.z1_offset, dtype=float)


# --------------------------------------------------------------------------- start without guessing
def _limit_box(robot, margin: float = 0.0):
    """Position limits shrunk by ``margin`` (never past the middle) and the range scale of each joint."""
    lo, hi = robot.position_limits()
    finite = np.isfinite(lo) & np.isfinite(hi)
    width = np.where(finite, np.where(finite, hi, 0.0) - np.where(finite, lo, 0.0), np.inf)
    mid = np.where(finite, np.where(finite, lo, 0.0) + 0.5 * np.where(finite, width, 0.0), 0.0)
    m = np.minimum(margin, 0.5 * width)
    scale = np.where(finite, width, 2.0 * np.pi)
    return lo + m, hi - m, mid, scale


def ik(nt: NumericTask, target_z1, *, prefer=None, margin: float = LIMIT_MARGIN, seeds: int = 24, seed: int = 0,
       max_iter: int = 200, tol: float = 1e-10) -> np.ndarray:
    """Limit-aware inverse kinematics: ``q`` with ``s(q) = [target_z1; 0]`` inside the joint limits.

    Damped least squares (Levenberg-Marquardt on ``S = ds/dq``) with the iterate clamped to
    the position limits shrunk by ``margin``, from ``prefer`` (or the middle of the joint
    ranges), the middle of the ranges and ``seeds`` random configurations inside the limits
    (reproducible: ``seed``).  Of the solutions found it returns the nearest to ``prefer``
    (or to the middle of the ranges), distances being measured in units of each joint's range.

    Raises
    ------
    ConvergenceError
        When no seed reaches the target inside the limits (the target is out of reach, or
        only reachable outside them).
    """
    task = nt.task
    robot = task.robot
    lo, hi, mid, scale = _limit_box(robot, margin)
    target = np.concatenate([np.asarray(target_z1, dtype=float).reshape(-1), np.zeros(task.m)])
    goal = mid if prefer is None else np.clip(np.asarray(prefer, dtype=float).reshape(-1), lo, hi)
    rng = np.random.default_rng(seed)
    starts = [goal, mid] + [np.clip(robot.random_q(rng), lo, hi) for _ in range(seeds)]
    tol_abs = tol * max(1.0, exact.norm(target))
    found, best_res = [], np.inf
    for q in starts:
        q = np.array(q, dtype=float)
        mu = 1e-2
        for _ in range(max_iter):
            r = np.array(nt.s(q)).reshape(-1) - target
            nr = exact.norm(r)
            if not np.isfinite(nr):
                break
            if nr < tol_abs:
                break
            S = np.array(nt.S(q))
            if not np.all(np.isfinite(S)):
                break
            while mu < 1e8:
                dq = exact.gram_solve(S, r, mu)
                qn = np.clip(q - dq, lo, hi)
                rn = exact.norm(np.array(nt.s(qn)).reshape(-1) - target)
                if rn < nr:
                    q, mu = qn, max(mu / 5.0, 1e-12)
                    break
                mu *= 4.0
            else:
                break
        best_res = min(best_res, nr)
        if nr < tol_abs * 1e3:
            try:
                q = project(nt, target[:task.nz], q)
            except HybridgenError:
                continue
            if np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9) and \
                    not any(np.max(np.abs((q - f) / scale)) < 1e-6 for f in found):
                found.append(q)
                if len(found) >= 6:
                    break
    if not found:
        raise ConvergenceError(f"task {task.name!r}: the inverse kinematics found no configuration with s(q) = "
                               f"{np.round(target, 4).tolist()} inside the joint limits (margin {margin:g}) from "
                               f"{len(starts)} starts (smallest residual {best_res:.3e}); the start pose may be out "
                               f"of reach: change the reference at t = 0, initial.z1 or initial.q_guess",
                               residual=best_res)
    return min(found, key=lambda f: float(np.sum(((f - goal) / scale) ** 2)))


def _within(robot, q, margin: float) -> bool:
    lo, hi, _, _ = _limit_box(robot, margin)
    return bool(np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12))


def start_configuration(nt: NumericTask) -> np.ndarray:
    """The configuration on ``s(q) = [z1d(0); 0]`` every projection of the task starts from (cached).

    ``initial.ik`` decides: ``"newton"`` projects ``initial.q_guess`` (the behaviour of a
    hand-found guess); ``"limits"`` runs :func:`ik`, preferring the solution nearest
    ``initial.q_guess`` or, without one, the middle of the joint ranges; ``"auto"`` (the
    default) projects a given ``q_guess`` and falls back to :func:`ik` when the result
    violates the joint limits, and runs :func:`ik` when there is no ``q_guess``.
    """
    cached = getattr(nt, "_start", None)
    if cached is not None:
        return cached.copy()
    task = nt.task
    spec = task.spec
    mode = getattr(spec, "ik", "auto") if spec is not None else "auto"
    given = spec is None or spec.q_guess is not None
    z1d0 = nt.references(0.0)[0]
    if mode == "newton" or (mode == "auto" and given):
        q = project(nt, z1d0, task.q_guess)
        if mode == "auto" and not _within(task.robot, q, LIMIT_MARGIN):
            try:
                q = ik(nt, z1d0, prefer=task.q_guess)
            except ConvergenceError:
                pass  # keep the projection: check_limits names the violated limit
    else:
        q = ik(nt, z1d0, prefer=task.q_guess if given else None)
    nt._start = q
    return q.copy()


@dataclass
class CheckReport:
    """Result of :func:`check_task`: per-sample conditioning along the desired trajectory."""

    task: str
    times: np.ndarray
    cond_J: np.ndarray
    cond_A: np.ndarray
    cond_S: np.ndarray
    rank_J: np.ndarray
    rank_S: np.ndarray
    ok: bool
    message: str
    q: np.ndarray = field(repr=False, default=None)
    limits: "LimitReport | None" = field(repr=False, default=None)

    def summary(self) -> str:
        """The report as text: rank and conditioning of J, A, S along the trajectory, and the verdict."""
        if not len(self.rank_J):
            return f"task {self.task}: FAIL: {self.message}"
        lines = [f"task {self.task}: {len(self.times)} samples over [{self.times[0]:g}, {self.times[-1]:g}] s",
                 f"  rank J  min {int(self.rank_J.min())}   cond J  max {self.cond_J.max():.3e}",
                 f"  cond A  max {self.cond_A.max():.3e}",
                 f"  rank S  min {int(self.rank_S.min())}   cond S  max {self.cond_S.max():.3e}"]
        if self.limits is not None and len(self.limits.times):
            lines += self.limits.lines()
        lines.append(f"  {'OK' if self.ok else 'FAIL'}: {self.message}")
        return "\n".join(lines)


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


def check_task(task, *, samples: int = 101, duration: float | None = None, cond_limit: float = COND_LIMIT,
               nt: NumericTask | None = None, raise_on_fail: bool = True, limits: bool = False,
               margin: float = LIMIT_MARGIN) -> CheckReport:
    """Sample the desired trajectory; fail on rank deficiency, ill conditioning or a violated limit.

    A coarse pass over ``samples`` evenly spaced instants reports rank and conditioning; then
    (``limits=True``, as ``hybridgen check`` does) :func:`check_limits` follows the trajectory at the control period:
    joint position (with ``margin``), velocity and effort limits, the start configuration,
    non-finite values and singularities between two control instants.

    Raises
    ------
    TaskError
        A reference is not finite at some control instant (:func:`check_references`).
    ConstraintError
        ``J`` loses rank (the constraint equations are dependent).
    SingularityError
        ``S`` is singular or ill-conditioned (s1 is a bad choice, or a workspace singularity).
    ConvergenceError
        The trajectory cannot be followed on the manifold (out of reach).
    LimitError
        The start or the desired trajectory violates a joint limit.
    """
    nt = nt or NumericTask(task)
    T = task.settings.duration if duration is None else duration
    try:
        check_references(task, duration=T)
    except TaskError as exc:
        if raise_on_fail:
            raise
        empty = np.array([])
        return CheckReport(task.name, empty, empty, empty, empty, empty, empty, False, str(exc), empty)
    times = np.linspace(0.0, T, samples)
    cJ, cA, cS, rJ, rS, qs, dets = [], [], [], [], [], [], []
    try:
        q = start_configuration(nt)
    except (SingularityError, ConvergenceError, ConstraintError):
        q = task.q_guess  # the first sample reports the failure with its time
    ok, msg = True, "J full rank and S well conditioned along the whole desired trajectory"
    err = None
    for t in times:
        z1d = nt.references(float(t))[0]
        try:
            q = project(nt, z1d, q)
        except (SingularityError, ConvergenceError, ConstraintError) as exc:
            msg = f"at t = {t:g} s on the desired trajectory: {exc}"
            if raise_on_fail:
                if isinstance(exc, ConvergenceError):
                    raise ConvergenceError(msg, residual=exc.residual) from exc
                raise type(exc)(msg) from exc
            return CheckReport(task.name, times[:len(cJ)], np.array(cJ), np.array(cA), np.array(cS), np.array(rJ),
                               np.array(rS), False, msg, np.array(qs))
        J, S, A = (np.array(f(q)) for f in (nt.J, nt.S, nt.A))
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(S))):
            msg = (f"at t = {t:g} s on the desired trajectory: J or S is not finite at q = "
                   f"{np.round(q, 4).tolist()} (a constraint or coordinate is not differentiable there)")
            if raise_on_fail:
                raise SingularityError(f"task {task.name!r}: {msg}")
            return CheckReport(task.name, times[:len(cJ)], np.array(cJ), np.array(cA), np.array(cS), np.array(rJ),
                               np.array(rS), False, msg, np.array(qs))
        sJ = np.linalg.svd(J, compute_uv=False)
        sS = np.linalg.svd(S, compute_uv=False)
        rJ.append(int(np.sum(sJ > sJ[0] * 1e-12)))
        rS.append(int(np.sum(sS > sS[0] * 1e-12)))
        cJ.append(sJ[0] / sJ[-1] if sJ[-1] > 0 else np.inf)
        cS.append(sS[0] / sS[-1] if sS[-1] > 0 else np.inf)
        with np.errstate(all="ignore"):
            cA.append(np.linalg.cond(A) if np.all(np.isfinite(A)) else np.inf)
        dets.append(_orientation(nt, q, S))
        qs.append(q)
        if ok and len(dets) > 1 and dets[-1] * dets[-2] < 0:
            t_star, q_star = _bracket(nt, float(times[len(dets) - 2]), float(t), qs[-2], dets[-2])
            ok, msg = False, (f"S = [S1; J] is singular between the samples t = {times[len(dets) - 2]:g} s and "
                              f"t = {t:g} s: det S changes sign, near t = {t_star:.6g} s at q = "
                              f"{np.round(q_star, 4).tolist()} (bad choice of s1 or a workspace singularity)")
            err = SingularityError
        if ok and (rJ[-1] < task.m or cJ[-1] > cond_limit):
            ok, msg = False, (f"the constraint Jacobian J is rank-deficient at t = {t:g} s (rank {rJ[-1]} < m = "
                              f"{task.m}, cond {cJ[-1]:.3e}): the constraint equations are dependent there")
            err = ConstraintError
        elif ok and (rS[-1] < task.n or cS[-1] > cond_limit):
            ok, msg = False, (f"S = [S1; J] is singular at t = {t:g} s (rank {rS[-1]} < n = {task.n}, cond "
                              f"{cS[-1]:.3e} > {cond_limit:.0e}) at q = {np.round(q, 4).tolist()}: the "
                              f"coordinates s1 do not fix the configuration there (bad choice of s1 or a "
                              f"workspace singularity)")
            err = SingularityError
    rep = CheckReport(task.name, times, np.array(cJ), np.array(cA), np.array(cS), np.array(rJ), np.array(rS),
                      ok, msg, np.array(qs))
    if ok and limits:
        lim = check_limits(task, nt=nt, duration=T, margin=margin, cond_limit=cond_limit, raise_on_fail=False)
        rep.limits = lim
        if not lim.ok:
            rep.ok, rep.message, err = False, lim.message, lim.error
    if not rep.ok and raise_on_fail:
        raise err(f"task {task.name!r}: {rep.message}")
    return rep


def _unit(robot, k: int, kind: str) -> str:
    prismatic = robot.joints[k].kind == "prismatic"
    return {"pos": "m" if prismatic else "rad", "vel": "m/s" if prismatic else "rad/s",
            "eff": "N" if prismatic else "N m"}[kind]


def _cross_time(t0: float, t1: float, v0: float, v1: float, level: float) -> float:
    """Time where the linear interpolation of ``v`` between two samples crosses ``level``."""
    if not (np.isfinite(v0) and np.isfinite(v1)) or v1 == v0:
        return t1
    return float(t0 + (t1 - t0) * np.clip((level - v0) / (v1 - v0), 0.0, 1.0))


def _motion(nt: NumericTask, Q, S, Z):
    """Desired ``q'``, ``q''`` and the nominal torque along projected configurations (batched)."""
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
    Qd, _, U = _motion(nt, q[None], S[None], (zd[None], zdd[None], lam[None]))
    return q, S, Qd[0], U[0]


def _rcond(S) -> float:
    if not np.all(np.isfinite(S)):
        return 0.0
    sv = np.linalg.svd(S, compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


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
    robot = task.robot
    names = robot.joint_names
    s = task.settings
    T = s.duration if duration is None else float(duration)
    N = max(2, samples or min(int(round(T / s.period)) + 1, LIMIT_SAMPLES))
    times = np.linspace(0.0, T, N)
    n, nz, m = task.n, task.nz, task.m
    lo, hi = robot.position_limits()
    vmax, umax = robot.velocity_limits(), robot.effort_limits()
    t_ = ca.SX.sym("t")
    refs = ca.Function("refs_all", [t_], list(task.references(t_)))
    with np.errstate(all="ignore"):
        Z, Zd, Zdd, L, _ = (np.array(v, dtype=float).T for v in refs.map(N)(ca.DM(times).T))
    fails = []  # (time, error class, message)

    def result(Q, Qd, U, condS, q0):
        pm = np.full(n, np.inf)
        if Q is not None and len(Q):
            allq = Q if q0 is None else np.vstack([Q, q0])
            with np.errstate(invalid="ignore"):
                pm = np.nanmin(np.minimum(allq - lo, hi - allq), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            vr = np.nanmax(np.abs(Qd) / vmax, axis=0) if Qd is not None and len(Qd) else np.zeros(n)
            er = np.nanmax(np.abs(U) / umax, axis=0) if U is not None and len(U) else np.zeros(n)
        if fails:
            t, err, msg = min(fails, key=lambda f: f[0])
            ok = False
        else:
            err, msg, ok = None, (f"J full rank, S well conditioned and the joint limits kept (position margin "
                                  f"{margin:g}, velocity, effort) along the whole desired trajectory at the "
                                  f"control period"), True
        rep = LimitReport(task.name, names, times[:0 if Q is None else len(Q)], Q, Qd, U, pm, vr, er, condS, ok,
                          msg, q0)
        rep.error = err
        if not ok and raise_on_fail:
            raise err(f"task {task.name!r}: {msg}")
        return rep

    # the start configuration and the initial state (with the initial motion error)
    try:
        q_start = start_configuration(nt)
        q0, _ = initial_state(nt)
    except (SingularityError, ConvergenceError, ConstraintError) as exc:
        fails.append((0.0, type(exc), f"the start configuration: {exc}"))
        return result(None, None, None, np.inf, None)
    lo_m, hi_m, _, _ = _limit_box(robot, margin)
    for what, qq in (("the start configuration q0", q0), ("the configuration at z1d(0)", q_start)):
        bad = [k for k in range(n) if not lo_m[k] - 1e-12 <= qq[k] <= hi_m[k] + 1e-12]
        if bad:
            parts = [f"joint {names[k]!r} at {qq[k]:.4g} {_unit(robot, k, 'pos')} (limits [{lo[k]:.4g}, "
                     f"{hi[k]:.4g}], margin {margin:g})" for k in bad]
            fails.append((0.0, LimitError, f"{what} = {np.round(qq, 4).tolist()} violates the position limits of "
                          f"{'; '.join(parts)} at t = 0 s; give initial.q_guess near an admissible configuration "
                          f"or set initial.ik = \"limits\""))
            break

    # follow the trajectory at the control period
    sS = getattr(nt, "_sS", None)
    if sS is None:
        M = nt.model
        sS = nt._sS = ca.Function("sS", [M.q], [ca.vertcat(M.s1, M.F), M.S])
    Q = np.empty((N, n))
    S = np.empty((N, n, n))
    q = q_start
    stop = N
    for k in range(N):
        target = np.concatenate([Z[k], np.zeros(m)])
        guess = q if k < 2 else 2.0 * Q[k - 1] - Q[k - 2]
        tol = 1e-12 * max(1.0, float(np.linalg.norm(target)))
        qq, done = guess.copy(), False
        for _ in range(8):
            r, Sk = (np.array(v) for v in sS(qq))
            r = r.reshape(-1) - target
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
                qq = project(nt, Z[k], q)
                Sk = np.array(nt.S(qq))
            except (SingularityError, ConvergenceError, ConstraintError) as exc:
                tk = float(times[k])
                where = f"between t = {times[k - 1]:.6g} s and t = {tk:.6g} s" if k else f"at t = {tk:.6g} s"
                fails.append((tk, type(exc), f"{where} on the desired trajectory (control period "
                              f"{s.period:g} s): {str(exc).replace(f'task {task.name!r}: ', '', 1)}"))
                stop = k
                break
        Q[k], S[k], q = qq, Sk, qq
    Q, S, times_, Zs = Q[:stop], S[:stop], times[:stop], (Zd[:stop], Zdd[:stop], L[:stop])
    if not stop:
        return result(Q, None, None, np.inf, q0)
    Qd, _, U = _motion(nt, Q, S, Zs)

    # non-finite values: bisect the first time between the last finite instant and the first non-finite one
    finite = np.all(np.isfinite(S), axis=(1, 2)) & np.all(np.isfinite(Qd), axis=1) & np.all(np.isfinite(U), axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        t0, t1, qg = (float(times_[k - 1]), float(times_[k]), Q[k - 1]) if k else (0.0, 0.0, Q[0])
        for _ in range(BRACKET_STEPS if k else 0):
            tm = 0.5 * (t0 + t1)
            try:
                qm, Sm, qdm, um = _at(nt, tm, qg)
                good = np.all(np.isfinite(Sm)) and np.all(np.isfinite(qdm)) and np.all(np.isfinite(um))
            except HybridgenError:
                good, qm = False, qg
            t0, t1, qg = (tm, t1, qm) if good else (t0, tm, qg)
        what = "S = [S1; J]" if not np.all(np.isfinite(S[k])) else \
            "the joint velocity S^-1 [z1d'; 0]" if not np.all(np.isfinite(Qd[k])) else "the nominal torque"
        fails.append((t1, SingularityError, f"{what} is not finite near t = {t1:.6g} s (first non-finite control "
                      f"instant t = {times_[k]:.6g} s) at q = {np.round(Q[k], 4).tolist()}: a constraint, "
                      f"coordinate or reference is not differentiable there, or S is singular"))

    # conditioning of S: at the instants, sign changes and local minima between them
    with np.errstate(all="ignore"):
        Sf = np.where(np.isfinite(S), S, 0.0)
        sv = np.linalg.svd(Sf, compute_uv=False)
        rc = np.where(finite, sv[:, -1] / np.maximum(sv[:, 0], 1e-300), 0.0)
        det = np.sign(np.linalg.det(Sf)) * finite
    condS = float(1.0 / max(np.min(rc[finite]), 1e-300)) if finite.any() else np.inf
    bad = np.flatnonzero(finite & (rc < 1.0 / cond_limit))
    if bad.size:
        k = int(bad[0])
        fails.append((float(times_[k]), SingularityError, f"S = [S1; J] is singular at t = {times_[k]:.6g} s (cond "
                      f"{1 / max(rc[k], 1e-300):.3e} > {cond_limit:.0e}) at q = {np.round(Q[k], 4).tolist()} "
                      f"(control-period pass): bad choice of s1 or a workspace singularity"))
    flips = np.flatnonzero((det[1:] * det[:-1]) < 0)
    if flips.size:
        k = int(flips[0]) + 1
        t_star, q_star = _bracket(nt, float(times_[k - 1]), float(times_[k]), Q[k - 1], det[k - 1])
        fails.append((t_star, SingularityError, f"S = [S1; J] is singular between the control instants t = "
                      f"{times_[k - 1]:.6g} s and t = {times_[k]:.6g} s: det S changes sign, near t = {t_star:.6g} s "
                      f"at q = {np.round(q_star, 4).tolist()} (bad choice of s1 or a workspace singularity)"))
    if rc.size >= 3:
        inner = np.flatnonzero((rc[1:-1] <= rc[:-2]) & (rc[1:-1] <= rc[2:]) & finite[1:-1] &
                               (rc[1:-1] < 1e3 / cond_limit)) + 1
        for k in inner[:20]:
            a, b, qg = float(times_[k - 1]), float(times_[k + 1]), Q[k]
            g = 0.5 * (np.sqrt(5.0) - 1.0)
            best = (float(rc[k]), float(times_[k]), Q[k])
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
            if best[0] < 1.0 / cond_limit:
                fails.append((best[1], SingularityError, f"S = [S1; J] is singular between the control instants "
                              f"t = {times_[k - 1]:.6g} s and t = {times_[k + 1]:.6g} s: its condition number "
                              f"peaks at {1 / max(best[0], 1e-300):.3e} > {cond_limit:.0e} near t = {best[1]:.6g} s "
                              f"at q = {np.round(best[2], 4).tolist()} (a singularity the samples straddle)"))
                break

    # position, velocity and effort limits
    def first(mask, kind, values, limit_lo, limit_hi, what):
        if not mask.any():
            return
        k, j = np.argwhere(mask)[np.argmin(np.argwhere(mask)[:, 0])]
        v = float(values[k, j])
        level = limit_hi[j] if v > limit_hi[j] else limit_lo[j]
        tc = _cross_time(float(times_[k - 1]), float(times_[k]), float(values[k - 1, j]), v, level) if k else 0.0
        unit = _unit(robot, j, kind)
        if kind == "pos":
            detail = (f"q = {v:.4g} {unit} at t = {times_[k]:.6g} s, limits [{lo[j]:.4g}, {hi[j]:.4g}] {unit} with a "
                      f"margin of {margin:g} {unit} (beyond it by {abs(v - level):.3g} {unit})")
        else:
            detail = (f"|{what}| = {abs(v):.4g} {unit} at t = {times_[k]:.6g} s, limit {limit_hi[j]:.4g} {unit} "
                      f"(exceeded by {abs(v) - limit_hi[j]:.3g} {unit}, margin {limit_hi[j] - abs(v):.3g} {unit})")
        label = {"pos": "position", "vel": "velocity", "eff": "effort"}[kind]
        fails.append((tc, LimitError, f"joint {names[j]!r} leaves its {label} limit near t = {tc:.6g} s "
                      f"(between control instants): {detail}" if k else
                      f"joint {names[j]!r} violates its {label} limit at t = 0 s: {detail}"))

    with np.errstate(invalid="ignore"):
        first(finite[:, None] & ((Q < lo_m[None] - 1e-12) | (Q > hi_m[None] + 1e-12)), "pos", Q, lo_m, hi_m, "q")
        first(finite[:, None] & (np.abs(Qd) > vmax[None] * (1 + 1e-12)), "vel", Qd, -vmax, vmax, "qdot")
        first(finite[:, None] & (np.abs(U) > umax[None] * (1 + 1e-12)), "eff", U, -umax, umax,
              "u (nominal torque of the desired motion and force)")
    return result(Q, Qd, U, condS, q0)


def _orientation(nt: NumericTask, q, S=None) -> float:
    """Sign of det S at ``q`` (0 when S is not finite)."""
    S = np.array(nt.S(q)) if S is None else S
    return float(np.sign(np.linalg.det(S))) if np.all(np.isfinite(S)) else 0.0


def _bracket(nt: NumericTask, t0: float, t1: float, q0, sign0: float):
    """Bisect ``[t0, t1]`` for the sign change of det S along the projected trajectory."""
    q = q0
    for _ in range(BRACKET_STEPS):
        tm = 0.5 * (t0 + t1)
        try:
            qm = project(nt, nt.references(tm)[0], q)
        except (SingularityError, ConvergenceError, ConstraintError):
            return tm, q
        if _orientation(nt, qm) == sign0:
            t0, q = tm, qm
        else:
            t1 = tm
    return 0.5 * (t0 + t1), q
