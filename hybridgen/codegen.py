"""Code generation pipeline: validate -> generate -> build -> load.

* :func:`validate` -- a task is loadable, its gains valid and its trajectory free of
  singularities (:func:`hybridgen.consistency.check_task`).
* :func:`generate` -- CasADi generates the kernels (laws, coordinates, references,
  plant) into ``<prefix>_kernels.c``; jinja2 renders the wrapper API, Makefile,
  CMakeLists.txt and README from one plain JSON-able dict (``spec.json``).
* :func:`build` / :func:`load` -- compile with the system C compiler and load with
  ctypes (:mod:`hybridgen.runtime`, which needs neither CasADi nor Pinocchio).

All CasADi functions pass through one :class:`GenerationContext`, which applies
common-subexpression elimination and the ``<prefix>_`` naming in one place; their
input and output names become C symbols and Python keywords.  Output is
deterministic: no timestamps, no absolute paths, sorted JSON.
"""

from __future__ import annotations

import json
import os
import re

import casadi as ca
import jinja2
import numpy as np

from . import ABI_VERSION, __version__
from .errors import HybridgenError
from .laws import LAWS
from .laws.base import GAIN_NAMES, INIT_INPUTS, LAW_INPUTS, LAW_OUTPUTS
from .linalg import ldl, ldl_solve, spd_solve

__all__ = ["GenerationContext", "generate", "validate", "build", "load", "ABI_VERSION", "TEMPLATES_DIR",
           "PLANT_INPUTS", "PLANT_DEFAULTS"]

TEMPLATES_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "templates")
PLANT_INPUTS = ("q", "qd", "u", "mass_scale", "payload", "viscous", "coulomb", "coulomb_vel", "alpha", "beta")
PLANT_DEFAULTS = {"mass_scale": 1.0, "payload": 0.0, "viscous": 0.0, "coulomb": 0.0, "coulomb_vel": 0.05,
                  "torque_limit": 0.0, "lam_noise": 0.0, "seed": 1}


class GenerationContext:
    """Collects the CasADi functions of one package; applies ``cse`` and the prefix.

    Parameters
    ----------
    prefix : str
        C identifier prefix of every exported symbol (the task name).
    """

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.functions: list[ca.Function] = []

    def add(self, name: str, inputs: dict, outputs: dict) -> ca.Function:
        """Add ``<prefix>_kern_<name>`` with named SX inputs and outputs.

        Common-subexpression elimination runs over all outputs jointly, so that
        quantities shared by several outputs are computed once.
        """
        outs = ca.cse([ca.densify(v) for v in outputs.values()])
        f = ca.Function(f"{self.prefix}_kern_{name}", list(inputs.values()),
                        outs, list(inputs), list(outputs))
        self.functions.append(f)
        return f

    def add_function(self, f: ca.Function, name: str) -> ca.Function:
        """Re-wrap an existing Function under the prefixed name (cse applied)."""
        ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        outs = f.call(ins)
        return self.add(name, dict(zip(f.name_in(), ins)), dict(zip(f.name_out(), outs)))

    def generate_c(self, folder: str, real: str = "double") -> str:
        """Write ``<prefix>_kernels.c`` and ``.h`` into ``folder``; returns the C file name."""
        fname = f"{self.prefix}_kernels.c"
        cg = ca.CodeGenerator(fname, {"with_header": True, "casadi_int": "int", "casadi_real": real,
                                         "with_export": False})
        for f in self.functions:
            cg.add(f)
        cg.generate(folder + os.sep)
        for ext in (".c", ".h"):
            path = os.path.join(folder, fname[:-2] + ext)
            with open(path) as fh:
                text = fh.read()
            with open(path, "w") as fh:
                fh.write(_postprocess(text, real))
        return fname


_FUNC_DEF = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )?(?:int|void|casadi_int|casadi_real|const char\*|const casadi_int\*)"
                       r" \w+\()([^)]*)\) \{\s*$")


_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt",
         "fabs", "fmin", "fmax", "pow", "floor", "ceil", "fmod", "erf")
_MATH_CALL = re.compile(r"\b(" + "|".join(_MATH) + r")\(")


def _postprocess(text: str, real: str = "double") -> str:
    """Make CasADi's output warning-free under ``-Wall -Wextra -pedantic``, and single precision for float.

    Adds ``(void)param;`` for every parameter of every function definition (CasADi
    leaves ``iw``, ``w`` and ``mem`` unused) and drops trailing whitespace.  For
    ``real = "float"`` the C99 math calls become their ``f`` versions (``sinf``...),
    so that a single-precision FPU never falls back to software double.
    """
    if real == "float":
        text = _MATH_CALL.sub(lambda m: m.group(1) + "f(", text)
    out = []
    for line in text.splitlines():
        out.append(line.rstrip())
        m = _FUNC_DEF.match(line)
        if m and m.group(2).strip() not in ("", "void"):
            names = [p.strip().split()[-1].lstrip("*") for p in m.group(2).split(",")]
            out.append("  " + " ".join(f"(void){n};" for n in names))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- kernels
def plant_expressions(model) -> tuple[dict, dict]:
    """Constrained forward dynamics with Baumgarte stabilisation and model mismatch.

    ``[D, -J^T; J, 0] [q''; lam] = [u - c - tau_f; -Jdot q' - 2 alpha J q' - beta^2 F]``
    with link inertias scaled by ``mass_scale``, a point ``payload`` (kg) at the task
    frame and friction ``tau_f = viscous q' + coulomb tanh(q' / coulomb_vel)``.
    """
    M = model
    n = M.n
    q, qd = M.q, M.qd
    s = {k: ca.SX.sym(k, n) for k in ("u", "mass_scale", "viscous", "coulomb")}
    for k in ("payload", "coulomb_vel", "alpha", "beta"):
        s[k] = ca.SX.sym(k)
    sym = M.sym
    inertias = [I.scaled(s["mass_scale"][k]) for k, I in enumerate(sym.inertias)]
    k_pay, pay = sym.payload_inertia(M.task.frame, s["payload"])
    if k_pay is not None:
        inertias[k_pay] = inertias[k_pay] + pay
    D = sym.crba(q, inertias)
    c = sym.nle(q, qd, inertias)
    tau_f = s["viscous"] * qd + s["coulomb"] * ca.tanh(qd / s["coulomb_vel"])
    L, d = ldl(D)
    b = s["u"] - c - tau_f
    sol = ldl_solve(L, d, ca.horzcat(b, M.J.T))
    Dinv_b, DinvJT = sol[:, 0], sol[:, 1:]
    A = ca.mtimes(M.J, DinvJT)
    gamma = -M.Jdot_qd - 2 * s["alpha"] * M.Jqd - s["beta"] ** 2 * M.F
    lam = spd_solve(A, gamma - ca.mtimes(M.J, Dinv_b))
    qdd = Dinv_b + ca.mtimes(DinvJT, lam)
    inputs = {"q": q, "qd": qd}
    inputs.update({k: s[k] for k in PLANT_INPUTS[2:]})
    return inputs, {"qdd": qdd, "lam": lam}


def build_kernels(task, model=None, laws=None) -> tuple[GenerationContext, dict]:
    """All CasADi functions of a task's package in one :class:`GenerationContext`."""
    from .projection import TaskModel
    M = model or TaskModel(task)
    ctx = GenerationContext(task.name)
    laws = list(laws or LAWS)
    info = {}
    for lname in laws:
        law = LAWS[lname](M)
        fns = law.functions()
        ctx.add_function(fns[lname], lname)
        ctx.add_function(fns[f"{lname}_init"], f"{lname}_init")
        info[lname] = {"name": lname, "nx": LAWS[lname].nx(M), "nsigma": int(fns[lname].size1_out("sigma")),
                       "uses_lam": bool(_depends(fns[lname], "lam")), "description": LAWS[lname].description}
    t = ca.SX.sym("t")
    refs = task.references(t)
    ctx.add("refs", {"t": t}, dict(zip(("z1d", "z1d_d", "z1d_dd", "lamd", "lamd_d"), refs)))
    ctx.add("coords", {"q": M.q, "qd": M.qd}, {"z1": M.s1, "z1_d": M.z1dot, "F": M.F})
    ctx.add("plant", *plant_expressions(M))
    return ctx, info


def _depends(f: ca.Function, name: str) -> bool:
    i = f.index_in(name)
    ins = [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(f.n_in())]
    outs = f.call(ins)
    return any(ca.depends_on(o, ins[i]) for o in outs if o.numel())


# --------------------------------------------------------------------------- spec and templates
def spec_dict(task, ctx: GenerationContext, laws: dict, real: str) -> dict:
    """The one plain JSON-able dict every template is rendered from."""
    nz, m, n = task.nz, task.m, task.n
    g = task.gains
    sizes = {"K1": nz, "K2": nz, "K3": m, "As1": nz * nz, "As2": m * m, "Ks1": nz, "Ks2": m, "phi1": nz, "phi2": m}
    params = [{"name": k, "size": sizes[k],
               "default": [float(v) for v in np.asarray(getattr(g, k)).reshape(-1, order="F")]}
              for k in GAIN_NAMES]
    plant = [{"name": "mass_scale", "size": n, "default": [1.0] * n},
             {"name": "payload", "size": 1, "default": [0.0]},
             {"name": "viscous", "size": n, "default": [0.0] * n},
             {"name": "coulomb", "size": n, "default": [0.0] * n},
             {"name": "coulomb_vel", "size": 1, "default": [PLANT_DEFAULTS["coulomb_vel"]]},
             {"name": "alpha", "size": 1, "default": [float(task.settings.baumgarte_alpha)]},
             {"name": "beta", "size": 1, "default": [float(task.settings.baumgarte_beta)]},
             {"name": "torque_limit", "size": n, "default": [0.0] * n},
             {"name": "lam_noise", "size": 1, "default": [0.0]}]
    kernels = []
    for f in ctx.functions:
        kernels.append({"name": f.name(), "short": f.name()[len(ctx.prefix) + 6:],
                        "inputs": [{"name": f.name_in(i), "size": int(f.numel_in(i))} for i in range(f.n_in())],
                        "outputs": [{"name": f.name_out(i), "size": int(f.numel_out(i))} for i in range(f.n_out())],
                        "instructions": int(f.n_instructions())})
    P = task.name
    return {
        "prefix": P, "PREFIX": P.upper(), "generator": f"hybridgen {__version__}", "abi": ABI_VERSION,
        "real": real, "task": task.name, "description": task.description, "robot": task.robot.name,
        "frame": task.frame, "joints": task.robot.joint_names,
        "nq": n, "nz": nz, "nlam": m, "nsigma": nz + m, "nx_max": max(v["nx"] for v in laws.values()),
        "laws": [laws[k] for k in laws], "params": params, "plant_params": plant, "kernels": kernels,
        "law_inputs": list(LAW_INPUTS), "law_outputs": list(LAW_OUTPUTS), "init_inputs": list(INIT_INPUTS),
        "plant_inputs": list(PLANT_INPUTS), "period": task.settings.period,
        "substeps": task.settings.substeps, "duration": task.settings.duration,
        "z1d": task.z1d, "lamd": task.lamd,
        "q_guess": [float(v) for v in task.q_guess], "z1_offset": [float(v) for v in task.z1_offset],
        "vsc_start": task.settings.vsc_start, "plant_scenario": task.settings.plant,
        "ctc_feedforward": task.settings.ctc_feedforward,
    }


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES_DIR), undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)


def validate(task) -> None:
    """Raise unless the task can be generated: gains valid, trajectory free of singularities."""
    from .consistency import check_task
    task.gains.validate()
    check_task(task)


def generate(task, out_dir: str, *, real: str = "double", check: bool = True, progress=None) -> str:
    """Generate the C package of ``task`` into ``out_dir`` (created); returns ``out_dir``.

    Parameters
    ----------
    real : {'double', 'float'}
        Floating-point type of the generated code.
    check : bool
        Run :func:`validate` first.
    progress : callable, optional
        Called with a short message at each step.
    """
    if real not in ("double", "float"):
        raise HybridgenError(f"real must be 'double' or 'float', got {real!r}")
    say = progress or (lambda msg: None)
    if check:
        say(f"{task.name}: validating")
        validate(task)
    say(f"{task.name}: building CasADi kernels")
    ctx, laws = build_kernels(task)
    os.makedirs(out_dir, exist_ok=True)
    say(f"{task.name}: generating C ({len(ctx.functions)} kernels)")
    ctx.generate_c(out_dir, real)
    spec = spec_dict(task, ctx, laws, real)
    from .consistency import NumericTask, initial_state
    q0, qd0 = initial_state(NumericTask(task))
    spec["q0"], spec["qd0"] = [float(v) for v in q0], [float(v) for v in qd0]
    env = _env()
    P = task.name
    for template, target in (("api.h.j2", f"{P}.h"), ("api.c.j2", f"{P}.c"), ("Makefile.j2", "Makefile"),
                             ("CMakeLists.txt.j2", "CMakeLists.txt"), ("README.md.j2", "README.md")):
        text = env.get_template(template).render(**spec)
        with open(os.path.join(out_dir, target), "w") as fh:
            fh.write(text)
    with open(os.path.join(out_dir, "spec.json"), "w") as fh:
        json.dump(spec, fh, indent=1, sort_keys=True)
        fh.write("\n")
    return out_dir


def build(folder: str, **kw) -> str:
    """Compile a generated package into a shared library (see :func:`hybridgen.runtime.build`)."""
    from .runtime import build as _build
    return _build(folder, **kw)


def load(folder: str):
    """Load a generated package with ctypes (see :func:`hybridgen.runtime.load`)."""
    from .runtime import load as _load
    return _load(folder)
