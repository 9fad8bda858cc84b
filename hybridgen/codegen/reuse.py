"""Code reuse decided by a content hash of what a package is made from.

A package generated from a task file records :func:`source_hash` in its ``spec.json``
(key ``source_hash``): the bytes of the task file and of a URDF it names, the version
of hybridgen, the generator's own sources (an edited law makes its packages stale),
the generation options (laws, kernel order), the minor versions of
CasADi and example-robot-data (pinned to a minor version by ``pyproject.toml``, as the
checked-in packages depend on them), the real type and the templates.  :func:`is_reuse_possible`
compares it with the hash of the current inputs,
so ``simulate``, ``sweep``, ``chattering``, ``report`` and ``bench`` regenerate only
when something that goes into the package changed.

This module needs neither CasADi nor Pinocchio (versions are read from the installed
distributions' metadata), so checking for reuse costs a few milliseconds.
"""

from __future__ import annotations

import hashlib
import json
import os
import tomllib
from importlib import metadata

from hybridgen import __version__

__all__ = ["source_hash", "is_reuse_possible", "generator_digest", "GENERATOR_SOURCES"]

_DISTRIBUTIONS = ("casadi", "example-robot-data")


def _version(dist: str) -> str:
    """``major.minor`` of an installed distribution (``absent`` when it is not installed)."""
    try:
        return ".".join(metadata.version(dist).split(".")[:2])
    except metadata.PackageNotFoundError:
        return "absent"


def _templates_digest() -> str:
    from hybridgen.codegen.templates import template_dir
    h = hashlib.sha256()
    folder = template_dir()
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            h.update(name.encode() + b"\0")
            with open(path, "rb") as fh:
                h.update(fh.read())
    return h.hexdigest()


#: The generator's own sources, relative to the ``hybridgen`` package: what turns a task into code.
GENERATOR_SOURCES = ("interface.py", "symbolic", "codegen", "spec")


def generator_digest(root: str | None = None) -> str:
    """Digest of the generator's Python sources (:data:`GENERATOR_SOURCES` under ``root``, default
    the installed ``hybridgen`` package): an edit of any of them, a law's module included, makes
    every package generated before it stale.

    Parameters
    ----------
    root : str, optional
        Folder of the ``hybridgen`` package.

    Returns
    -------
    str
        Hex digest.
    """
    root = root or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha256()
    for item in GENERATOR_SOURCES:
        path = os.path.join(root, item)
        files = [path] if os.path.isfile(path) else []
        for dirpath, dirnames, filenames in os.walk(path):
            dirnames.sort()
            files += [os.path.join(dirpath, f) for f in sorted(filenames) if f.endswith(".py")]
        for f in files:
            h.update(os.path.relpath(f, root).replace(os.sep, "/").encode() + b"\0")
            with open(f, "rb") as fh:
                h.update(fh.read())
    return h.hexdigest()


def source_hash(task_path: str, real: str = "double", options: dict | None = None) -> str:
    """SHA-256 of everything a package generated from ``task_path`` is made from.

    Parameters
    ----------
    task_path : str
        Path of the task file (TOML).
    real : {'double', 'float'}
        Floating-point type of the package.
    options : dict, optional
        The generation options (``laws``, ``kernel_order``, ``share_model``); None and the defaults
        hash alike.

    Returns
    -------
    str
        Hex digest.
    """
    h = hashlib.sha256()
    with open(task_path, "rb") as fh:
        text = fh.read()
    h.update(text)
    try:
        robot = tomllib.loads(text.decode("utf-8")).get("robot", {})
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        robot = {}
    urdf = robot.get("urdf") if isinstance(robot, dict) else None
    if isinstance(urdf, str):
        path = urdf if os.path.isabs(urdf) else os.path.join(os.path.dirname(os.path.abspath(task_path)), urdf)
        if os.path.isfile(path):
            with open(path, "rb") as fh:
                h.update(fh.read())
    opts = {"laws": None, "kernel_order": "scheduled", "share_model": False, **(options or {})}
    opts["laws"] = list(opts["laws"]) if opts["laws"] else None
    meta = {"generator": __version__, "real": real, "templates": _templates_digest(),
            "sources": generator_digest(), "options": opts, **{d: _version(d) for d in _DISTRIBUTIONS}}
    h.update(json.dumps(meta, sort_keys=True).encode())
    return h.hexdigest()


def is_reuse_possible(folder: str, digest: str) -> bool:
    """True when ``folder`` holds a complete package whose recorded ``source_hash`` is ``digest``."""
    path = os.path.join(folder, "spec.json")
    try:
        with open(path) as fh:
            spec = json.load(fh)
    except (OSError, ValueError):
        return False
    if spec.get("source_hash") != digest:
        return False
    P = spec.get("prefix", "")
    return all(os.path.isfile(os.path.join(folder, f)) for f in (f"{P}.h", f"{P}.c", f"{P}_kernels.c",
                                                                  f"{P}_kernels.h"))
