"""Layering: the runtime needs neither CasADi nor Pinocchio; the symbolic side never uses ctypes."""

import os
import subprocess
import sys

from conftest import ROOT

SYMBOLIC = ["robot.py", "dynamics.py", "constraint.py", "coordinates.py", "expr.py", "task.py", "gains.py",
            "projection.py", "linalg.py", "consistency.py", "laws/base.py", "laws/ctc.py", "laws/vsc.py",
            "codegen.py"]


def test_runtime_imports_without_casadi_or_pinocchio():
    code = ("import sys; import hybridgen.runtime, hybridgen.study, hybridgen.plots, hybridgen.scenarios; "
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
            "u = pkg.ctc(pkg.q0, pkg.qd0, pkg.references(0.0)); print(len(u))")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.strip() == "6", out.stderr


def test_symbolic_side_never_imports_ctypes_nor_network():
    for rel in SYMBOLIC:
        text = open(os.path.join(ROOT, "hybridgen", rel)).read()
        assert "import ctypes" not in text and "from ctypes" not in text, rel
    for dirpath, _, files in os.walk(os.path.join(ROOT, "hybridgen")):
        for f in files:
            if f.endswith(".py"):
                text = open(os.path.join(dirpath, f)).read()
                for bad in ("urllib", "requests", "http.client", "socket"):
                    assert f"import {bad}" not in text and f"from {bad}" not in text, (f, bad)
