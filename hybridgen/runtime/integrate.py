"""The sampled loop's plant integrators in Python (numpy only), with the torque held.

Same arithmetic as the C loop of ``<prefix>_simulate`` with one substep: :func:`rk4_zoh`
(plant parameter ``plant_integrator = 0``) and :func:`ros2_zoh` (``plant_integrator = 1``, the
Rosenbrock step that is linearly implicit in the joint friction); used by the Python
reference simulations of the tests and by the benchmark's Python loop.
:func:`substeps_for` is the rule that picks the substeps from the plant's fastest
friction mode (docs/derivation.md section 12).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rk4_zoh", "ros2_zoh", "ros2_advance", "ROS2_GAMMA", "ROS2_TOL", "ROS2_MAXDIV", "SUBSTEP_RATE",
           "INTEGRATOR_IDS", "substeps_for"]

#: ROS2's gamma, ``1 + 1/sqrt(2)``: L-stable, and of order 2 for any W (a W-method).
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
#: A ROS2 step is halved while its embedded first-order velocity differs by more than
#: ``ROS2_TOL * coulomb_vel`` (the C macros of the same names) ...
ROS2_TOL = 0.02
#: ... down to ``h / ROS2_MAXDIV``.
ROS2_MAXDIV = 64

#: Plant integrators: name -> value of the plant parameter ``integrator``.
INTEGRATOR_IDS = {"rk4": 0, "rosenbrock": 1}

#: Largest ``h * rate`` (substep times the fastest friction mode, 1/s) each integrator is run at:
#: RK4's real stability limit is 2.785 (kept at 2.5); the Rosenbrock step is L-stable on the
#: friction modes, and 100 keeps its error at the accuracy measured by
#: ``tests/test_integrator.py`` (bench/README.md, "Plant integrator").
SUBSTEP_RATE = {"rk4": 2.5, "rosenbrock": 100.0}


def rk4_zoh(accel, q, qdot, u, h):
    """Advance ``q'' = accel(q, q', u)`` by ``h`` with ``u`` held; returns ``(q, q')``."""
    a1 = accel(q, qdot, u)
    v2 = qdot + 0.5 * h * a1
    a2 = accel(q + 0.5 * h * qdot, v2, u)
    v3 = qdot + 0.5 * h * a2
    a3 = accel(q + 0.5 * h * v2, v3, u)
    v4 = qdot + h * a3
    a4 = accel(q + h * v3, v4, u)
    return q + h / 6 * (qdot + 2 * v2 + 2 * v3 + v4), qdot + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def _ros2_step(a1, W, accel, q, qdot, u, s):
    """One ROS2 step of size ``s`` from the plant ``a1`` and ``W`` at ``(q, q')``: ``(q+, q'+, err)``.

    The Jacobian taken is ``[0, I; 0, -W]``, so with ``M = I + gamma s W`` each stage solves
    ``[I, -gamma s I; 0, M] k = r``: ``k_v = M^-1 r_v``, ``k_q = r_q + gamma s k_v``, with
    ``r = f(y)`` for ``k1`` and ``r = f(y + s k1) - 2 k1`` for ``k2``; ``y+ = y + s (3 k1 + k2) / 2``.
    ``err = max |s (k1 + k2)_v / 2|``, the velocity difference from the embedded ``y + s k1``.
    """
    gs = ROS2_GAMMA * s
    M = np.eye(len(q)) + gs * np.asarray(W, dtype=float)
    k1v = np.linalg.solve(M, a1)
    k1q = qdot + gs * k1v
    qt, vt = q + s * k1q, qdot + s * k1v
    k2v = np.linalg.solve(M, accel(qt, vt, u) - 2 * k1v)
    k2q = vt - 2 * k1q + gs * k2v
    err = float(np.max(np.abs(0.5 * s * (k1v + k2v))))
    return q + s * 0.5 * (3 * k1q + k2q), qdot + s * 0.5 * (3 * k1v + k2v), err


def ros2_zoh(accel_lin, accel, q, qdot, u, h):
    """One ROS2 step (Verwer et al. 1999) of ``q'' = accel(q, q', u`` held), linearly implicit in ``W``.

    ``accel_lin(q, q', u)`` returns ``(q'', W)`` with ``W = G B`` (minus the joint-friction
    part of ``dq''/dq'``, kernel ``plant_lin``); the step is :func:`_ros2_step`.  Returns ``(q, q')``.
    """
    a1, W = accel_lin(q, qdot, u)
    q1, v1, _ = _ros2_step(a1, W, accel, q, qdot, u, h)
    return q1, v1


def ros2_advance(accel_lin, accel, q, qdot, u, h, tol):
    """Advance by ``h`` with ROS2 steps, halving a step while its error estimate exceeds ``tol``.

    The error-controlled loop of the C ``ros2_advance`` (docs/derivation.md section 12): the
    embedded first-order solution against the step's (``err`` of :func:`_ros2_step`); a step is
    halved (down to ``h / ROS2_MAXDIV``) while ``err > tol`` and doubled back (up to ``h``) below
    ``tol / 4``.  Returns ``(q, q', accepted steps)``.
    """
    rem, s, n = h, h, 0
    a1, W = accel_lin(q, qdot, u)
    while rem > 0:
        s = min(s, rem)
        q1, v1, err = _ros2_step(a1, W, accel, q, qdot, u, s)
        if not err <= tol and s > h / ROS2_MAXDIV:
            s *= 0.5
            continue
        q, qdot = q1, v1
        rem -= s
        n += 1
        if rem > 0:
            a1, W = accel_lin(q, qdot, u)
        if err < tol / 4 and s < h:
            s *= 2
    return q, qdot, n


def substeps_for(rate: float, dt: float, integrator: str = "rk4") -> int:
    """Plant substeps per control period ``dt`` for a fastest friction mode ``rate`` (1/s).

    ``max(1, ceil(dt * rate / SUBSTEP_RATE[integrator]))``: the substep ``h = dt / substeps``
    keeps ``h * rate`` within the integrator's limit (:data:`SUBSTEP_RATE`).
    """
    if integrator not in SUBSTEP_RATE:
        raise KeyError(integrator)
    if not (rate >= 0 and math.isfinite(rate)):
        raise ValueError(f"rate must be finite and >= 0, got {rate!r}")
    return max(1, int(math.ceil(dt * rate / SUBSTEP_RATE[integrator] - 1e-12)))
