"""The simulation plant's symbolic model: constrained forward dynamics with model mismatch.

Its parameters are declared in :data:`hybridgen.interface.PLANT_PARAMS`; the kernel takes
``q, qdot, u`` and the :data:`~hybridgen.interface.PLANT_KERNEL_PARAMS`, in that order.
"""

from __future__ import annotations

import casadi as ca

from hybridgen.interface import PLANT_KERNEL_PARAMS, PLANT_OUTPUTS, names, plant_param, size
from hybridgen.symbolic.linalg import ldl, ldl_solve, spd_solve

__all__ = ["plant_expressions"]


def plant_expressions(model) -> tuple[dict, dict]:
    """Constrained forward dynamics with Baumgarte stabilisation and model mismatch.

    ``[D, -J^T; J, 0] [q''; lam] = [u - c - tau_f; -Jdot q' - 2 alpha J q' - beta^2 F]``
    with link inertias scaled by ``mass_scale``, a point ``payload`` (kg) at the task
    frame and friction ``tau_f = viscous q' + coulomb tanh(q' / coulomb_vel)``.
    """
    M = model
    n = M.n
    q, qdot = M.q, M.qdot
    s = {"u": ca.SX.sym("u", n)}
    for k in PLANT_KERNEL_PARAMS:
        s[k] = ca.SX.sym(k, size(plant_param(k).shape, {"n": n}))
    sym = M.sym
    inertias = [I.scaled(s["mass_scale"][k]) for k, I in enumerate(sym.inertias)]
    k_pay, pay = sym.payload_inertia(M.task.frame, s["payload"])
    if k_pay is not None:
        inertias[k_pay] = inertias[k_pay] + pay
    D = sym.crba(q, inertias)
    c = sym.nle(q, qdot, inertias)
    tau_f = s["viscous"] * qdot + s["coulomb"] * ca.tanh(qdot / s["coulomb_vel"])
    L, d = ldl(D)
    b = s["u"] - c - tau_f
    sol = ldl_solve(L, d, ca.horzcat(b, M.J.T))
    Dinv_b, DinvJT = sol[:, 0], sol[:, 1:]
    A = ca.mtimes(M.J, DinvJT)
    gamma = -M.Jdot_qdot - 2 * s["alpha"] * M.Jqdot - s["beta"] ** 2 * M.F
    lam = spd_solve(A, gamma - ca.mtimes(M.J, Dinv_b))
    qddot = Dinv_b + ca.mtimes(DinvJT, lam)
    inputs = {"q": q, "qdot": qdot, "u": s["u"]}
    inputs.update({k: s[k] for k in PLANT_KERNEL_PARAMS})
    return inputs, dict(zip(names(PLANT_OUTPUTS), (qddot, lam)))
