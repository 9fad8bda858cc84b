"""The one declaration of the generated interface (pure Python: no CasADi, Pinocchio or numpy).

Everything that crosses the boundary between the generator, the generated C, the
ctypes runtime, the CLI and the docs is declared here once, as data:

* :data:`LAWS` -- the control laws, one :class:`LawDecl` each (name, state layout, the
  gains it reads, its task-file options), in C law-id order;
* :data:`GAINS` -- run-time gains of the laws (names, shapes, rules, defaults);
* :data:`MEASURED`, :data:`REFERENCE`, :data:`LAW_COMMON_INPUTS`, :data:`LAW_OUTPUTS`,
  :data:`INIT_COMMON_INPUTS` -- the signature of the law kernels (then each law's gains);
* :data:`COORDINATE_OUTPUTS` -- the task-coordinates kernel;
* :data:`PLANT_PARAMS` -- parameters of the simulation plant (names, units, ranges, defaults);
* :data:`LOG_FIELDS` -- the closed-loop simulation log (names, shapes, units);
* :data:`STATUS` -- status codes of every C function (values and messages);
* :data:`RCOND_MIN`, :func:`kernel_name` -- the singularity threshold and the kernel naming;
* :data:`SCENARIOS` -- named sets of plant parameters.

The templates, the ctypes runtime, the scenarios, the CLI's ``--set``, the docs tables
and the tests derive from these tuples; adding an entry here is enough for it to reach
the C structs, the runtime and the command line.

Naming: the paper's superscript *d* is the suffix ``d`` of desired values (``z1d``,
``lamd``); time derivatives are ``_dot`` / ``_ddot`` (``qdot``, ``z1_dot``,
``z1d_dot``, ``lamd_dot``).

Shapes are tuples of dimension names resolved per task by :func:`size`:
``n`` joints, ``m`` constraint equations, ``nz = n - m`` motion coordinates,
``nsigma = nz + m`` switching functions, ``nx`` the law's state size.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ABI_VERSION", "Field", "Option", "LawDecl", "LAWS", "DEFAULT_LAW", "DESIGN_LAW", "CTC_FUNCTION_LAWS",
           "law", "law_id", "Dims", "GAINS", "MEASURED", "REFERENCE", "LAW_COMMON_INPUTS", "LAW_OUTPUTS",
           "INIT_COMMON_INPUTS", "LAW_FRICTION_INPUTS", "COORDINATE_OUTPUTS", "PLANT_PARAMS", "LOG_FIELDS", "STATUS",
           "FLAGS",
           "WARNING_STATUS", "KERNEL_GAINS", "WRAPPER_KERNELS", "WRAPPER_OFF", "STATE_FIELDS", "NOISE_SEEDS", "flag",
           "RCOND_MIN", "SCENARIOS", "RULES", "UNCERTAINTY_BOX", "uncertainty_box", "JOINT_INERTIA_CAPPED",
           "C_FUNCTIONS", "kernel_name", "size", "names", "gain",
           "plant_param", "scenario", "status_code", "PARAMS_TAIL", "LOG_TAIL", "PLANT_LIN_OUTPUTS",
           "INTEGRATORS", "INTEGRATOR_PARAM", "field_values", "SAFE_DEFAULTS",
           "REQUIREMENTS", "FORCE_WINDOW"]

#: Version of the generated C API and of ``spec.json``; checked by :func:`hybridgen.runtime.load`.
ABI_VERSION = 7  # 6 (issue 24): plant parameter armature in <p>_plant_params; 7 (issue 22): the phase supervisor

#: Rules a value must satisfy (checked in Python and, except ``hurwitz``, in the generated C).
RULES = {
    "any": "any finite value",
    "positive": "> 0",
    "nonnegative": ">= 0",
    "hurwitz": "a Hurwitz matrix (every eigenvalue with negative real part)",
}


@dataclass(frozen=True)
class Field:
    """One named quantity of the interface.

    Attributes
    ----------
    name : str
        C identifier, Python keyword and npz key.
    shape : tuple of str
        Dimension names (see :func:`size`); ``()`` is a scalar.
    unit : str
        SI unit, or ``"1"`` for dimensionless.
    doc : str
        One line of meaning.
    default : float or None
        Default of every entry (matrices: ``default * I``); None when it has none.
    rule : str
        Key of :data:`RULES`.
    ctype : str
        ``real`` (the package's real type) or ``ulong``.
    setting : str or None
        Name of the task setting (:class:`hybridgen.symbolic.task.Settings`) that gives
        the default for a task, instead of ``default``; ``"effort_limits"`` is the robot's
        URDF effort limits (0 where it gives none).
    kernel : bool
        Gains only: True when the gain is an input of the law kernels; False for the gains
        the C wrapper applies around every law (force filter, contact supervision, torque
        saturation, friction compensation).
    maximum : float or None
        Largest accepted value (checked in Python and in the generated C), None for none.
    """

    name: str
    shape: tuple = ()
    unit: str = "1"
    doc: str = ""
    default: float | None = None
    rule: str = "any"
    ctype: str = "real"
    setting: str | None = None
    kernel: bool = True
    maximum: float | None = None

    @property
    def matrix(self) -> bool:
        """True for a square matrix (stored column-major)."""
        return len(self.shape) == 2

    def to_c(self, value, dims) -> list:
        """``value`` as the flat list of floats the C struct stores: the one conversion to the C layout.

        Parameters
        ----------
        value : float or array_like
            A scalar (broadcast to every entry; a matrix field takes ``value * I``), a vector of
            the field's size, a square matrix (stored column-major), or a matrix already flat in
            the C layout.
        dims : Dims or dict
            The task's dimensions.

        Returns
        -------
        list of float
            The entries in C order.

        Raises
        ------
        hybridgen.errors.DimensionError
            When ``value`` has neither one entry nor the field's size.
        """
        import numpy as np

        from hybridgen.errors import DimensionError
        n = size(self.shape, dims)
        arr = np.asarray(value, dtype=float)
        if self.matrix:
            k = dims[self.shape[0]]
            if arr.ndim == 0:
                arr = arr * np.eye(k)
            elif arr.ndim == 1 and arr.size == n:
                arr = arr.reshape(k, k, order="F")
            if arr.shape != (k, k):
                raise DimensionError(f"{self.name} must be a {k}x{k} matrix, got shape {arr.shape}")
            return [float(v) for v in arr.reshape(-1, order="F")]
        if arr.size == 1:
            return [float(arr.reshape(-1)[0])] * n
        if arr.size != n:
            raise DimensionError(f"{self.name} must have {n} entries, got {arr.size}")
        return [float(v) for v in arr.reshape(-1)]

    def from_c(self, flat):
        """The value stored flat in the C layout as an array of the field's shape (inverse of :meth:`to_c`).

        Parameters
        ----------
        flat : array_like
            The entries in C order.

        Returns
        -------
        numpy.ndarray
            A square matrix for a matrix field, otherwise the flat vector (a scalar field: one entry).
        """
        import numpy as np
        arr = np.asarray(flat, dtype=float).reshape(-1)
        if self.matrix:
            k = int(round(arr.size ** 0.5))
            return arr.reshape(k, k, order="F")
        return arr


# ----------------------------------------------------------------------------- gains
#: Run-time gains of the laws (the ``<p>_params`` struct, task file ``[gains]``, ``--set``).
GAINS = (
    Field("K1", ("nz",), "1/s", "damping of the motion error, e'' + K1 e' + K2 e = 0", 20.0, "positive"),
    Field("K2", ("nz",), "1/s^2", "stiffness of the motion error", 100.0, "positive"),
    Field("K3", ("m",), "1/s", "force-error rate, (lam - lamd)' + K3 (lam - lamd) = 0", 50.0, "positive"),
    Field("As1", ("nz", "nz"), "1/s", "linear part of the motion reaching law sigma' = As sigma - K sgn(sigma)",
          -30.0, "hurwitz"),
    Field("As2", ("m", "m"), "1/s", "linear part of the force reaching law", -30.0, "hurwitz"),
    Field("Ks1", ("nz",), "1/s", "switching gain of the motion channels", 2.0, "positive"),
    Field("Ks2", ("m",), "1/s", "switching gain of the force channels", 2.0, "positive"),
    Field("phi1", ("nz",), "1", "boundary-layer width of the motion channels (0 = pure sgn)", 0.0, "nonnegative"),
    Field("phi2", ("m",), "1", "boundary-layer width of the force channels (0 = pure sgn)", 0.0, "nonnegative"),
    # baseline laws (docs/baselines.md): rc Raibert-Craig, osc Khatib operational space, imp admittance
    Field("Kp_rc", ("nz",), "N/m or N m/rad", "rc: motion stiffness, task force -Kp_rc e - Kd_rc e' through S1^T",
          100.0, "positive"),
    Field("Kd_rc", ("nz",), "N s/m or N m s/rad", "rc: motion damping", 20.0, "positive"),
    Field("Kf_rc", ("m",), "1", "rc: proportional force gain, lamc = lamd + Kf (lamd - lam) + Ki int(lamd - lam) "
          "(< 1 on a stiff contact)", 0.5, "nonnegative"),
    Field("Ki_rc", ("m",), "1/s", "rc: integral force gain", 20.0, "nonnegative"),
    Field("Kp_os", ("nz",), "1/s^2", "osc: motion stiffness, e'' + Kd_os e' + Kp_os e = 0", 100.0, "positive"),
    Field("Kd_os", ("nz",), "1/s", "osc: motion damping", 20.0, "positive"),
    Field("Kf_os", ("m",), "1", "osc: proportional force gain (< 1 on a stiff contact)", 0.5, "nonnegative"),
    Field("Ki_os", ("m",), "1/s", "osc: integral force gain", 20.0, "nonnegative"),
    Field("Kn_os", ("nz",), "1/s", "osc: null-space damping of the joint-type (self-motion) coordinates", 10.0,
          "nonnegative"),
    Field("M_imp", ("m",), "kg or kg m^2", "imp: target mass (> half the contact-direction inertia A^-1)", 10.0,
          "positive"),
    Field("D_imp", ("m",), "N s/m or N m s/rad", "imp: target damping", 200.0, "positive"),
    Field("K_imp", ("m",), "N/m or N m/rad", "imp: target stiffness; set-point offset lamd / K_imp into the surface",
          1000.0, "positive"),
    # applied by the C wrapper around every law (docs/real-contact.md), not the laws' own gains; mu_hat and
    # mu_slip_vel (LAW_FRICTION_INPUTS) are inputs of every law kernel
    Field("lam_cutoff", ("m",), "Hz", "cut-off of the first-order low-pass filter of the measured force "
          "(0 = pass-through); default: the task's (SAFE_DEFAULTS)", None, "nonnegative", kernel=False,
          setting="safe_lam_cutoff"),
    Field("lost_ratio", ("m",), "1", "contact supervision: contact lost when the filtered force of a contact stays "
          "below lost_ratio * lamd for lost_window (0 = off); default: the task's (SAFE_DEFAULTS)", None, "nonnegative",
          kernel=False, setting="safe_lost_ratio"),
    Field("lost_window", (), "s", "contact supervision: how long the force may stay low; default: the task's "
          "(SAFE_DEFAULTS)", None, "nonnegative", kernel=False, setting="safe_lost_window"),
    Field("lost_residual", ("m",), "m", "contact supervision: contact lost when |F(q)| exceeds this (0 = off)", 0.0,
          "nonnegative", kernel=False),
    Field("safe_damping", ("n",), "N m s/rad or N s/m", "joint damping of the safe output after a contact loss, "
          "u = g(q) - safe_damping q'", 1.0, "nonnegative", kernel=False),
    Field("u_max", ("n",), "N m or N", "torque limit of the laws: |u| clipped, law state frozen while clipped "
          "(anti-windup); default: the URDF effort limits (0 = none)", None, "nonnegative", kernel=False,
          setting="effort_limits"),
    Field("mu_hat", (), "1", "estimate of the surface friction coefficient compensated by the laws (0 = off)", 0.0,
          "nonnegative", kernel=False),
    Field("mu_slip_vel", (), "m/s", "slip velocity below which the friction compensation is regularised", 1e-3,
          "positive", kernel=False),
)

# ----------------------------------------------------------------------------- safe defaults (issue 21)
#: The wrapper's safety stages are on for every task unless its ``[gains]`` switch them off
#: explicitly (value 0): gain -> (task setting of :attr:`Field.setting`, the rule that derives the
#: default from the task).  :func:`hybridgen.symbolic.task.task_setting` computes them;
#: ``u_max`` (the URDF effort limits, setting ``effort_limits``) is the fourth safe default.
SAFE_DEFAULTS = {
    "lam_cutoff": ("safe_lam_cutoff", "30 Hz on every row, at most a twentieth of the control rate, "
                   "1 / (20 period)"),
    "lost_ratio": ("safe_lost_ratio", "0.3 on every contact row (plane, sphere, cylinder) whose desired force "
                   "lamd(t) stays > 0 over the simulated duration; 0 elsewhere (a force that reaches 0 or pulls "
                   "cannot be supervised by a ratio)"),
    "lost_window": ("safe_lost_window", "10 ms, at least 10 control periods"),
    "u_max": ("effort_limits", "the URDF effort limits (0 where the URDF gives none)"),
}
#: Values of the safe defaults' rule (SAFE_DEFAULTS): the force filter's cut-off (Hz), its cap as a fraction
#: of the control rate, the supervision ratio, the window (s) and its least number of periods.
SAFE_LAM_CUTOFF, SAFE_CUTOFF_RATE, SAFE_LOST_RATIO, SAFE_LOST_WINDOW, SAFE_WINDOW_PERIODS = 30.0, 0.05, 0.3, 0.01, 10

#: Values of the wrapper's gains that switch its stages off (no filter, no supervision, no
#: saturation, no friction compensation): the wrapper is then the identity around the laws.
WRAPPER_OFF = {"lam_cutoff": 0.0, "lost_ratio": 0.0, "lost_residual": 0.0, "u_max": 0.0, "mu_hat": 0.0}

#: Names of the gains that are inputs of the law kernels.
KERNEL_GAINS = tuple(f.name for f in GAINS if f.kernel)


# ----------------------------------------------------------------------------- laws
@dataclass(frozen=True)
class Option:
    """A task-file setting that belongs to one law (its key, section, choices and default).

    Attributes
    ----------
    name : str
        Key in the task file and attribute of :class:`hybridgen.spec.task.Settings`.
    section : str
        Task-file table (``control`` or ``simulation``).
    doc : str
    choices : tuple of str
    default : str
    """

    name: str
    section: str
    doc: str
    choices: tuple
    default: str


@dataclass(frozen=True)
class LawDecl:
    """One control law of the generated package, declared once.

    The symbolic module of the law (:mod:`hybridgen.symbolic.laws`), its C kernels and
    wrapper, the runtime, the CLI, the schema, the studies and the tests all derive from
    this declaration.  The C law id is the position in :data:`LAWS`.

    Attributes
    ----------
    name : str
        Short name: C enum ``<P>_LAW_<NAME>``, kernel ``<p>_kern_<name>``, ``--law`` choice.
    description : str
        One line (C comment, ``--law`` help, tables).
    gains : tuple of str
        The :data:`GAINS` (kernel gains) the law reads: its kernel's gain inputs, in this order.
    state : tuple of Field
        Layout of the law state ``x`` (shapes in ``nz``, ``m``); empty for a stateless law.
    options : tuple of Option
        Task-file settings of the law.
    paper : bool
        One of the paper's laws (the default set of the demo and of the Monte-Carlo sweeps).
    sliding : bool
        A sliding-mode law: it outputs switching functions ``sigma`` (``nsigma``), and
        ``sigma0`` of :data:`INIT_COMMON_INPUTS` sets its initial distance to the sliding surface.
    """

    name: str
    description: str
    gains: tuple
    state: tuple = ()
    options: tuple = ()
    paper: bool = False
    sliding: bool = False

    def nx(self, dims) -> int:
        """Size of the law state for the dimensions ``dims`` (a :class:`Dims` or a dict)."""
        return sum(size(f.shape, dims) for f in self.state)

    @property
    def inputs(self) -> tuple:
        """Names of the inputs of the law kernel ``<p>_kern_<name>``, in order."""
        return LAW_COMMON_INPUTS + self.gains

    @property
    def init_inputs(self) -> tuple:
        """Names of the inputs of the initial-state kernel ``<p>_kern_<name>_init``, in order."""
        return INIT_COMMON_INPUTS + self.gains


#: Every law, in C law-id order.  A new law: one entry here, one module in
#: ``hybridgen/symbolic/laws/``, one function in ``hybridgen/oracle/`` and its tests.
LAWS = (
    LawDecl("ctc", "computed-torque hybrid law (30), (31), (39), measured-velocity force feed-forward",
            gains=("K1", "K2"), paper=True,
            options=(Option("ctc_feedforward", "control", "force feed-forward of the CTC law: measured or desired "
                            "joint velocity", ("measured", "desired"), "measured"),)),
    LawDecl("ctc_desired", "computed-torque hybrid law with the paper's desired-velocity force feed-forward (31)",
            gains=("K1", "K2")),
    LawDecl("vsc", "dynamic-compensator variable-structure law (42)-(54), reaching law (51)",
            gains=("K1", "K2", "K3", "As1", "As2", "Ks1", "Ks2", "phi1", "phi2"), paper=True, sliding=True,
            state=(Field("y1", ("nz",), "m/s or rad/s", "motion compensator"),
                   Field("y2", ("m",), "1", "force compensator"),
                   Field("lamc", ("m",), "N", "commanded force")),
            options=(Option("vsc_start", "simulation", "initial VSC state: on the sliding surface, or zero "
                            "compensator ('off')", ("surface", "off"), "surface"),)),
    LawDecl("rc", "Raibert-Craig hybrid control: PD motion, PI force, Jacobian-transpose torques, c(q, q') "
            "compensation", gains=("Kp_rc", "Kd_rc", "Kf_rc", "Ki_rc"),
            state=(Field("xi", ("m",), "N s", "integral of the force error"),)),
    LawDecl("osc", "Khatib operational-space hybrid control: decoupled PD motion, PI force, null-space damping",
            gains=("Kp_os", "Kd_os", "Kf_os", "Ki_os", "Kn_os"),
            state=(Field("xi", ("m",), "N s", "integral of the force error"),)),
    LawDecl("imp", "impedance/admittance control: target mass-damper-spring, force through a set-point offset",
            gains=("K1", "K2", "M_imp", "D_imp", "K_imp"),
            state=(Field("x_c", ("m",), "m", "compliant set-point"), Field("v_c", ("m",), "m/s", "its rate"))),
)

#: The law of commands and functions that take one when none is named (``--law``, ``simulate``).
DEFAULT_LAW = "ctc"

#: ``<p>_ctc``, the computed-torque function of the C API: the law it runs for each value of the
#: task file's ``control.ctc_feedforward`` (ERR_LAW when the package was generated without it).
CTC_FUNCTION_LAWS = {"measured": "ctc", "desired": "ctc_desired"}

#: The law ``hybridgen tune`` designs and validates, and the studies of one robust law run
#: (chattering, Monte-Carlo validation, the MuJoCo plant's default).
DESIGN_LAW = "vsc"


def law(name: str) -> LawDecl:
    """The :class:`LawDecl` of law ``name``.

    Raises
    ------
    KeyError
        For an unknown law name (the message lists the known ones).
    """
    for d in LAWS:
        if d.name == name:
            return d
    raise KeyError(f"unknown law {name!r}; known laws: {', '.join(d.name for d in LAWS)}")


def law_id(name: str) -> int:
    """C law id (``<P>_LAW_<NAME>``) of law ``name``: its position in :data:`LAWS`."""
    return LAWS.index(law(name))

# ----------------------------------------------------------------------------- law signature
#: Measured inputs of a law.
MEASURED = (
    Field("q", ("n",), "rad or m", "joint positions"),
    Field("qdot", ("n",), "rad/s or m/s", "joint velocities"),
    Field("lam", ("m",), "N", "measured constraint force (multiplier)"),
)

#: Desired trajectory at one instant (the ``<p>_ref`` struct, the references kernel).
REFERENCE = (
    Field("z1d", ("nz",), "m or rad", "desired task coordinates"),
    Field("z1d_dot", ("nz",), "m/s or rad/s", "their first derivative"),
    Field("z1d_ddot", ("nz",), "m/s^2 or rad/s^2", "their second derivative"),
    Field("lamd", ("m",), "N", "desired constraint force"),
    Field("lamd_dot", ("m",), "N/s", "its derivative"),
)

#: Law state and period inputs.
LAW_STATE = (
    Field("x", ("nx",), "", "law state (compensators, commanded force)"),
    Field("dt", (), "s", "control period"),
)

#: Fields of the controller state ``<p>_state`` (C struct and ctypes mirror, in this order).
STATE_FIELDS = (
    Field("law", (), "", "law id (<P>_LAW_<NAME>)", ctype="int"),
    Field("x", ("nx_max",), "", "law state (compensators, commanded force)"),
    Field("lam_f", ("m",), "N", "filtered measured force"),
    Field("lost_time", (), "s", "how long the force has been below the supervision threshold"),
    Field("flags", (), "", "flags of the last step (FLAGS; CONTACT_LOST and CONTACT_ARMED are latched)",
          ctype="int"),
)

#: Gains every law kernel reads after :data:`LAW_STATE`: the surface-friction compensation
#: ``u += Jp^T mu_hat |lamd| v_t / sqrt(|v_t|^2 + mu_slip_vel^2)`` is part of every law's graph, so that
#: its kinematics are the law's own (one model evaluation per control step; 0 at ``mu_hat = 0``).
LAW_FRICTION_INPUTS = ("mu_hat", "mu_slip_vel")

#: Names of the inputs every law kernel starts with (then the law's own gains, :attr:`LawDecl.inputs`).
LAW_COMMON_INPUTS = tuple(f.name for f in MEASURED + REFERENCE + LAW_STATE) + LAW_FRICTION_INPUTS

#: Outputs of every law kernel, in order.
LAW_OUTPUTS = (
    Field("u", ("n",), "N m or N", "joint torques"),
    Field("xdot", ("nx",), "", "law state derivative"),
    Field("x_next", ("nx",), "", "next state, x + dt xdot (forward Euler)"),
    Field("sigma", ("nsigma",), "", "switching functions (VSC), empty otherwise"),
    Field("rcond", (), "1", "reciprocal condition estimate of S = [S1; J]"),
    Field("F", ("m",), "m", "constraint residual F(q) (contact supervision)"),
)

#: The fields after the gains in ``<p>_params`` (not gains): the copy of the gains that
#: ``<p>_set_params`` validated (``ngain`` reals, every gain's entries in order) and its tag.
PARAMS_TAIL = (
    Field("validated", ("ngain",), "", "the gains validated by <p>_set_params / _default_params"),
    Field("validated_tag", (), "", "set when the copy is valid", ctype="uint64"),
)

#: The fields after the log arrays in ``<p>_log``: one int per step each (NULL: not logged).
LOG_TAIL = (
    Field("status", ("steps",), "", "status of each step", ctype="int"),
    Field("flags", ("steps",), "", "flags of each step: the controller's and the plant's (<P>_FLAG_*)", ctype="int"),
)

#: Names of the inputs every initial-state kernel ``<law>_init`` starts with (then the law's gains).
INIT_COMMON_INPUTS = ("q", "qdot", "lam", "sigma0")

#: Kernels the C wrapper calls around the laws: name -> (inputs, outputs).
WRAPPER_KERNELS = {
    "grav": (("q",), ("g",)),                                   # gravity torques g(q) (safe output)
}

#: Outputs of the task-coordinates kernel.
COORDINATE_OUTPUTS = (
    Field("z1", ("nz",), "m or rad", "task coordinates s1(q)"),
    Field("z1_dot", ("nz",), "m/s or rad/s", "their rates S1 qdot"),
    Field("F", ("m",), "m", "constraint residual F(q)"),
)

# ----------------------------------------------------------------------------- plant
#: Parameters of the simulation plant (the ``<p>_plant_params`` struct).  ``kernel`` ones
#: enter the plant kernel (in this order, after ``q qdot u``); the others are used by the
#: simulation loop.
PLANT_PARAMS = (
    Field("mass_scale", ("n",), "1", "scale of each link's mass and rotational inertia", 1.0, "positive"),
    Field("payload", (), "kg", "point mass at the task frame", 0.0, "nonnegative"),
    Field("viscous", ("n",), "N m s/rad", "viscous joint friction", 0.0, "nonnegative"),
    Field("coulomb", ("n",), "N m", "Coulomb joint friction (smoothed by tanh(qdot / coulomb_vel))", 0.0,
          "nonnegative"),
    Field("coulomb_vel", (), "rad/s", "velocity scale of the Coulomb friction's tanh", 0.05, "positive"),
    # issue 24: rotor inertia the controller's model may lack
    Field("armature", ("n",), "kg m^2", "rotor inertia (armature) added to the diagonal of the plant's mass matrix",
          0.0, "nonnegative"),
    Field("alpha", (), "1/s", "Baumgarte velocity gain (default: task simulation.baumgarte_alpha)", None,
          "nonnegative", setting="baumgarte_alpha"),
    Field("beta", (), "1/s", "Baumgarte position gain (default: task simulation.baumgarte_beta)", None,
          "nonnegative", setting="baumgarte_beta"),
    Field("contact_stiffness", (), "N/m", "0: rigid contact (KKT); > 0: compliant one-sided Kelvin-Voigt contact",
          0.0, "nonnegative"),
    Field("contact_damping", (), "N s/m", "damping of the compliant contact", 0.0, "nonnegative"),
    Field("surface_mu", (), "1", "Coulomb friction coefficient of the surface at the tool point", 0.0,
          "nonnegative"),
    Field("surface_viscous", (), "N s/m", "viscous friction of the surface at the tool point", 0.0, "nonnegative"),
    Field("surface_slip_vel", (), "m/s", "slip velocity below which Coulomb friction is regularised", 1e-3,
          "positive"),
    Field("torque_limit", ("n",), "N m", "actuator saturation |u| <= limit applied by the plant; default: the "
          "URDF effort limits (0 = none)", None, "nonnegative", setting="effort_limits"),
    Field("surface_move", (), "m", "contact-loss scenario: every contact surface moves away from the tool by this "
          "much along its normal at surface_move_time", 0.0, "nonnegative"),
    Field("surface_move_time", (), "s", "time at which the surface moves by surface_move", 0.0, "nonnegative"),
    # force sensor: measured = bias + noise + lowpass(delay(sample(lam)))
    Field("sensor_cutoff", (), "Hz", "cut-off of the force sensor's first-order low-pass (0 = none)", 0.0,
          "nonnegative"),
    Field("lam_bias", ("m",), "N", "bias of the measured force", 0.0, "any"),
    Field("lam_noise", (), "N", "standard deviation of Gaussian noise on the measured force", 0.0, "nonnegative"),
    Field("sensor_average", (), "1", "force sampling: 0 the value at the sample instant, 1 the average over the "
          "last control period", 0, "nonnegative", "ulong", maximum=1),
    Field("sensor_delay", (), "1", "delay of the force measurement in control periods", 0, "nonnegative", "ulong",
          maximum=16),
    Field("seed", (), "1", "seed of the force-measurement noise", 1, "nonnegative", "ulong"),
    Field("plant_integrator", (), "1", "plant integrator of <p>_simulate: 0 RK4, 1 Rosenbrock (ROS2, linearly implicit "
          "in the joint friction: light links need few substeps)", 0, "nonnegative", "ulong", maximum=1),
)

#: Integer plant parameters that seed random draws (unbounded), as opposed to integer settings
#: with a maximum (the sensor's sampling mode and delay).
NOISE_SEEDS = tuple(f.name for f in PLANT_PARAMS if f.ctype == "ulong" and f.maximum is None)

#: Plant parameters that are inputs of the plant kernel, after ``q qdot u surface_shift``
#: (``surface_shift``, m, is set by the loop from ``surface_move`` and ``surface_move_time``);
#: the other plant parameters act in the simulation loop.
PLANT_KERNEL_PARAMS = ("mass_scale", "payload", "viscous", "coulomb", "coulomb_vel", "alpha", "beta",
                       "contact_stiffness", "contact_damping", "surface_mu", "surface_viscous", "surface_slip_vel",
                       "armature")  # issue 24

#: Outputs of the plant kernel.
PLANT_OUTPUTS = (
    Field("qddot", ("n",), "rad/s^2 or m/s^2", "joint accelerations"),
    Field("lam", ("m",), "N", "constraint force"),
)

#: Outputs of the linearised plant kernel ``plant_lin`` (the Rosenbrock plant step): the plant's,
#: then ``W = G B``, minus the derivative of ``q''`` in ``q'`` through the joint friction.
PLANT_LIN_OUTPUTS = PLANT_OUTPUTS + (
    Field("W", ("n", "n"), "1/s", "joint-friction Jacobian -dq''/dq' (column-major)"),
    Field("v_scale", (), "rad/s", "velocity scale of the joint friction's regularisation (coulomb_vel): the ROS2 "
          "step's error tolerance is ROS2_TOL times it"),
)

#: Plant integrators of ``<p>_simulate`` (plant parameter :data:`INTEGRATOR_PARAM`): value -> name.
INTEGRATORS = {0: "rk4", 1: "rosenbrock"}
#: The plant parameter that selects the integrator of ``<p>_simulate``.
INTEGRATOR_PARAM = "plant_integrator"

# ----------------------------------------------------------------------------- simulation log
#: Arrays of the closed-loop log (``<p>_log``: one row per control step), SimResult, npz/CSV.
LOG_FIELDS = (
    Field("t", (), "s", "time of the control step"),
    Field("q", ("n",), "rad or m", "joint positions"),
    Field("qdot", ("n",), "rad/s or m/s", "joint velocities"),
    Field("u", ("n",), "N m or N", "commanded torques"),
    Field("lam", ("m",), "N", "true constraint force"),
    Field("lamd", ("m",), "N", "desired constraint force"),
    Field("z1", ("nz",), "m or rad", "task coordinates"),
    Field("z1d", ("nz",), "m or rad", "desired task coordinates"),
    Field("z1_dot", ("nz",), "m/s or rad/s", "task coordinate rates"),
    Field("z1d_dot", ("nz",), "m/s or rad/s", "desired task coordinate rates"),
    Field("F", ("m",), "m", "constraint residual"),
    Field("sigma", ("nsigma",), "1", "switching functions"),
    Field("lam_meas", ("m",), "N", "force given to the controller (sensor model)"),
    Field("lam_f", ("m",), "N", "the controller's filtered force"),
)

#: Bits of the per-step flags (``<p>_state.flags``, the log's ``flags``).
FLAGS = (
    (1, "SATURATED", "the law's torque was clipped at u_max (law state frozen)"),
    (2, "CONTACT_LOST", "contact supervision: contact lost, safe output"),
    (4, "CONTACT_ARMED", "contact supervision: contact established since the last reset"),
    (8, "PLANT_SATURATED", "the plant clipped a torque at torque_limit"),
    (16, "POSITION_LIMIT", "a joint is beyond its URDF position limit"),
    (32, "VELOCITY_LIMIT", "a joint is faster than its URDF velocity limit"),
)

# ----------------------------------------------------------------------------- status codes
#: ``(value, NAME, message)`` of every status code; 0 is success.
STATUS = (
    (0, "OK", "ok"),
    (1, "ERR_NULL", "a required pointer is NULL"),
    (2, "ERR_NONFINITE", "an input is NaN or Inf"),
    (3, "ERR_PARAM", "a gain or plant parameter is out of range"),
    (4, "ERR_SINGULAR", "S = [S1; J] is singular at this configuration"),
    (5, "ERR_PERIOD", "the control period must be positive"),
    (6, "ERR_OUTPUT", "a computed output is not finite"),
    (7, "ERR_KERNEL", "a CasADi kernel failed"),
    (8, "ERR_LAW", "unknown law id"),
    (9, "ERR_SIZE", "steps and substeps must be positive"),
    (10, "CONTACT_LOST", "contact lost: safe output (gravity compensation and joint damping) until law_reset"),
)

#: Statuses that are not errors: the outputs are written (the safe output).
WARNING_STATUS = ("CONTACT_LOST",)

# ----------------------------------------------------------------------------- C functions
#: The public C functions ``<p>_<name>`` of a package: name -> (return type, argument types), as the
#: ctypes runtime binds them.  ``"P:<struct>"`` is a pointer to ``<p>_<struct>``, ``"R"`` a real, ``"A"`` an
#: array of reals, ``"i"`` an int, ``"I"`` a pointer to an int, ``"s"`` a C string, None void.
C_FUNCTIONS = {
    "status_string": ("s", ["i"]),
    "info": ("s", []),
    "default_params": (None, ["P:params"]),
    "check_params": ("i", ["P:params"]),
    "set_params": ("i", ["P:params"]),
    "default_plant": (None, ["P:plant"]),
    "references": ("i", ["R", "P:ref"]),
    "coordinates": ("i", ["A", "A", "A", "A", "A"]),
    "ctc": ("i", ["P:params", "A", "A", "P:ref", "A"]),
    "law_reset": ("i", ["i", "P:params", "P:state", "A", "A", "A", "A"]),
    "law_step": ("i", ["P:params", "P:state", "A", "A", "A", "P:ref", "R", "A", "A"]),
    "plant": ("i", ["P:plant", "A", "A", "A", "A", "A"]),
    "simulate": ("i", ["i", "P:params", "P:plant", "A", "A", "A", "R", "i", "i", "P:log", "I"]),
}


#: Smallest accepted reciprocal condition of ``S = [S1; J]`` (min |R_ii| / max |R_ii| of its QR).
RCOND_MIN = {"double": 1e-7, "float": 1e-4}


def flag(name: str) -> int:
    """Bit of flag ``name`` (:data:`FLAGS`)."""
    for value, n, _ in FLAGS:
        if n == name:
            return value
    raise KeyError(name)


def status_code(name: str) -> int:
    """Value of the status code ``name`` (``"OK"``, ``"ERR_SINGULAR"``...)."""
    for value, n, _ in STATUS:
        if n == name:
            return value
    raise KeyError(name)


def kernel_name(prefix: str, name: str) -> str:
    """C symbol of kernel ``name`` of package ``prefix``."""
    return f"{prefix}_kern_{name}"


# ----------------------------------------------------------------------------- scenarios
#: Plant scenarios: parameter values (a dict value keyed ``planar``/``other`` depends on the robot).
SCENARIOS = {
    "nominal": {},
    "standard-mismatch": {"mass_scale": 1.3, "payload": {"planar": 0.5, "other": 1.0}, "viscous": 0.5,
                          "coulomb": 0.2, "lam_noise": 0.05, "armature": 0.02},
    # issue 24: what real actuators add to a URDF: rotor inertia and joint damping (MuJoCo community models)
    "armature-damping": {"armature": 0.1, "viscous": 1.0},
    # a stiff one-sided contact (1e5 N/m, about critically damped for a few kg) with Coulomb friction 0.3
    "compliant-friction": {"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_mu": 0.3},
    # the compliant frictional contact read by a real force sensor: sampled over the period,
    # one period late, 0.2 N bias, 0.3 N noise
    "force-sensor": {"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_mu": 0.3, "sensor_average": 1,
                     "sensor_delay": 1, "lam_bias": 0.2, "lam_noise": 0.3},
    # the surface moves 5 mm away at t = 2 s: the supervision must report the contact lost
    "contact-loss": {"contact_stiffness": 1e5, "contact_damping": 1e3, "surface_move": 0.005,
                     "surface_move_time": 2.0},
}


#: The standard uncertainty box of Monte-Carlo sweeps: plant parameter -> (low, high), drawn
#: uniformly per entry (per joint for joint-sized parameters).
UNCERTAINTY_BOX = {"mass_scale": (0.8, 1.5), "payload": (0.0, 1.0), "viscous": (0.0, 1.0), "coulomb": (0.0, 0.4),
                   "lam_noise": (0.0, 0.1),
                   "armature": (0.0, 0.02)}  # issue 24: rotor inertia per joint (joint damping: viscous)


#: Parameters of the standard scenarios and box capped per joint by the joint's own inertia (the
#: diagonal of the nominal ``D(q0)``, ``spec.json`` ``joint_inertia``): an unmodelled rotor inertia
#: of 0.02 kg m^2 is 0.2 % of a UR10 shoulder's inertia but 30 times a TIAGo wrist's; capped, the
#: standard mismatch adds at most 100 % to any joint's inertia (the mass scale adds 30-50 %).
#: A value given explicitly (``--set``, ``--uncertainty``, a dict) is never capped.
JOINT_INERTIA_CAPPED = ("armature",)


def _capped(name: str, value, joint_inertia):
    if joint_inertia is None or name not in JOINT_INERTIA_CAPPED:
        return value
    cap = [float(x) for x in joint_inertia]
    return [min(float(v), c) for v, c in zip([float(value)] * len(cap) if not isinstance(value, (list, tuple))
                                             else value, cap)]


def scenario(name: str, robot: str = "", joint_inertia=None) -> dict:
    """Plant parameters of scenario ``name`` for a package of robot ``robot``.

    ``joint_inertia`` (per joint, ``spec.json``): caps the parameters of :data:`JOINT_INERTIA_CAPPED`.

    Raises
    ------
    KeyError
        For an unknown scenario name.
    """
    if name not in SCENARIOS:
        raise KeyError(f"unknown plant scenario {name!r}; known: {', '.join(SCENARIOS)}")
    kind = "planar" if str(robot).startswith("planar") else "other"
    return {k: _capped(k, v[kind] if isinstance(v, dict) else v, joint_inertia) for k, v in SCENARIOS[name].items()}


def uncertainty_box(joint_inertia=None) -> dict:
    """The standard uncertainty box (:data:`UNCERTAINTY_BOX`), the upper bound of each parameter of
    :data:`JOINT_INERTIA_CAPPED` capped per joint by ``joint_inertia`` (a list then; none given: as declared)."""
    return {k: (lo, _capped(k, hi, joint_inertia)) if joint_inertia is not None and k in JOINT_INERTIA_CAPPED
            else (lo, hi) for k, (lo, hi) in UNCERTAINTY_BOX.items()}


# ----------------------------------------------------------------------------- helpers
@dataclass(frozen=True)
class Dims:
    """The dimensions of one task, by the names the shapes of :class:`Field` use.

    Attributes
    ----------
    n : int
        Joints.
    m : int
        Constraint equations.
    nx : int
        State size of one law (0 when no law is meant).
    nx_max : int
        Largest state size of the package's laws.

    ``nz = n - m`` (motion coordinates) and ``nsigma = nz + m`` (switching functions) are
    derived; ``dims["nz"]`` and :func:`size` read every name.
    """

    n: int
    m: int
    nx: int = 0
    nx_max: int = 0

    @property
    def nz(self) -> int:
        """Motion coordinates ``n - m``."""
        return self.n - self.m

    @property
    def nsigma(self) -> int:
        """Switching functions ``nz + m``."""
        return self.n

    def __getitem__(self, name: str) -> int:
        if name not in ("n", "m", "nz", "nsigma", "nx", "nx_max"):
            raise KeyError(f"unknown dimension {name!r}")
        return getattr(self, name)

    def get(self, name: str, default=None):
        """``self[name]``, or ``default`` for a name that is not a dimension."""
        try:
            return self[name]
        except KeyError:
            return default

    def size(self, shape: tuple) -> int:
        """Number of entries of ``shape``."""
        return size(shape, self)

    def with_law(self, decl: "LawDecl") -> "Dims":
        """These dimensions with ``nx`` of law ``decl``."""
        return Dims(self.n, self.m, decl.nx(self), self.nx_max)


def size(shape: tuple, dims) -> int:
    """Number of entries of ``shape`` with the dimensions ``dims`` (a :class:`Dims` or ``{"n": 6, ...}``)."""
    out = 1
    for d in shape:
        out *= dims[d]
    return out


def names(fields) -> tuple:
    """Names of a tuple of :class:`Field`."""
    return tuple(f.name for f in fields)


def gain(name: str) -> Field:
    """The :class:`Field` of gain ``name``."""
    return {f.name: f for f in GAINS}[name]


def plant_param(name: str) -> Field:
    """The :class:`Field` of plant parameter ``name``."""
    return {f.name: f for f in PLANT_PARAMS}[name]


def field_values(spec_fields, fields=None) -> dict:
    """``{name: value}`` of a ``spec.json`` field list (``params``, ``plant``) in the fields' shapes.

    Parameters
    ----------
    spec_fields : list of dict
        Entries with ``name`` and ``default`` (flat, in the C layout), as :func:`Field.to_c` wrote them.
    fields : tuple of Field, optional
        The declarations to read the shapes from (default: :data:`GAINS` and :data:`PLANT_PARAMS`).

    Returns
    -------
    dict
        Each default through :meth:`Field.from_c` (matrices square, vectors flat); entries without
        a default are left out.
    """
    decl = {f.name: f for f in (fields if fields is not None else GAINS + PLANT_PARAMS)}
    return {e["name"]: decl[e["name"]].from_c(e["default"]) for e in spec_fields
            if e.get("default") is not None and e["name"] in decl}


# ----------------------------------------------------------------------------- run requirements (issue 21)
#: The requirements every run is judged against (``hybridgen.study.verdict``: PASS or FAIL per run).
#: Defaults: the acceptance bounds of ``hybridgen tune`` (``hybridgen.design.tune.Requirements``) and
#: the safety limits below; a task's ``[requirements]`` table and the commands' ``--require NAME=VALUE``
#: override them.  Each is an upper bound on a figure measured from the run's log (``shape ("nz",)``: one
#: bound per task coordinate, a scalar for all of them).  Errors are taken after the first second of a run
#: longer than that (the transient of the initial error); the other figures over the whole run.
REQUIREMENTS = (
    Field("motion_error", ("nz",), "m or rad", "RMS motion error z1 - z1d after 1 s, per coordinate", 2e-3,
          "positive"),
    Field("peak_motion_error", ("nz",), "m or rad", "peak |z1 - z1d| after 1 s, per coordinate", 1e-2, "positive"),
    Field("force_error", (), "N", "RMS force error |lam - lamd| after 1 s, of its 10 ms moving average", 0.5,
          "positive"),
    Field("peak_force_error", (), "N", "peak force error |lam - lamd| after 1 s, of its 10 ms moving average",
          5.0, "positive"),
    Field("torque_rate", (), "N m/s", "RMS torque rate |u'|", 1e3, "positive"),
    Field("peak_torque_rate", (), "N m/s", "peak torque rate max |u_j'| over joints and steps, of the 10 ms moving "
          "average of u", 1e4, "positive"),
    Field("torque_ratio", (), "1", "peak |u_j| / effort limit of joint j (joints with a limit)", 1.0, "positive"),
    Field("saturated_time", (), "1", "fraction of the steps with a torque clipped (SATURATED or PLANT_SATURATED)",
          0.1, "nonnegative"),
    Field("gap", (), "m", "largest constraint residual |F(q)|: the tool off (lift-off, bounce) or into the "
          "surface", 1e-3, "positive"),
    Field("lift_off", (), "1", "fraction of the steps in which a contact whose desired force presses (lamd > 0) "
          "carries no force (its 10 ms moving average lam <= 0)", 0.05, "nonnegative"),
    Field("stopped", (), "1", "the run did not complete with status OK (divergence, a non-finite value, a "
          "singularity, a contact loss): 1, else 0", 0.0, "nonnegative"),
)

#: Length of the moving average of the force errors and the torque rate of :data:`REQUIREMENTS`, s
#: (a stiff frictional contact's micro-bounces average out; one period or less: no averaging).
FORCE_WINDOW = 0.01
# ============================================================================= task phases (issue 22)
# From free space into contact and out again (docs/phases.md): the phase supervisor <p>_task_step
# around the laws.  Declared in this block only; the tuples above are extended, not reordered.
__all__ += ["PHASES", "PHASE_PARAMS", "TASK_FIELDS", "phase_id", "PHASE_SETTINGS", "FREE_MOTION_GAINS"]

#: The phases of ``<p>_task_step``, in C id order: ``(id, NAME, meaning)`` (enum ``<P>_PHASE_<NAME>``).
PHASES = (
    (0, "FREE", "free space: task-space motion control holding the start pose, no force term"),
    (1, "APPROACH", "guarded move along the surface normal at approach_speed until the force exceeds "
                    "contact_threshold in two consecutive periods"),
    (2, "ENGAGE", "first touch: the law starts from the measured state; force reference ramped from the "
                  "measured force to lamd and motion reference ramped in over engage_time"),
    (3, "HYBRID", "the chosen law on the task's references (<p>_law_step), for the hybrid duration"),
    (4, "RELEASE", "task-space control holding the surface point, the force fed forward on a ramp to zero over "
                   "release_time (the torque blends from the law's over blend_time)"),
    (5, "RETRACT", "task-space motion control moving retract_distance away along the normal at retract_speed"),
    (6, "DONE", "at rest at the retract pose (task-space hold)"),
    (7, "FAULT", "missed surface (task-space hold where it was found) or unexpected contact (the safe output), "
                 "until task_reset"),
)


def phase_id(name: str) -> int:
    """C id of phase ``name`` (:data:`PHASES`)."""
    for value, n, _ in PHASES:
        if n == name:
            return value
    raise KeyError(f"unknown phase {name!r}; known: {', '.join(n for _, n, _ in PHASES)}")


STATUS = STATUS + (
    (11, "PHASE_MISSED", "approach: no contact within search_distance past the surface (phase FAULT: the tool "
                         "stops and holds until task_reset)"),
    (12, "PHASE_UNEXPECTED", "unexpected contact during the free phase (phase FAULT, safe output until "
                             "task_reset)"),
    (13, "ERR_PHASE", "the phase supervisor's state has an unknown phase or law: call task_reset"),
)
WARNING_STATUS = WARNING_STATUS + ("PHASE_MISSED", "PHASE_UNEXPECTED")

FLAGS = FLAGS + (
    (64, "TOUCHED", "phase supervisor: the first touch has been detected since task_reset"),
)

#: The requirements of a whole task cycle (``--start free``, docs/phases.md), judged on such runs only; the
#: requirements above are then taken over the HYBRID phase (its first second left out as for any run).
CYCLE_REQUIREMENTS = (
    Field("impact_ratio", (), "1", "task cycle: impact peak (largest period-average contact force in the 20 ms "
          "after the first touch) / |lamd|", 2.0, "positive"),
    Field("settling_time", (), "s", "task cycle: from the first touch until the 20 ms average of |lam - lamd| "
          "stays within 10 % of |lamd|", 0.2, "positive"),
    Field("bounces", (), "1", "task cycle: losses of contact between the touch and RELEASE (10 ms average force "
          "below 0.3 |lamd|)", 0.0, "nonnegative"),
    Field("release_torque_step", (), "1", "task cycle: largest torque change between two periods from RELEASE on, "
          "/ the effort limit (the run's peak |u| without limits)", 0.1, "positive"),
    Field("cycle_incomplete", (), "1", "task cycle: the run did not end in DONE (a FAULT, or RETRACT not "
          "finished): 1, else 0", 0.0, "nonnegative"),
)
REQUIREMENTS = REQUIREMENTS + CYCLE_REQUIREMENTS
__all__ += ["CYCLE_REQUIREMENTS"]

#: Parameters of the phase supervisor (the ``<p>_phase_params`` struct; task file ``[approach]``,
#: ``[release]``).  ``setting`` names the :class:`hybridgen.spec.task.Settings` attribute that gives
#: the task's default (None there: derived from the task, :mod:`hybridgen.symbolic.phases`).
PHASE_PARAMS = (
    Field("clearance", (), "m", "start of a --start free run: this far from the surface along its normal, "
          "above the first reference point", 0.01, "positive", setting="approach_clearance"),
    Field("approach_speed", (), "m/s", "speed of the guarded move along the normal", 0.005, "positive",
          setting="approach_speed"),
    Field("contact_threshold", (), "N", "first touch: the measured force of a contact exceeds this in two "
          "consecutive periods", 1.0,
          "positive", setting="approach_threshold"),
    Field("search_distance", (), "m", "FAULT (PHASE_MISSED) when the guarded move's target is this far past the "
          "surface without a touch", 0.01, "positive", setting="approach_search"),
    Field("engage_time", (), "s", "ENGAGE: ramp of the force reference to lamd and of the motion reference's "
          "speed from 0 to 1", 0.05, "positive", setting="approach_engage_time"),
    Field("release_time", (), "s", "RELEASE: ramp of the force reference to zero", 0.2, "positive",
          setting="release_time"),
    Field("retract_distance", (), "m", "RETRACT: distance moved away from the surface along its normal", 0.01,
          "positive", setting="release_retract"),
    Field("retract_speed", (), "m/s", "RETRACT: speed along the normal", 0.02, "positive",
          setting="release_retract_speed"),
    Field("Kp_free", (), "1/s^2", "free-space phases: stiffness of the normal channel, F'' = Fr'' - Kd_free "
          "(F' - Fr') - Kp_free (F - Fr); the motion channels use K1, K2", 900.0, "positive"),
    Field("Kd_free", (), "1/s", "free-space phases: damping of the normal channel", 60.0, "positive"),
    Field("blend_time", (), "s", "RELEASE: the torque blends from the law's last output to the free-space "
          "control over this time", 0.05, "nonnegative"),
)

#: Task settings the :data:`PHASE_PARAMS` defaults come from (Settings attributes), with the task-file
#: key each one is read from.
PHASE_SETTINGS = {f.setting: f for f in PHASE_PARAMS if f.setting}

#: Fields of the phase supervisor's state ``<p>_task`` (after the law state ``<p>_state law``).
TASK_FIELDS = (
    Field("phase", (), "", "current phase (<P>_PHASE_*)", ctype="int"),
    Field("law_id", (), "", "the law of the hybrid phases", ctype="int"),
    Field("status", (), "", "latched FAULT status (0 otherwise)", ctype="int"),
    Field("flags", (), "", "the supervisor's flags of the last step (TOUCHED latched; the law's in the law phases)",
          ctype="int"),
    Field("touch_count", (), "", "consecutive periods with a contact force above contact_threshold", ctype="int"),
    Field("t_phase", (), "s", "time in the current phase"),
    Field("tau", (), "s", "time of the task's references (advances at rate rho from the first touch)"),
    Field("rho", (), "1", "rate of the reference time (0 before the touch, ramped to 1 in ENGAGE, to 0 in RETRACT)"),
    Field("hybrid_time", (), "s", "duration of the HYBRID phase (task_reset; <= 0: no release)"),
    Field("t_move", (), "s", "duration of the current free-space move (FREE, RETRACT)"),
    Field("z1_start", ("nz",), "m or rad", "task coordinates where FREE (or a missed-surface FAULT) started"),
    Field("F_start", ("m",), "m", "constraint residual where FREE, RELEASE, RETRACT or a missed-surface FAULT "
          "started"),
    Field("lam_touch", ("m",), "N", "measured force at the first touch (start of the ENGAGE ramp)"),
    Field("u_last", ("n",), "N m or N", "the law's last output (torque blend into RELEASE)"),
)

#: The phase of each step of a simulation log (one int per step, after status and flags).
LOG_TAIL = LOG_TAIL + (
    Field("phase", ("steps",), "", "phase of each step (<P>_PHASE_*; HYBRID for runs without the supervisor)",
          ctype="int"),
)

#: The free-space control of the phases (kernel ``free``): computed torque in the coordinates (z1, F):
#: ``q'' = S^-1 [a1 - S1' q'; aF - J' q']``, ``a1 = z1d'' - K1 (z1' - z1d') - K2 (z1 - z1d)`` (the motion
#: gains of the laws), ``aF = Fr'' - Kd_free (F' - Fr') - Kp_free (F - Fr)``, ``u = D q'' + c - J^T fn``.
FREE_MOTION_GAINS = ("K1", "K2")
WRAPPER_KERNELS["free"] = (("q", "qdot", "z1d", "z1d_dot", "z1d_ddot") + FREE_MOTION_GAINS +
                           ("Fr", "Fr_dot", "Fr_ddot", "Kp_free", "Kd_free", "fn"), ("u", "rcond", "F_dot"))

C_FUNCTIONS.update({
    "default_phase": (None, ["P:phase"]),
    "check_phase": ("i", ["P:phase"]),
    "task_reset": ("i", ["i", "P:params", "P:phase", "P:task", "A", "A", "A", "R"]),
    "task_step": ("i", ["P:params", "P:phase", "P:task", "A", "A", "A", "R", "A", "A", "P:ref"]),
    "task_simulate": ("i", ["i", "P:params", "P:phase", "P:plant", "A", "A", "R", "i", "i", "R", "P:log", "I"]),
})
