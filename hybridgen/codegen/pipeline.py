"""Code generation pipeline: validate -> generate -> build -> load.

* :func:`validate` -- a task is loadable, its gains valid and its trajectory free of
  singularities (:func:`hybridgen.symbolic.consistency.check_task`).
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

import contextlib
import json
import os
import re
import shutil
import tempfile

import casadi as ca
import jinja2
import numpy as np

from hybridgen import __version__, interface
from hybridgen.codegen.templates import template_dir
from hybridgen.codegen.schedule import schedule_kernels
from hybridgen.codegen.sharing import Shared, share
from hybridgen.errors import ArgumentError, UnknownLawError
from hybridgen.interface import ABI_VERSION, kernel_name
from hybridgen.symbolic.laws import LAWS
from hybridgen.symbolic.plant import CONTACT_TYPES, plant_expressions
from hybridgen.symbolic.wrapper import wrapper_expressions

__all__ = ["GenerationContext", "generate", "validate", "build", "load", "build_kernels", "written_functions",
           "spec_dict", "TEMPLATES_DIR"]

TEMPLATES_DIR = template_dir()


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
        self.model_info = {"size": 0, "inputs": [], "users": {}, "wrapper_kernels": {}, "nplant_model": 0}

    def add(self, name: str, inputs: dict, outputs: dict) -> ca.Function:
        """Add ``<prefix>_kern_<name>`` with named SX inputs and outputs.

        Common-subexpression elimination runs over all outputs jointly, so that
        quantities shared by several outputs are computed once.
        """
        outs = ca.cse([ca.densify(v) for v in outputs.values()])
        f = ca.Function(kernel_name(self.prefix, name), list(inputs.values()),
                        outs, list(inputs), list(outputs))
        self.functions.append(f)
        return f

    def add_function(self, f: ca.Function, name: str) -> ca.Function:
        """Re-wrap an existing Function under the prefixed name (cse applied)."""
        ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        outs = f.call(ins)
        return self.add(name, dict(zip(f.name_in(), ins)), dict(zip(f.name_out(), outs)))

    def generate_c(self, folder: str, real: str = "double", schedule: bool = True) -> str:
        """Write ``<prefix>_kernels.c`` and ``.h`` into ``folder``; returns the C file name.

        With ``schedule`` (the default), the statements of each kernel are reordered by
        :func:`hybridgen.codegen.schedule.schedule_kernels` (same operations, same results).
        """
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
                text = _postprocess(text, real, schedule=schedule and ext == ".c")
                if ext == ".c":
                    text = _trust_model_pointers(text, self.prefix, self.model_info["users"])
                fh.write(text)
        return fname


_EXPORT = re.compile(r"^(?:CASADI_SYMBOL_EXPORT )?int (\w+)\(const casadi_real\*\* arg.*\)\{\n  return (casadi_f\d+)\(",
                     re.M)


def _trust_model_pointers(text: str, prefix: str, users: dict) -> str:
    """Drop CasADi's NULL tests on the shared model: the ``model`` kernel's output and the
    ``model`` input of the kernels that read it (``users``: kernel short name -> input index).

    The wrapper always passes the model buffer, and CasADi tests the pointer at every entry
    (``arg[i]? arg[i][k] : 0``, ``if (res[0]!=0) ...``): a compare and a branch per value
    passed.  Only the bodies of those functions change.
    """
    impl = {name[len(kernel_name(prefix, "")):]: f for name, f in _EXPORT.findall(text)}
    edits = {impl[k]: lambda body: body.replace("if (res[0]!=0) res[0][", "res[0][")
             for k in ("model", "plant_model") if k in impl}
    for short, i in users.items():
        if short in impl:
            pat = re.compile(rf"arg\[{i}\]\? arg\[{i}\]\[(\d+)\] : 0")
            edits[impl[short]] = lambda body, pat=pat, i=i: pat.sub(rf"arg[{i}][\1]", body)
    out, cur = [], None
    for line in text.splitlines(keepends=True):
        m = re.match(r"^static int (casadi_f\d+)\(", line)
        if m:
            cur = m.group(1)
        elif line.startswith("}"):
            cur = None
        out.append(edits[cur](line) if cur in edits else line)
    return "".join(out)


_FUNC_DEF = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )?"
                       r"(?:int|void|casadi_int|casadi_real|const char\*|const casadi_int\*)"
                       r" \w+\()([^)]*)\) \{\s*$")


_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt",
         "fabs", "fmin", "fmax", "pow", "floor", "ceil", "fmod", "erf")
_MATH_CALL = re.compile(r"\b(" + "|".join(_MATH) + r")\(")


def _postprocess(text: str, real: str = "double", schedule: bool = False) -> str:
    """Make CasADi's output warning-free under ``-Wall -Wextra -pedantic``, and single precision for float.

    With ``schedule``, the kernel bodies are first put in the order of
    :func:`hybridgen.codegen.schedule.schedule_kernels`.

    Adds ``(void)param;`` for every parameter of every function definition (CasADi
    leaves ``iw``, ``w`` and ``mem`` unused) and drops trailing whitespace.  For
    ``real = "float"`` the C99 math calls become their ``f`` versions (``sinf``...),
    so that a single-precision FPU never falls back to software double.
    """
    if schedule:
        text = schedule_kernels(text)
    # CasADi's casadi_fmin/fmax call libm's fmin/fmax, which GCC does not inline without
    # -ffinite-math-only: a call in the middle of straight-line code, and every live
    # register spilled around it.  The same C99 semantics inline (the non-NaN operand if one
    # is NaN; only the sign of an equal zero may differ, which C99 leaves open):
    # bench/README.md, VSC 5-8 % faster.
    text = text.replace("return fmin(x, y);", "return (x < y || y != y) ? x : y;")
    text = text.replace("return fmax(x, y);", "return (x > y || y != y) ? x : y;")
    if real == "float":
        text = _MATH_CALL.sub(lambda m: m.group(1) + "f(", text)
    # state the CasADi minor version only: pyproject pins the minor version, so the
    # checked-in packages stay byte-identical across its patch releases
    text = re.sub(r"generated by CasADi (\d+\.\d+)\.\d+\S*\.", r"generated by CasADi \1.", text, count=1)
    out = []
    for line in text.splitlines():
        out.append(line.rstrip())
        m = _FUNC_DEF.match(line)
        if m and m.group(2).strip() not in ("", "void"):
            names = [p.strip().split()[-1].lstrip("*") for p in m.group(2).split(",")]
            out.append("  " + " ".join(f"(void){n};" for n in names))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- kernels
def build_kernels(task, model=None, laws=None, share_model: bool = False) -> tuple[GenerationContext, dict]:
    """All CasADi functions of a task's package in one :class:`GenerationContext`.

    ``laws`` (names; default every declared law) selects the laws of the package; they keep
    their declared C law ids.  With ``share_model``, what every selected law computes from
    ``(q, q')`` alone is one ``model`` kernel (:func:`hybridgen.codegen.sharing.share`),
    evaluated once per control step and read by the law kernels: less code for a package of
    several laws, at 5-16 % more instructions per step (``bench/README.md``); by default each
    law kernel computes everything itself.
    """
    from hybridgen.symbolic.projection import TaskModel
    M = model or TaskModel(task)
    ctx = GenerationContext(task.name)
    names = [d.name for d in interface.LAWS if laws is None or d.name in laws]
    unknown = sorted(set(laws or ()) - set(names))
    if unknown or not names:
        raise UnknownLawError(f"unknown law(s) {', '.join(map(repr, unknown)) or 'none given'}; known laws: "
                              f"{', '.join(d.name for d in interface.LAWS)}")
    fns = {name: LAWS[name](M).functions() for name in names}
    users = {f"{name}_init": fns[name][f"{name}_init"] for name in names}
    for name in interface.WRAPPER_KERNELS:
        ins, outs = wrapper_expressions(M, name)
        users[name] = ca.Function(name, list(ins.values()), list(outs.values()), list(ins), list(outs))
    if share_model:
        shared = share({name: fns[name][name] for name in names}, users=users)
        ctx.add_function(shared.model, "model")
    else:
        shared = Shared(None, {name: fns[name][name] for name in names}, 0, {}, users)
    info = {}
    for name in names:
        decl = interface.law(name)
        f = shared.laws[name]
        ctx.add_function(f, name)
        ctx.add_function(shared.users[f"{name}_init"], f"{name}_init")
        info[name] = {"name": name, "id": interface.law_id(name), "nx": LAWS[name].nx(M),
                      "nsigma": int(f.size1_out("sigma")), "uses_lam": bool(_depends(fns[name][name], "lam")),
                      "description": decl.description, "inputs": list(f.name_in()),
                      "init_inputs": list(shared.users[f"{name}_init"].name_in()), "gains": list(decl.gains),
                      "base": shared.bases.get(name)}
    info_model = {"size": shared.size, "inputs": list(shared.model.name_in()) if share_model else [],
                  "users": {**{name: shared.laws[name].index_in("model") for name in names},
                            **{name: f.index_in("model") for name, f in shared.users.items()}}
                  if share_model else {}}
    t = ca.SX.sym("t")
    refs = task.references(t)
    ctx.add("refs", {"t": t}, dict(zip(interface.names(interface.REFERENCE), refs)))
    ctx.add("coords", {"q": M.q, "qdot": M.qdot},
            dict(zip(interface.names(interface.COORDINATE_OUTPUTS), (M.s1, M.z1_dot, M.F))))
    # the plant and its linearisation (the Rosenbrock step's): plant_lin is the plant plus W, so the
    # plant is one kernel, plant_model, whose output plant (a copy) and plant_lin (W) read
    plants = {}
    for name, jac in (("plant", False), ("plant_lin", True)):
        ins, outs = plant_expressions(M, jacobian=jac)
        plants[name] = ca.Function(name, list(ins.values()), list(outs.values()), list(ins), list(outs))
    psh = share(plants, shared_inputs=tuple(plants["plant"].name_in()), bases=False)
    ctx.add_function(psh.model, "plant_model")
    for name in plants:
        ctx.add_function(psh.laws[name], name)
        info_model["users"][name] = psh.laws[name].index_in("model")
    info_model["nplant_model"] = psh.size
    for name in interface.WRAPPER_KERNELS:
        ctx.add_function(shared.users[name], name)
    info_model["wrapper_kernels"] = {k: {"inputs": list(shared.users[k].name_in()),
                                         "outputs": list(shared.users[k].name_out())}
                                     for k in interface.WRAPPER_KERNELS}
    ctx.model_info = info_model
    return ctx, info


def written_functions(task, model=None) -> dict:
    """Every CasADi function of a task's package as written: one graph each, no shared model.

    The generated kernels compute the same (``share`` splits the graphs, it does not change an
    operation); these are the references the tests hold the C to: the laws and their initial
    states, ``refs``, ``coords``, ``plant``, ``plant_lin``, ``grav`` and ``fric``, by short name.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    model : hybridgen.symbolic.projection.TaskModel, optional

    Returns
    -------
    dict of str to casadi.Function
    """
    from hybridgen.symbolic.projection import TaskModel
    M = model or TaskModel(task)
    out = {}
    for name, cls in LAWS.items():
        out.update(cls(M).functions())
    t = ca.SX.sym("t")
    out["refs"] = ca.Function("refs", [t], list(task.references(t)), ["t"], list(interface.names(interface.REFERENCE)))
    out["coords"] = ca.Function("coords", [M.q, M.qdot], [M.s1, M.z1_dot, M.F], ["q", "qdot"],
                                list(interface.names(interface.COORDINATE_OUTPUTS)))
    for name, jac in (("plant", False), ("plant_lin", True)):
        ins, outs = plant_expressions(M, jacobian=jac)
        out[name] = ca.Function(name, list(ins.values()), list(outs.values()), list(ins), list(outs))
    for name in interface.WRAPPER_KERNELS:
        ins, outs = wrapper_expressions(M, name)
        out[name] = ca.Function(name, list(ins.values()), list(outs.values()), list(ins), list(outs))
    return out


def _depends(f: ca.Function, name: str) -> bool:
    i = f.index_in(name)
    ins = [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(f.n_in())]
    outs = f.call(ins)
    return any(ca.depends_on(o, ins[i]) for o in outs if o.numel())


# --------------------------------------------------------------------------- spec and templates
def _fields(fields, dims: dict, defaults: dict | None = None) -> list:
    """Declared fields resolved for one task: name, size, unit, rule, ctype, default (column-major)."""
    out = []
    for f in fields:
        n = interface.size(f.shape, dims)
        d = (defaults or {}).get(f.name, f.default)
        if d is None:
            default = None
        elif f.matrix:
            arr = np.asarray(d, dtype=float)
            arr = arr * np.eye(dims[f.shape[0]]) if arr.ndim == 0 else arr
            default = [float(v) for v in arr.reshape(-1, order="F")]
        else:
            default = [float(v) for v in np.broadcast_to(np.asarray(d, dtype=float), (n,))]
        text = {"positive": "> 0", "nonnegative": ">= 0", "hurwitz": "Hurwitz"}.get(f.rule, "")
        if f.maximum is not None:
            text = (text + ", " if text else "") + f"<= {f.maximum:g}"
        out.append({"name": f.name, "size": n, "shape": list(f.shape), "unit": f.unit, "doc": f.doc,
                    "rule": f.rule, "ctype": f.ctype, "default": default, "maximum": f.maximum,
                    "rule_text": text, "kernel": f.kernel})
    return out


def _joint_limits(robot) -> list:
    """Per joint ``{"lower", "upper", "velocity"}`` from the URDF (None where it gives none)."""
    lo, hi = robot.position_limits()
    vel = robot.velocity_limits()
    def num(v):
        return float(v) if np.isfinite(v) else None
    return [{"lower": num(a), "upper": num(b), "velocity": num(v)} for a, b, v in zip(lo, hi, vel)]


def spec_dict(task, ctx: GenerationContext, laws: dict, real: str) -> dict:
    """The one plain JSON-able dict every template is rendered from (``spec.json``).

    Every list of names in it comes from :mod:`hybridgen.interface`, resolved for the task.
    """
    nz, m, n = task.nz, task.m, task.n
    dims = interface.Dims(n, m, nx_max=max(1, max(v["nx"] for v in laws.values())))
    g = task.gains
    params = _fields(interface.GAINS, dims, {k: getattr(g, k) for k in interface.names(interface.GAINS)})
    plant = _fields(interface.PLANT_PARAMS, dims, {f.name: task.setting(f.setting)
                                                   for f in interface.PLANT_PARAMS if f.setting})
    kernels = []
    for f in ctx.functions:
        kernels.append({"name": f.name(), "short": f.name()[len(kernel_name(ctx.prefix, "")):],
                        "inputs": [{"name": f.name_in(i), "size": int(f.numel_in(i))} for i in range(f.n_in())],
                        "outputs": [{"name": f.name_out(i), "size": int(f.numel_out(i))} for i in range(f.n_out())],
                        "instructions": int(f.n_instructions())})
    P = task.name
    return {
        "prefix": P, "PREFIX": P.upper(), "generator": f"hybridgen {__version__}", "abi": ABI_VERSION,
        "casadi": ".".join(ca.__version__.split(".")[:2]), "real": real, "task": task.name,
        "description": task.description,
        "robot": task.robot.name, "frame": task.frame, "joints": task.robot.joint_names,
        "joint_units": ["m" if j.kind == "prismatic" else "rad" for j in task.robot.joints],
        "nq": n, "nz": nz, "nlam": m, "nsigma": nz + m, "nx_max": max(v["nx"] for v in laws.values()),
        "laws": [laws[k] for k in laws], "params": params, "plant_params": plant, "kernels": kernels,
        "measured": _fields(interface.MEASURED, dims), "ref_fields": _fields(interface.REFERENCE, dims),
        "coord_fields": _fields(interface.COORDINATE_OUTPUTS, dims), "log_fields": _fields(interface.LOG_FIELDS, dims),
        "law_outputs": list(interface.names(interface.LAW_OUTPUTS)), "nmodel": ctx.model_info["size"],
        "model_inputs": ctx.model_info["inputs"], "nplant_model": ctx.model_info["nplant_model"],
        "plant_kernel_params": list(interface.PLANT_KERNEL_PARAMS),
        "all_laws": [d.name for d in interface.LAWS],
        "status": [{"value": v, "name": nm, "message": msg} for v, nm, msg in interface.STATUS],
        "rcond_min": interface.RCOND_MIN[real], "period": task.settings.period,
        "substeps": task.settings.substeps, "duration": task.settings.duration,
        "z1d": task.z1d, "lamd": task.lamd,
        "coordinates": [{"label": c.label(task.robot), "unit": c.unit_for(task.robot)} for c in task.coordinates
                        for _ in range(c.size)],
        "constraints": [{"label": part.type if part.m == 1 else f"{part.type}[{i}]", "unit": part.force_unit}
                        for part in task.constraint.parts for i in range(part.m)],
        "q_guess": [float(v) for v in task.q_guess], "z1_offset": [float(v) for v in task.z1_offset],
        "state_fields": _fields(interface.STATE_FIELDS, dims),
        "flags": [{"value": v, "name": nm, "message": msg} for v, nm, msg in interface.FLAGS],
        "warning_status": list(interface.WARNING_STATUS),
        "contact_rows": [1 if part.type in CONTACT_TYPES else 0 for part in task.constraint.parts
                         for _ in range(part.m)],
        "joint_limits": _joint_limits(task.robot),
        "wrapper_kernels": ctx.model_info["wrapper_kernels"],
        "vsc_start": task.settings.vsc_start, "plant_scenario": task.settings.plant,
        "ctc_feedforward": task.settings.ctc_feedforward,
        "ctc_law_id": interface.law_id(interface.CTC_FUNCTION_LAWS[task.settings.ctc_feedforward]),
    }


def _env() -> jinja2.Environment:
    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES_DIR), undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)


def validate(task, numeric=None) -> None:
    """Raise unless the task can be generated: gains valid, trajectory free of singularities.

    ``numeric`` is the task's :class:`~hybridgen.symbolic.consistency.NumericTask` when
    the caller already has one (it is built otherwise).
    """
    from hybridgen.symbolic.consistency import check_task
    task.gains.validate(period=task.settings.period)
    check_task(task, nt=numeric)


def generate(task, out_dir: str, *, real: str = "double", check: bool = True, progress=None,
             source_hash: str | None = None, schedule: bool = True, laws=None, share_model: bool = False) -> str:
    """Generate the C package of ``task`` into ``out_dir`` (created); returns ``out_dir``.

    Parameters
    ----------
    real : {'double', 'float'}
        Floating-point type of the generated code.
    check : bool
        Run :func:`validate` first.
    progress : callable, optional
        Called with a short message at each step.
    source_hash : str, optional
        :func:`hybridgen.codegen.reuse.source_hash` of the task file the task was loaded
        from, recorded in ``spec.json`` so that an up-to-date package is reused.
    schedule : bool
        Put the kernels' statements in the order of
        :func:`hybridgen.codegen.schedule.schedule_kernels` (the default), or keep CasADi's
        (smaller code and stack on a microcontroller, slower on an out-of-order core:
        ``bench/README.md``).  Recorded as ``kernel_order`` in ``spec.json``.
    laws : sequence of str, optional
        Only these laws (names of :data:`hybridgen.interface.LAWS`; default every law); they
        keep their declared C law ids.
    share_model : bool
        One shared ``model`` kernel for what every law computes from ``(q, q')`` alone (see
        :func:`build_kernels`); recorded as ``share_model`` in ``spec.json``.

    The symbolic model is built once and shared by the check, the kernels and the
    initial state.  The package is written atomically (see :func:`_atomic_folder`).
    """
    if real not in ("double", "float"):
        raise ArgumentError(f"real must be 'double' or 'float', got {real!r}")
    from hybridgen.symbolic.consistency import NumericTask, initial_state
    from hybridgen.symbolic.projection import TaskModel
    say = progress or (lambda msg: None)
    model = TaskModel(task)                 # the one symbolic model of this generation
    numeric = NumericTask(task, model)
    if check:
        say(f"{task.name}: validating")
        validate(task, numeric)
    say(f"{task.name}: building CasADi kernels")
    ctx, laws = build_kernels(task, model, laws, share_model=share_model)
    q0, qdot0 = initial_state(numeric)
    spec = spec_dict(task, ctx, laws, real)
    spec["q0"], spec["qdot0"] = [float(v) for v in q0], [float(v) for v in qdot0]
    spec["source_hash"] = source_hash
    spec["kernel_order"] = "scheduled" if schedule else "casadi"
    spec["share_model"] = bool(share_model)
    say(f"{task.name}: generating C ({len(ctx.functions)} kernels)")
    with _atomic_folder(out_dir) as tmp:
        ctx.generate_c(tmp, real, schedule=schedule)
        env = _env()
        P = task.name
        for template, target in (("api.h.j2", f"{P}.h"), ("api.c.j2", f"{P}.c"), ("Makefile.j2", "Makefile"),
                                 ("CMakeLists.txt.j2", "CMakeLists.txt"), ("README.md.j2", "README.md")):
            text = env.get_template(template).render(**spec)
            with open(os.path.join(tmp, target), "w") as fh:
                fh.write(text)
        with open(os.path.join(tmp, "spec.json"), "w") as fh:
            json.dump(spec, fh, indent=1, sort_keys=True)
            fh.write("\n")
    return out_dir


@contextlib.contextmanager
def _atomic_folder(out_dir: str):
    """Write a package into a temporary sibling folder, then move it into place.

    A failure leaves ``out_dir`` as it was (absent, or the previous complete package);
    never a half-written or half-updated package.
    """
    out_dir = os.path.abspath(out_dir)
    parent = os.path.dirname(out_dir)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(out_dir)}.", dir=parent)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    try:
        yield tmp
        old = None
        if os.path.lexists(out_dir):
            old = tempfile.mkdtemp(prefix=f".{os.path.basename(out_dir)}.old.", dir=parent)
            os.rmdir(old)
            os.replace(out_dir, old)
        try:
            os.replace(tmp, out_dir)
        except OSError:
            if old:
                os.replace(old, out_dir)
            raise
        if old:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)


def build(folder: str, **kw) -> str:
    """Compile a generated package into a shared library (see :func:`hybridgen.runtime.build`)."""
    from hybridgen.runtime import build as _build
    return _build(folder, **kw)


def load(folder: str):
    """Load a generated package with ctypes (see :func:`hybridgen.runtime.load`)."""
    from hybridgen.runtime import load as _load
    return _load(folder)
