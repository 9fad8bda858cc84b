"""Numeric functions of a task and configurations on its manifold ``s(q) = [z1; 0]``.

* :class:`NumericTask` holds the numeric CasADi functions of a task (``s``, ``S``, ``J``,
  ``A``, ``Q1``, the references, the drift and the inverse dynamics of a trajectory).
* :func:`project` solves ``s(q) = [z1_target; 0]`` by damped Newton on ``S = ds/dq``.
* :func:`initial_state` gives ``q0`` on the manifold and the trajectory (plus an
  optional initial motion error) and ``q0' = Q1 m^-1 z1d'(0)``.
* :func:`start_configuration` finds the start configuration without a hand-found guess:
  a limit-aware damped-least-squares inverse kinematics (:func:`ik`) from several seeds,
  preferring the solution nearest ``initial.q_guess`` (or the middle of the joint ranges).
* :func:`det_sign` and :func:`bracket_sign_change` locate a sign change of ``det S``
  between two instants of the desired trajectory (a singularity two samples straddle).

The checks along the desired trajectory built on these are in
:mod:`hybridgen.symbolic.trajectory_check` and :mod:`hybridgen.symbolic.limit_check`;
:mod:`hybridgen.symbolic.consistency` re-exports all of them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridgen.errors import ConstraintError, ConvergenceError, HybridgenError, SingularityError
from hybridgen.symbolic import exact

__all__ = ["NumericTask", "project", "initial_state", "start_offset", "ik", "start_configuration", "limit_box",
           "within_limits", "det_sign", "bracket_sign_change", "COND_LIMIT", "BRACKET_STEPS", "LIMIT_MARGIN"]

COND_LIMIT = 1e7  # consistent with the generated code's default RCOND_MIN of 1e-7
#: Bisection steps locating a sign change of det S between two instants (:func:`bracket_sign_change`).
BRACKET_STEPS = 30
#: Margin kept from the URDF joint position limits by the desired trajectory and the start (rad or m).
LIMIT_MARGIN = 0.02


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
        #: per entry of ``[s1; F]``: an angle on the circle (its residual is wrapped to (-pi, pi])
        self.periodic = np.array(list(M.periodic) + [False] * task.m, dtype=bool)
        t = ca.SX.sym("t")
        self.refs = ca.Function("refs", [t], list(task.references(t)))
        self._traj = None
        self._sS = None
        self._start = None
        self._charts = None

    def joint_inertia(self, q) -> list:
        """The diagonal of the nominal mass matrix ``D(q)`` (kg m^2 or kg), to 4 significant digits.

        Caps the rotor inertia of the standard uncertainty box and scenarios
        (:func:`hybridgen.interface.uncertainty_box`); rounded so that the value written to
        ``spec.json`` does not depend on the last bit of a libm call.
        """
        if getattr(self, "_Ddiag", None) is None:
            M = self.model
            self._Ddiag = ca.Function("Ddiag", [M.q], [ca.diag(M.D)])
        d = np.asarray(self._Ddiag(np.asarray(q, dtype=float))).reshape(-1)
        return [float(f"{max(float(v), 0.0):.4g}") for v in d]

    def trajectory_functions(self):
        """``(drift, torque)``: ``[S1dot q'; Jdot q'](q, q')`` and ``u = D q'' + c - J^T lam`` (q, q', q'', lam)."""
        if self._traj is None:
            M = self.model
            qdd, lam = ca.SX.sym("qdd", M.n), ca.SX.sym("lam", M.m)
            self._traj = (ca.Function("drift", [M.q, M.qdot], [ca.vertcat(M.S1dot_qdot, M.Jdot_qdot)]),
                          ca.Function("torque", [M.q, M.qdot, qdd, lam], [M.torque(qdd, lam)]))
        return self._traj

    def residual_and_jacobian(self):
        """``sS(q) -> ([s1; F](q), S(q))``: the manifold residual and its Jacobian in one call (cached)."""
        if self._sS is None:
            M = self.model
            self._sS = ca.Function("sS", [M.q], [ca.vertcat(M.s1, M.F), M.S])
        return self._sS

    def charts(self):
        """``(radii, rows)``: a Function ``q -> radius`` of every coordinate with an ``atan2`` chart
        (:meth:`hybridgen.symbolic.coordinates.Coordinate.chart`; None when there is none), and per
        output ``(row of s1, label, unit of the radius)`` (cached)."""
        if self._charts is None:
            from hybridgen.symbolic.constraint import FrameKinematics
            task = self.task
            kin = FrameKinematics(task.robot, self.model.q, task.frame)
            exprs, rows, row = [], [], 0
            for c in task.coordinates:
                ch = c.chart(kin)
                if ch is not None:
                    exprs.append(ch[0])
                    rows.append((row, c.label(task.robot), ch[1]))
                row += c.size
            fn = ca.Function("charts", [self.model.q], [ca.vertcat(*exprs)]) if exprs else None
            self._charts = (fn, rows)
        return self._charts

    def residual(self, s_value, target) -> np.ndarray:
        """``[s1; F] - target`` with the angles' entries wrapped to (-pi, pi] (the reference unwrapped).

        Parameters
        ----------
        s_value : array_like
            ``[s1; F](q)`` (nz + m,).
        target : array_like
            ``[z1; 0]`` (nz + m,); an angle's target may lie anywhere on the real line.

        Returns
        -------
        numpy.ndarray
            The residual, whose angle entries are the shortest signed distance on the circle.
        """
        r = np.asarray(s_value, dtype=float).reshape(-1) - np.asarray(target, dtype=float).reshape(-1)
        if self.periodic.any():
            r = np.where(self.periodic, np.pi - np.mod(np.pi - r, 2.0 * np.pi), r)
        return r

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
        r = nt.residual(nt.s(qq), target)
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
def limit_box(robot, margin: float = 0.0):
    """Joint position limits shrunk by ``margin`` (never past the middle), and the range of each joint.

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
        The robot whose URDF position limits are used (infinite where there is none).
    margin : float
        Distance kept from each limit (rad or m).

    Returns
    -------
    lo, hi : numpy.ndarray
        The shrunk lower and upper limits.
    mid : numpy.ndarray
        The middle of each finite range (0 for an unlimited joint).
    scale : numpy.ndarray
        The width of each finite range, ``2 pi`` for an unlimited joint (the unit of distances of :func:`ik`).
    """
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
    lo, hi, mid, scale = limit_box(robot, margin)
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
            r = nt.residual(nt.s(q), target)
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
                rn = exact.norm(nt.residual(nt.s(qn), target))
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


def within_limits(robot, q, margin: float) -> bool:
    """Whether ``q`` keeps ``margin`` from every joint position limit.

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
        The robot.
    q : array_like
        A configuration (n,).
    margin : float
        Distance to keep from each limit (rad or m).

    Returns
    -------
    bool
        True when every joint lies in :func:`limit_box` ``(robot, margin)`` (to 1e-12).
    """
    lo, hi, _, _ = limit_box(robot, margin)
    return bool(np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12))


def start_configuration(nt: NumericTask) -> np.ndarray:
    """The configuration on ``s(q) = [z1d(0); 0]`` every projection of the task starts from (cached).

    ``initial.ik`` decides: ``"newton"`` projects ``initial.q_guess`` (the behaviour of a
    hand-found guess); ``"limits"`` runs :func:`ik`, preferring the solution nearest
    ``initial.q_guess`` or, without one, the middle of the joint ranges; ``"auto"`` (the
    default) projects a given ``q_guess`` and falls back to :func:`ik` when the result
    violates the joint limits, and runs :func:`ik` when there is no ``q_guess``.
    """
    cached = nt._start
    if cached is not None:
        return cached.copy()
    task = nt.task
    spec = task.spec
    mode = getattr(spec, "ik", "auto") if spec is not None else "auto"
    given = spec is None or spec.q_guess is not None
    z1d0 = nt.references(0.0)[0]
    if mode == "newton" or (mode == "auto" and given):
        q = project(nt, z1d0, task.q_guess)
        if mode == "auto" and not within_limits(task.robot, q, LIMIT_MARGIN):
            try:
                q = ik(nt, z1d0, prefer=task.q_guess)
            except ConvergenceError:
                pass  # keep the projection: check_limits names the violated limit
    else:
        q = ik(nt, z1d0, prefer=task.q_guess if given else None)
    nt._start = q
    return q.copy()


def det_sign(nt: NumericTask, q, S=None) -> float:
    """Sign of ``det S`` at ``q`` (0 when ``S`` is not finite).

    Parameters
    ----------
    nt : NumericTask
        The task.
    q : array_like
        A configuration (n,).
    S : array_like, optional
        ``S(q)`` when the caller has it (evaluated otherwise).

    Returns
    -------
    float
        -1.0, 0.0 or 1.0.
    """
    S = np.array(nt.S(q)) if S is None else S
    return float(np.sign(np.linalg.det(S))) if np.all(np.isfinite(S)) else 0.0


def bracket_sign_change(nt: NumericTask, t0: float, t1: float, q0, sign0: float):
    """Bisect ``[t0, t1]`` for the sign change of ``det S`` along the projected desired trajectory.

    Parameters
    ----------
    nt : NumericTask
        The task.
    t0, t1 : float
        Instants of the desired trajectory where ``det S`` has the sign ``sign0`` and the other sign.
    q0 : array_like
        The configuration on the manifold at ``t0`` (start of the projections).
    sign0 : float
        :func:`det_sign` at ``t0``.

    Returns
    -------
    t_star : float
        The instant of the sign change, to :data:`BRACKET_STEPS` bisections (or where a projection failed).
    q_star : numpy.ndarray
        The last configuration on the manifold with the sign ``sign0``.
    """
    q = q0
    for _ in range(BRACKET_STEPS):
        tm = 0.5 * (t0 + t1)
        try:
            qm = project(nt, nt.references(tm)[0], q)
        except (SingularityError, ConvergenceError, ConstraintError):
            return tm, q
        if det_sign(nt, qm) == sign0:
            t0, q = tm, qm
        else:
            t1 = tm
    return 0.5 * (t0 + t1), q
