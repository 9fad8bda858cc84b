"""Common interface of the control laws.

Each law builds two CasADi Functions with fixed, named signatures:

``<law>`` (one control evaluation)
    inputs  :data:`LAW_INPUTS`  -- measured ``q, qdot, lam``, the references, law state
    ``x``, control period ``dt`` and every run-time gain of
    :data:`hybridgen.interface.GAINS` (matrices column-major), in that order;
    outputs :data:`LAW_OUTPUTS` -- torques ``u``, state derivative ``xdot``, next state
    ``x_next = x + dt xdot`` (forward Euler), switching functions ``sigma``,
    ``rcond`` (reciprocal condition estimate of ``S``, checked by the C wrapper) and the
    constraint residual ``F`` (for the wrapper's contact supervision).

``<law>_init`` (initial law state)
    inputs ``q, qdot, lam, sigma0`` and the gains; output ``x0``.

The gains are those of :data:`hybridgen.interface.KERNEL_GAINS`; the others (force filter,
contact supervision, torque limits, friction compensation) are applied by the C wrapper
around every law, the same for all laws.

Stateless laws have ``nx = 0``.  Unused inputs are simply ignored.
"""

from __future__ import annotations

import casadi as ca

from hybridgen import interface
from hybridgen.errors import HybridgenError
from hybridgen.interface import GAINS, MEASURED, REFERENCE, names

__all__ = ["Law", "LAWS", "LAW_INPUTS", "LAW_OUTPUTS", "GAIN_NAMES", "register", "get_law"]

GAIN_NAMES = names(GAINS)
LAW_INPUTS = interface.LAW_INPUTS
LAW_OUTPUTS = names(interface.LAW_OUTPUTS)
INIT_INPUTS = interface.INIT_INPUTS

LAWS: dict[str, type] = {}


def register(cls):
    """Class decorator: add a law to :data:`LAWS` under ``cls.name``."""
    LAWS[cls.name] = cls
    return cls


def get_law(name: str) -> type:
    """The registered law class ``name``; HybridgenError listing the known laws otherwise."""
    if name not in LAWS:
        raise HybridgenError(f"unknown law {name!r}; known laws: {', '.join(LAWS)}")
    return LAWS[name]


class Law:
    """Base class.  Subclasses set ``name``, ``nx(model)`` and implement :meth:`expressions`."""

    name = ""
    description = ""

    def __init__(self, model):
        self.model = model
        M = model
        nz, m = M.nz, M.m
        dims = {"n": M.n, "m": m, "nz": nz, "nsigma": nz + m, "nx": self.nx(M)}

        def sym(f):
            shape = [dims[d] for d in f.shape] + [1] * (2 - len(f.shape))
            return ca.SX.sym(f.name, *shape)

        self.sym = {f.name: sym(f) for f in MEASURED[2:] + REFERENCE + GAINS if f.kernel}
        self.sym.update(q=M.q, qdot=M.qdot, x=ca.SX.sym("x", dims["nx"]), dt=ca.SX.sym("dt"),
                        sigma0=ca.SX.sym("sigma0", nz + m))

    @classmethod
    def nx(cls, model) -> int:
        """Size of the law's state on ``model`` (0 for a stateless law)."""
        return 0

    # -- to implement -----------------------------------------------------------------
    def expressions(self) -> dict:
        """Return SX for ``u``, ``xdot``, ``sigma``, ``rcond`` in terms of :attr:`sym`."""
        raise NotImplementedError

    def init_expression(self):
        """SX of the initial state ``x0`` (default: empty)."""
        return ca.SX.zeros(0, 1)

    # -- shared -------------------------------------------------------------------------
    def functions(self, prefix: str = "") -> dict:
        """The two named CasADi Functions ``{prefix}{name}`` and ``{prefix}{name}_init``."""
        e = self.expressions()
        x, dt = self.sym["x"], self.sym["dt"]
        outs = {"u": e["u"], "xdot": e["xdot"], "x_next": x + dt * e["xdot"],
                "sigma": e["sigma"], "rcond": e["rcond"], "F": self.model.F}
        f = ca.Function(f"{prefix}{self.name}", [self.sym[k] for k in LAW_INPUTS],
                        [outs[k] for k in LAW_OUTPUTS], list(LAW_INPUTS), list(LAW_OUTPUTS))
        g = ca.Function(f"{prefix}{self.name}_init", [self.sym[k] for k in INIT_INPUTS],
                        [self.init_expression()], list(INIT_INPUTS), ["x0"])
        return {self.name: f, f"{self.name}_init": g}

    def tracking_error(self):
        """``(e, e_dot)`` motion error in task coordinates."""
        M = self.model
        return M.s1 - self.sym["z1d"], M.z1_dot - self.sym["z1d_dot"]


def switch(sigma, K, phi):
    """``K sgn(sigma)``, or ``K sat(sigma / phi)`` where ``phi > 0`` (boundary layer), elementwise."""
    safe_phi = phi + (phi <= 0)  # avoids 0/0 in the branch that is not taken
    sat = ca.fmin(ca.fmax(sigma / safe_phi, -1), 1)
    return K * ca.if_else(phi > 0, sat, ca.sign(sigma))
