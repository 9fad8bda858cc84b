"""The control laws of the oracle (numpy + Pinocchio): one function per law, with its kernel's signature.

For every law of :data:`hybridgen.interface.LAWS` there is a step function and an init
function whose keyword arguments are the inputs of the generated kernels, by name:

* ``law(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, <gains>) -> dict``
  (``LawDecl.inputs``), returning the kernel's outputs
  (:data:`hybridgen.interface.LAW_OUTPUTS`): ``u``, ``xdot``, ``x_next = x + dt xdot``,
  ``sigma`` (empty for a law that does not slide), ``rcond`` (a reciprocal condition
  estimate of ``S``, :meth:`hybridgen.oracle.geometry.Evaluation.rcond`) and ``F``;
* ``law_init(oracle, *, q, qdot, lam, sigma0, <gains>) -> x0`` (``LawDecl.init_inputs``).

``oracle`` is a :class:`hybridgen.oracle.geometry.TaskGeometry` of the task (or its
subclass :class:`hybridgen.oracle.reference.ReferenceLaws`).  Gains are full-size arrays
(vectors for diagonal gains; ``As1``, ``As2`` square matrices, or flat column-major as in
the C parameters).  :data:`ORACLE` maps each law name to ``(step, init)``.  The formulas are
those of ``docs/derivation.md`` (sections 6 and 7) and ``docs/baselines.md``, written
literally (``osc`` forms ``Lambda``; ``imp`` multiplies by ``D`` from CRBA).

>>> from hybridgen.symbolic.task import load_task
>>> from hybridgen.oracle.geometry import TaskGeometry
>>> task = load_task("planar2_wall")
>>> oracle = TaskGeometry(task)
>>> out = ctc(oracle, q=task.q_guess, qdot=[0.0, 0.0], lam=[0.0], x=[], dt=1e-3,
...           K1=task.gains.K1, K2=task.gains.K2, **oracle.references(0.0))
>>> sorted(out)
['F', 'rcond', 'sigma', 'u', 'x_next', 'xdot']
"""

from __future__ import annotations

import numpy as np

__all__ = ["ORACLE", "ctc", "ctc_init", "ctc_desired", "ctc_desired_init", "vsc", "vsc_init", "rc", "rc_init",
           "osc", "osc_init", "imp", "imp_init"]

_EMPTY = np.zeros(0)


# ============================================================================ shared terms
def _vec(a):
    return np.asarray(a, dtype=float).reshape(-1)


def _square(A, k):
    """A gain matrix: a (k x k) array as is, a flat one column-major (C layout), a scalar ``A I``."""
    a = np.asarray(A, dtype=float)
    if a.ndim == 0:
        return a * np.eye(k)
    return a.reshape(k, k, order="F") if a.ndim == 1 else a


def _outputs(ev, u, x, dt, xdot=_EMPTY, sigma=_EMPTY, fric=None):
    """The kernel's outputs (``interface.LAW_OUTPUTS``), the state advanced by one Euler step.

    ``fric = (lamd, mu_hat, mu_slip_vel)`` adds the surface-friction compensation that every law
    kernel adds (:meth:`hybridgen.oracle.geometry.TaskGeometry.friction_compensation`).
    """
    if fric is not None and fric[1] != 0:
        u = u + ev.owner.friction_compensation(ev, *fric)
    return {"u": u, "xdot": xdot, "x_next": _vec(x) + float(dt) * xdot, "sigma": sigma, "rcond": ev.rcond(),
            "F": ev.geo.F}


def _motion_pd(ev, z1d, z1d_dot, z1d_ddot, Kd, Kp):
    """The motion command ``a = z1d'' - Kd (z1' - z1d') - Kp (z1 - z1d)``."""
    geo = ev.geo
    return _vec(z1d_ddot) - Kd * (geo.S1 @ ev.qdot - _vec(z1d_dot)) - Kp * ev.owner.motion_error(geo.s1, z1d)


def _accel(geo, a, a_force=None):
    """``S^-1 [a - S1dot q'; a_force - Jdot q']`` (``a_force = 0``: stay on the constraint)."""
    lower = -geo.Jdot_qdot if a_force is None else a_force - geo.Jdot_qdot
    return np.linalg.solve(geo.S, np.concatenate([a - geo.S1dot_qdot, lower]))


def _pi_force(lam, lamd, xi, Kf, Ki):
    """``(lamc, xi')`` of the PI force loop ``lamc = lamd + Kf (lamd - lam) + Ki xi``, ``xi' = lamd - lam``."""
    err = lamd - lam
    return lamd + Kf * err + Ki * xi, err


def _switch(sigma, K, phi):
    """``K sgn(sigma)``, or ``K sat(sigma / phi)`` where ``phi > 0``, elementwise."""
    K, phi = np.asarray(K, dtype=float), np.asarray(phi, dtype=float)
    if K.shape != sigma.shape or phi.shape != sigma.shape:   # scalar gains: one per channel
        K, phi = np.broadcast_to(K, sigma.shape), np.broadcast_to(phi, sigma.shape)
    out = K * np.sign(sigma)
    layer = phi > 0
    if np.any(layer):
        out[layer] = K[layer] * np.clip(sigma[layer] / phi[layer], -1.0, 1.0)
    return out


def _ctc(ev, x, dt, z1d, z1d_dot, z1d_ddot, lamd, K1, K2, fric):
    a = _motion_pd(ev, z1d, z1d_dot, z1d_ddot, K1, K2)
    u = ev.rnea(_accel(ev.geo, a)) - ev.geo.J.T @ _vec(lamd)
    return _outputs(ev, u, x, dt, fric=fric)


# ============================================================================ laws
def ctc(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, K1, K2) -> dict:
    """Computed-torque law with the measured-velocity force feed-forward.

    ``a = z1d'' - K1 e' - K2 e``, ``qddot* = S^-1 [a - S1dot q'; -Jdot q']``,
    ``u = rnea(q, q', qddot*) - J^T lamd``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
        Measured state.
    lam : array_like (m,)
        Measured force (not used).
    z1d, z1d_dot, z1d_ddot : array_like (nz,)
        Desired coordinates and their derivatives.
    lamd, lamd_dot : array_like (m,)
        Desired force and its derivative (``lamd_dot`` not used).
    x : array_like (0,)
        Law state (empty).
    dt : float
        Control period.
    mu_hat, mu_slip_vel : float
        The surface-friction compensation every law adds (``mu_hat = 0``: none; docs/real-contact.md).
    K1, K2 : array_like (nz,)
        Damping and stiffness of the motion error.

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F`` (``xdot``, ``x_next``, ``sigma`` empty).
    """
    return _ctc(oracle.evaluate(q, qdot), x, dt, z1d, z1d_dot, z1d_ddot, lamd, K1, K2,
                (lamd, mu_hat, mu_slip_vel))


def ctc_desired(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, K1, K2) -> dict:
    """Computed-torque law with the paper's desired-velocity force feed-forward (31).

    :func:`ctc` plus ``J^T A^-1 (Jdot q' - Jdot(q, q') q'_d)`` with ``q'_d = Q1 z1d'``,
    ``Q1`` the first ``n - m`` columns of ``S^-1`` and ``A = J D^-1 J^T``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt, mu_hat, mu_slip_vel, K1, K2
        As for :func:`ctc`.

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F`` (``xdot``, ``x_next``, ``sigma`` empty).
    """
    ev = oracle.evaluate(q, qdot)
    out = _ctc(ev, x, dt, z1d, z1d_dot, z1d_ddot, lamd, K1, K2, (lamd, mu_hat, mu_slip_vel))
    geo = ev.geo
    qdot_des = np.linalg.solve(geo.S, np.concatenate([_vec(z1d_dot), np.zeros(geo.J.shape[0])]))
    w = geo.Jdot_qdot - ev.jdot_times(qdot_des)
    A = geo.J @ np.linalg.solve(ev.inertia(), geo.J.T)
    out["u"] = out["u"] + geo.J.T @ np.linalg.solve(A, w)
    return out


def vsc(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, K1, K2, K3, As1, As2, Ks1, Ks2,
        phi1, phi2) -> dict:
    """Dynamic-compensator variable-structure law (42)-(54), reaching law (51).

    State ``x = [y1 (nz); y2 (m); lamc (m)]``::

        sigma1 = z1' + y1,           sigma2 = -lam / K3 + y2
        y1'    = K2 e + K1 e' - z1d'',  y2' = -(lam - lamd) + lamd' / K3
        a1     = As1 sigma1 - sw(sigma1, Ks1, phi1) - y1'
        lamc'  = K3 (y2' - As2 sigma2 + sw(sigma2, Ks2, phi2))
        u      = rnea(q, q', S^-1 [a1 - S1dot q'; -Jdot q']) - J^T lamc

    with ``sw(s, K, phi) = K sgn(s)``, or ``K sat(s / phi)`` where ``phi > 0``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
        Measured state.
    lam : array_like (m,)
        Measured constraint force.
    z1d, z1d_dot, z1d_ddot : array_like (nz,)
    lamd, lamd_dot : array_like (m,)
    x : array_like (nz + 2 m,)
        Law state.
    dt : float
        Control period (forward Euler step of the law state).
    K1, K2 : array_like (nz,)
    K3 : array_like (m,)
    As1 : array_like (nz, nz)
    As2 : array_like (m, m)
    Ks1, phi1 : array_like (nz,)
    Ks2, phi2 : array_like (m,)

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F``; ``sigma = [sigma1; sigma2]`` (nz + m).
    """
    nz, m = oracle.nz, oracle.m
    z1d, z1d_dot, z1d_ddot, lamd, lamd_dot = map(_vec, (z1d, z1d_dot, z1d_ddot, lamd, lamd_dot))
    lam, x = _vec(lam), _vec(x)
    y1, y2, lamc = x[:nz], x[nz:nz + m], x[nz + m:]
    ev = oracle.evaluate(q, qdot)
    geo = ev.geo
    z1_dot = geo.S1 @ ev.qdot
    e, ed = oracle.motion_error(geo.s1, z1d), z1_dot - z1d_dot
    sigma1 = z1_dot + y1
    sigma2 = -lam / K3 + y2
    y1_dot = K2 * e + K1 * ed - z1d_ddot
    y2_dot = -(lam - lamd) + lamd_dot / K3
    a1 = _square(As1, nz) @ sigma1 - _switch(sigma1, Ks1, phi1) - y1_dot
    lamc_dot = K3 * (y2_dot - _square(As2, m) @ sigma2 + _switch(sigma2, Ks2, phi2))
    u = ev.rnea(_accel(geo, a1)) - geo.J.T @ lamc
    return _outputs(ev, u, x, dt, np.concatenate([y1_dot, y2_dot, lamc_dot]), np.concatenate([sigma1, sigma2]),
                    fric=(lamd, mu_hat, mu_slip_vel))


def rc(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, Kp_rc, Kd_rc, Kf_rc, Ki_rc) -> dict:
    """Raibert-Craig hybrid law (Jacobian-transpose form, gravity and velocity terms compensated).

    ``w1 = -Kp_rc e - Kd_rc e'``, ``lamc = lamd + Kf_rc (lamd - lam) + Ki_rc xi``,
    ``u = c(q, q') + S1^T w1 - J^T lamc``; state ``x = xi``, ``xi' = lamd - lam``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
    lam : array_like (m,)
    z1d, z1d_dot, z1d_ddot : array_like (nz,)
        (``z1d_ddot`` not used.)
    lamd, lamd_dot : array_like (m,)
        (``lamd_dot`` not used.)
    x : array_like (m,)
        Integral of the force error.
    dt : float
    Kp_rc, Kd_rc : array_like (nz,)
    Kf_rc, Ki_rc : array_like (m,)

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F`` (``sigma`` empty).
    """
    xi = _vec(x)
    ev = oracle.evaluate(q, qdot)
    geo = ev.geo
    w1 = -Kp_rc * oracle.motion_error(geo.s1, z1d) - Kd_rc * (geo.S1 @ ev.qdot - _vec(z1d_dot))
    lamc, xi_dot = _pi_force(_vec(lam), _vec(lamd), xi, Kf_rc, Ki_rc)
    u = ev.bias() + geo.S1.T @ w1 - geo.J.T @ lamc
    arm = np.asarray(getattr(oracle.robot, "armature", 0.0), dtype=float)
    if np.any(arm != 0):  # an identified model's rotor inertia at the desired acceleration (issue 24)
        u = u + arm * _accel(geo, _vec(z1d_ddot))
    return _outputs(ev, u, xi, dt, xi_dot, fric=(lamd, mu_hat, mu_slip_vel))


def osc(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, Kp_os, Kd_os, Kf_os, Ki_os,
        Kn_os) -> dict:
    """Khatib operational-space hybrid law in the constraint frame.

    ``a1 = z1d'' - Kd_os e' - Kp_os e`` (``-Kn_os z1'`` on joint-type coordinates),
    ``lamc`` the PI force command with ``Kf_os``, ``Ki_os``; with the operational-space
    inertia ``Lambda = S^-T D S^-1`` and ``mu + p = S^-T c - Lambda [S1dot q'; Jdot q']``::

        u = S^T (Lambda [a1; 0] + mu + p) - J^T lamc

    computed literally (``D`` from CRBA, ``Lambda`` by an explicit inverse).

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
    lam : array_like (m,)
    z1d, z1d_dot, z1d_ddot : array_like (nz,)
    lamd, lamd_dot : array_like (m,)
        (``lamd_dot`` not used.)
    x : array_like (m,)
        Integral of the force error.
    dt : float
    Kp_os, Kd_os, Kn_os : array_like (nz,)
    Kf_os, Ki_os : array_like (m,)

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F`` (``sigma`` empty).
    """
    xi = _vec(x)
    ev = oracle.evaluate(q, qdot)
    geo = ev.geo
    a1 = _motion_pd(ev, z1d, z1d_dot, z1d_ddot, Kd_os, Kp_os)
    null = oracle.joint_coordinates
    a1[null] = -(Kn_os * (geo.S1 @ ev.qdot))[null]
    lamc, xi_dot = _pi_force(_vec(lam), _vec(lamd), xi, Kf_os, Ki_os)
    D = ev.inertia()
    c = ev.bias()
    Sinv = np.linalg.inv(geo.S)
    Lam = Sinv.T @ D @ Sinv
    mu_p = Sinv.T @ c - Lam @ np.concatenate([geo.S1dot_qdot, geo.Jdot_qdot])
    u = geo.S.T @ (Lam @ np.concatenate([a1, np.zeros(geo.J.shape[0])]) + mu_p) - geo.J.T @ lamc
    return _outputs(ev, u, xi, dt, xi_dot, fric=(lamd, mu_hat, mu_slip_vel))


def imp(oracle, *, q, qdot, lam, z1d, z1d_dot, z1d_ddot, lamd, lamd_dot, x, dt,
        mu_hat=0.0, mu_slip_vel=1e-3, K1, K2, M_imp, D_imp,
        K_imp) -> dict:
    """Admittance (impedance) law: target mass-damper-spring in the force directions.

    State ``x = [x_c; v_c]``; ``x_0 = -lamd / K_imp``;
    ``v_c' = (lam - D_imp v_c - K_imp (x_c - x_0)) / M_imp``;
    ``a_F = v_c' + D_imp / M_imp (v_c - J q') + K_imp / M_imp (x_c - F)``;
    ``a1 = z1d'' - K1 e' - K2 e``;
    ``u = D S^-1 [a1 - S1dot q'; a_F - Jdot q'] + c - J^T lam`` (``D`` from CRBA).

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
    lam : array_like (m,)
    z1d, z1d_dot, z1d_ddot : array_like (nz,)
    lamd, lamd_dot : array_like (m,)
        (``lamd_dot`` not used.)
    x : array_like (2 m,)
        Compliant set-point and its rate.
    dt : float
    K1, K2 : array_like (nz,)
    M_imp, D_imp, K_imp : array_like (m,)

    Returns
    -------
    dict
        ``u, xdot, x_next, sigma, rcond, F`` (``sigma`` empty).
    """
    m = oracle.m
    lam, x = _vec(lam), _vec(x)
    x_c, v_c = x[:m], x[m:]
    ev = oracle.evaluate(q, qdot)
    geo = ev.geo
    x_0 = -_vec(lamd) / K_imp
    v_c_dot = (lam - D_imp * v_c - K_imp * (x_c - x_0)) / M_imp
    a_F = v_c_dot + D_imp / M_imp * (v_c - geo.J @ ev.qdot) + K_imp / M_imp * (x_c - geo.F)
    a1 = _motion_pd(ev, z1d, z1d_dot, z1d_ddot, K1, K2)
    u = ev.inertia() @ _accel(geo, a1, a_F) + ev.bias() - geo.J.T @ lam
    return _outputs(ev, u, x, dt, np.concatenate([v_c, v_c_dot]), fric=(lamd, mu_hat, mu_slip_vel))


# ============================================================================ initial states
def ctc_init(oracle, *, q, qdot, lam, sigma0=None, K1, K2) -> np.ndarray:
    """Initial state of :func:`ctc`: none.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot, lam, sigma0, K1, K2
        The init kernel's inputs (not used).

    Returns
    -------
    x0 : ndarray (0,)
    """
    return np.zeros(0)


def ctc_desired_init(oracle, *, q, qdot, lam, sigma0=None, K1, K2) -> np.ndarray:
    """Initial state of :func:`ctc_desired`: none.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot, lam, sigma0, K1, K2
        The init kernel's inputs (not used).

    Returns
    -------
    x0 : ndarray (0,)
    """
    return np.zeros(0)


def vsc_init(oracle, *, q, qdot, lam, sigma0=None, K1, K2, K3, As1, As2, Ks1, Ks2, phi1, phi2) -> np.ndarray:
    """Initial state of :func:`vsc`: ``x0 = [-z1' + sigma0_1; lam / K3 + sigma0_2; lam]``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
    lam : array_like (m,)
        Measured constraint force.
    sigma0 : array_like (nz + m,) or None
        Initial switching functions (None or 0: start on the sliding surface).
    K1, K2, K3, As1, As2, Ks1, Ks2, phi1, phi2
        The law's gains (only ``K3`` is used).

    Returns
    -------
    x0 : ndarray (nz + 2 m,)
    """
    nz = oracle.nz
    lam = _vec(lam)
    s0 = np.zeros(nz + oracle.m) if sigma0 is None else _vec(sigma0)
    ev = oracle.evaluate(q, qdot)
    return np.concatenate([-(ev.geo.S1 @ ev.qdot) + s0[:nz], lam / K3 + s0[nz:], lam])


def rc_init(oracle, *, q, qdot, lam, sigma0=None, Kp_rc, Kd_rc, Kf_rc, Ki_rc) -> np.ndarray:
    """Initial state of :func:`rc`: ``xi = 0``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot, lam, sigma0, Kp_rc, Kd_rc, Kf_rc, Ki_rc
        The init kernel's inputs (not used).

    Returns
    -------
    x0 : ndarray (m,)
    """
    return np.zeros(oracle.m)


def osc_init(oracle, *, q, qdot, lam, sigma0=None, Kp_os, Kd_os, Kf_os, Ki_os, Kn_os) -> np.ndarray:
    """Initial state of :func:`osc`: ``xi = 0``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot, lam, sigma0, Kp_os, Kd_os, Kf_os, Ki_os, Kn_os
        The init kernel's inputs (not used).

    Returns
    -------
    x0 : ndarray (m,)
    """
    return np.zeros(oracle.m)


def imp_init(oracle, *, q, qdot, lam, sigma0=None, K1, K2, M_imp, D_imp, K_imp) -> np.ndarray:
    """Initial state of :func:`imp`: the set-point on the surface, ``[F(q); J q']``.

    Parameters
    ----------
    oracle : hybridgen.oracle.geometry.TaskGeometry
    q, qdot : array_like (n,)
    lam, sigma0, K1, K2, M_imp, D_imp, K_imp
        The other inputs of the init kernel (not used).

    Returns
    -------
    x0 : ndarray (2 m,)
    """
    ev = oracle.evaluate(q, qdot)
    return np.concatenate([ev.geo.F, ev.geo.J @ ev.qdot])


#: Law name -> ``(step, init)``, in the order of :data:`hybridgen.interface.LAWS`.
ORACLE = {
    "ctc": (ctc, ctc_init),
    "ctc_desired": (ctc_desired, ctc_desired_init),
    "vsc": (vsc, vsc_init),
    "rc": (rc, rc_init),
    "osc": (osc, osc_init),
    "imp": (imp, imp_init),
}
