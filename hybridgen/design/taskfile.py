"""``hybridgen tune --write``: rewrite only the ``[gains]`` table of a task file.

Everything else of the file (comments, order, formatting of the other tables) is kept byte for
byte.  In ``[gains]`` the lines of the written gains are replaced (multi-line values
included); other gains and comments stay.  Without a ``[gains]`` table one is inserted before
the first of ``[control]`` / ``[simulation]`` (or appended).  The result is read back with
tomllib and must give the written values.
"""

from __future__ import annotations

import math
import os
import re
import tomllib

from hybridgen.errors import TaskError

__all__ = ["format_value", "rewrite_gains", "write_gains"]

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\s*(#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def format_value(v) -> str:
    """TOML text of a number, a list of numbers or a list of lists."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    x = float(v)
    if not math.isfinite(x):
        raise TaskError(f"cannot write the non-finite gain value {x!r}", "--write")
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _value_end(lines: list, k: int) -> int:
    """Index after the last line of the key/value that starts at line ``k`` (brackets balanced)."""
    depth = 0
    j = k
    while j < len(lines):
        text = lines[j].split("#", 1)[0]
        depth += text.count("[") - text.count("]")
        j += 1
        if depth <= 0:
            break
    return j


def rewrite_gains(text: str, gains: dict, comment: str | None = None) -> str:
    """``text`` of a task file with ``gains`` (name -> number / list) written into its ``[gains]`` table."""
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    start = None
    for k, line in enumerate(lines):
        m = _HEADER.match(line)
        if m and not _ARRAY_HEADER.match(line) and m.group(1).strip() == "gains":
            start = k
            break
    new = [f"{name} = {format_value(v)}\n" for name, v in gains.items()]
    if comment:
        new = [f"# {comment}\n"] + new
    if start is None:
        data = tomllib.loads(text)
        if "gains" in data:
            raise TaskError("the gains are not in a [gains] table (dotted or inline keys); move them into one "
                            "to use --write", "gains")
        at = len(lines)
        for k, line in enumerate(lines):
            m = _HEADER.match(line)
            if (m and m.group(1).strip() in ("control", "simulation")) and not _ARRAY_HEADER.match(line):
                at = k
                break
        block = ["[gains]\n"] + new + ["\n"]
        if at == len(lines) and lines and lines[-1].strip():
            block = ["\n"] + block[:-1]
        out = lines[:at] + block + lines[at:]
    else:
        end = len(lines)
        for k in range(start + 1, len(lines)):
            if _HEADER.match(lines[k]) or _ARRAY_HEADER.match(lines[k]):
                end = k
                break
        body, k = [], start + 1
        while k < end:
            m = _KEY.match(lines[k])
            if m and m.group(1) in gains:
                k = _value_end(lines, k)
                continue
            if comment and lines[k].strip() == f"# {comment}":
                k += 1
                continue
            body.append(lines[k])
            k += 1
        # the written gains first, then what the table kept (other gains, comments)
        out = lines[:start + 1] + new + body + lines[end:]
    result = "".join(out)
    try:
        back = tomllib.loads(result).get("gains", {})
    except tomllib.TOMLDecodeError as exc:  # pragma: no cover - the formatter writes valid TOML
        raise TaskError(f"the rewritten task file does not parse: {exc}", "--write") from None
    for name, v in gains.items():
        if back.get(name) != v and not _close(back.get(name), v):
            raise TaskError(f"the rewritten [gains] reads {name} = {back.get(name)!r}, not {v!r}", "--write")
    return result


def _close(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    except (TypeError, ValueError):
        return False


def write_gains(path: str, gains: dict, comment: str | None = None) -> str:
    """Rewrite the ``[gains]`` table of the task file ``path`` in place (atomically); returns ``path``."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise TaskError(f"cannot read {path}: {exc.strerror or exc}", "--write") from None
    result = rewrite_gains(text, gains, comment)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(result)
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise TaskError(f"cannot write {path}: {exc.strerror or exc}", "--write") from None
    return path
