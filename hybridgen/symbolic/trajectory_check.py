"""The checks of the desired trajectory: finite references, rank and conditioning (``hybridgen check``).

* :func:`check_references` evaluates every reference and its derivatives at the control
  period over the whole duration (at most :data:`REFERENCE_SAMPLES` points) and refuses
  non-finite values, naming the key (``reference.lamd[0]``) and the time.
* :func:`check_task` samples the desired trajectory and reports rank and condition
  numbers of ``J``, ``A`` and ``S`` (``hybridgen check TASK``); between two samples it
  brackets a sign change of ``det S`` (a singularity the samples straddle); with
  ``limits=True`` it then runs :func:`hybridgen.symbolic.limit_check.check_limits`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ConvergenceError, SingularityError, TaskError
from hybridgen.symbolic import manifold
from hybridgen.symbolic.limit_check import LimitReport, check_limits
from hybridgen.symbolic.manifold import COND_LIMIT, LIMIT_MARGIN, NumericTask, project, start_configuration
from hybridgen.symbolic.coordinates import CHART_RADIUS_WARN

__all__ = ["check_references", "check_task", "CheckReport", "REFERENCE_SAMPLES", "chart_warnings"]

#: Most reference evaluations of :func:`check_references` (the control period, or finer than it
#: never; coarser only when duration / period exceeds it).
REFERENCE_SAMPLES = 200_001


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



def chart_warnings(nt: NumericTask, times, qs) -> list:
    """Where an angle coordinate's chart comes close to singular along the sampled trajectory.

    An angle ``atan2(a, b)`` (orientation, sphere, cylinder angle, an ``atan2`` expression) is
    singular where ``a = b = 0``: near it the angle turns fast for small motions and ``S`` loses
    conditioning.  A warning names the coordinate, the instant of the smallest radius
    ``hypot(a, b)`` and the radius, when it is below
    :data:`hybridgen.symbolic.coordinates.CHART_RADIUS_WARN` (0.1 for rotation entries, 0.01 m
    for positions).

    Parameters
    ----------
    nt : NumericTask
        The task.
    times : array_like
        The sampled instants.
    qs : sequence of numpy.ndarray
        The configurations on the manifold at those instants.

    Returns
    -------
    list of str
        One line per coordinate whose chart comes too close to singular.
    """
    fn, rows = nt.charts()
    if fn is None or not len(qs):
        return []
    radii = np.array([np.array(fn(q)).reshape(-1) for q in qs])
    out = []
    for j, (row, label, unit) in enumerate(rows):
        k = int(np.argmin(radii[:, j]))
        limit = CHART_RADIUS_WARN[unit]
        if radii[k, j] < limit:
            u = "" if unit == "1" else " m"
            out.append(f"coordinate {row + 1} ({label}): its atan2 chart is close to singular at t = {times[k]:g} s "
                       f"(hypot of the atan2 arguments {radii[k, j]:.3g}{u}, below {limit:g}{u}): the angle turns "
                       f"fast for small motions there and is undefined where the radius is 0; choose another "
                       f"chart (e.g. atan2 of other rotation entries, or another reference direction)")
    return out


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
    limits: LimitReport | None = field(repr=False, default=None)
    #: warnings that do not fail the check (e.g. a coordinate's chart close to singular)
    warnings: list = field(default_factory=list)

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
        lines += [f"  WARNING: {w}" for w in self.warnings]
        lines.append(f"  {'OK' if self.ok else 'FAIL'}: {self.message}")
        return "\n".join(lines)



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
    except (SingularityError, ConvergenceError, ConstraintError) as exc:
        # no start configuration (the IK's or the projection's own message, not a later symptom of it)
        msg = f"no start configuration on s(q) = [z1d(0); 0]: {exc}"
        if raise_on_fail:
            if isinstance(exc, ConvergenceError):
                raise ConvergenceError(msg, residual=exc.residual) from exc
            raise type(exc)(msg) from exc
        empty = np.array([])
        return CheckReport(task.name, empty, empty, empty, empty, empty, empty, False, msg, empty)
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
        dets.append(manifold.det_sign(nt, q, S))
        qs.append(q)
        if ok and len(dets) > 1 and dets[-1] * dets[-2] < 0:
            t_star, q_star = manifold.bracket_sign_change(nt, float(times[len(dets) - 2]), float(t), qs[-2], dets[-2])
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
                      ok, msg, np.array(qs), warnings=chart_warnings(nt, times, qs))
    if ok and limits:
        lim = check_limits(task, nt=nt, duration=T, margin=margin, cond_limit=cond_limit, raise_on_fail=False)
        rep.limits = lim
        if not lim.ok:
            rep.ok, rep.message, err = False, lim.message, lim.error
    if not rep.ok and raise_on_fail:
        raise err(f"task {task.name!r}: {rep.message}")
    return rep

