"""Code hygiene of the package, checked on every ``make test``.

* ``ruff check hybridgen`` finds nothing (rules and per-file ignores in ``pyproject.toml``);
* every error class of :mod:`hybridgen.errors` subclasses a builtin besides ``Exception``, and no
  module raises the bare base class ``HybridgenError`` (a typed subclass says what went wrong);
* no module of the package imports another module's private (``_``) names;
* every dotted name ``hybridgen.x.y`` written in the docs (``README.md``, ``docs/*.md``,
  ``bench/README.md``) and in the package's docstrings resolves to a module or an attribute;
* the shared tool check of ``tests/conftest.py`` skips locally and fails under CI, naming the package.
"""

import ast
import glob
import importlib
import inspect
import os
import re
import subprocess
import sys
import tomllib

import pytest

import hybridgen.errors as errors
from conftest import ROOT, TOOLS, Tool, require

PKG = os.path.join(ROOT, "hybridgen")
FILES = sorted(glob.glob(os.path.join(PKG, "**", "*.py"), recursive=True))


def _rel(path):
    return os.path.relpath(path, ROOT).replace(os.sep, "/")


def _module_name(path):
    rel = _rel(path)[:-3].replace("/", ".")
    return rel.removesuffix(".__init__")


# --------------------------------------------------------------------------- ruff
def _ruff():
    exe = os.path.join(os.path.dirname(sys.executable), "ruff")
    if os.path.isfile(exe):
        return [exe]
    try:
        import ruff  # noqa: F401
    except ImportError:
        pytest.fail("ruff is not installed: pip install -e '.[test]' (it is in the test extra)", pytrace=False)
    return [sys.executable, "-m", "ruff"]


def test_ruff_is_clean_on_the_package():
    proc = subprocess.run([*_ruff(), "check", "--no-cache", "hybridgen"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, f"ruff check hybridgen:\n{proc.stdout}{proc.stderr}"


def test_ruff_config_finds_what_it_should(tmp_path):
    """The configuration is live: the same check reports an unused import and a long line."""
    bad = tmp_path / "hybridgen_bad.py"
    bad.write_text("import os\nx = '" + "a" * 130 + "'\n")
    proc = subprocess.run([*_ruff(), "check", "--no-cache", "--config", os.path.join(ROOT, "pyproject.toml"),
                           str(bad)], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 1 and "F401" in proc.stdout and "E501" in proc.stdout, proc.stdout + proc.stderr


# --------------------------------------------------------------------------- errors
def test_every_error_subclasses_a_builtin():
    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass)
               if issubclass(c, errors.HybridgenError) and c is not errors.HybridgenError]
    assert len(classes) >= 15
    for c in classes:
        builtins = [b for b in c.__mro__ if b.__module__ == "builtins" and b not in (Exception, BaseException, object)]
        assert builtins, f"{c.__name__} subclasses no builtin exception"


def test_unknown_names_read_well_and_catch_as_key_errors():
    exc = errors.UnknownNameError("unknown law 'nope'; known laws: ctc, vsc")
    assert str(exc) == "unknown law 'nope'; known laws: ctc, vsc"     # a bare KeyError would quote it
    assert str(KeyError("unknown law 'nope'")) == "\"unknown law 'nope'\""
    assert isinstance(exc, KeyError) and isinstance(exc, errors.HybridgenError)
    assert issubclass(errors.FrameError, errors.UnknownNameError)


def _bare_raises(path):
    """Line numbers of ``raise HybridgenError(...)`` (or ``raise HybridgenError``) in a file."""
    out = []
    for node in ast.walk(ast.parse(open(path).read(), path)):
        if isinstance(node, ast.Raise) and node.exc is not None:
            target = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", None)
            if name == "HybridgenError":
                out.append(node.lineno)
    return out


#: Bare raises left in files another branch is changing now (issue 20, law declarations and kernels); the
#: classes they should become are in hybridgen.errors: UnknownNameError (unknown law, gain, scenario),
#: PackageError (no spec.json, ABI/size mismatch), ArgumentError (duration, real, file name), StateError
#: (step before reset).  The count must match exactly, so converting them fails here until the entry goes.
PENDING_BARE_RAISES: dict = {}


def test_no_bare_base_class_raises():
    found = {_rel(f): _bare_raises(f) for f in FILES}
    bad = {f: v for f, v in found.items() if v and f not in PENDING_BARE_RAISES}
    assert not bad, f"raise a typed subclass of HybridgenError (hybridgen/errors.py), not the base class: {bad}"
    stale = {f: (len(found.get(f, [])), n) for f, n in PENDING_BARE_RAISES.items() if len(found.get(f, [])) != n}
    assert not stale, f"update PENDING_BARE_RAISES (found, listed): {stale}"


def test_the_bare_raise_scan_finds_them(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("from hybridgen import errors\nfrom hybridgen.errors import HybridgenError, TaskError\n"
                   "def f(x):\n    if x:\n        raise HybridgenError('a')\n    if x > 1:\n"
                   "        raise errors.HybridgenError\n    raise TaskError('b')\n")
    assert _bare_raises(str(src)) == [5, 7]


# --------------------------------------------------------------------------- private imports
def _private_imports(source, name, package=False):
    """``(line, module, name)`` of every ``from <hybridgen module> import _name`` of another module in the
    ``source`` of module ``name`` (``package``: it is an ``__init__.py``)."""
    pkg = name if package else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = pkg
            for _ in range(node.level - 1):
                base = base.rpartition(".")[0]
            mod = f"{base}.{node.module}" if node.module else base
        else:
            mod = node.module or ""
        if not (mod == "hybridgen" or mod.startswith("hybridgen.")) or mod == name:
            continue
        out += [(node.lineno, mod, a.name) for a in node.names if a.name.startswith("_") and not
                a.name.startswith("__")]
    return out


def test_no_module_imports_private_names_of_another():
    bad = {_rel(f): v for f in FILES
           if (v := _private_imports(open(f).read(), _module_name(f), f.endswith("__init__.py")))}
    assert not bad, f"make these names public (or move them): {bad}"


def test_the_private_import_scan_finds_them():
    src = ("from hybridgen.study.sweep import _blob, sweep\nfrom .plots import _plt\n"
           "from hybridgen.symbolic.linalg import snap as _snap\nfrom __future__ import annotations\n"
           "from hybridgen.study.x import _own\nfrom os import _exit\n")
    assert _private_imports(src, "hybridgen.study.x") == [(1, "hybridgen.study.sweep", "_blob"),
                                                          (2, "hybridgen.study.plots", "_plt")]
    assert _private_imports("from .sweep import _blob\n", "hybridgen.study", package=True) == \
        [(1, "hybridgen.study.sweep", "_blob")]


# --------------------------------------------------------------------------- dotted names in the docs
REF = re.compile(r"(?<![\w./-])hybridgen(?:\.[A-Za-z_]\w*)+")


def _packages():
    """The packages of the distribution (pyproject): data packages such as hybridgen.templates included."""
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        return set(tomllib.load(fh)["tool"]["setuptools"]["packages"])


PACKAGES = _packages()


def resolve(name: str) -> bool:
    """Whether a dotted name is a module of hybridgen or an attribute (chain) of one."""
    if name in PACKAGES:
        return True
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            try:
                obj = getattr(obj, attr)
            except AttributeError:
                return False
        return True
    return False


def references(text: str) -> list:
    """Every ``hybridgen.x.y`` dotted name in a text (not inside a path or another dotted name)."""
    return REF.findall(text)


def _doc_references():
    """``(file, line, name)`` of the dotted names of the docs and of the package's docstrings."""
    docs = [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "bench", "README.md")]
    docs += sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))
    out = []
    for d in docs:
        with open(d) as fh:
            for i, line in enumerate(fh, 1):
                out += [(_rel(d), i, m) for m in references(line)]
    for f in FILES:
        for node in ast.walk(ast.parse(open(f).read(), f)):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    out += [(_rel(f), node.body[0].lineno, m) for m in references(doc)]
    return out


#: Stale names in docstrings of files another branch is changing now (issue 20); each must still be stale
#: (fixing one fails here until its entry goes).
PENDING_REFERENCES: set = set()


def test_dotted_names_in_docs_and_docstrings_resolve():
    refs = _doc_references()
    assert len(refs) > 100          # the scan reads the docs and the docstrings
    bad = sorted({(f, ln, n) for f, ln, n in refs if (f, n) not in PENDING_REFERENCES and not resolve(n)})
    assert not bad, "stale references (file, line, name):\n" + "\n".join(map(str, bad))
    fixed = sorted(p for p in PENDING_REFERENCES if not any((f, n) == p and not resolve(n) for f, _, n in refs))
    assert not fixed, f"fixed or gone, remove from PENDING_REFERENCES: {fixed}"


def test_the_resolver_refuses_stale_names():
    assert resolve("hybridgen.symbolic.consistency.check_task")
    assert resolve("hybridgen.symbolic.limit_check.check_limits")
    assert resolve("hybridgen.runtime.package.SimResult.metrics")     # attribute chain
    assert resolve("hybridgen.templates")                             # a data package of the wheel
    assert resolve("hybridgen.load")                                  # a lazy attribute (PEP 562)
    assert not resolve("hybridgen.consistency.check_task")            # the path before the layering
    assert not resolve("hybridgen.bench.op_counts")                   # moved to bench/harness.py
    assert not resolve("hybridgen.symbolic.consistency.no_such_function")
    assert not resolve("hybridgen.nothing")


def test_the_reference_scan():
    text = ("see :func:`hybridgen.symbolic.task.load_task`. Then hybridgen.errors.TaskError, not "
            "out/hybridgen.toml nor my.hybridgen.thing; `hybridgen generate` is a command")
    assert references(text) == ["hybridgen.symbolic.task.load_task", "hybridgen.errors.TaskError"]


# --------------------------------------------------------------------------- the shared tool check
def test_a_missing_tool_skips_locally_and_fails_under_ci(monkeypatch):
    monkeypatch.setitem(TOOLS, "no-such-tool", Tool(lambda: False, "no-such-package"))
    with pytest.raises(pytest.skip.Exception, match="apt-get install --no-install-recommends no-such-package"):
        require("no-such-tool", ci=False)
    with pytest.raises(pytest.fail.Exception, match="no-such-package .*CI=true"):
        require("no-such-tool", ci=True)
    monkeypatch.setitem(TOOLS, "a-tool", Tool(lambda: True, "a-package"))
    require("a-tool", ci=True)          # present: nothing happens


def test_a_marked_tool_needs_the_marker_on_the_test(monkeypatch):
    monkeypatch.setitem(TOOLS, "fake-qemu", Tool(lambda: True, "qemu-user", "qemu"))
    with pytest.raises(pytest.fail.Exception, match=r"not marked @pytest\.mark\.qemu"):
        require("fake-qemu")


@pytest.mark.qemu
def test_a_marked_test_may_require_its_tool(monkeypatch):
    monkeypatch.setitem(TOOLS, "fake-qemu", Tool(lambda: True, "qemu-user", "qemu"))
    require("fake-qemu")


def test_tool_markers_are_registered():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        opts = tomllib.load(fh)["tool"]["pytest"]["ini_options"]
    registered = {m.split(":")[0] for m in opts["markers"]}
    assert {t.marker for t in TOOLS.values() if t.marker} <= registered
    assert {"arm_toolchain", "qemu", "valgrind", "sanitizers"} <= registered
    assert "--strict-markers" in opts["addopts"]


# --------------------------------------------------------------------------- the benchmarks are not the library
def test_benchmark_harness_is_in_bench_not_in_the_package(monkeypatch, capsys):
    from hybridgen import cli
    with pytest.raises(ImportError):
        importlib.import_module("hybridgen.bench")
    harness = cli._bench_harness()          # bench/harness.py of this checkout
    assert os.path.samefile(harness.__file__, os.path.join(ROOT, "bench", "harness.py"))
    assert callable(harness.bench_task) and callable(harness.c_law_times)
    monkeypatch.setattr(cli, "_bench_harness", lambda: None)    # an installed hybridgen: no bench/
    assert cli.main(["bench", "planar2_wall"]) == 1
    assert "source checkout" in capsys.readouterr().err
