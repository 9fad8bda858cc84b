"""Compiling a generated package into the shared library the runtime loads (the system C compiler).

:func:`build` compiles ``<p>.c`` and ``<p>_kernels.c`` with ``-std=c99`` into
``<folder>/build/lib<p>.so`` when it is missing or older than the sources, atomically.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile

from hybridgen.errors import BuildError, PackageError

__all__ = ["build", "package_spec"]


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("no C compiler found: install gcc (apt-get install build-essential) or set CC")
    return cc


def package_spec(folder: str) -> dict:
    """The ``spec.json`` of a generated package folder.

    Raises
    ------
    PackageError
        When ``folder`` holds no ``spec.json``.
    """
    path = os.path.join(folder, "spec.json")
    if not os.path.isfile(path):
        raise PackageError(f"{folder} is not a generated hybridgen package (no spec.json); "
                           f"run `hybridgen generate TASK --out {folder}`")
    with open(path) as fh:
        return json.load(fh)


def build(folder: str, *, cflags: tuple = ("-O2",), force: bool = False, libdir: str | None = None) -> str:
    """Compile the package in ``folder`` into ``<libdir>/lib<prefix>.so`` if missing or stale.

    Returns the library path.  Compilation uses ``-std=c99`` and writes atomically, so
    concurrent loaders are safe.
    """
    spec = package_spec(folder)
    P = spec["prefix"]
    srcs = [os.path.join(folder, f) for f in (f"{P}.c", f"{P}_kernels.c")]
    hdrs = [os.path.join(folder, f) for f in (f"{P}.h", f"{P}_kernels.h")]
    libdir = libdir or os.path.join(folder, "build")
    os.makedirs(libdir, exist_ok=True)
    lib = os.path.join(libdir, f"lib{P}.so")
    newest = max(os.path.getmtime(p) for p in srcs + hdrs)
    if not force and os.path.isfile(lib) and os.path.getmtime(lib) >= newest:
        return lib
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=libdir)
    os.close(fd)
    cmd = [_compiler(), *cflags, "-std=c99", "-fPIC", "-shared", "-o", tmp, *srcs, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise BuildError(f"compiling {folder} failed ({' '.join(cmd)}):\n{proc.stderr.strip()[-2000:]}")
    os.replace(tmp, lib)
    return lib
