"""Shared fixtures and helpers of the test suite.

External tools (the one CI switch)
----------------------------------
A test that needs a tool outside Python (a C compiler, the ARM toolchains, qemu, valgrind, the
sanitizer runtimes) calls :func:`require` with the names of :data:`TOOLS` at its start::

    from conftest import require

    @pytest.mark.qemu
    def test_runs_on_an_emulated_board():
        require("cc", "arm-none-eabi-gcc", "newlib", "qemu-system-arm")
        ...

A missing tool **skips** the test locally and **fails** it under CI (:data:`CI`: the environment
variable ``CI`` is set to anything but ``""``, ``0``, ``false``, ``no``; ``.ci/run`` installs every
tool), naming the Debian packages to install.  Tools of a marked category (:data:`TOOLS` ``marker``:
``arm_toolchain``, ``qemu``, ``valgrind``, ``sanitizers``, registered in ``pyproject.toml``) may only
be required by a test that carries the marker, so ``pytest -m "not qemu"`` deselects exactly the tests
that need qemu.  A new tool is one more :class:`Tool` entry in :data:`TOOLS`.
"""

import functools
import os
import shutil
import subprocess
import sys
import tempfile
from typing import Callable, NamedTuple

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

#: True under CI: a missing tool fails the test (a broken CI image) instead of skipping it.
CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")

ARM_SYSROOT = "/usr/arm-linux-gnueabihf"


class Tool(NamedTuple):
    """An external tool: how to detect it, the Debian packages that provide it, the marker of its tests."""

    present: Callable[[], bool]
    debian: str
    marker: str | None = None


def _which(*programs):
    return lambda: all(shutil.which(p) for p in programs)


@functools.lru_cache(maxsize=None)
def _sanitizers_link() -> bool:
    """Whether ``cc -fsanitize=address,undefined`` links a program (libasan and libubsan are installed)."""
    cc = shutil.which("cc")
    if not cc:
        return False
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "s.c")
        with open(src, "w") as fh:
            fh.write("int main(void) { return 0; }\n")
        proc = subprocess.run([cc, "-fsanitize=address,undefined", src, "-o", os.path.join(tmp, "s")],
                              capture_output=True)
    return proc.returncode == 0


#: Every external tool a test may require: name -> :class:`Tool`.
TOOLS = {
    "cc": Tool(_which("cc"), "build-essential"),
    "make": Tool(_which("make"), "make"),
    "cmake": Tool(_which("cmake"), "cmake"),
    "arm-none-eabi-gcc": Tool(_which("arm-none-eabi-gcc", "arm-none-eabi-ar", "arm-none-eabi-objdump",
                                     "arm-none-eabi-size", "arm-none-eabi-nm"), "gcc-arm-none-eabi", "arm_toolchain"),
    "newlib": Tool(lambda: os.path.isfile("/usr/include/newlib/math.h"), "libnewlib-arm-none-eabi", "arm_toolchain"),
    "arm-linux-gnueabihf-gcc": Tool(_which("arm-linux-gnueabihf-gcc"), "gcc-arm-linux-gnueabihf", "arm_toolchain"),
    "armhf-libc": Tool(lambda: os.path.isfile(os.path.join(ARM_SYSROOT, "lib", "ld-linux-armhf.so.3"))
                       and os.path.isfile(os.path.join(ARM_SYSROOT, "include", "stdio.h")), "libc6-dev-armhf-cross",
                       "arm_toolchain"),
    "qemu-arm": Tool(_which("qemu-arm"), "qemu-user", "qemu"),
    "qemu-system-arm": Tool(_which("qemu-system-arm"), "qemu-system-arm", "qemu"),
    "valgrind": Tool(_which("valgrind"), "valgrind", "valgrind"),
    "sanitizers": Tool(_sanitizers_link, "build-essential (gcc's libasan and libubsan)", "sanitizers"),
}

#: The test being set up or run (for the marker check of :func:`require`); None between tests.
_current = {"item": None}


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    _current["item"] = item


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item):
    _current["item"] = None


def missing_tools(*tools) -> list:
    """The names among ``tools`` (keys of :data:`TOOLS`) that are not installed."""
    unknown = [t for t in tools if t not in TOOLS]
    if unknown:
        raise KeyError(f"unknown tool(s) {unknown}; add them to TOOLS in tests/conftest.py")
    return [t for t in tools if not TOOLS[t].present()]


def require(*tools, ci: bool | None = None) -> None:
    """Skip the test (locally) or fail it (under CI) when one of ``tools`` is missing, naming its Debian packages.

    ``tools`` are keys of :data:`TOOLS`; ``ci`` overrides :data:`CI`.  A tool of a marked category needs
    the marker on the calling test (fails otherwise, whether or not the tool is installed).
    """
    item = _current["item"]
    if item is not None:
        unmarked = sorted({TOOLS[t].marker for t in tools if t in TOOLS and TOOLS[t].marker
                           and item.get_closest_marker(TOOLS[t].marker) is None})
        if unmarked:
            pytest.fail(f"{item.nodeid} requires {', '.join(tools)} but is not marked "
                        f"{' '.join('@pytest.mark.' + m for m in unmarked)}", pytrace=False)
    missing = missing_tools(*tools)
    if not missing:
        return
    debs = " ".join(TOOLS[t].debian for t in missing)
    msg = f"missing {', '.join(missing)}: apt-get install --no-install-recommends {debs} (.ci/run installs them)"
    if CI if ci is None else ci:
        pytest.fail(msg + " -- CI=true, so this is an error of .ci/run", pytrace=False)
    pytest.skip(msg)


def load_bench(name: str):
    """The module ``bench/<name>.py`` of the repository (the benchmark code is not part of the package)."""
    bench = os.path.join(ROOT, "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    return __import__(name)


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def relerr(a, b):
    """Max relative error with a floor of 1 on the scale (absolute for small values)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) if b.size else 0.0


def bare(pkg, **gains):
    """``pkg.params`` with the C wrapper's stages off (``interface.WRAPPER_OFF``): the laws exactly
    as derived (no force filter, supervision, saturation or friction compensation), then ``gains``."""
    from hybridgen.interface import WRAPPER_OFF
    return pkg.params(**{**WRAPPER_OFF, **gains})


@pytest.fixture
def say(capsys, request):
    """Print a result line even though pytest captures output (tagged with the test module)."""
    tag = request.module.__name__.rpartition(".")[2].removeprefix("test_")

    def _say(msg):
        with capsys.disabled():
            print(f"\n  [{tag}] {msg}", end="", flush=True)
    return _say
