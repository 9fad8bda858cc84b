"""Every public module, class, function and method of the package has a docstring."""

import importlib
import inspect
import os
import pkgutil

import pytest

import hybridgen
from conftest import ROOT


def _modules():
    names = ["hybridgen"]
    for info in pkgutil.walk_packages(hybridgen.__path__, "hybridgen."):
        names.append(info.name)
    return sorted(names)


MODULES = _modules()


def _public_members(mod):
    for name, obj in vars(mod).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if inspect.isclass(obj) or inspect.isfunction(obj):
            yield name, obj


def test_the_walk_finds_every_module_file():
    files = {os.path.relpath(os.path.join(d, f), ROOT)[:-3].replace(os.sep, ".").removesuffix(".__init__")
             for d, _, fs in os.walk(os.path.join(ROOT, "hybridgen")) for f in fs if f.endswith(".py")}
    assert files <= set(MODULES), files - set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_public_api_has_docstrings(name):
    mod = importlib.import_module(name)
    assert (mod.__doc__ or "").strip(), f"module {name} has no docstring"
    missing = []
    for attr, obj in _public_members(mod):
        if not (obj.__doc__ or "").strip():
            missing.append(attr)
        if inspect.isclass(obj):
            fields = getattr(obj, "__dataclass_fields__", {})
            for mname, m in vars(obj).items():
                if mname.startswith("_") or mname in fields or not (inspect.isfunction(m) or isinstance(m, (property, classmethod,
                                                                                             staticmethod))):
                    continue
                # an override inherits its base's documented contract (inspect.getdoc)
                if not (inspect.getdoc(getattr(obj, mname)) or "").strip():
                    missing.append(f"{attr}.{mname}")
    assert not missing, f"{name}: no docstring on {', '.join(missing)}"


def test_import_hybridgen_needs_no_casadi_pinocchio_or_numpy():
    import subprocess
    import sys
    code = ("import sys, hybridgen; hybridgen.__version__; "
            "print([m for m in ('casadi', 'pinocchio', 'numpy') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr
    code = "import sys, hybridgen; hybridgen.load; print('casadi' in sys.modules, 'pinocchio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "False False", out.stderr
