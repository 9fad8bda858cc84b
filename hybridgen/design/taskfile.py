"""``hybridgen tune --write``: rewrite the ``[gains]`` and ``[simulation]`` tables of a task file.

Everything else of the file (comments, order, formatting of the other tables) is kept byte for
byte.  In a rewritten table the lines of the written keys are replaced (multi-line values
included); other keys and comments stay.  Without a ``[gains]`` table one is inserted before
the first of ``[control]`` / ``[simulation]`` (or appended); without a ``[simulation]`` table one
is appended.  The result is read back with tomllib and must give the written values.
:func:`write_tuned` writes what ``tune`` validated with: the gains and the plant integration
(``[simulation] integrator`` and ``substeps``), in one atomic replacement of the file.
"""

from __future__ import annotations

import math
import os
import re
import tomllib

from hybridgen.errors import TaskError

__all__ = ["format_value", "rewrite_gains", "rewrite_table", "rewrite_file", "write_gains", "write_tuned"]

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\" ]+?)\s*\]\s*(#.*)?$")
_ARRAY_HEADER = re.compile(r"^\s*\[\[")
_KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")


def format_value(v) -> str:
    """TOML text of a number, a string, a list of numbers or a list of lists."""
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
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
    return rewrite_table(text, "gains", gains, comment, before=("control", "simulation"))


def rewrite_table(text: str, table: str, values: dict, comment: str | None = None, before=()) -> str:
    """``text`` of a task file with ``values`` (key -> number / string / list) written into ``[table]``.

    Parameters
    ----------
    text : str
        The task file.
    table : str
        The top-level table (``gains``, ``simulation``).
    values : dict
        The keys to write; the table's other keys and comments stay.
    comment : str, optional
        A comment line written above the keys (an older copy of it is dropped).
    before : tuple of str
        Where a missing table is inserted: before the first of these tables (else appended).

    Returns
    -------
    str
        The new text, checked to read back the written values.
    """
    gains = values
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines[-1] += "\n"
    start = None
    for k, line in enumerate(lines):
        m = _HEADER.match(line)
        if m and not _ARRAY_HEADER.match(line) and m.group(1).strip() == table:
            start = k
            break
    new = [f"{name} = {format_value(v)}\n" for name, v in gains.items()]
    if comment:
        new = [f"# {comment}\n"] + new
    if start is None:
        data = tomllib.loads(text)
        if table in data:
            raise TaskError(f"the {table} are not in a [{table}] table (dotted or inline keys); move them into one "
                            "to use --write", table)
        at = len(lines)
        for k, line in enumerate(lines):
            m = _HEADER.match(line)
            if (m and m.group(1).strip() in before) and not _ARRAY_HEADER.match(line):
                at = k
                break
        block = [f"[{table}]\n"] + new + ["\n"]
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
        back = tomllib.loads(result).get(table, {})
    except tomllib.TOMLDecodeError as exc:  # pragma: no cover - the formatter writes valid TOML
        raise TaskError(f"the rewritten task file does not parse: {exc}", "--write") from None
    for name, v in gains.items():
        if back.get(name) != v and not _close(back.get(name), v):
            raise TaskError(f"the rewritten [{table}] reads {name} = {back.get(name)!r}, not {v!r}", "--write")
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
    return write_tuned(path, gains, None, comment)


def write_tuned(path: str, gains: dict, simulation: dict | None, comment: str | None = None) -> str:
    """Rewrite ``[gains]`` and, with ``simulation``, keys of ``[simulation]`` of the task file ``path``.

    Parameters
    ----------
    path : str
        The task file, replaced atomically (both tables or neither).
    gains : dict
        Gain name -> number / list.
    simulation : dict or None
        ``[simulation]`` key -> value (e.g. ``integrator``, ``substeps``: what tune validated with).
    comment : str, optional
        A comment line above the written keys of each table.

    Returns
    -------
    str
        ``path``.
    """
    def rewrite(text):
        result = rewrite_gains(text, gains, comment)
        return rewrite_table(result, "simulation", simulation, comment) if simulation else result
    return rewrite_file(path, rewrite)


def rewrite_file(path: str, rewrite) -> str:
    """Replace the task file ``path`` atomically by ``rewrite(its text)`` (nothing written on an error).

    Parameters
    ----------
    path : str
        The task file.
    rewrite : callable
        ``rewrite(text) -> text``; a :class:`~hybridgen.errors.TaskError` it raises leaves the file as it is.

    Returns
    -------
    str
        ``path``.

    Raises
    ------
    hybridgen.errors.TaskError
        When the file cannot be read or written (naming ``--write``).
    """
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise TaskError(f"cannot read {path}: {exc.strerror or exc}", "--write") from None
    result = rewrite(text)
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
