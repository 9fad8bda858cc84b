"""The sampled loop's integrator in Python (numpy only): one RK4 step with the torque held.

Same arithmetic as the C loop of ``<prefix>_simulate`` with one substep; used by the
Python reference simulations of the tests and by the benchmark's Python loop.
"""

from __future__ import annotations

__all__ = ["rk4_zoh"]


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
