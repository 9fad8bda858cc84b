import os
import shutil
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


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


# --------------------------------------------------------------------------- external tools
#: under CI (``CI=true``) a missing tool is an error of ``.ci/run``, locally a reason to skip
CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
ARM_SYSROOT = "/usr/arm-linux-gnueabihf"

# tool -> (how to detect it, Debian packages that provide it)
TOOLS = {
    "cc": (lambda: shutil.which("cc"), "build-essential"),
    "arm-none-eabi-gcc": (lambda: shutil.which("arm-none-eabi-gcc") and shutil.which("arm-none-eabi-size")
                          and shutil.which("arm-none-eabi-nm"), "gcc-arm-none-eabi"),
    "newlib": (lambda: os.path.isfile("/usr/include/newlib/math.h"), "libnewlib-arm-none-eabi"),
    "arm-linux-gnueabihf-gcc": (lambda: shutil.which("arm-linux-gnueabihf-gcc"), "gcc-arm-linux-gnueabihf"),
    "armhf-libc": (lambda: os.path.isfile(os.path.join(ARM_SYSROOT, "lib", "ld-linux-armhf.so.3"))
                   and os.path.isfile(os.path.join(ARM_SYSROOT, "include", "stdio.h")), "libc6-dev-armhf-cross"),
    "qemu-arm": (lambda: shutil.which("qemu-arm"), "qemu-user"),
    "qemu-system-arm": (lambda: shutil.which("qemu-system-arm"), "qemu-system-arm"),
    "valgrind": (lambda: shutil.which("valgrind"), "valgrind"),
}


def require(*tools):
    """Skip (locally) or fail (under CI) when a tool is missing, naming the Debian packages."""
    missing = [t for t in tools if not TOOLS[t][0]()]
    if missing:
        debs = " ".join(TOOLS[t][1] for t in missing)
        msg = (f"missing {', '.join(missing)}: apt-get install --no-install-recommends {debs} "
               f"(.ci/run installs them)")
        if CI:
            pytest.fail(msg + " -- CI=true, so this is an error of .ci/run", pytrace=False)
        pytest.skip(msg)


@pytest.fixture
def say(capsys, request):
    """Print a result line even though pytest captures output (tagged with the test module)."""
    tag = request.module.__name__.rpartition(".")[2].removeprefix("test_")

    def _say(msg):
        with capsys.disabled():
            print(f"\n  [{tag}] {msg}", end="", flush=True)
    return _say
