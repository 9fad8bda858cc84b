"""Design every run-time gain of a task from stated requirements (``hybridgen tune TASK``).

The design works on the model (docs/derivation.md sections 5-7 and 12):

* **Equivalent disturbance in task coordinates.**  The VSC law commands, through its nominal
  model, ``u = D qdd* + c - J^T lamc`` for the acceleration ``qdd*`` that gives ``z1'' = a1``.
  On a plant with inertia ``D'`` (link masses scaled, a payload), bias ``c'`` and joint
  friction ``tau_f``, the torque error ``delta = (D - D') qdd* + (c - c') - tau_f`` (the
  nominal torque minus the torque the true plant needs for ``qdd*``) gives

  ``q'' - qdd* = (I - D'^-1 J^T A'^-1 J) D'^-1 delta``,  ``lam - lamc = -A'^-1 J D'^-1 delta``

  with ``A' = J D'^-1 J^T``.  Hence ``sigma1' = As1 sigma1 - sw1 + d1`` with
  ``d1 = S1 (q'' - qdd*)`` and ``sigma2' = As2 sigma2 - sw2 + d2`` with
  ``d2 = -K3^-1 (lam - lamc)'``.  Both are evaluated along the desired trajectory (batched,
  :meth:`NumericTask.trajectory_functions`) for the corners and random vertices of the
  uncertainty box; Coulomb friction counts at its full magnitude in the worst direction
  (a joint at rest may break away either way).  The reaching condition (section 7) is
  ``Ks_i > |d_i|``: ``Ks_i = safety * max |d_i|``.
* **Boundary layers** from the sampled-loop condition: inside the layer the reaching law is
  linear with rate ``lambda = |As| + K / phi``; forward Euler at the period ``dt`` needs
  ``lambda dt < 2`` (``phi > K dt / (2 - |As| dt)``, checked by the generator).  The design
  keeps ``lambda1 dt`` at a fraction of it (the plant's acceleration gain ``D'^-1 D`` is up to
  1 / min(mass scale) times the model's).  The force channel sees the force one period late
  (the sensor is read before the new torque), which turns the loop on ``lam`` into
  ``x+ = x - (K3 + lambda2) dt x-`` (stable for ``(K3 + lambda2) dt < 1``, well damped
  below 1/4); the design keeps ``(K3 + lambda2) dt`` at a stated fraction.
* **K1, K2** from a motion bandwidth ``wn`` (critically damped, ``K1 = 2 wn``, ``K2 = wn^2``),
  limited so that the sampled loop (zero-order hold at ``dt``, the double integrator
  ``e'' = a``) keeps a stated phase margin, and so that the torque of the initial motion
  error (``a(0) = -K2 e0``) stays within the effort limits over the box.
* **K3** from a force bandwidth below the sensor and contact bandwidths (a factor 5).
* **As** from a reaching bandwidth well below the sampling rate (``|As| dt <= 0.1``).
* **Torque limits**: the torque the true plant needs along the trajectory (every box point,
  Coulomb friction at full magnitude) and at the start must stay below the effort limits.

:func:`tune` then generates the package and validates the design by a Monte-Carlo sweep over
the box (:mod:`hybridgen.design.validate`), iterating (wider boundary layers if the torque
rate or a failed run says so, larger switching gains or bandwidth if an error bound is missed).
The sweeps run the Rosenbrock plant (``Requirements.integrator``; substeps from the fastest
friction mode of the box, :func:`hybridgen.runtime.integrate.substeps_for`), sequentially: each
stops at its first miss, and the plants of the round that accepts the gains count towards the
final sweep (the statistic is in :mod:`hybridgen.design.validate`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hybridgen import interface
from hybridgen.errors import TaskError
from hybridgen.interface import PLANT_PARAMS, UNCERTAINTY_BOX, plant_param

__all__ = ["Requirements", "Design", "parse_uncertainty", "box_points", "zoh_phase_margin", "max_bandwidth",
           "disturbance", "design", "tune", "standard_box", "format_design", "gains_for_file", "ALIASES",
           "failure_reason", "baseline_gains"]

#: Short names accepted by ``--uncertainty`` (besides the plant parameter names).
ALIASES = {"mass": "mass_scale", "noise": "lam_noise", "force_noise": "lam_noise"}
#: Plant parameters an uncertainty box may range over.
BOX_PARAMS = tuple(f.name for f in PLANT_PARAMS if f.ctype == "real" and f.shape in ((), ("n",))
                   and f.name not in ("alpha", "beta"))


_REQ = {f.name: f.default for f in interface.REQUIREMENTS}


@dataclass(frozen=True)
class Requirements:
    """What the design must meet (defaults: the acceptance of issue 11).

    Bandwidths in rad/s; ``None`` for the sensor bandwidth means the Nyquist rate ``pi / dt``,
    ``None`` for the contact bandwidth a rigid contact.
    """

    motion_bandwidth: float = 10.0
    force_bandwidth: float = 50.0
    reaching_bandwidth: float = 30.0
    sensor_bandwidth: float | None = None
    contact_bandwidth: float | None = None
    phase_margin: float = 60.0          # deg, sampled motion loop
    motion_layer: float = 0.5           # lambda1 dt (the sampled-loop limit is 2)
    force_layer: float = 0.3            # (K3 + lambda2) dt (the delayed force loop's limit is 1)
    safety: float = 2.0                 # Ks = safety * disturbance bound
    torque_margin: float = 0.9          # design torques <= margin * effort limit
    # the acceptance bounds: the defaults of the runs' verdict (interface.REQUIREMENTS), declared once there
    motion_error: float = _REQ["motion_error"]    # RMS motion error after 1 s per coordinate (m or rad), 2e-3
    force_error: float = _REQ["force_error"]      # RMS force error after 1 s (N), 0.5
    torque_rate: float = _REQ["torque_rate"]      # RMS torque rate (N m/s), 1e3
    samples: int = 400                  # trajectory samples of the disturbance bound
    random_points: int = 32             # random vertices of the box (besides its uniform corners)
    tune_margin: float = 0.8            # the tuning sweeps hold the figures to this fraction of the bounds
    seed: int = 0
    integrator: str = "rosenbrock"      # plant integrator of the validation sweeps (rk4 or rosenbrock)
    verdict: dict | None = None         # further bounds of every run's verdict (hybridgen.study.verdict)


@dataclass
class Design:
    """Designed gains (full-size arrays, ``interface.GAINS`` names) and what each satisfies."""

    task: str
    gains: dict
    rows: list                      # (gain, value text, bound text)
    bounds: dict                    # d1, d2 (per channel), dl, torque estimates...
    box: dict
    requirements: Requirements
    notes: list = field(default_factory=list)
    period: float = 1e-3


# --------------------------------------------------------------------------- the uncertainty box
def parse_uncertainty(text: str | None, *, base: dict | None = None, key: str = "--uncertainty") -> dict:
    """``"mass=0.8..1.5,payload=0..1"`` -> ``{"mass_scale": (0.8, 1.5), "payload": (0.0, 1.0), ...}``.

    Parameters not named keep the standard box (:data:`hybridgen.interface.UNCERTAINTY_BOX`,
    or ``base``); ``a`` alone means ``a..a``.  Raises :class:`TaskError` naming ``key``.
    """
    box = dict(UNCERTAINTY_BOX if base is None else base)
    if text is None or not str(text).strip():
        return box
    seen = set()
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            raise TaskError(f"empty entry in {text!r}; expected NAME=LOW..HIGH[,NAME=LOW..HIGH]", key)
        if "=" not in item:
            raise TaskError(f"expected NAME=LOW..HIGH, got {item!r}", key)
        name, _, rng = (s.strip() for s in item.partition("="))
        name = ALIASES.get(name, name)
        if name not in BOX_PARAMS:
            known = ", ".join(sorted(set(BOX_PARAMS) | set(ALIASES)))
            raise TaskError(f"unknown plant parameter {name!r}; known: {known}", key)
        if name in seen:
            raise TaskError(f"{name} given twice", key)
        seen.add(name)
        lo_t, sep, hi_t = rng.partition("..")
        try:
            lo = float(lo_t)
            hi = float(hi_t) if sep else lo
        except ValueError:
            raise TaskError(f"{name}: expected LOW..HIGH (two numbers), got {rng!r}", key) from None
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise TaskError(f"{name}: bounds must be finite, got {rng!r}", key)
        if lo > hi:
            raise TaskError(f"{name}: LOW must be <= HIGH, got {lo:g}..{hi:g}", key)
        rule = plant_param(name).rule
        if rule == "positive" and lo <= 0:
            raise TaskError(f"{name}: must be > 0, got {lo:g}..{hi:g}", key)
        if rule == "nonnegative" and lo < 0:
            raise TaskError(f"{name}: must be >= 0, got {lo:g}..{hi:g}", key)
        box[name] = (lo, hi)
    return box


def _bound(v) -> str:
    """A bound of the box as text: a number, or ``[a, b, ...]`` per joint."""
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(x):g}" for x in v) + "]"
    return f"{float(v):g}"


def standard_box(nt) -> dict:
    """The standard uncertainty box of a task: :func:`hybridgen.interface.uncertainty_box` with the rotor
    inertia capped by the joint inertia at the task's start (``spec.json`` ``joint_inertia``).

    Parameters
    ----------
    nt : hybridgen.symbolic.manifold.NumericTask

    Returns
    -------
    dict
        Plant parameter -> ``(low, high)``; a capped high bound is a list (one per joint).
    """
    from hybridgen.symbolic.consistency import initial_state
    return interface.uncertainty_box(nt.joint_inertia(initial_state(nt)[0]))


def box_points(box: dict, n: int, random_points: int = 32, seed: int = 0) -> list[dict]:
    """Corners of the box (every joint alike) and ``random_points`` random vertices (per joint)."""
    names = [k for k in ("mass_scale", "payload", "viscous", "coulomb", "armature") if k in box]
    joint = {k for k in names if plant_param(k).shape == ("n",)}
    pts = []
    for bits in range(1 << len(names)):
        p = {}
        for i, k in enumerate(names):
            v = box[k][(bits >> i) & 1]
            p[k] = np.full(n, v) if k in joint else float(v)
        pts.append(p)
    rng = np.random.default_rng(seed)
    for _ in range(random_points):
        p = {}
        for k in names:
            lo, hi = box[k]
            p[k] = np.where(rng.random(n) < 0.5, lo, hi) if k in joint else float(hi if rng.random() < 0.5 else lo)
        pts.append(p)
    return pts


# --------------------------------------------------------------------------- the sampled motion loop
def _zoh_loop(wn: float, dt: float):
    Phi = np.array([[1.0, dt], [0.0, 1.0]])
    Gam = np.array([[0.5 * dt * dt], [dt]])
    K = np.array([[wn * wn, 2.0 * wn]])
    return Phi, Gam, K


def zoh_phase_margin(wn: float, dt: float) -> tuple[float, float]:
    """``(phase margin in degrees, spectral radius)`` of ``e'' = a``, ``a = -K2 e - K1 e'`` sampled at ``dt``.

    The loop ``L(z) = K (zI - Phi)^-1 Gamma`` of the zero-order-hold double integrator with
    the critically damped state feedback ``K = [wn^2, 2 wn]``, broken at the plant input.
    """
    Phi, Gam, K = _zoh_loop(wn, dt)
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi - Gam @ K))))
    w = np.geomspace(1e-3 * wn, math.pi / dt, 4000)
    z = np.exp(1j * w * dt)
    # (zI - Phi)^-1 Gamma for the 2x2 Phi = [[1, dt], [0, 1]]
    d = (z - 1.0) ** 2
    x1 = (Gam[0, 0] * (z - 1.0) + dt * Gam[1, 0]) / d
    x2 = Gam[1, 0] / (z - 1.0)
    L = K[0, 0] * x1 + K[0, 1] * x2
    mag = np.abs(L)
    cross = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if rho >= 1.0:
        return -180.0, rho
    if not cross.size:
        return 180.0, rho
    k = int(cross[0])
    ph = np.angle(L[k:k + 2], deg=True)
    return float(180.0 + np.mean(ph)), rho


def max_bandwidth(dt: float, phase_margin: float) -> float:
    """Largest ``wn`` whose sampled loop keeps ``phase_margin`` degrees (bisection)."""
    lo, hi = 1e-6 / dt, 2.0 / dt
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        pm, rho = zoh_phase_margin(mid, dt)
        lo, hi = (mid, hi) if (pm >= phase_margin and rho < 1.0) else (lo, mid)
    return lo


# --------------------------------------------------------------------------- the disturbance
def _rep(x, cols):
    x = np.asarray(x, dtype=float).reshape(-1, 1) if np.ndim(x) <= 1 else np.asarray(x, dtype=float)
    return np.repeat(x, cols, axis=1) if x.shape[1] == 1 else x


class _TrueModel:
    """Numeric D'(q) and the rigid inverse dynamics of the mismatched plant (mass scale, payload)."""

    def __init__(self, nt):
        M = nt.model
        task = nt.task
        sym = M.sym
        n = M.n
        ms, pay = ca.SX.sym("mass_scale", n), ca.SX.sym("payload")
        arm = ca.SX.sym("armature", n)  # issue 24: the box's rotor inertia
        qdd, lam = ca.SX.sym("qdd", n), ca.SX.sym("lam", M.m)
        inertias = [I.scaled(ms[k]) for k, I in enumerate(sym.inertias)]
        k_pay, pI = sym.payload_inertia(task.frame, pay)
        if k_pay is not None:
            inertias[k_pay] = inertias[k_pay] + pI
        D = sym.crba(M.q, inertias) + ca.diag(arm)
        tau = sym.rnea(M.q, M.qdot, qdd, inertias) + arm * qdd - ca.mtimes(M.J.T, lam)
        self.D = ca.Function("Dtrue", [M.q, ms, pay, arm], [D])
        self.tau = ca.Function("tautrue", [M.q, M.qdot, qdd, lam, ms, pay, arm], [tau])
        self.n = n


def _trajectory(nt, samples: int, duration: float):
    """Desired ``t, q, q', q'', S, lamd, lamd'`` at ``samples`` evenly spaced instants (batched)."""
    from hybridgen.symbolic.consistency import check_limits, desired_motion
    task = nt.task
    rep = check_limits(task, nt=nt, duration=duration)          # raises on a limit or a singularity
    N_all = rep.q.shape[0]
    idx = np.unique(np.linspace(0, N_all - 1, min(samples, N_all)).round().astype(int))
    t = rep.times[idx]
    Q = rep.q[idx]
    n = task.n
    S = np.array(nt.S.map(len(idx))(Q.T)).reshape(n, len(idx), n).transpose(1, 0, 2)
    tt = ca.SX.sym("t")
    refs = ca.Function("refs_all", [tt], list(task.references(tt)))
    Z, Zd, Zdd, L, Ld = (np.array(v, dtype=float).T for v in refs.map(len(idx))(ca.DM(t).T))
    Qd, Qdd, U = desired_motion(nt, Q, S, (Zd, Zdd, L))
    return dict(t=t, Q=Q, Qd=Qd, Qdd=Qdd, U=U, S=S, L=L, Ld=Ld, report=rep)


def disturbance(nt, traj: dict, points: list[dict], *, coulomb_vel: float | None = None, true_model=None) -> dict:
    """Equivalent disturbance of every box point along the trajectory (module docstring).

    Returns ``d1`` (P, N, nz) bound of ``|S1 (q'' - qdd*)|`` with Coulomb friction at its worst
    direction, ``dl`` (P, N, m) ``lam - lamc`` at the desired velocities, ``dl_dot`` its time
    derivative, ``u_true`` (P, N, n) bound of ``|u|`` the true plant needs, and the maps
    ``M`` (P, N, nz, n) and ``Nl`` (P, N, m, n) from a joint torque error to ``d1`` and ``dl``,
    ``d1_dot`` (P, N, nz) the time derivative of ``d1`` at the desired velocities and ``stiff``
    (P, N) the fastest friction mode of the plant (1/s).
    """
    task = nt.task
    n, nz = task.n, task.nz
    tm = true_model or _TrueModel(nt)
    cv = plant_param("coulomb_vel").default if coulomb_vel is None else coulomb_vel
    Q, Qd, Qdd, U, S, L, t = (traj[k] for k in ("Q", "Qd", "Qdd", "U", "S", "L", "t"))
    N, P = Q.shape[0], len(points)
    ms = np.stack([np.broadcast_to(np.asarray(p.get("mass_scale", 1.0), float), (n,)) for p in points])
    pay = np.array([float(p.get("payload", 0.0)) for p in points])
    vis = np.stack([np.broadcast_to(np.asarray(p.get("viscous", 0.0), float), (n,)) for p in points])
    cou = np.stack([np.broadcast_to(np.asarray(p.get("coulomb", 0.0), float), (n,)) for p in points])
    arm = np.stack([np.broadcast_to(np.asarray(p.get("armature", 0.0), float), (n,)) for p in points])
    cols = P * N
    Qc, Qdc, Qddc, Lc = (np.tile(a.T, (1, P)) for a in (Q, Qd, Qdd, L))
    MSc = np.repeat(ms.T, N, axis=1)
    PAc = np.repeat(pay[None], N, axis=1)
    ARc = np.repeat(arm.T, N, axis=1)
    Dt = np.array(tm.D.map(cols)(Qc, MSc, PAc, ARc)).reshape(n, cols, n).transpose(1, 0, 2).reshape(P, N, n, n)
    Ur = np.array(tm.tau.map(cols)(Qc, Qdc, Qddc, Lc, MSc, PAc, ARc)).T.reshape(P, N, n)
    fric_v = vis[:, None, :] * Qd[None]
    fric_c = cou[:, None, :] * np.tanh(Qd[None] / cv)
    delta = U[None] - (Ur + fric_v + fric_c)                     # nominal minus true torque (P, N, n)
    J = S[:, nz:, :]                                              # (N, m, n)
    S1 = S[:, :nz, :]
    Dinv = np.linalg.inv(Dt)                                      # (P, N, n, n), numeric
    DinvJT = Dinv @ np.swapaxes(J, 1, 2)[None]                    # (P, N, n, m)
    A = J[None] @ DinvJT                                          # (P, N, m, m)
    Ainv = np.linalg.inv(A)
    Nl = -Ainv @ J[None] @ Dinv                                   # lam - lamc = Nl delta  (P, N, m, n)
    M = S1[None] @ (Dinv + DinvJT @ Nl)                           # d1 = M delta          (P, N, nz, n)
    delta_nc = U[None] - (Ur + fric_v)                            # without Coulomb
    d1_nc = np.einsum("pnij,pnj->pni", M, delta_nc)
    d1 = np.abs(d1_nc) + np.einsum("pnij,pj->pni", np.abs(M), cou)
    d1_signed = np.einsum("pnij,pnj->pni", M, delta)
    d1_dot = np.gradient(d1_signed, t, axis=1) if N > 1 else np.zeros_like(d1_signed)
    # fastest friction mode of the plant, eig(D'^-1 B) with B = viscous + coulomb / coulomb_vel (the slope of
    # the Coulomb tanh at rest): an explicit RK4 plant step h needs h * rate < 2.78
    B = vis + cou / cv                                            # (P, n)
    rate = np.max(np.linalg.eigvals(Dinv * B[:, None, None, :]).real, axis=-1)
    dl = np.einsum("pnij,pnj->pni", Nl, delta)
    dl_dot = np.gradient(dl, t, axis=1) if N > 1 else np.zeros_like(dl)
    u_true = np.abs(Ur + fric_v) + cou[:, None, :]
    return dict(d1=d1, d1_dot=d1_dot, stiff=rate, dl=dl, dl_dot=dl_dot, u_true=u_true, M=M, Nl=Nl, Dt=Dt, ms=ms,
                pay=pay, vis=vis, cou=cou)


def _initial_torque(nt, tm, points, q0, qd0, e0):
    """``(u0 (P, n), du (P, n))``: true torque at the start for ``a = z1d''(0) - K2 e0`` is ``u0 + K2 du``."""
    task = nt.task
    n, nz, m = task.n, task.nz, task.m
    z, zd, zdd, lam, _ = nt.references(0.0)
    S = np.array(nt.S(q0))
    drift, _ = nt.trajectory_functions()
    dr = np.array(drift(q0, qd0)).reshape(-1)
    qdd_ff = np.linalg.solve(S, np.concatenate([zdd - dr[:nz], -dr[nz:]]))
    dqdd = np.linalg.solve(S, np.concatenate([-np.asarray(e0, float), np.zeros(m)]))  # per unit K2
    u0, du = [], []
    for p in points:
        ms = np.broadcast_to(np.asarray(p.get("mass_scale", 1.0), float), (n,))
        pay = float(p.get("payload", 0.0))
        ar = np.broadcast_to(np.asarray(p.get("armature", 0.0), float), (n,))
        tau = np.array(tm.tau(q0, qd0, qdd_ff, lam, ms, pay, ar)).reshape(-1)
        fr = np.broadcast_to(np.asarray(p.get("viscous", 0.0), float), (n,)) * qd0
        u0.append(np.abs(tau + fr) + np.broadcast_to(np.asarray(p.get("coulomb", 0.0), float), (n,)))
        D = np.array(tm.D(q0, ms, pay, ar))
        du.append(D @ dqdd)
    return np.array(u0), np.array(du)


# --------------------------------------------------------------------------- the design
def _fmt(v) -> str:
    v = np.asarray(v, dtype=float)
    if v.ndim == 2:
        v = np.diag(v)
    if v.size and np.allclose(v, v.flat[0], rtol=1e-12, atol=0):
        return f"{v.flat[0]:.4g}"
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"


def _round_up(x: float) -> float:
    """``x`` to 4 significant digits, never below ``x``."""
    if x <= 0 or not math.isfinite(x):
        return x
    r = float(f"{x:.4g}")
    while r < x:
        e = math.floor(math.log10(abs(x))) - 3
        r = float(f"{r + 10.0 ** e:.4g}")
    return r


def _round(x: float) -> float:
    return float(f"{x:.4g}") if math.isfinite(x) else x


def design(task, *, box: dict | None = None, req: Requirements = Requirements(), nt=None, scale: dict | None = None,
           cache: dict | None = None) -> Design:
    """Design every run-time gain of ``task`` (module docstring); ``scale`` holds the iteration factors.

    ``scale``: ``{"wn": f, "Ks1": f or array, "Ks2": f or array, "motion_layer": f, "force_layer": f}``
    multiplies the bandwidth, the switching gains and the in-layer rates of the first design.
    ``cache`` (a dict) keeps the trajectory and the disturbance between iterations.
    """
    from hybridgen.symbolic.consistency import NumericTask, initial_state, start_offset
    nt = nt or NumericTask(task)
    box = dict(standard_box(nt) if box is None else box)
    scale = dict(scale or {})
    cache = {} if cache is None else cache
    s = task.settings
    dt, T = s.period, s.duration
    n, nz, m = task.n, task.nz, task.m
    robot = task.robot
    notes = []
    if "dist" not in cache:
        tm = _TrueModel(nt)
        traj = _trajectory(nt, req.samples, T)
        points = box_points(box, n, req.random_points, req.seed)
        dist = disturbance(nt, traj, points, true_model=tm)
        q0, qd0 = initial_state(nt)
        e0 = start_offset(nt)
        u0, du = _initial_torque(nt, tm, points, q0, qd0, e0)
        cache.update(dist=dist, traj=traj, points=points, u0=u0, du=du, e0=e0)
    dist, traj, points, u0, du, e0 = (cache[k] for k in ("dist", "traj", "points", "u0", "du", "e0"))
    umax = robot.effort_limits()
    names = robot.joint_names

    # ---- torque limits along the trajectory (no gain can lower the torque the plant needs)
    u_traj = dist["u_true"].max(axis=(0, 1))
    over = np.flatnonzero(u_traj > req.torque_margin * umax)
    if over.size:
        j = int(over[0])
        raise TaskError(f"task {task.name!r}: over the uncertainty box the plant needs |u| up to {u_traj[j]:.4g} N m "
                        f"at joint {names[j]!r} along the desired trajectory, above {req.torque_margin:g} x its "
                        f"effort limit {umax[j]:.4g}; slow the trajectory, lower the force or shrink the box",
                        "--uncertainty")

    # ---- K1, K2: motion bandwidth, sampled-loop margin, effort limits at the initial offset
    wn_zoh = max_bandwidth(dt, req.phase_margin)
    budget = req.torque_margin * umax[None] - u0                 # (P, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        k2_lim = np.where(np.abs(du) > 1e-12, budget / np.abs(du), np.inf)
    k2_max = float(np.min(k2_lim)) if np.isfinite(k2_lim).any() else np.inf
    wn_torque = math.sqrt(k2_max) if k2_max > 0 else 0.0
    wn_req = req.motion_bandwidth * scale.get("wn", 1.0)
    lam1 = req.motion_layer * scale.get("motion_layer", 1.0) / dt
    # inside the layer sigma1 ~ d1 / lambda1, so e'' + K1 e' + K2 e = sigma1' ~ d1' / lambda1 and the error is
    # about |d1'| / (lambda1 K2): K2 from the motion-error bound (peak <= half the RMS bound)
    d1dot = np.abs(dist["d1_dot"]).max(axis=(0, 1))
    wn_err = np.sqrt(d1dot / (lam1 * 0.5 * req.motion_error))
    offset = np.abs(np.asarray(e0, dtype=float)) > 0
    cap = np.where(offset, min(wn_zoh, wn_torque), wn_zoh)
    wn_c = np.minimum(np.maximum(wn_req, wn_err), cap)
    if wn_torque <= 0 and offset.any():
        raise TaskError(f"task {task.name!r}: the initial motion error leaves no torque for the motion loop within "
                        f"the effort limits; reduce initial.z1_offset", "initial")
    short = wn_c < np.maximum(wn_req, wn_err) * (1 - 1e-9)
    if short.any():
        notes.append(f"motion bandwidth capped at {_fmt(wn_c[short])} rad/s on channel(s) "
                     f"{np.flatnonzero(short).tolist()} (the sampled-loop phase margin or the effort limits); the "
                     f"motion-error bound asks for {_fmt(wn_err[short])}")
    wn_c = np.array([_round(x) for x in wn_c])
    wn = float(np.max(wn_c))
    pm, rho = zoh_phase_margin(wn, dt)
    K1, K2 = np.array([_round(2 * x) for x in wn_c]), np.array([_round(x * x) for x in wn_c])
    from hybridgen.runtime.integrate import SUBSTEP_RATE, substeps_for
    if req.integrator not in SUBSTEP_RATE:
        raise TaskError(f"unknown plant integrator {req.integrator!r}; known: {', '.join(SUBSTEP_RATE)}",
                        "--integrator")
    steps_needed = substeps_for(float(np.max(dist["stiff"])), dt, req.integrator)
    # RK4 keeps the task's substeps as a floor; the Rosenbrock step needs only its own rule
    floor = 1 if s.substeps == "auto" else int(s.substeps)
    substeps = max(floor, steps_needed) if req.integrator == "rk4" else steps_needed

    # ---- K3: force bandwidth below the sensor and contact bandwidths
    sensor = req.sensor_bandwidth or math.pi / dt
    contact = req.contact_bandwidth or math.inf
    k3 = min(req.force_bandwidth, sensor / 5.0, contact / 5.0)
    if k3 < req.force_bandwidth:
        notes.append(f"force bandwidth {req.force_bandwidth:g} rad/s lowered to {k3:.4g} rad/s (1/5 of the "
                     f"{'sensor' if sensor <= contact else 'contact'} bandwidth)")
    k3 = _round(k3)
    K3 = np.full(m, k3)

    # ---- As: reaching bandwidth well below the sampling rate
    a = _round(min(req.reaching_bandwidth, 0.1 / dt))
    if a < req.reaching_bandwidth:
        notes.append(f"reaching bandwidth lowered to {a:g} rad/s (|As| dt <= 0.1)")

    # ---- switching gains from the disturbance bounds (reaching condition)
    d1 = dist["d1"].max(axis=(0, 1))                              # (nz,)
    d2 = np.abs(dist["dl_dot"]).max(axis=(0, 1)) / k3             # (m,)
    Ks1 = np.maximum(req.safety * d1, 1e-2) * np.broadcast_to(scale.get("Ks1", 1.0), (nz,))
    Ks2 = np.maximum(req.safety * d2, 1e-2) * np.broadcast_to(scale.get("Ks2", 1.0), (m,))
    Ks1 = np.array([_round(x) for x in Ks1])
    Ks2 = np.array([_round(x) for x in Ks2])

    # ---- boundary layers: in-layer rates at a fraction of the sampled-loop limits
    lam2 = req.force_layer * scale.get("force_layer", 1.0) / dt - k3
    if lam1 <= a * 1.5:
        raise TaskError(f"the motion layer rate {lam1:g} 1/s is not above |As| = {a:g}", "--reaching-bandwidth")
    if lam2 <= a * 1.5 and "force_layer" in scale:
        lam2 = 2.0 * a                                            # iterating: the slowest force layer kept
    if lam2 <= a * 1.5:
        raise TaskError(f"K3 = {k3:g} leaves no room for the force layer at dt = {dt:g} s ((K3 + lambda2) dt = "
                        f"{req.force_layer:g}); lower --force-bandwidth", "--force-bandwidth")
    noise = float(box.get("lam_noise", (0.0, 0.0))[1])
    phi1 = np.array([_round_up(k / (lam1 - a)) for k in Ks1])
    phi2_noise = 3.0 * noise / k3
    phi2 = np.array([_round_up(max(k / (lam2 - a), phi2_noise)) for k in Ks2])
    need1 = Ks1 * dt / (2 - a * dt)
    need2 = Ks2 * dt / (2 - a * dt)

    gains = {"K1": K1, "K2": K2, "K3": K3, "As1": -a * np.eye(nz), "As2": -a * np.eye(m), "Ks1": Ks1,
             "Ks2": Ks2, "phi1": phi1, "phi2": phi2}
    peak0 = (u0 + float(np.max(K2[offset], initial=0.0)) * np.abs(du)).max(axis=0)
    rows = [
        ("K1", _fmt(K1), f"= 2 wn, wn = {_fmt(wn_c)} rad/s (asked {wn_req:g}; the motion-error bound "
                         f"|d1'|/(lambda1 K2) <= {req.motion_error / 2:g} asks {_fmt(wn_err)}; <= {wn_zoh:.4g} for a "
                         f"{req.phase_margin:g} deg phase margin at dt = {dt:g} s, <= {wn_torque:.4g} for the effort "
                         f"limits at the start where z1(0) != z1d(0))"),
        ("K2", _fmt(K2), f"= wn^2; sampled loop at the largest wn: phase margin {pm:.1f} deg >= {req.phase_margin:g}, "
                         f"closed-loop spectral radius {rho:.6f} < 1"),
        ("K3", _fmt(K3), f"force bandwidth {k3:g} rad/s <= sensor {sensor:.4g}/5, contact "
                         f"{'rigid' if contact == math.inf else f'{contact:.4g}/5'}"),
        ("As1", _fmt(-a * np.ones(nz)), f"reaching bandwidth {a:g} rad/s, |As1| dt = {a * dt:.3g} <= 0.1"),
        ("As2", _fmt(-a * np.ones(m)), f"|As2| dt = {a * dt:.3g} <= 0.1"),
        ("Ks1", _fmt(Ks1), f"> |d1| <= {_fmt(d1)} (x {req.safety:g}): max over {len(points)} plants of the box along "
                           f"{traj['t'].size} trajectory samples"),
        ("Ks2", _fmt(Ks2), f"> |d2| = |dlam'|/K3 <= {_fmt(d2)} (x {req.safety:g})"),
        ("phi1", _fmt(phi1), f"> K dt/(2 - |As| dt) = {_fmt(need1)}; in-layer rate (|As1| + Ks1/phi1) dt = "
                             f"{_fmt((a + Ks1 / phi1) * dt)} < 2"),
        ("phi2", _fmt(phi2), f"> K dt/(2 - |As| dt) = {_fmt(need2)}; (K3 + |As2| + Ks2/phi2) dt = "
                             f"{_fmt((k3 + a + Ks2 / phi2) * dt)} < 1 (one-period force delay); >= 3 x noise/K3 = "
                             f"{phi2_noise:.3g}"),
    ]
    limit = SUBSTEP_RATE[req.integrator]
    rows.append(("plant", "", f"{'RK4' if req.integrator == 'rk4' else 'Rosenbrock'} plant substeps {substeps} (task "
                              f"{s.substeps} for RK4): the fastest friction mode of the box, "
                              f"{float(np.max(dist['stiff'])):.4g} 1/s, needs dt/substeps <= {limit:g}/rate"))
    ratio = np.maximum(u_traj, peak0) / umax
    j = int(np.argmax(ratio))
    rows.append(("torque", "", "no effort limits in the robot description" if not np.isfinite(umax).any() else
                 f"design peak |u| / effort limit <= {ratio[j]:.3f} (joint {names[j]!r}: "
                 f"{max(u_traj[j], peak0[j]):.4g} of {umax[j]:.4g} N m) over the box, trajectory and start"))
    bounds = dict(d1=d1, d2=d2, dl=np.abs(dist["dl"]).max(axis=(0, 1)), u_traj=u_traj, u_start=peak0, umax=umax,
                  wn=wn_c, wn_err=wn_err, d1_dot=d1dot, substeps=substeps, integrator=req.integrator,
                  stiff=float(np.max(dist["stiff"])),
                  wn_zoh=wn_zoh, wn_torque=wn_torque, phase_margin=pm, rho=rho, lam1=lam1, lam2=lam2,
                  points=len(points), samples=int(traj["t"].size))
    base_gains, base_rows = baseline_gains(nt, traj, K1, K2)
    gains.update(base_gains)
    rows += base_rows
    from hybridgen.spec.gains import Gains
    Gains(**{k: gains.get(k, np.asarray(getattr(task.gains, k))) for k in Gains.DEFAULTS}).validate(
        "tune", period=dt)
    return Design(task.name, gains, rows, bounds, box, req, notes, dt)


#: Bandwidth (rad/s) and damping ratio of the Raibert-Craig motion loop the baseline design asks for
#: (docs/baselines.md: Kp_rc ~ 100 diag(Lambda_z), Kd_rc ~ 20 diag(Lambda_z)).
RC_BANDWIDTH, RC_DAMPING = 10.0, 1.0
#: The impedance law's target mass over the largest contact-direction inertia A^-1 along the trajectory
#: (stable for 0 < A^-1 / M_imp < 2 on the true plant: docs/baselines.md).
IMP_MASS_MARGIN = 1.25


def baseline_gains(nt, traj, K1, K2) -> tuple[dict, list]:
    """The gains of the baseline laws of :data:`hybridgen.interface.LAWS` from the task's model.

    * ``rc``: ``Kp_rc = wn^2 diag(Lambda_z)``, ``Kd_rc = 2 zeta wn diag(Lambda_z)`` with the
      task-space inertia ``Lambda_z = Q1^T D Q1``, its largest diagonal over the trajectory samples
      (wn = :data:`RC_BANDWIDTH`, zeta = :data:`RC_DAMPING`): the Jacobian-transpose loop is not
      inertia-normalised, so its gains scale with each coordinate's inertia;
    * ``osc``: the motion loop of the design, ``Kp_os = K2``, ``Kd_os = K1`` (the same
      ``e'' + K1 e' + K2 e = 0`` as ``ctc``, ``imp`` and the VSC's sliding surface);
    * ``imp``: ``M_imp`` = :data:`IMP_MASS_MARGIN` times the largest contact-direction inertia
      ``A^-1`` along the trajectory, ``D_imp = 2 sqrt(K_imp M_imp)`` (critically damped target);
    * the force PI gains (``Kf_rc Ki_rc Kf_os Ki_os``), ``K_imp`` and ``Kn_os``: the interface
      defaults (docs/baselines.md: stable on a stiff contact with one period of delay).

    Parameters
    ----------
    nt : hybridgen.symbolic.consistency.NumericTask
        The task.
    traj : dict
        The design's trajectory samples (``Q``: configurations).
    K1, K2 : numpy.ndarray
        The designed motion gains (nz,).

    Returns
    -------
    gains : dict
        Name -> array of every baseline gain.
    rows : list
        ``(gain, value text, rule text)`` rows of the printed design.
    """
    M = nt.model
    task = nt.task
    nz, m = task.nz, task.m
    lam_z = ca.Function("lambda_z", [M.q], [ca.diag(ca.mtimes([M.Q1.T, M.D, M.Q1]))])
    Q = np.asarray(traj["Q"], dtype=float)
    diag_l = np.max([np.array(lam_z(q)).reshape(-1) for q in Q], axis=0)
    a_inv = np.max([np.diag(np.linalg.inv(np.array(nt.A(q)))) for q in Q], axis=0)
    wn, zeta = RC_BANDWIDTH, RC_DAMPING
    defaults = {f.name: np.full(nz if f.shape == ("nz",) else m, float(f.default)) for f in interface.GAINS
                if f.name in ("Kf_rc", "Ki_rc", "Kf_os", "Ki_os", "Kn_os", "K_imp")}
    M_imp = np.array([_round(IMP_MASS_MARGIN * x) for x in a_inv])
    out = {"Kp_rc": np.array([_round(wn * wn * x) for x in diag_l]),
           "Kd_rc": np.array([_round(2 * zeta * wn * x) for x in diag_l]),
           "Kp_os": np.asarray(K2, dtype=float).copy(), "Kd_os": np.asarray(K1, dtype=float).copy(),
           "M_imp": M_imp, "D_imp": np.array([_round(2 * math.sqrt(k * mm)) for k, mm in
                                              zip(defaults["K_imp"], M_imp)]), **defaults}
    rows = [
        ("Kp_rc", _fmt(out["Kp_rc"]), f"rc: = wn^2 diag(Lambda_z), wn = {wn:g} rad/s, Lambda_z = Q1^T D Q1 up to "
                                      f"{_fmt(diag_l)} along the trajectory"),
        ("Kd_rc", _fmt(out["Kd_rc"]), f"rc: = 2 zeta wn diag(Lambda_z), zeta = {zeta:g}"),
        ("Kp_os", _fmt(out["Kp_os"]), "osc: = K2 (the design's motion loop e'' + K1 e' + K2 e = 0)"),
        ("Kd_os", _fmt(out["Kd_os"]), "osc: = K1"),
        ("M_imp", _fmt(M_imp), f"imp: = {IMP_MASS_MARGIN:g} x the contact-direction inertia A^-1 <= {_fmt(a_inv)} "
                               f"along the trajectory (stable for A^-1 / M_imp < 2)"),
        ("D_imp", _fmt(out["D_imp"]), "imp: = 2 sqrt(K_imp M_imp) (critically damped target impedance)"),
    ]
    rows += [(k, _fmt(v), f"{interface.gain(k).doc.split(':')[0]}: the interface default (docs/baselines.md)")
             for k, v in defaults.items()]
    return out, rows


def failure_reason(d: Design, final, n: int) -> str:
    """One line: which bounds the final sweep misses, by how much, what limited the design, what to change.

    Parameters
    ----------
    d : Design
        The final design.
    final : hybridgen.design.validate.Validation
        Its final sweep.
    n : int
        The plants the final sweep was to run.

    Returns
    -------
    str
        The reason, e.g. ``misses motion on the 200-plant sweep (worst atan2(r11, r01) 2.96e-03 > 2e-03) ...``.
    """
    fails = final.failures()
    s = final.summary()
    parts = []
    if "motion" in fails:
        rc = np.array([r["rms_coord"] for r in final.runs if r["status"] == 0])
        if rc.size:
            worst = np.nanmax(rc, axis=0)
            j = int(np.argmax(worst))
            name = final.coord_names[j] if j < len(final.coord_names) else f"z1[{j}]"
            parts.append(f"worst coordinate {name}: {worst[j]:.3g} > {d.requirements.motion_error:g}")
    for key, tag in (("rms_force", "force"), ("rms_torque_rate", "torque_rate"), ("torque_ratio", "torque")):
        if tag in fails:
            parts.append(f"{key} {s[key]['max']:.3g} > {s[key]['limit']:g}")
    if "failed" in fails:
        bad = [r for r in final.runs if r["status"] != 0]
        parts.append(f"{len(bad)} run(s) failed (status {bad[0]['status']})")
    capped = [x for x in d.notes if x.startswith("motion bandwidth capped")]
    limit = f"; {capped[-1]}" if capped else ""
    return (f"the design misses {', '.join(fails)} on the {n}-plant sweep ({'; '.join(parts)}{limit}); "
            f"relax the bound (--motion-error, --force-error, --torque-rate), narrow --uncertainty or shorten "
            f"[control] period")


def format_design(d: Design) -> str:
    """The design printed gain by gain with the bound each satisfies."""
    head = f"{d.task}: gains designed at dt = {d.period:g} s over the box " + \
        ", ".join(f"{k}={_bound(lo)}..{_bound(hi)}" for k, (lo, hi) in d.box.items())
    lines = [head]
    w = max(len(r[1]) for r in d.rows)
    for g, v, b in d.rows:
        lines.append(f"  {g:6s} {v:{w}s}  {b}")
    lines += [f"  note: {x}" for x in d.notes]
    return "\n".join(lines)


def gains_for_file(gains: dict) -> dict:
    """Compact TOML values of designed gains (scalars where every entry is equal, diagonals of matrices)."""
    out = {}
    for k, v in gains.items():
        v = np.asarray(v, dtype=float)
        if v.ndim == 2:
            if np.count_nonzero(v - np.diag(np.diag(v))):
                out[k] = [[float(x) for x in row] for row in v]
                continue
            v = np.diag(v)
        out[k] = float(v.flat[0]) if v.size and np.all(v == v.flat[0]) else [float(x) for x in v]
    return out


# --------------------------------------------------------------------------- design + validation loop
def tune(task_path: str, *, box: dict | None = None, req: Requirements = Requirements(), n_tune: int = 50,
         n: int = 200, build_dir: str = os.path.join("out", "packages"), executor=None, rounds: int = 4,
         progress=None, law: str = interface.DESIGN_LAW, time_budget: float | None = None):
    """Design, generate, validate on ``n_tune`` plants and iterate; then validate on ``n`` plants.

    Returns ``(design, validation)`` (:class:`Design`, :class:`hybridgen.design.validate.Validation`)
    and the list of ``(round, design, validation)`` of the iteration.  ``progress`` (a callable
    taking a line) gets the stages and, during every sweep, a line with the runs done and an ETA;
    ``time_budget`` (s, None: unlimited) bounds the whole call: when it is spent (checked after
    every chunk of runs) :class:`hybridgen.errors.BudgetError` names the stage and what the rounds
    so far missed.
    """
    from hybridgen.errors import BudgetError
    from hybridgen.study.progress import Budget, Progress
    budget = Budget(time_budget)
    from hybridgen.codegen import generate
    from hybridgen.codegen.reuse import is_reuse_possible, source_hash
    from hybridgen.design.validate import runner as validation_runner, validate
    from hybridgen.runtime import load
    from hybridgen.symbolic.consistency import NumericTask
    from hybridgen.spec.task import find_task
    from hybridgen.symbolic.task import load_task
    say = progress or (lambda msg: None)
    task_path = find_task(task_path)
    task = load_task(task_path)
    nt = NumericTask(task)
    box = dict(standard_box(nt), **(box or {}))     # the entries ``box`` names, the standard box for the rest
    say(f"{task.name}: disturbance bound along the trajectory over the box")
    cache, scale = {}, {}
    d = design(task, box=box, req=req, nt=nt, cache=cache)
    folder = os.path.join(build_dir, task.name)
    digest = source_hash(task_path, "double")
    if not is_reuse_possible(folder, digest):
        say(f"{task.name}: generating the package in {folder}")
        generate(task, folder, real="double", source_hash=digest)
    pkg = load(folder)
    limits = d.bounds["umax"]
    history = []
    # one pool (or one scatter of the package) for every sweep of the design; sequential sweeps
    # stop at the first plant that misses (hybridgen.design.validate, module docstring)
    with validation_runner(pkg.folder, executor) as runner:
        def missed():
            return "; ".join(f"round {k} missed {', '.join(v.failures(req.tune_margin)) or 'nothing'}"
                             for k, _, v in history) or "no round finished"

        def iterate(fails, r, stopped_after):
            """The next design from what each failed bound asks for; None when it cannot change any more."""
            nonlocal d
            if "failed" in fails or "torque_rate" in fails:
                scale["motion_layer"] = scale.get("motion_layer", 1.0) * 0.5
                scale["force_layer"] = scale.get("force_layer", 1.0) * 0.5
            if "motion" in fails:
                # the error inside the layer is about d / lambda1 filtered by the sliding surface (wn):
                # a faster layer (up to lambda1 dt = 1) and a higher bandwidth (within the limits)
                scale["motion_layer"] = min(scale.get("motion_layer", 1.0) * 1.5, 1.0 / req.motion_layer)
                scale["wn"] = scale.get("wn", 1.0) * 1.5
            if "force" in fails:
                scale["Ks2"] = np.asarray(scale.get("Ks2", 1.0)) * 2.0
            if "torque" in fails:
                scale["wn"] = scale.get("wn", 1.0) * 0.7
            d.notes.append(f"{r} missed {', '.join(fails)}"
                           f"{f' (stopped after {stopped_after} plants)' if stopped_after else ''}: iterating")
            notes, previous = d.notes, d
            d = design(task, box=box, req=req, nt=nt, cache=cache, scale=scale)
            d.notes = notes + d.notes
            if all(np.array_equal(np.asarray(previous.gains[k]), np.asarray(d.gains[k])) for k in d.gains):
                # every iteration factor is at its cap (bandwidth, layers): another round would rerun the
                # same gains; stop, and say what limits the design
                d = previous
                d.notes.append(f"{r}: the iteration cannot change the design any more (the bandwidth and "
                               f"the boundary layers are at their limits at dt = {d.period:g} s): stopped")
                return False
            return True

        r = 0
        while True:
            while r < rounds:
                r += 1
                say(f"{task.name}: round {r}: validating on {n_tune} plants")
                try:
                    budget.check(f"before round {r}")
                    v = validate(pkg.folder, n_tune, d.gains, box=box, limits=limits, req=req, seed=1000 + r - 1,
                                 law=law, substeps=d.bounds["substeps"], integrator=d.bounds["integrator"],
                                 sequential=True, margin=req.tune_margin, runner=runner, budget=budget,
                                 progress=Progress(f"{task.name}: round {r}", n_tune, progress))
                except BudgetError as exc:
                    raise BudgetError(f"tune {task.name}: {exc} in round {r}: the design did not converge in "
                                      f"time ({missed()}); raise --time-budget, lower --n-tune or widen the "
                                      f"bounds") from None
                history.append((r, d, v))
                fails = v.failures(margin=req.tune_margin)
                if not fails or r == rounds or not iterate(fails, f"round {r}", len(v.runs) if v.stopped else 0):
                    break
            # the last round's plants count when that round met every bound (at the stricter tuning margin)
            prior = history[-1][2] if history and history[-1][1] is d and not history[-1][2].failures(
                margin=req.tune_margin) else None
            say(f"{task.name}: final validation on {n} plants" +
                (f" ({len(prior.runs)} of them from round {history[-1][0]})" if prior is not None else ""))
            try:
                budget.check("before the final validation")
                final = validate(pkg.folder, n, d.gains, box=box, limits=limits, req=req, seed=0, law=law,
                                 substeps=d.bounds["substeps"], integrator=d.bounds["integrator"], sequential=True,
                                 margin=1.0, prior=prior, runner=runner, budget=budget,
                                 progress=Progress(f"{task.name}: final validation", n - (len(prior.runs) if prior
                                                                                          else 0), progress))
            except BudgetError as exc:
                raise BudgetError(f"tune {task.name}: {exc} in the final validation on {n} plants ({missed()}); "
                                  f"raise --time-budget or lower --n") from None
            fails = final.failures()
            # a miss of the final sweep, after a round that met every bound on fewer plants, is one more
            # round's result: iterate while rounds remain (its plants are drawn afresh in the next round)
            if not fails or r >= rounds or history[-1][1] is not d or \
                    not iterate(fails, f"the final validation after round {r}", len(final.runs) if final.stopped
                                else 0):
                break
    return d, final, history
