"""Layering, enforced over the whole package from its import statements (not a hand list).

* ``runtime/`` and ``study/`` never import CasADi, Pinocchio, jinja2, nor the symbolic,
  codegen or oracle layers: a generated package plus the runtime works without them;
* the symbolic, spec and codegen layers never import ctypes;
* ``firmware/`` (bare-metal images of a generated package) never imports CasADi, Pinocchio,
  ctypes nor the symbolic, codegen, runtime or oracle layers;
* ``spec/`` (the task-file layer) imports numpy and tomllib but never CasADi, Pinocchio nor the
  symbolic, codegen, runtime or oracle layers: a task file loads into frozen objects without them;
* no module imports a network library;
* there are no import cycles between hybridgen's modules (lazy imports included).
"""

import ast
import os
import subprocess
import sys

import pytest

from conftest import ROOT

PKG = os.path.join(ROOT, "hybridgen")


def _modules():
    """{dotted module name: file path} of every module of the package."""
    out = {}
    for dirpath, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                out[rel[:-9] if rel.endswith(".__init__") else rel] = path
    return out


def _imports(name, path):
    """Every module named by an import statement of a file (lazy imports included), absolute."""
    tree = ast.parse(open(path).read(), path)
    pkg = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module
            out.add(mod)
            for a in node.names:  # "from pkg import module"
                out.add(f"{mod}.{a.name}")
    return out


MODULES = _modules()
IMPORTS = {m: _imports(m, p) for m, p in MODULES.items()}


def _layer(mod):
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 and os.path.isdir(os.path.join(PKG, parts[1])) else None


def _hits(imports, forbidden):
    return sorted(i for i in imports if any(i == f or i.startswith(f + ".") for f in forbidden))


def test_every_module_is_in_a_layer():
    loose = [m for m in MODULES if _layer(m) is None and m not in
             ("hybridgen", "hybridgen.errors", "hybridgen.interface", "hybridgen.cli")]
    assert not loose, f"modules outside the layer folders: {loose}"


@pytest.mark.parametrize("layer", ["runtime", "study"])
def test_runtime_and_study_need_no_symbolic_tools(layer):
    forbidden = ("casadi", "pinocchio", "jinja2", "hybridgen.symbolic", "hybridgen.codegen", "hybridgen.oracle",
                 "hybridgen.spec.expr")
    bad = {m: _hits(IMPORTS[m], forbidden) for m in MODULES if _layer(m) == layer}
    bad = {m: v for m, v in bad.items() if v}
    assert not bad, bad


@pytest.mark.parametrize("layer", ["symbolic", "spec", "codegen", "oracle"])
def test_generation_side_never_imports_ctypes(layer):
    bad = {m: _hits(IMPORTS[m], ("ctypes", "hybridgen.runtime.package", "hybridgen.runtime"))
           for m in MODULES if _layer(m) == layer}
    # codegen may hand a finished package to the runtime (build/load verbs), nothing else may
    if layer == "codegen":
        bad = {m: [i for i in v if i == "ctypes"] for m, v in bad.items()}
    bad = {m: v for m, v in bad.items() if v}
    assert not bad, bad


def test_firmware_needs_no_symbolic_tools():
    # hybridgen.firmware builds images of a generated package: no CasADi, Pinocchio, nor the
    # symbolic, codegen or oracle layers (the CLI generates the package first)
    forbidden = ("casadi", "pinocchio", "ctypes", "hybridgen.symbolic", "hybridgen.codegen", "hybridgen.oracle",
                 "hybridgen.runtime", "hybridgen.spec.expr")
    mods = [m for m in MODULES if _layer(m) == "firmware"]
    assert mods
    bad = {m: _hits(IMPORTS[m], forbidden) for m in mods}
    assert not {m: v for m, v in bad.items() if v}, bad


def test_spec_needs_no_symbolic_tools():
    forbidden = ("casadi", "pinocchio", "jinja2", "ctypes", "hybridgen.symbolic", "hybridgen.codegen",
                 "hybridgen.runtime", "hybridgen.oracle", "hybridgen.study")
    bad = {m: _hits(IMPORTS[m], forbidden) for m in MODULES if _layer(m) == "spec"}
    bad = {m: v for m, v in bad.items() if v}
    assert not bad, bad


def test_no_network_modules():
    bad = {m: _hits(v, ("urllib", "requests", "http", "socket", "ftplib", "smtplib")) for m, v in IMPORTS.items()}
    assert not {m: v for m, v in bad.items() if v}


def test_no_import_cycles():
    graph = {m: {i for i in v if i in MODULES and i != m} for m, v in IMPORTS.items()}
    # importing a package's submodule also runs the package's __init__
    for m in list(graph):
        graph[m] |= {p for i in list(graph[m]) for p in _parents(i) if p in MODULES and p != m
                     and not m.startswith(p + ".")}
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def _parents(mod):
    parts = mod.split(".")
    return [".".join(parts[:k]) for k in range(2, len(parts))]


def test_runtime_imports_without_casadi_or_pinocchio():
    code = ("import sys; import hybridgen.runtime, hybridgen.study.sweep, hybridgen.study.plots; "
            "pkg = hybridgen.runtime.load('generated/planar2_wall'); r = pkg.simulate('vsc', 0.2); "
            "assert r.success, r.message; "
            "bad = [m for m in ('casadi', 'pinocchio', 'jinja2') if m in sys.modules]; "
            "assert not bad, bad; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_runtime_works_when_casadi_and_pinocchio_are_absent(tmp_path):
    # shadow the packages with modules that fail on import: the runtime must not need them
    for name in ("casadi", "pinocchio"):
        (tmp_path / f"{name}.py").write_text(f"raise ImportError('{name} is not installed on this box')\n")
    code = ("import hybridgen.runtime as rt; pkg = rt.load('generated/ur5_table'); "
            "u = pkg.ctc(pkg.q0, pkg.qdot0, pkg.references(0.0)); print(len(u))")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.strip() == "6", out.stderr


def test_mujoco_plant_needs_no_symbolic_tools():
    # the MuJoCo closed loop runs from a generated package and an MJCF: numpy + mujoco + the
    # ctypes runtime; only hybridgen.mujoco.mjcf (building the MJCF) may use Pinocchio
    forbidden = ("casadi", "pinocchio", "hybridgen.symbolic", "hybridgen.codegen", "hybridgen.oracle",
                 "hybridgen.spec.expr", "hybridgen.mujoco.mjcf")
    plant = [m for m in MODULES if m in ("hybridgen.mujoco.plant", "hybridgen.mujoco.layout", "hybridgen.mujoco")]
    assert "hybridgen.mujoco.plant" in plant
    bad = {m: _hits(IMPORTS[m], forbidden) for m in plant}
    assert not {m: v for m, v in bad.items() if v}, bad
