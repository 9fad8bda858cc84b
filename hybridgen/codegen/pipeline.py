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
import shutil
import tempfile

import casadi as ca
import jinja2

from hybridgen import interface
from hybridgen.codegen.templates import template_dir
from hybridgen.codegen.ctext import postprocess, trust_model_pointers
from hybridgen.codegen.description import phase_fields, spec_dict
from hybridgen.codegen.sharing import Shared, share
from hybridgen.errors import ArgumentError, UnknownLawError
from hybridgen.interface import kernel_name
from hybridgen.symbolic.laws import LAWS
from hybridgen.symbolic.plant import plant_expressions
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
                text = postprocess(text, real, schedule=schedule and ext == ".c")
                if ext == ".c":
                    text = trust_model_pointers(text, self.prefix, self.model_info["users"])
                fh.write(text)
        return fname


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
    states, ``refs``, ``coords``, ``plant``, ``plant_lin``, ``grav`` and ``free``, by short name.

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
    spec["joint_inertia"] = numeric.joint_inertia(q0)   # caps the standard box's rotor inertia
    spec["phase_params"] = phase_fields(task, model, q0)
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
