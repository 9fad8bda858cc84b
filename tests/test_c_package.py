"""The generated package installs like a C package (issue 9, point 6).

(a) ``cmake --install`` into a prefix, then a separate consumer project finds it with
    ``find_package(<task>)``, links ``<task>::<task>`` and computes the same torques as the
    Python runtime; the header's initial-state and joint-name initialisers match spec.json.
(b) ``make`` builds only the static library; ``make shared`` the shared one; ``make install``.
(c) A bare-metal ``make CC=arm-none-eabi-gcc CFLAGS=...`` builds ``lib<task>.a`` for a
    Cortex-M4 (float package) and a Cortex-M7 (double package), without -fPIC.

A missing tool skips locally and fails under CI (``CI=true``): ``require`` of ``tests/conftest.py``.
"""

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from hybridgen.codegen import generate
from hybridgen.runtime import load
from hybridgen.symbolic.task import load_task
from conftest import require

TASK = "planar2_wall"
T = 0.37   # reference time of the consumer's call

CORTEX_M = {
    "m4-float": ("float", "-O2 -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16"),
    "m7-double": ("double", "-O2 -mcpu=cortex-m7 -mthumb -mfloat-abi=hard -mfpu=fpv5-d16"),
}


def run(cmd, cwd=None, **kw):
    """Run a command; on failure, fail the test with its output."""
    env = kw.pop("env", None)
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, env=env, **kw)
    if proc.returncode != 0:
        pytest.fail(f"`{' '.join(map(str, cmd))}` failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                    f"{proc.stderr[-3000:]}", pytrace=False)
    return proc


def make_env():
    """The environment without make/compiler variables of the caller, so the Makefile's defaults hold."""
    env = {k: v for k, v in os.environ.items() if k not in ("CC", "CFLAGS", "CPPFLAGS", "LDFLAGS", "AR",
                                                           "MAKEFLAGS", "MFLAGS", "PREFIX", "DESTDIR")}
    return env


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    """planar2_wall generated from the current templates (double), shared by the tests of this module."""
    folder = tmp_path_factory.mktemp("pkg") / TASK
    generate(load_task(TASK), str(folder))
    return folder


def copy(package, dest):
    shutil.copytree(package, dest, ignore=shutil.ignore_patterns("build"))
    return dest


CONSUMER_MAIN = r"""
#include <math.h>
#include <stdio.h>
#include "{p}.h"

int main(void) {{
  static const char* names[{P}_NQ] = {P}_JOINT_NAMES_INIT;
  {p}_real q[{P}_NQ] = {P}_Q0_INIT;
  {p}_real qdot[{P}_NQ] = {P}_QDOT0_INIT;
  {p}_real u[{P}_NQ];
  {p}_params p;
  {p}_ref ref;
  int i, st;
  {p}_default_params(&p);
  st = {p}_references(({p}_real){t!r}, &ref);
  if (st == {P}_OK) st = {p}_ctc(&p, q, qdot, &ref, u);
  if (st != {P}_OK) {{
    fprintf(stderr, "%s\n", {p}_status_string(st));
    return 1;
  }}
  for (i = 0; i < {P}_NQ; ++i) printf("joint %s\n", names[i]);
  for (i = 0; i < {P}_NQ; ++i) {{
    if (!isfinite((double)u[i])) return 2;
    printf("u %.17g\n", (double)u[i]);
  }}
  return 0;
}}
"""

CONSUMER_CMAKE = """cmake_minimum_required(VERSION 3.10)
project(consumer C)
set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
find_package({p} {version} REQUIRED)
add_executable(app main.c)
target_link_libraries(app PRIVATE {p}::{p})
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(app PRIVATE -Wall -Wextra -pedantic -Werror)
endif()
"""


def write_consumer(folder, P, version):
    folder.mkdir()
    (folder / "main.c").write_text(CONSUMER_MAIN.format(p=P, P=P.upper(), t=T))
    (folder / "CMakeLists.txt").write_text(CONSUMER_CMAKE.format(p=P, version=version))
    return folder


# --------------------------------------------------------------------------- (a) CMake package
@pytest.mark.parametrize("shared", [False, True], ids=["static", "shared"])
def test_cmake_install_and_find_package_from_consumer(package, tmp_path, shared):
    require("cc", "cmake")
    P = TASK
    spec = json.loads((package / "spec.json").read_text())
    version = spec["generator"].split()[-1]
    pkg = copy(package, tmp_path / "pkg")
    build, prefix = tmp_path / "build", tmp_path / "prefix"
    run(["cmake", "-S", pkg, "-B", build, "-DCMAKE_BUILD_TYPE=Release", "-DCMAKE_C_FLAGS=-Werror",
         f"-DBUILD_SHARED_LIBS={'ON' if shared else 'OFF'}"])
    run(["cmake", "--build", build])
    run(["cmake", "--install", build, "--prefix", prefix])
    libdirs = [d for d in prefix.iterdir() if d.name.startswith("lib")]
    assert len(libdirs) == 1, list(prefix.iterdir())
    lib = libdirs[0]
    assert (prefix / "include" / f"{P}.h").is_file() and (prefix / "include" / f"{P}_kernels.h").is_file()
    assert (lib / f"lib{P}.a").is_file() == (not shared)
    assert (lib / f"lib{P}.so").exists() == shared
    cmake_dir = lib / "cmake" / P
    assert (cmake_dir / f"{P}Config.cmake").is_file() and (cmake_dir / f"{P}ConfigVersion.cmake").is_file()
    assert f'PACKAGE_VERSION "{version}"' in (cmake_dir / f"{P}ConfigVersion.cmake").read_text()
    for f in cmake_dir.iterdir():   # relocatable: no path of the build machine
        assert str(tmp_path) not in f.read_text(), f

    # a separate project, finding the installed package only through CMAKE_PREFIX_PATH
    shutil.rmtree(pkg)
    shutil.rmtree(build)
    app = write_consumer(tmp_path / "consumer", P, version)
    abuild = tmp_path / "consumer-build"
    run(["cmake", "-S", app, "-B", abuild, f"-DCMAKE_PREFIX_PATH={prefix}", "-DCMAKE_BUILD_TYPE=Release"])
    run(["cmake", "--build", abuild])
    out = run([abuild / "app"]).stdout.split("\n")
    names = [ln.split(" ", 1)[1] for ln in out if ln.startswith("joint ")]
    u = np.array([float(ln.split()[1]) for ln in out if ln.startswith("u ")])
    assert names == spec["joints"]
    assert u.shape == (spec["nq"],) and np.all(np.isfinite(u))

    rt = load(str(package))
    np.testing.assert_array_equal(rt.q0, spec["q0"])
    ref = rt.references(T)
    u_py = rt.ctc(np.array(spec["q0"]), np.array(spec["qdot0"]), ref)
    assert np.max(np.abs(u - u_py)) <= 1e-12 * max(1.0, float(np.max(np.abs(u_py)))), (u, u_py)

    if not shared:   # the version file refuses an incompatible request
        major = int(version.split(".")[0])
        bad = write_consumer(tmp_path / "consumer-bad", P, f"{major + 1}.0")
        proc = subprocess.run(["cmake", "-S", str(bad), "-B", str(tmp_path / "bad-build"),
                               f"-DCMAKE_PREFIX_PATH={prefix}"], capture_output=True, text=True)
        assert proc.returncode != 0 and "version" in (proc.stdout + proc.stderr).lower()


# --------------------------------------------------------------------------- (b) make
def test_make_builds_static_by_default_and_shared_on_request(package, tmp_path):
    require("cc", "make")
    P = TASK
    pkg = copy(package, tmp_path / "pkg")
    env = make_env()
    out = run(["make"], cwd=pkg, env=env).stdout
    assert (pkg / f"lib{P}.a").is_file()
    assert not list(pkg.glob("*.so*")), "the default target must not build the shared library"
    assert "-fPIC" not in out and "-std=c99" in out and "-Wall" in out
    out = run(["make", "shared"], cwd=pkg, env=env).stdout
    assert (pkg / f"lib{P}.so").is_file() and "-fPIC" in out
    # a command-line CFLAGS keeps the package's C99 and warning flags
    run(["make", "clean"], cwd=pkg, env=env)
    out = run(["make", "CFLAGS=-O1 -Werror"], cwd=pkg, env=env).stdout
    assert "-std=c99" in out and "-Werror" in out
    # install with PREFIX and DESTDIR
    dest = tmp_path / "dest"
    run(["make", "install", "PREFIX=/opt/hg", f"DESTDIR={dest}"], cwd=pkg, env=env)
    root = dest / "opt" / "hg"
    assert (root / "lib" / f"lib{P}.a").is_file()
    assert (root / "include" / f"{P}.h").is_file() and (root / "include" / f"{P}_kernels.h").is_file()
    assert not (root / "lib" / f"lib{P}.so").exists()
    run(["make", "install-shared", "PREFIX=/opt/hg", f"DESTDIR={dest}"], cwd=pkg, env=env)
    assert (root / "lib" / f"lib{P}.so").is_file()
    run(["make", "clean"], cwd=pkg, env=env)
    assert not list(pkg.glob("*.o")) and not list(pkg.glob("lib*"))


# --------------------------------------------------------------------------- (c) bare metal
@pytest.mark.arm_toolchain
@pytest.mark.parametrize("target", list(CORTEX_M))
def test_bare_metal_make(package, tmp_path, target):
    require("make", "arm-none-eabi-gcc", "newlib")
    real, cflags = CORTEX_M[target]
    P = TASK
    pkg = tmp_path / "pkg"
    if real == "double":
        copy(package, pkg)
    else:
        generate(load_task(TASK), str(pkg), real="float", check=False)
    out = run(["make", "CC=arm-none-eabi-gcc", f"CFLAGS={cflags}"], cwd=pkg, env=make_env()).stdout
    lib = pkg / f"lib{P}.a"
    assert lib.is_file() and not list(pkg.glob("*.so*"))
    assert "-fPIC" not in out and "arm-none-eabi-ar" in out
    info = run(["arm-none-eabi-objdump", "-f", lib]).stdout
    assert "elf32-littlearm" in info and f"{P}.o" in info and f"{P}_kernels.o" in info
    attrs = run(["arm-none-eabi-readelf", "-A", pkg / f"{P}.o"]).stdout if shutil.which("arm-none-eabi-readelf") else ""
    if attrs:
        assert "Tag_ABI_VFP_args: VFP registers" in attrs, attrs
