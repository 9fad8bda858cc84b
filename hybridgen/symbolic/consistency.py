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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ConvergenceError, SingularityError, TaskError

__all__ = ["NumericTask", "project", "initial_state", "check_task", "check_references", "CheckReport",
           "REFERENCE_SAMPLES"]

COND_LIMIT = 1e7  # consistent with the generated code's default RCOND_MIN of 1e-7
#: Most reference evaluations of :func:`check_references` (the control period, or finer than it
#: never; coarser only when duration / period exceeds it).
REFERENCE_SAMPLES = 200_001
#: Bisection steps locating a sign change of det S between two samples of :func:`check_task`.
BRACKET_STEPS = 30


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

    def references(self, t: float):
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
        return r, float(np.linalg.norm(r))

    r, nr = resid(q)
    for _ in range(max_iter):
        if nr < tol * max(1.0, float(np.linalg.norm(target))):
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
        dq = np.linalg.solve(S, r)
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
    if nr < tol * max(1.0, float(np.linalg.norm(target))) * 1e3:
        return q
    raise ConvergenceError(f"task {task.name!r}: Newton projection onto s(q) = [z1; 0] did not converge "
                           f"(residual {nr:.3e} after {max_iter} iterations, from q_guess = "
                           f"{np.round(np.asarray(q_guess, dtype=float), 4).tolist()}); the target may be "
                           f"out of reach: change initial.q_guess or the reference", residual=nr)


def initial_state(nt: NumericTask, *, offset=None, q_guess=None, t0: float = 0.0):
    """Consistent ``(q0, qdot0)``: on the manifold, at ``z1d(t0) + offset``, with ``q0' = Q1 z1d'(t0)``."""
    task = nt.task
    z1d, z1d_dot = nt.references(t0)[:2]
    off = task.z1_offset if offset is None else np.asarray(offset, dtype=float)
    q0 = project(nt, z1d + off, task.q_guess if q_guess is None else q_guess)
    qdot0 = np.array(nt.Q1(q0)) @ z1d_dot  # m = S1 Q1 = I for this choice of Q1
    return q0, qdot0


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

    def summary(self) -> str:
        if not len(self.rank_J):
            return f"task {self.task}: FAIL: {self.message}"
        lines = [f"task {self.task}: {len(self.times)} samples over [{self.times[0]:g}, {self.times[-1]:g}] s",
                 f"  rank J  min {int(self.rank_J.min())}   cond J  max {self.cond_J.max():.3e}",
                 f"  cond A  max {self.cond_A.max():.3e}",
                 f"  rank S  min {int(self.rank_S.min())}   cond S  max {self.cond_S.max():.3e}",
                 f"  {'OK' if self.ok else 'FAIL'}: {self.message}"]
        return "\n".join(lines)


def check_task(task, *, samples: int = 101, duration: float | None = None, cond_limit: float = COND_LIMIT,
               nt: NumericTask | None = None, raise_on_fail: bool = True) -> CheckReport:
    """Sample the desired trajectory; fail on rank deficiency or ill conditioning.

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
    q = task.q_guess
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
    if not ok and raise_on_fail:
        raise err(f"task {task.name!r}: {msg}")
    return rep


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
