"""hybridgen installs like a Python package: sdist -> wheel -> fresh virtual environment -> CLI.

One module-scoped fixture does the expensive part once:

1. copies the source tree as a clean checkout would hold it (``git ls-files``: tracked
   plus untracked-but-not-ignored files, so no ``.venv``, ``build/`` or ``*.so``) into
   ``tmp/src``, so the build never writes into the working tree;
2. builds the sdist there with the venv's setuptools (PEP 517 ``build_sdist``), then the
   wheel *from the sdist* with ``pip wheel --no-deps --no-build-isolation --no-index``,
   which also proves the sdist is complete; no network is needed (``setuptools>=77`` is
   in the ``test`` extra);
3. creates a fresh virtual environment (``python -m venv --without-pip``) and installs
   the wheel into it with this venv's pip (``pip --python <fresh> install --no-deps``).

Dependencies of the fresh venv: ``--system-site-packages`` would expose the *base*
interpreter's site-packages, where CasADi, Pinocchio, jinja2 and numpy are not
installed; they live in this project's ``.venv``.  So the fresh venv gets a ``.pth``
file naming ``.venv``'s site-packages, followed by the import lines of ``.venv``'s own
``.pth`` files (Pinocchio's ``cmeel.pth`` puts its prefix on ``sys.path`` that way),
except ``__editable__*`` ones: those would put the working tree's hybridgen back on the
path.  Path lines of a ``.pth`` file are *appended* to ``sys.path``, after the fresh
venv's own site-packages, so the installed hybridgen wins in any case; the test checks
that the imported module is the installed one.

The commands then run from ``tmp/work``, outside the repository, with no ``PYTHONPATH``.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile

import numpy as np
import pytest

from conftest import ROOT

import hybridgen

VERSION = hybridgen.__version__
PY = sys.executable


def _run(cmd, cwd, env=None, timeout=300):
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}"
    return p


def _source_files():
    """Paths (relative to ROOT) a clean checkout holds, plus untracked work not ignored by git."""
    p = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                       cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"not a git checkout: {p.stderr.strip()}")
    return sorted({f for f in p.stdout.split("\0") if f and os.path.isfile(os.path.join(ROOT, f))})


def _tracked_packages():
    """Dotted names of hybridgen's committed packages (folders with a tracked __init__.py)."""
    out = subprocess.run(["git", "ls-files", "hybridgen"], cwd=ROOT, capture_output=True, text=True).stdout
    return sorted(os.path.dirname(f).replace("/", ".") for f in out.split()
                  if f.endswith("/__init__.py") and os.path.isfile(os.path.join(ROOT, f)))


def _clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(MPLBACKEND="Agg", **extra)
    return env


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    """{"sdist", "wheel", "venv", "work", "env"}: built artifacts and a fresh venv holding the wheel."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    for rel in _source_files():
        dst = src / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(os.path.join(ROOT, rel), dst)
    out = tmp / "dist"
    out.mkdir()
    env = _clean_env()
    sdist = _run([PY, "-c", "import sys; from setuptools import build_meta as b; print(b.build_sdist(sys.argv[1]))",
                  str(out)], cwd=src, env=env).stdout.strip().splitlines()[-1]
    _run([PY, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", str(out), str(out / sdist)], cwd=tmp, env=env)
    wheels = sorted(out.glob("hybridgen-*.whl"))
    assert len(wheels) == 1, wheels

    venv = tmp / "venv"
    _run([PY, "-m", "venv", "--without-pip", str(venv)], cwd=tmp, env=env)
    vpy = venv / "bin" / "python"
    _run([PY, "-m", "pip", "--python", str(vpy), "install", "-q", "--no-deps", "--no-index", str(wheels[0])],
         cwd=tmp, env=env)
    site = _run([str(vpy), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                cwd=tmp, env=env).stdout.strip()
    deps = sysconfig.get_path("purelib")  # this (test) venv's site-packages
    lines = [deps]
    for pth in sorted(os.listdir(deps)):
        if pth.endswith(".pth") and not pth.startswith("__editable__"):
            with open(os.path.join(deps, pth)) as f:
                lines += [ln.rstrip("\n") for ln in f if ln.startswith(("import ", "import\t"))]
    with open(os.path.join(site, "_hybridgen_test_deps.pth"), "w") as f:
        f.write("\n".join(lines) + "\n")
    work = tmp / "work"
    work.mkdir()
    return {"sdist": out / sdist, "wheel": wheels[0], "venv": venv, "work": work, "env": env}


#: the files of templates/ that ship (jinja2 templates; the firmware's C sources in templates/firmware/)
TEMPLATE_FILES = (".j2", ".c", ".h")


def _template_files():
    """Paths under templates/ (subfolders included, e.g. firmware/main.c.j2) of the shipped files."""
    base = os.path.join(ROOT, "templates")
    return sorted(os.path.relpath(os.path.join(d, f), base).replace(os.sep, "/")
                  for d, _, files in os.walk(base) for f in files if f.endswith(TEMPLATE_FILES))


def test_sdist_contains_templates_tasks_and_license(dist):
    with tarfile.open(dist["sdist"]) as tf:
        names = [n.split("/", 1)[1] for n in tf.getnames() if "/" in n]
    templates = {n[len("templates/"):] for n in names if n.startswith("templates/") and n.endswith(TEMPLATE_FILES)}
    tasks = {os.path.basename(n) for n in names if n.startswith("hybridgen/tasks/") and n.endswith(".toml")}
    assert templates == set(_template_files())
    assert tasks == {f for f in os.listdir(os.path.join(ROOT, "hybridgen", "tasks")) if f.endswith(".toml")}
    assert "LICENSE" in names and "pyproject.toml" in names
    assert not [n for n in names if n.startswith((".venv/", "build/")) or n.endswith((".so", ".pyc"))]


def test_wheel_contains_every_package_templates_tasks_and_license(dist):
    with zipfile.ZipFile(dist["wheel"]) as zf:
        names = set(zf.namelist())
        meta = zf.read(f"hybridgen-{VERSION}.dist-info/METADATA").decode()
    for f in _template_files():
        assert f"hybridgen/templates/{f}" in names, f
    for f in os.listdir(os.path.join(ROOT, "hybridgen", "tasks")):
        if f.endswith(".toml"):
            assert f"hybridgen/tasks/{f}" in names
    examples = [f for f in os.listdir(os.path.join(ROOT, "examples", "tasks")) if f.endswith(".toml")]
    assert examples and all(f"hybridgen/examples/{f}" in names for f in examples), examples
    missing = [p for p in _tracked_packages() if f"{p.replace('.', '/')}/__init__.py" not in names]
    assert not missing, f"packages missing from the wheel (add them to [tool.setuptools] packages): {missing}"
    assert f"hybridgen-{VERSION}.dist-info/licenses/LICENSE" in names
    assert f"\nVersion: {VERSION}\n" in meta
    assert "License-Expression: BSD-3-Clause" in meta
    assert "Requires-Dist: casadi<3.9,>=3.8" in meta


def test_installed_cli_generates_and_simulates_outside_the_repository(dist):
    vbin, work, env = dist["venv"] / "bin", dist["work"], dist["env"]
    where = _run([str(vbin / "python"), "-c",
                  "import hybridgen, hybridgen.codegen.pipeline as p; print(hybridgen.__file__); print(p.TEMPLATES_DIR)"],
                 cwd=work, env=env).stdout.split()
    site = os.path.realpath(dist["venv"])
    assert all(os.path.realpath(w).startswith(site + os.sep) for w in where), where
    assert not any(os.path.realpath(w).startswith(os.path.realpath(ROOT) + os.sep) for w in where), where

    v = _run([str(vbin / "hybridgen"), "--version"], cwd=work, env=env)
    assert v.stdout.strip() == f"hybridgen {VERSION}"
    listed = _run([str(vbin / "hybridgen"), "tasks"], cwd=work, env=env).stdout
    for f in os.listdir(os.path.join(ROOT, "examples", "tasks")):          # the examples ship and are listed
        if f.endswith(".toml"):
            assert f"{f[:-5]} " in listed and "example" in listed, listed

    _run([str(vbin / "hybridgen"), "generate", "planar2_wall", "--out", "pkg"], cwd=work, env=env)
    for f in ("planar2_wall.h", "planar2_wall.c", "planar2_wall_kernels.c", "Makefile", "CMakeLists.txt",
              "README.md", "spec.json"):
        assert (work / "pkg" / f).is_file(), f
    _run([str(vbin / "hybridgen"), "simulate", "planar2_wall", "--law", "vsc", "--duration", "0.5",
          "--out", "run.npz"], cwd=work, env=env)
    with np.load(work / "run.npz") as run:
        assert {"t", "q", "lam", "metric_rms_motion"} <= set(run.files)
        assert run["t"][-1] == pytest.approx(0.5, abs=0.01)
    assert (work / "run.png").stat().st_size > 0


def test_template_dir_of_the_source_tree():
    """Editable installs and PYTHONPATH use read the repository's top-level templates/."""
    from hybridgen.codegen.templates import template_dir
    assert os.path.realpath(template_dir()) == os.path.realpath(os.path.join(ROOT, "templates"))
    p = _run([PY, "-c", "from hybridgen.codegen.templates import template_dir; print(template_dir())"],
             cwd=os.path.dirname(ROOT), env=_clean_env(PYTHONPATH=ROOT, PYTHONNOUSERSITE="1"))
    assert os.path.realpath(p.stdout.strip()) == os.path.realpath(os.path.join(ROOT, "templates"))
