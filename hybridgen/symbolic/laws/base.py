"""Common interface of the control laws.

Every law is declared once in :data:`hybridgen.interface.LAWS` (a
:class:`~hybridgen.interface.LawDecl`: name, state layout, the gains it reads, its task-file
options); its symbolic module here subclasses :class:`Law` with the same ``name`` and
implements :meth:`Law.expressions`.  Each law builds two CasADi Functions:

``<law>`` (one control evaluation)
    inputs  :data:`hybridgen.interface.LAW_COMMON_INPUTS` -- measured ``q, qdot, lam``, the
    references, the law state ``x``, the control period ``dt`` and the friction compensation's
    ``mu_hat, mu_slip_vel`` -- then the law's own gains (``LawDecl.gains``, matrices column-major);
    outputs :data:`LAW_OUTPUTS` -- torques ``u`` (the law's, plus the surface-friction compensation
    :func:`friction_compensation`, zero at ``mu_hat = 0``), state derivative ``xdot``, next state
    ``x_next = x + dt xdot`` (forward Euler), switching functions ``sigma``,
    ``rcond`` (reciprocal condition estimate of ``S``, checked by the C wrapper) and the
    constraint residual ``F`` (for the wrapper's contact supervision).

``<law>_init`` (initial law state)
    inputs ``q, qdot, lam, sigma0`` and the law's gains; output ``x0``.

The gains that are not kernel inputs (force filter, contact supervision, torque limits) are
applied by the C wrapper around every law, the same for all.  The friction compensation is in
every law's own graph (:data:`hybridgen.interface.LAW_FRICTION_INPUTS`), so that it reuses the
law's kinematics: a control step evaluates the model once.
The generator moves what every law computes from ``(q, q')`` alone into one shared model
kernel (:mod:`hybridgen.codegen.sharing`); a law is written as if it computed everything.

Stateless laws have an empty state.  Unused inputs are simply ignored.
"""

from __future__ import annotations

import casadi as ca

from hybridgen import interface
from hybridgen.errors import UnknownLawError
from hybridgen.interface import GAINS, MEASURED, REFERENCE, names
from hybridgen.symbolic.coordinates import wrap_error

__all__ = ["Law", "LAWS", "LAW_OUTPUTS", "GAIN_NAMES", "register", "get_law", "switch", "ForcePILaw",
           "friction_compensation"]

GAIN_NAMES = names(GAINS)
LAW_OUTPUTS = names(interface.LAW_OUTPUTS)

LAWS: dict[str, type] = {}


def register(cls):
    """Class decorator: add a law to :data:`LAWS` under ``cls.name`` (declared in :data:`hybridgen.interface.LAWS`)."""
    cls.decl = interface.law(cls.name)
    LAWS[cls.name] = cls
    return cls


def get_law(name: str) -> type:
    """The registered law class ``name``; :class:`~hybridgen.errors.UnknownLawError` listing the known ones."""
    if name not in LAWS:
        raise UnknownLawError(f"unknown law {name!r}; known laws: {', '.join(LAWS)}")
    return LAWS[name]


class Law:
    """Base class.  Subclasses set ``name`` (a :data:`hybridgen.interface.LAWS` entry) and implement
    :meth:`expressions` (and :meth:`init_expression` for a law with a state)."""

    name = ""
    decl: interface.LawDecl

    def __init__(self, model):
        self.model = model
        M = model
        dims = interface.Dims(M.n, M.m)
        dims = dims.with_law(self.decl)

        def sym(f):
            shape = [dims[d] for d in f.shape] + [1] * (2 - len(f.shape))
            return ca.SX.sym(f.name, *shape)

        self.sym = {f.name: sym(f) for f in MEASURED[2:] + REFERENCE}
        self.sym.update({f.name: sym(f) for f in GAINS if f.name in self.decl.gains + interface.LAW_FRICTION_INPUTS})
        self.sym.update(q=M.q, qdot=M.qdot, x=ca.SX.sym("x", dims.nx), dt=ca.SX.sym("dt"),
                        sigma0=ca.SX.sym("sigma0", dims.nsigma))

    @property
    def description(self) -> str:
        """The declared one-line description."""
        return self.decl.description

    @classmethod
    def nx(cls, model) -> int:
        """Size of the law's state on ``model`` (0 for a stateless law), from its declared layout."""
        return cls.decl.nx(interface.Dims(model.n, model.m))

    def state(self) -> dict:
        """The parts of the state symbol ``x`` by their declared names (``LawDecl.state``)."""
        out, k = {}, 0
        dims = interface.Dims(self.model.n, self.model.m)
        for f in self.decl.state:
            n = dims.size(f.shape)
            out[f.name] = self.sym["x"][k:k + n]
            k += n
        return out

    # -- to implement -----------------------------------------------------------------
    def expressions(self) -> dict:
        """Return SX for ``u``, ``xdot``, ``sigma``, ``rcond`` in terms of :attr:`sym` (and ``compensated=True``
        when ``u`` already holds the friction compensation, :meth:`compensated`)."""
        raise NotImplementedError

    def init_expression(self):
        """SX of the initial state ``x0`` (default: empty)."""
        return ca.SX.zeros(0, 1)

    # -- shared -------------------------------------------------------------------------
    def functions(self, prefix: str = "") -> dict:
        """The two named CasADi Functions ``{prefix}{name}`` and ``{prefix}{name}_init``."""
        e = self.expressions()
        x, dt = self.sym["x"], self.sym["dt"]
        u = e["u"] if e.get("compensated") else self.compensated(e["u"])
        outs = {"u": u, "xdot": e["xdot"], "x_next": x + dt * e["xdot"],
                "sigma": e["sigma"], "rcond": e["rcond"], "F": self.model.F}
        ins, init_ins = self.decl.inputs, self.decl.init_inputs
        f = ca.Function(f"{prefix}{self.name}", [self.sym[k] for k in ins],
                        [outs[k] for k in LAW_OUTPUTS], list(ins), list(LAW_OUTPUTS))
        g = ca.Function(f"{prefix}{self.name}_init", [self.sym[k] for k in init_ins],
                        [self.init_expression()], list(init_ins), ["x0"])
        return {self.name: f, f"{self.name}_init": g}

    def compensated(self, u):
        """``u`` plus the surface-friction compensation (:func:`friction_compensation`).

        :meth:`functions` adds it to every law's torque; a law whose torque is another law's
        plus a term (``ctc_desired``) adds it to that law's torque itself, so that its graph
        holds the other law's outputs as they are (and returns ``compensated=True``).
        """
        s = self.sym
        return u + friction_compensation(self.model, s["lamd"], s["mu_hat"], s["mu_slip_vel"])

    def tracking_error(self):
        """``(e, e_dot)`` motion error in task coordinates; an angle's error wrapped to (-pi, pi]
        (:func:`hybridgen.symbolic.coordinates.wrap_error`), so a reference across the branch cut of
        an ``atan2`` coordinate sees no 2 pi jump."""
        M = self.model
        return wrap_error(M.s1 - self.sym["z1d"], M.periodic), M.z1_dot - self.sym["z1d_dot"]

    def motion_command(self, kd: str, kp: str):
        """The commanded task acceleration of a PD law with feed-forward, ``z1d'' - Kd e' - Kp e``,
        with the gains named ``kd`` and ``kp`` (closed loop ``e'' + Kd e' + Kp e = 0``)."""
        e, ed = self.tracking_error()
        s = self.sym
        return s["z1d_ddot"] - s[kd] * ed - s[kp] * e


class ForcePILaw(Law):
    """A law with a PI force loop whose state is the integral ``xi`` of the force error.

    Subclasses set ``force_gains = (Kf, Ki)``: ``lamc = lamd + Kf (lamd - lam) + Ki xi``,
    ``xi' = lamd - lam``, ``xi(0) = 0``.
    """

    force_gains = ("", "")

    def force_pi(self):
        """``(lamc, xi')`` of the PI force loop."""
        s = self.sym
        kf, ki = self.force_gains
        err = s["lamd"] - s["lam"]
        return s["lamd"] + s[kf] * err + s[ki] * self.state()["xi"], err

    def init_expression(self):
        """``xi(0) = 0``."""
        return ca.SX.zeros(self.model.m, 1)


def friction_compensation(model, lamd, mu_hat, mu_slip_vel):
    """The torque that cancels the plant model's surface friction at the desired normal force.

    ``-tau_s`` of :func:`hybridgen.symbolic.plant.friction_torque` with coefficient ``mu_hat`` at
    ``|lamd|``, regularised below ``mu_slip_vel``:
    ``Jp^T mu_hat |lamd| v_t / sqrt(|v_t|^2 + mu_slip_vel^2)`` for every contact equation
    (docs/real-contact.md; zero at ``mu_hat = 0`` and for a task without a surface contact).
    The tool point's velocity ``v`` and Jacobian ``Jp`` are those of the model's own frame
    recursion (:meth:`hybridgen.symbolic.dynamics.SymbolicModel.frame_motion`), which the law's
    ``J`` and ``S1`` are built from: after ``cse`` the compensation adds about ``6 n`` operations
    per contact to the law's kernel, not a second kinematics.
    """
    from hybridgen.symbolic.constraint import FrameSymbols
    from hybridgen.symbolic.plant import CONTACT_TYPES, surface_gradient
    M, task = model, model.task
    sym = FrameSymbols(task.robot, M.q, task.frame)
    tau = ca.SX.zeros(M.n, 1)
    row = 0
    for part in task.constraint.parts:
        if part.type in CONTACT_TYPES:
            mo = M.sym.frame_motion(part.frame or task.frame, M.q, M.qdot)
            grad = surface_gradient(part, sym, mo["R"], mo["p"])
            nhat = grad / ca.norm_2(grad)
            v = mo["v"]
            vt = v - nhat * ca.dot(nhat, v)
            f = mu_hat * ca.fabs(lamd[row]) * vt / ca.sqrt(ca.dot(vt, vt) + mu_slip_vel ** 2)
            tau += ca.mtimes(mo["Jlin"].T, f)
        row += part.m
    return tau


def switch(sigma, K, phi):
    """``K sgn(sigma)``, or ``K sat(sigma / phi)`` where ``phi > 0`` (boundary layer), elementwise."""
    safe_phi = phi + (phi <= 0)  # avoids 0/0 in the branch that is not taken
    sat = ca.fmin(ca.fmax(sigma / safe_phi, -1), 1)
    return K * ca.if_else(phi > 0, sat, ca.sign(sigma))
