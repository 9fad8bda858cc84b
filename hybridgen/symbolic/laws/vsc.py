"""Dynamic-compensator variable-structure law, paper eqs. (42)-(54), with the errata resolved.

Switching functions (43), (44) -- the force one unweighted by ``A`` (see the derivation)::

    sigma1 = z1' + y1                  (m = I)
    sigma2 = -K3^-1 lam + y2

Compensators, (45) with its sign corrected, and (46) unweighted::

    y1' = K2 (z1 - z1d) + K1 (z1' - z1d') - z1d''
    y2' = -(lam - lamd) + K3^-1 lamd'

so that ``sigma1' = 0`` gives (49) and ``sigma2' = 0`` gives ``(lam - lamd)' + K3 (lam - lamd) = 0``.

Reaching law (51): ``sigma' = As sigma - K sgn(sigma)`` (or ``K sat(sigma / phi)``).
Motion channel, from (28)::

    z1'' = a1 = As1 sigma1 - sw1 - y1'

Force channel: ``lam`` is an algebraic function of ``u2`` (29), so ``lam'`` cannot be
assigned by ``u2`` at the same instant.  The law uses a dynamic extension with the
commanded force ``lamc`` as a state (``u2 = -A lamc - Jdot q'``, hence nominal
``lam = lamc``) and::

    lamc' = K3 (y2' - As2 sigma2 + sw2)    =>  nominal sigma2' = As2 sigma2 - sw2

State ``x = [y1; y2; lamc]``, advanced by forward Euler over one control period.
"""

from __future__ import annotations

import casadi as ca

from .base import Law, register, switch


@register
class VariableStructure(Law):
    """Dynamic-compensator variable-structure law (42)-(54); state ``[y1; y2; lamc]``."""
    name = "vsc"

    def expressions(self):
        M, s = self.model, self.sym
        st = self.state()
        y1, y2, lamc = st["y1"], st["y2"], st["lamc"]
        e, ed = self.tracking_error()
        lam = s["lam"]
        sigma1 = M.z1_dot + y1
        sigma2 = -lam / s["K3"] + y2
        y1_dot = s["K2"] * e + s["K1"] * ed - s["z1d_ddot"]
        y2_dot = -(lam - s["lamd"]) + s["lamd_dot"] / s["K3"]
        a1 = ca.mtimes(s["As1"], sigma1) - switch(sigma1, s["Ks1"], s["phi1"]) - y1_dot
        lamc_dot = s["K3"] * (y2_dot - ca.mtimes(s["As2"], sigma2) + switch(sigma2, s["Ks2"], s["phi2"]))
        qddot, rcond = M.accel_from_task(a1)
        u = M.torque(qddot, lamc)
        return {"u": u, "xdot": ca.vertcat(y1_dot, y2_dot, lamc_dot), "sigma": ca.vertcat(sigma1, sigma2),
                "rcond": rcond}

    def init_expression(self):
        """``y1 = -z1' + sigma0_1``, ``y2 = K3^-1 lam + sigma0_2``, ``lamc = lam``.

        ``sigma0 = 0`` starts on the sliding surface (no reaching phase).
        """
        M, s = self.model, self.sym
        nz = M.nz
        s0 = s["sigma0"]
        return ca.vertcat(-M.z1_dot + s0[:nz], s["lam"] / s["K3"] + s0[nz:], s["lam"])
