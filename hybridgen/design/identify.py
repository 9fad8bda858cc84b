"""Model identification from logs: ``hybridgen excite`` and ``hybridgen identify`` (design-time tools).

The joint torques of a rigid arm are linear in its parameters::

    u = Y(q, q', q'') pi + diag(q'') armature + diag(q') viscous + diag(tanh(q' / coulomb_vel)) coulomb

``Y`` is Pinocchio's joint-torque regressor (``pin.computeJointTorqueRegressor``; ``pi`` the 10
dynamic parameters of every body, Pinocchio's order ``m, m c, I`` about the joint frame).

**Excitation** (:func:`design_excitation`): a free-space joint trajectory, a finite Fourier series
per joint about a centre configuration lifted off the task's surface, faded in and out by a
septic window (it starts and ends at rest)::

    q(t) = q_c + w(t) sum_l (a_l sin(l wf t) + b_l (cos(l wf t) - 1))

whose coefficients are chosen (random search, then a local search) for the smallest condition
number of the column-normalised base regressor along the trajectory, within the position
limits (less a margin), velocity and torque limits (a fraction of the URDF's) and with every
constraint residual ``F(q)`` above a clearance.  :func:`run_excitation` tracks it on a plant (the
project's C plant, or MuJoCo) with a joint PD around the model's inverse dynamics and logs
``t, q, qdot, u`` in the layout of ``simulate``'s logs.

**Identification** (:func:`identify`): the logged ``q`` and ``qdot`` smoothed by a non-causal
Savitzky-Golay filter, and one sample per control period at its midpoint (the log's ``u_k`` is
held over ``[t_k, t_k+1]``): ``q``, ``q'`` the means of its ends, ``q''`` the velocity difference
over the period (:func:`samples_from_logs`); samples in contact (``lam != 0``) are dropped.
The base parameters (independent regressor columns, armature and friction first) are
estimated by least squares, with their standard errors from the residual.  The full parameter
vector is the least-squares solution regularised toward the description's inertial parameters
(a small weight: the identifiable combinations are the data's, the others the URDF's), and the
regularisation is raised until every body is physically consistent (positive mass, an inertia
about the centre of mass that :class:`~hybridgen.symbolic.robot.Robot` accepts).
"""

from __future__ import annotations

import math
import os
import re
import tomllib

import numpy as np
import pinocchio as pin

from hybridgen.errors import ArgumentError, TaskError

__all__ = ["savgol", "regressor", "base_columns", "load_log", "identify", "Identification", "Excitation",
           "design_excitation", "run_excitation", "write_identified", "rewrite_identified", "MIN_SAMPLES",
           "PARAM_NAMES"]

#: Fewest usable samples of a log set.
MIN_SAMPLES = 200
#: Names of a body's 10 dynamic parameters (Pinocchio's order).
PARAM_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


# ----------------------------------------------------------------------------- signals
def savgol(x: np.ndarray, dt: float, window: int = 21, order: int = 4, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay filter (non-causal) of the rows of ``x`` (N x k), derivative ``deriv``.

    The polynomial of degree ``order`` fitted by least squares to the ``window`` samples centred on
    each sample (at the ends, to the first or last ``window`` samples) is evaluated, or
    differentiated, there.
    """
    x = np.asarray(x, dtype=float)
    N = x.shape[0]
    w = int(window) | 1
    if N < w:
        raise ArgumentError(f"a log of {N} samples is shorter than the filter window of {w}")
    h = w // 2
    t = np.arange(-h, h + 1, dtype=float)
    V = np.vander(t, order + 1, increasing=True)              # w x (order+1)
    P = np.linalg.pinv(V)                                      # (order+1) x w: polynomial coefficients
    coef = P[deriv] * math.factorial(deriv) / dt ** deriv
    out = np.empty_like(x)
    # interior: a correlation with the centre row
    acc = np.zeros((N - 2 * h,) + x.shape[1:])
    for i in range(w):
        acc += coef[i] * x[i:N - 2 * h + i]
    out[h:N - h] = acc
    # ends: the polynomial of the first / last window evaluated off-centre
    for side in (0, 1):
        seg = x[:w] if side == 0 else x[N - w:]
        c = P @ seg.reshape(w, -1)                              # (order+1) x k
        for j in range(h):
            k = j if side == 0 else N - h + j
            s = (j - h) if side == 0 else (j + 1)
            d = np.zeros(order + 1)
            for p in range(deriv, order + 1):
                d[p] = math.factorial(p) / math.factorial(p - deriv) * s ** (p - deriv)
            out[k] = (d @ c).reshape(x.shape[1:]) / dt ** deriv
    return out


# ----------------------------------------------------------------------------- regressor
def regressor(robot, Q, Qd, Qdd) -> np.ndarray:
    """Stacked regressor ``(N n) x 13 n`` of ``u`` in ``[pi (10 n), armature (n), viscous (n), coulomb (n)]``.

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
    Q, Qd, Qdd : ndarray (N, n)

    Returns
    -------
    ndarray
    """
    model, data = robot.model, robot.model.createData()
    n = robot.nq
    Q, Qd, Qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (Q, Qd, Qdd))
    N = Q.shape[0]
    iv = [model.joints[j.index].idx_v for j in robot.joints]
    cols = [10 * (j.index - 1) for j in robot.joints]
    out = np.zeros((N * n, 13 * n))
    for i in range(N):
        Y = pin.computeJointTorqueRegressor(model, data, robot.pin_q(Q[i]), robot.pin_v(Qd[i]), robot.pin_v(Qdd[i]))
        rows = slice(i * n, (i + 1) * n)
        blk = np.asarray(Y)[iv]
        for k, c in enumerate(cols):
            out[rows, 10 * k:10 * k + 10] = blk[:, c:c + 10]
        out[rows, 10 * n:11 * n] = np.diag(Qdd[i])
        out[rows, 11 * n:12 * n] = np.diag(Qd[i])
        out[rows, 12 * n:13 * n] = np.diag(np.tanh(Qd[i] / robot.coulomb_vel))
    return out


def param_names(robot) -> list:
    """Names of the 13 n parameters of :func:`regressor` (``m_1``, ..., ``armature_<joint>``...)."""
    out = [f"{p}_{j.name}" for j in robot.joints for p in PARAM_NAMES]
    for kind in ("armature", "viscous", "coulomb"):
        out += [f"{kind}_{j.name}" for j in robot.joints]
    return out


def base_columns(W: np.ndarray, tol: float = 1e-8) -> list:
    """Indices of independent columns of ``W`` (armature and friction first, then the inertial ones).

    Greedy Gram-Schmidt on the column-normalised matrix: a column is kept when its component
    orthogonal to the kept ones exceeds ``tol`` of its norm.
    """
    p = W.shape[1]
    n = p // 13
    order = list(range(10 * n, p)) + list(range(10 * n))
    norms = np.linalg.norm(W, axis=0)
    basis = []
    keep = []
    for c in order:
        if norms[c] <= 0:
            continue
        v = W[:, c] / norms[c]
        for b in basis:
            v = v - (b @ v) * b
        for b in basis:  # twice is enough (re-orthogonalisation)
            v = v - (b @ v) * b
        r = np.linalg.norm(v)
        if r > tol:
            basis.append(v / r)
            keep.append(c)
    return sorted(keep)


# ----------------------------------------------------------------------------- logs
def load_log(path: str, n: int) -> dict:
    """``{t, q, qdot, u, lam}`` of a log (``.npz`` of ``simulate``/``excite``, or its ``.csv``).

    Raises
    ------
    ArgumentError
        Missing or unreadable file, missing columns, wrong joint count, NaN, too short, uneven time.
    """
    if not os.path.isfile(path):
        raise ArgumentError(f"log {path}: no such file")
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext == ".npz":
            with np.load(path, allow_pickle=False) as z:
                data = {k: np.asarray(z[k], dtype=float) for k in ("t", "q", "qdot", "u", "lam") if k in z.files}
        elif ext == ".csv":
            data = _read_csv(path)
        else:
            raise ArgumentError(f"log {path}: use a .npz or .csv log (the layout of simulate's logs)")
    except (OSError, ValueError, KeyError) as exc:
        raise ArgumentError(f"log {path}: cannot read it ({str(exc).splitlines()[0] if str(exc) else exc!r})") \
            from None
    for k in ("t", "q", "u"):
        if k not in data:
            raise ArgumentError(f"log {path}: no {k!r} (a log needs t, q, qdot, u)")
    t = data["t"].reshape(-1)
    out = {"t": t}
    for k in ("q", "qdot", "u"):
        if k not in data:
            continue
        a = data[k].reshape(len(data[k]), -1) if data[k].ndim else data[k].reshape(1, -1)
        if a.shape[1] != n:
            raise ArgumentError(f"log {path}: {k} has {a.shape[1]} joints, the task's robot has {n}")
        if a.shape[0] != t.size:
            raise ArgumentError(f"log {path}: {k} has {a.shape[0]} rows, t has {t.size}")
        out[k] = a
    if "lam" in data:
        lam = data["lam"].reshape(t.size, -1) if data["lam"].size else np.zeros((t.size, 0))
        out["lam"] = lam
    for k, a in out.items():
        if not np.all(np.isfinite(a)):
            bad = int(np.argmax(~np.all(np.isfinite(a.reshape(t.size, -1)), axis=1)))
            raise ArgumentError(f"log {path}: {k} is not finite (NaN or Inf) at row {bad}")
    if t.size < MIN_SAMPLES:
        raise ArgumentError(f"log {path}: {t.size} samples is too short (at least {MIN_SAMPLES})")
    dt = np.diff(t)
    if not (np.all(dt > 0) and np.ptp(dt) <= 1e-6 * np.mean(dt) + 1e-12):
        raise ArgumentError(f"log {path}: t must be evenly spaced and increasing (a fixed control period)")
    out["dt"] = float(np.mean(dt))
    return out


def _read_csv(path: str) -> dict:
    import csv
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError("empty file")
    head = [re.sub(r"\s*\[.*\]$", "", h).strip() for h in rows[0]]
    vals = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float).reshape(-1, len(head))
    out = {}
    for name in ("t", "q", "qdot", "u", "lam"):
        idx = [i for i, h in enumerate(head) if h == name or h.startswith(name + ":")]
        if idx:
            out[name] = vals[:, idx] if name != "t" else vals[:, idx[0]]
    return out


# ----------------------------------------------------------------------------- identification
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    armature, viscous, coulomb : ndarray (n,)
    coulomb_vel : float
    inertial : ndarray (n, 10)
        Physically consistent dynamic parameters of the bodies.
    base : list of (name, value, standard error)
        The base parameters (independent regressor columns).
    residual_rms : ndarray (n,)
        RMS torque residual per joint of the fit (N m).
    torque_rms : ndarray (n,)
        RMS of the fitted torques per joint (N m).
    samples : int
    condition : float
        Condition number of the column-normalised base regressor.
    regularisation : float
        Final weight of the pull toward the description's inertial parameters.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def table(self) -> dict:
        """The ``[robot.identified]`` table (lists of floats)."""
        return {"armature": [float(x) for x in self.armature], "viscous": [float(x) for x in self.viscous],
                "coulomb": [float(x) for x in self.coulomb], "coulomb_vel": float(self.coulomb_vel),
                "inertial": [float(x) for x in self.inertial.reshape(-1)]}

    def lines(self, joints) -> list:
        """A summary: per joint armature, viscous, Coulomb friction with standard errors, residual torque."""
        se = {name: s for name, _, s in self.base}
        out = [f"identified from {self.samples} samples: base regressor {len(self.base)} columns, condition "
               f"{self.condition:.3g}, regularisation {self.regularisation:.1e}",
               f"  {'joint':<16} {'armature kg m^2':>20} {'viscous N m s/rad':>20} {'coulomb N m':>20} "
               f"{'residual N m':>13} {'of RMS u':>9}"]

        def cell(kind, j, v):
            s = se.get(f"{kind}_{j}")
            return f"{v:10.4g} +-{s:8.2g}" if s is not None else f"{v:10.4g} (comb.)"
        for k, j in enumerate(joints):
            out.append(f"  {j:<16} {cell('armature', j, self.armature[k]):>20} "
                       f"{cell('viscous', j, self.viscous[k]):>20} "
                       f"{cell('coulomb', j, self.coulomb[k]):>20} {self.residual_rms[k]:13.3e} "
                       f"{self.residual_rms[k] / max(self.torque_rms[k], 1e-300):9.2e}")
        return out


def _consistent(pi10: np.ndarray) -> bool:
    """A body :class:`~hybridgen.symbolic.robot.Robot` accepts: positive mass, a positive definite inertia about
    the centre of mass satisfying the triangle inequality (within the Robot's tolerance)."""
    from hybridgen.symbolic.robot import INERTIA_TOL, TRIANGLE_TOL
    if not pi10[0] > 0:
        return False
    if not np.all(np.isfinite(pi10)):
        return False
    Y = pin.Inertia.FromDynamicParameters(np.asarray(pi10, dtype=float))
    try:
        eig = np.linalg.eigvalsh(0.5 * (Y.inertia + Y.inertia.T))
    except np.linalg.LinAlgError:
        return False
    scale = max(float(np.max(np.abs(eig))), 1e-300)
    return bool(eig[0] > INERTIA_TOL * scale and eig[0] + eig[1] >= eig[2] * (1 - TRIANGLE_TOL))


def samples_from_logs(robot, logs: list, *, window: int = 5, order: int = 4) -> tuple:
    """``(Q, Qd, Qdd, U)`` of the free-space samples of the logs, one per control period (module docstring).

    ``q`` and ``qdot`` are smoothed by a Savitzky-Golay filter (``window`` samples, ``order``; a log
    without ``qdot`` gets it as the filter's derivative of ``q``); the torque ``u_k`` was held over
    ``[t_k, t_k+1]``, so its sample is the period's midpoint: ``q``, ``q'`` the means of the two ends and
    ``q''`` their velocity difference over the period (exact to second order in the period).
    """
    Qs, Qds, Qdds, Us = [], [], [], []
    w = int(window) | 1
    h = w // 2
    for lg in logs:
        q, u, dt = lg["q"], lg["u"], lg["dt"]
        qs = savgol(q, dt, w, order, 0) if w > 1 else q
        qd = lg.get("qdot")
        qds = savgol(q, dt, max(w, order + 3) | 1, order, 1) if qd is None else (
            savgol(qd, dt, w, order, 0) if w > 1 else qd)
        Qm, Qdm = 0.5 * (qs[1:] + qs[:-1]), 0.5 * (qds[1:] + qds[:-1])
        A = (qds[1:] - qds[:-1]) / dt
        keep = np.zeros(len(q) - 1, dtype=bool)
        keep[h:len(q) - 1 - h] = True
        if "lam" in lg and lg["lam"].size:
            free = np.abs(lg["lam"]).max(axis=1) <= 1e-9
            keep &= free[1:] & free[:-1]
        Qs.append(Qm[keep])
        Qds.append(Qdm[keep])
        Qdds.append(A[keep])
        Us.append(u[:-1][keep])
    return tuple(np.concatenate(a) for a in (Qs, Qds, Qdds, Us))


def identify(robot, logs: list, *, window: int = 5, order: int = 4, reg: float = 1e-6,
             prior_robot=None, max_rows: int = 6000) -> Identification:
    """Identify armature, joint friction and inertial parameters of ``robot`` from logs (module docstring).

    Parameters
    ----------
    robot : hybridgen.symbolic.robot.Robot
        The controller's model (its description's inertial parameters are the prior).
    logs : list of dict
        From :func:`load_log`.
    window, order : int
        Savitzky-Golay window (samples, odd) and polynomial order.
    reg : float
        Initial relative weight of the pull toward the prior inertial parameters.
    prior_robot : Robot, optional
        The robot whose inertial parameters are the prior (default ``robot``).
    max_rows : int
        At most this many samples are used (evenly spaced).

    Returns
    -------
    Identification

    Raises
    ------
    ArgumentError
        Too few free-space samples, or a log that does not excite every joint.
    """
    n = robot.nq
    Q, Qd, Qdd, U = samples_from_logs(robot, logs, window=window, order=order)
    if len(Q) < MIN_SAMPLES:
        raise ArgumentError(f"the logs have {len(Q)} free-space samples (at least {MIN_SAMPLES}); identification "
                            f"needs the tool off the surface (lam = 0): use a log of `hybridgen excite`")
    span = Q.max(axis=0) - Q.min(axis=0)
    vel = np.abs(Qd).max(axis=0)
    dead = [robot.joint_names[j] for j in range(n) if span[j] < 1e-3 or vel[j] < 1e-2]
    if dead:
        raise ArgumentError(f"the logs do not excite joint(s) {', '.join(dead)} (they hardly move): identification "
                            f"needs every joint to move, e.g. a log of `hybridgen excite`")
    if len(Q) > max_rows:
        idx = np.unique(np.linspace(0, len(Q) - 1, max_rows).round().astype(int))
        Q, Qd, Qdd, U = Q[idx], Qd[idx], Qdd[idx], U[idx]
    W = regressor(robot, Q, Qd, Qdd)
    tau = U.reshape(-1)
    base = base_columns(W)
    needed = list(range(10 * n, 13 * n))
    lost = [c for c in needed if c not in base and np.linalg.norm(W[:, c]) > 0]
    Wb = W[:, base]
    sc = np.linalg.norm(Wb, axis=0)
    sv = np.linalg.svd(Wb / sc, compute_uv=False)
    cond = float(sv[0] / sv[-1])
    if cond > 1e8:
        raise ArgumentError(f"the logs do not excite the dynamics enough (condition number {cond:.3g} of the base "
                            f"regressor); use a richer trajectory, e.g. `hybridgen excite`")
    # base parameters and their standard errors
    theta_b, *_ = np.linalg.lstsq(Wb / sc, tau, rcond=None)
    theta_b = theta_b / sc
    r = tau - Wb @ theta_b
    dof = max(len(tau) - len(base), 1)
    sigma2 = float(r @ r) / dof
    cov = sigma2 * np.linalg.inv((Wb / sc).T @ (Wb / sc)) / np.outer(sc, sc)
    names = param_names(robot)
    base_out = [(names[c], float(theta_b[i]), float(math.sqrt(max(cov[i, i], 0.0)))) for i, c in enumerate(base)]
    # the full, physically consistent parameter vector: regularised toward the prior inertial parameters
    prior = (prior_robot or robot).inertial_parameters().reshape(-1)
    p = W.shape[1]
    norms = np.linalg.norm(W, axis=0)
    rho = float(np.median(norms[norms > 0]))                 # the typical column norm
    colscale = np.maximum(norms, 1e-3 * rho)
    Ws = W / colscale
    prior_full = np.concatenate([prior, np.zeros(3 * n)])
    # the pull acts on the parameters themselves (a column the data hardly sees is held at the prior):
    # weight rho / colscale on the scaled unknowns
    reg_w = np.concatenate([rho / colscale[:10 * n], np.zeros(3 * n)])
    # armature and friction are >= 0: a negative one is fixed at 0 and the rest re-solved (an active set)
    lam = reg
    for _ in range(14):
        free = np.ones(p, dtype=bool)
        for _ in range(3 * n + 1):
            A = np.vstack([Ws[:, free], math.sqrt(lam) * np.diag(reg_w)[:, free]])
            b = np.concatenate([tau, math.sqrt(lam) * reg_w * colscale * prior_full])
            sol, *_ = np.linalg.lstsq(A, b, rcond=None)
            th = np.zeros(p)
            th[free] = sol
            th = th / colscale
            neg = [c for c in range(10 * n, p) if free[c] and th[c] < 0]
            if not neg:
                break
            free[neg] = False
        pis = th[:10 * n].reshape(n, 10)
        if all(_consistent(x) for x in pis):
            break
        lam *= 10
    else:
        raise ArgumentError("no physically consistent model fits the logs (a body with a negative mass or an "
                            "impossible inertia even with a strong pull toward the description); check the log's "
                            "torques and joint order")
    res = (tau - W @ th).reshape(-1, n)
    return Identification(armature=np.maximum(th[10 * n:11 * n], 0.0), viscous=np.maximum(th[11 * n:12 * n], 0.0),
                          coulomb=np.maximum(th[12 * n:], 0.0), coulomb_vel=robot.coulomb_vel, inertial=pis,
                          base=base_out, residual_rms=np.sqrt(np.mean(res ** 2, axis=0)),
                          torque_rms=np.sqrt(np.mean(U ** 2, axis=0)), samples=len(Q), condition=cond,
                          regularisation=lam, combined=[names[c] for c in lost], theta=th, p=p)


# ----------------------------------------------------------------------------- writing the task file
_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\]?\s*(#.*)?$")


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    x = float(v)
    if not math.isfinite(x):
        raise TaskError(f"cannot write the non-finite value {x!r}", "--write")
    return repr(x)


def rewrite_identified(text: str, table: dict, comment: str | None = None) -> str:
    """``text`` of a task file with its ``[robot.identified]`` table replaced by ``table`` (appended at the end)."""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    out, skip = [], False
    for line in lines:
        m = _HEADER.match(line)
        if m:
            skip = m.group(1).strip() == "robot.identified"
        if not skip:
            out.append(line)
    data = tomllib.loads("".join(out))
    if isinstance(data.get("robot"), dict) and "identified" in data["robot"]:
        raise TaskError("the task file gives robot.identified as dotted or inline keys; move them into a "
                        "[robot.identified] table to use --write", "--write")
    while out and not out[-1].strip():
        out.pop()
    block = ["\n"] + ([f"# {comment}\n"] if comment else []) + ["[robot.identified]\n"]
    block += [f"{k} = {_fmt(v)}\n" for k, v in table.items()]
    result = "".join(out + block)
    back = tomllib.loads(result)["robot"]["identified"]
    for k, v in table.items():
        if not np.allclose(np.asarray(back[k], float), np.asarray(v, float), rtol=1e-15, atol=0):
            raise TaskError(f"the rewritten [robot.identified] reads {k} = {back[k]!r}", "--write")  # pragma: no cover
    return result


def write_identified(path: str, table: dict, comment: str | None = None) -> str:
    """Rewrite the ``[robot.identified]`` table of the task file ``path`` (atomically); returns ``path``."""
    from hybridgen.design.taskfile import rewrite_file
    return rewrite_file(path, lambda text: rewrite_identified(text, table, comment))


# ----------------------------------------------------------------------------- excitation
def _window(t, T, ramp):
    """Fade-in over ``[0, ramp]`` and fade-out over ``[T - ramp, T]`` (the septic smoothstep: three continuous
    derivatives, so that the torques are smooth for the Savitzky-Golay filter): (w, w', w'')."""
    t = np.asarray(t, dtype=float)
    w, wd, wdd = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
    for side in (0, 1):
        s = t / ramp if side == 0 else (T - t) / ramp
        sgn = 1.0 if side == 0 else -1.0
        m = s < 1
        x = np.clip(s[m], 0, 1)
        w[m] = 35 * x ** 4 - 84 * x ** 5 + 70 * x ** 6 - 20 * x ** 7
        wd[m] = sgn * (140 * x ** 3 - 420 * x ** 4 + 420 * x ** 5 - 140 * x ** 6) / ramp
        wdd[m] = (420 * x ** 2 - 1680 * x ** 3 + 2100 * x ** 4 - 840 * x ** 5) / ramp ** 2
    return w, wd, wdd


class Excitation:
    """A windowed finite Fourier series per joint (module docstring).

    Attributes
    ----------
    qc : ndarray (n,)
        Centre configuration (start and end, at rest).
    a, b : ndarray (n, L)
        Sine and cosine coefficients (rad).
    wf : float
        Base angular frequency (rad/s).
    duration, ramp : float
        Seconds; the fade-in/out time.
    dt : float
        Sample period of logs.
    condition : float
        Condition number of the normalised base regressor along it.
    """

    def __init__(self, qc, a, b, wf, duration, ramp, dt, condition=float("nan")):
        self.qc, self.a, self.b = np.asarray(qc, float), np.asarray(a, float), np.asarray(b, float)
        self.wf, self.duration, self.ramp, self.dt = float(wf), float(duration), float(ramp), float(dt)
        self.condition = float(condition)

    def __call__(self, t):
        """``(q, q', q'')`` at the times ``t`` (arrays N x n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        L = self.a.shape[1]
        lw = self.wf * np.arange(1, L + 1)
        arg = t[:, None] * lw[None]                                   # N x L
        S, C = np.sin(arg), np.cos(arg)
        f = S @ self.a.T + (C - 1) @ self.b.T
        fd = (C * lw) @ self.a.T - (S * lw) @ self.b.T
        fdd = -(S * lw ** 2) @ self.a.T - (C * lw ** 2) @ self.b.T
        w, wd, wdd = (x[:, None] for x in _window(t, self.duration, self.ramp))
        return self.qc + w * f, wd * f + w * fd, wdd * f + 2 * wd * fd + w * fdd

    @property
    def times(self) -> np.ndarray:
        """The sample times ``0, dt, ..., duration``."""
        return np.arange(int(round(self.duration / self.dt)) + 1) * self.dt


def _lift(nt, q0, lift: float):
    """A configuration near ``q0`` whose constraint residuals are all ``lift`` (Gauss-Newton, least norm)."""
    q = np.array(q0, dtype=float)
    nz = nt.task.nz
    for _ in range(50):
        F = np.array(nt.s(q)).reshape(-1)[nz:]
        J = np.array(nt.J(q))
        dq = np.linalg.lstsq(J, lift - F, rcond=None)[0]
        q = q + dq
        if np.max(np.abs(lift - F)) < 1e-9:
            break
    return q


def design_excitation(task, *, duration: float = 20.0, period: float = 10.0, harmonics: int = 5,
                      clearance: float = 0.05, lift: float = 0.15, ramp: float = 1.0, limit_fraction: float = 0.8,
                      candidates: int = 40, refine: int = 60, samples: int = 200, seed: int = 0,
                      dt: float | None = None, say=None) -> Excitation:
    """An excitation trajectory of ``task``'s robot, free of its surface (module docstring).

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    duration : float
        Seconds, fades included.
    period : float
        Period of the Fourier series' base frequency (s).
    harmonics : int
        Harmonics per joint.
    clearance : float
        Smallest constraint residual ``F(q)`` along the trajectory (m for a surface).
    lift : float
        Residual of the centre configuration (the start lifted off the surface).
    ramp : float
        Fade-in and fade-out time (s).
    limit_fraction : float
        Fraction of the URDF's velocity and effort limits the trajectory may use; position limits
        less ``(1 - limit_fraction) / 2`` of the range on each side.
    candidates, refine : int
        Random candidates, then local perturbations of the best.
    samples : int
        Trajectory samples of the condition number and the limit checks.
    seed : int
    dt : float, optional
        Sample (control) period of the runs and logs (default: the task's period).
    say : callable, optional
        Progress lines.

    Returns
    -------
    Excitation

    Raises
    ------
    TaskError
        When no candidate satisfies the limits and the clearance.
    """
    from hybridgen.symbolic.consistency import check_limits
    from hybridgen.symbolic.manifold import NumericTask
    robot = task.robot
    n = robot.nq
    nt = NumericTask(task)
    rep = check_limits(task, nt=nt, samples=50, raise_on_fail=False)
    q0 = rep.q0 if rep.q0 is not None else np.asarray(task.q_guess, float)
    qc = _lift(nt, q0, lift)
    lo, hi = robot.position_limits()
    rng_ = np.where(np.isfinite(hi - lo), hi - lo, 2 * math.pi)
    lo = np.where(np.isfinite(lo), lo + (1 - limit_fraction) / 2 * rng_, qc - math.pi)
    hi = np.where(np.isfinite(hi), hi - (1 - limit_fraction) / 2 * rng_, qc + math.pi)
    if np.any(qc <= lo) or np.any(qc >= hi):
        raise TaskError(f"the start lifted {lift:g} off the surface is outside the joint limits' margins; "
                        f"lower --lift", "excite")
    vmax = limit_fraction * np.where(np.isfinite(robot.velocity_limits()), robot.velocity_limits(), 2.0)
    umax = limit_fraction * robot.effort_limits()
    dt = float(task.settings.period if dt is None else dt)
    wf = 2 * math.pi / period
    ts = np.linspace(0, duration, samples)
    F_map = nt.s.map(samples)
    model, data = robot.model, robot.model.createData()

    def torque(Q, Qd, Qdd):
        return np.array([pin.rnea(model, data, robot.pin_q(Q[i]), robot.pin_v(Qd[i]), robot.pin_v(Qdd[i]))
                         for i in range(len(Q))]) + robot.joint_friction(Qd)

    probe = Excitation(qc, np.zeros((n, harmonics)), np.zeros((n, harmonics)), wf, duration, ramp, dt)

    def feasible(ex):
        Q, Qd, Qdd = ex(ts)
        if np.any(Q < lo) or np.any(Q > hi) or np.any(np.abs(Qd) > vmax):
            return False
        if np.any(np.abs(torque(Q, Qd, Qdd)) > umax):
            return False
        F = np.array(F_map(Q.T))[task.nz:]
        return bool(np.all(F >= clearance))

    def scaled(a, b):
        """The largest multiple of (a, b) within the position and velocity limits, then shrunk to feasibility."""
        probe.a, probe.b = a, b
        Q, Qd, _ = probe(ts)
        dQ = Q - qc
        with np.errstate(divide="ignore", invalid="ignore"):
            sp = np.where(dQ > 0, (hi - qc) / dQ, np.where(dQ < 0, (lo - qc) / dQ, np.inf))
            sv = np.where(np.abs(Qd) > 0, vmax / np.abs(Qd), np.inf)
        s = min(float(np.min(sp)), float(np.min(sv)))
        for _ in range(12):
            ex = Excitation(qc, s * a, s * b, wf, duration, ramp, dt)
            if feasible(ex):
                return ex
            s *= 0.7
        return None

    tsub = ts[::max(1, samples // 60)]
    cols = None

    def condition(ex):
        nonlocal cols
        Q, Qd, Qdd = ex(tsub)
        W = regressor(robot, Q, Qd, Qdd)
        if cols is None:
            cols = base_columns(W)
        Wb = W[:, cols]
        Wb = Wb / np.maximum(np.linalg.norm(Wb, axis=0), 1e-300)
        sv = np.linalg.svd(Wb, compute_uv=False)
        return float(sv[0] / max(sv[-1], 1e-300))

    rng = np.random.default_rng(seed)
    decay = 1.0 / np.arange(1, harmonics + 1)
    best, best_c = None, math.inf
    for i in range(candidates):
        a, b = rng.normal(size=(n, harmonics)) * decay, rng.normal(size=(n, harmonics)) * decay
        ex = scaled(a, b)
        if ex is None:
            continue
        c = condition(ex)
        if c < best_c:
            best, best_c = ex, c
    if best is None:
        raise TaskError("no excitation trajectory within the limits and clear of the surface was found; lower "
                        "--lift or --clearance, or give a longer --period", "excite")
    if say:
        say(f"excite: best of {candidates} random trajectories, condition {best_c:.4g}; refining")
    for i in range(refine):
        step = 0.3 * (1 - i / max(refine, 1)) + 0.05
        a = best.a * (1 + step * rng.normal(size=best.a.shape))
        b = best.b * (1 + step * rng.normal(size=best.b.shape))
        ex = scaled(a, b)
        if ex is None:
            continue
        c = condition(ex)
        if c < best_c:
            best, best_c = ex, c
    best.condition = best_c
    if say:
        say(f"excite: condition number of the base regressor {best_c:.4g}")
    return best


def excitation_result(task, ex: Excitation, *, t=None, q=None, qdot=None, u=None, plant: str = "desired",
                      meta: dict | None = None):
    """The excitation (or a run of it) as a :class:`hybridgen.runtime.result.SimResult` (``simulate``'s layout).

    Without ``q, qdot, u``: the desired trajectory and the model's torques.  Motion and force
    fields are zero (free space); ``lam`` is zero or the plant's.
    """
    from hybridgen import interface
    from hybridgen.runtime.result import SimResult
    robot = task.robot
    if q is None:
        t = ex.times
        q, qdot, qdd = ex(t)
        model, data = robot.model, robot.model.createData()
        u = np.array([pin.rnea(model, data, robot.pin_q(q[i]), robot.pin_v(qdot[i]), robot.pin_v(qdd[i]))
                      for i in range(len(q))]) + robot.joint_friction(qdot)
    N, m, nz = len(t), task.m, task.nz
    z = np.zeros
    arrays = dict(t=np.asarray(t, float), q=q, qdot=qdot, u=u, lam=z((N, m)), lamd=z((N, m)), z1=z((N, nz)),
                  z1d=z((N, nz)), z1_dot=z((N, nz)), z1d_dot=z((N, nz)), F=z((N, m)), sigma=z((N, task.n)),
                  lam_meas=z((N, m)), lam_f=z((N, m)))
    arrays.update({k: v for k, v in (meta or {}).items() if isinstance(v, np.ndarray)})
    units = ["m" if j.kind == "prismatic" else "rad" for j in robot.joints]
    info = {"joints": robot.joint_names, "joint_units": units,
            "log_fields": [{"name": f.name, "shape": list(f.shape), "unit": f.unit} for f in interface.LOG_FIELDS]}
    return SimResult(law="excite", task=task.name, dt=float(ex.dt), status=0, message="ok", steps=N, plant=plant,
                     arrays=arrays, status_log=np.zeros(N, dtype=np.intc), flags=np.zeros(N, dtype=np.intc),
                     meta=info, integrator="exact" if plant == "desired" else plant)


def run_excitation(task, ex: Excitation, *, pkg=None, plant="nominal", mujoco_model=None, kp: float = 400.0,
                   kd: float = 40.0, substeps: int = 4):
    """Track ``ex`` on a plant with ``u = model inverse dynamics + D (kp e + kd e')`` (clipped at the effort limits).

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    ex : Excitation
    pkg : hybridgen.runtime.package.Package, optional
        The project's C plant (with ``plant``, a scenario name or a dict of plant parameters); the
        contact is made compliant and one-sided, so that the tool, clear of the surface, moves freely.
    plant : str or dict
    mujoco_model : mujoco.MjModel, optional
        MuJoCo as the plant instead (a scene of :mod:`hybridgen.mujoco`).
    kp, kd : float
        Joint PD gains (1/s^2, 1/s) of the tracking loop, through the model's mass matrix.
    substeps : int
        RK4 substeps per period on the project's plant.

    Returns
    -------
    SimResult
        The log (``t, q, qdot, u``; ``lam`` the plant's contact force).
    """
    robot = task.robot
    model, data = robot.model, robot.model.createData()
    t = ex.times
    Qd_, Qdd_, Qddd_ = ex(t)
    N, n, dt = len(t), robot.nq, ex.dt
    umax = robot.effort_limits()
    q, qd = Qd_[0].copy(), Qdd_[0].copy()
    Q, QD, U, LAM = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, task.m))
    if mujoco_model is not None:
        import mujoco

        from hybridgen.mujoco.layout import joint_addresses, model_mjcf_joints, model_surfaces
        from hybridgen.mujoco.plant import compile_model, contact_forces, default_substeps
        m = compile_model(mujoco_model)
        ms = default_substeps(m, dt)
        m.opt.timestep = dt / ms
        d = mujoco.MjData(m)
        qa, va = joint_addresses(m, model_mjcf_joints(m))
        surf = model_surfaces(m)
        d.qpos[qa], d.qvel[va] = q, qd
        mujoco.mj_forward(m, d)
    else:
        pp = pkg.plant_params(plant, contact_stiffness=1e5, contact_damping=1e3) if not isinstance(plant, dict) \
            else pkg.plant_params(dict(plant, contact_stiffness=1e5, contact_damping=1e3))

        def f(qq, vv, uu):
            a, lam = pkg.plant(qq, vv, uu, pp)
            return a, lam
    for k in range(N):
        if mujoco_model is not None:
            q, qd = d.qpos[qa].copy(), d.qvel[va].copy()
        e, ed = Qd_[k] - q, Qdd_[k] - qd
        pq, pv = robot.pin_q(q), robot.pin_v(qd)
        D = pin.crba(model, data, pq)
        D = np.triu(D) + np.triu(D, 1).T
        u = pin.rnea(model, data, pq, pv, robot.pin_v(Qddd_[k])) + robot.joint_friction(qd) + D @ (kp * e + kd * ed)
        u = np.clip(u, -umax, umax)
        Q[k], QD[k], U[k] = q, qd, u
        if mujoco_model is not None:
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[va] = u
            acc = np.zeros(len(surf))
            for _ in range(ms):
                mujoco.mj_step(m, d)
                acc += contact_forces(m, d, surf)
            LAM[k] = acc / ms
        else:
            h = dt / substeps
            lam_acc = np.zeros(task.m)
            for _ in range(substeps):
                k1v, l1 = f(q, qd, u)
                k1q = qd
                k2v, _ = f(q + 0.5 * h * k1q, qd + 0.5 * h * k1v, u)
                k2q = qd + 0.5 * h * k1v
                k3v, _ = f(q + 0.5 * h * k2q, qd + 0.5 * h * k2v, u)
                k3q = qd + 0.5 * h * k2v
                k4v, _ = f(q + h * k3q, qd + h * k3v, u)
                k4q = qd + h * k3v
                q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
                qd = qd + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
                lam_acc += l1
            LAM[k] = lam_acc / substeps
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ArgumentError(f"the excitation run diverged at t = {t[k]:g} s")
    res = excitation_result(task, ex, t=t, q=Q, qdot=QD, u=U, plant="mujoco" if mujoco_model is not None
                            else (plant if isinstance(plant, str) else "custom"))
    res.arrays["lam"] = LAM
    return res


# ----------------------------------------------------------------------------- commands
def excite_command(task_path: str, out: str, *, pkg=None, plant=None, mujoco_model=None, duration: float = 20.0,
                   period: float = 10.0, harmonics: int = 5, clearance: float = 0.05, lift: float = 0.15,
                   seed: int = 0, say=print) -> str:
    """``hybridgen excite``: design the excitation, run it on a plant when one is given, write the log.

    Parameters
    ----------
    task_path : str
    out : str
        ``.npz``, ``.csv`` or ``.json`` (``simulate``'s layout).
    pkg : Package, optional
        The task's package, for a run on the project's plant ``plant``.
    plant : str, optional
        A plant scenario of the project's plant (with ``pkg``).
    mujoco_model : optional
        A MuJoCo scene to run on instead.
    duration, period, harmonics, clearance, lift, seed
        As :func:`design_excitation`.
    say : callable

    Returns
    -------
    str
        ``out``.
    """
    from hybridgen.symbolic.task import load_task
    if os.path.splitext(out)[1].lower() not in (".npz", ".csv", ".json"):
        raise ArgumentError(f"--out {out}: use a .npz, .csv or .json file name")
    task = load_task(task_path)
    ex = design_excitation(task, duration=duration, period=period, harmonics=harmonics, clearance=clearance,
                           lift=lift, seed=seed, say=say)
    if mujoco_model is not None:
        say(f"excite: tracking it on MuJoCo ({duration:g} s)")
        res = run_excitation(task, ex, mujoco_model=mujoco_model)
    elif pkg is not None:
        say(f"excite: tracking it on the project's {plant or 'nominal'} plant ({duration:g} s)")
        res = run_excitation(task, ex, pkg=pkg, plant=plant or "nominal")
    else:
        res = excitation_result(task, ex)
    res.export(out)
    Q, Qd, U = res.q, res.qdot, res.u
    say(f"excite: {len(Q)} samples, |qdot| up to {np.abs(Qd).max():.3g}, |u| up to {np.abs(U).max():.3g}, condition "
        f"{ex.condition:.4g}; wrote {out}")
    return out


def identify_command(task_path: str, logs: list, *, write: bool = False, window: int = 5, order: int = 4,
                     say=print) -> Identification:
    """``hybridgen identify``: identify the task's robot from logs; ``write`` puts ``[robot.identified]`` in the file.

    The prior (and the regressor's kinematics) is the task's robot without a previous
    ``[robot.identified]``; the logs' joint count must be the robot's.

    Returns
    -------
    Identification
    """
    from hybridgen.spec.task import load_spec
    from hybridgen.symbolic.task import build_task
    if write and not os.access(task_path, os.W_OK):
        raise TaskError(f"{task_path} cannot be written", "--write")
    spec = load_spec(task_path)
    import dataclasses
    bare = dataclasses.replace(spec, robot=dataclasses.replace(spec.robot, identified=None))
    task = build_task(bare)
    cv = float((spec.robot.identified or {}).get("coulomb_vel", task.robot.coulomb_vel))
    robot = task.robot.with_identified(coulomb_vel=cv)
    data = [load_log(p, robot.nq) for p in logs]
    idn = identify(robot, data, window=window, order=order)
    for line in idn.lines(robot.joint_names):
        say(line)
    if write:
        write_identified(task_path, idn.table(), comment=f"identified by hybridgen identify from "
                         f"{', '.join(os.path.basename(p) for p in logs)}")
        say(f"wrote [robot.identified] into {task_path}")
    return idn
