"""Statement order of the generated kernels: the longest chains of latency first.

CasADi writes a kernel as straight-line scalar code in the order of a depth-first sort of
its expression graph, reusing a few hundred work variables.  GCC keeps that order on
x86-64 at ``-O2`` (no scheduling before register allocation), and an out-of-order core
only sees a window of the instruction stream: where a long serial chain (the steps of the
QR of ``S``, a second solve) is written before work that does not depend on it, or after
it, the core waits on the chain with the window full.  This pass

1. renames every assignment to a variable of its own (SSA), so that statements can move;
2. list-schedules them: at each step the ready statements (operands computed, their
   latency elapsed in a model of the core) with the longest latency path to the end of
   the kernel go first, :data:`WIDTH` per step; ties keep CasADi's order;
3. puts every read of an input before the first write of an output, so that an output
   buffer may alias an input.

Operations, operands and rounding are CasADi's: only the order changes, so the results
are bitwise those of the unscheduled code (``tests/test_schedule.py``).  A function body
with a statement the pass does not recognise is left as it is.  ``bench/README.md``
measures the effect (``schedule_study`` of ``bench/harness.py``).
"""

from __future__ import annotations

import heapq
import re

__all__ = ["schedule_kernels", "WIDTH", "LATENCY"]

#: statements issued per step of the list schedule (2 measured best: bench/README.md)
WIDTH = 2

#: latency model in cycles (a generic out-of-order core; only the ranking matters)
LATENCY = {"load": 5, "const": 0, "add": 3, "mul": 4, "div": 14, "sqrt": 18, "call": 40,
           "sq": 4, "fabs": 1, "minmax": 3, "cmp": 3}

_VAR = re.compile(r"\ba(\d+)\b")
_ASSIGN = re.compile(r"^  a(\d+)=(.*);$")
_STORE = re.compile(r"^  if \(res\[\d+\]!=0\) res\[\d+\]\[\d+\]=(.*);$")
_DECL = re.compile(r"^  casadi_real a\d+(, a\d+)*;$")
_FUNC = re.compile(r"^static int casadi_f\d+\(const casadi_real\*\* arg, casadi_real\*\* res, "
                   r"casadi_int\* iw, casadi_real\* w, int mem\) \{$")
_NUMBER = re.compile(r"^-?[0-9.]+(e[-+]?[0-9]+)?$")
_CALLS = (("sqrt(", "sqrt"), ("casadi_sq(", "sq"), ("casadi_fabs(", "fabs"), ("casadi_fmin(", "minmax"),
          ("casadi_fmax(", "minmax"))


def _latency(rhs: str) -> int:
    if rhs.startswith("arg["):
        return LATENCY["load"]
    if _NUMBER.match(rhs):
        return LATENCY["const"]
    for prefix, kind in _CALLS:
        if rhs.startswith(prefix):
            return LATENCY[kind]
    if re.match(r"^\w+\(", rhs):
        return LATENCY["call"]
    if "?" in rhs or "<" in rhs or ">" in rhs or "==" in rhs or "!=" in rhs:
        return LATENCY["cmp"]
    if "/" in rhs:
        return LATENCY["div"]
    if "*" in rhs:
        return LATENCY["mul"]
    return LATENCY["add"]


def _parse(lines: list[str]):
    """SSA statements ``[kind, text with @k@ operands, operands, latency]``, or None."""
    current, stmts = {}, []

    def rename(text, deps):
        def sub(m):
            if m.group(1) not in current:
                raise KeyError(m.group(1))
            k = current[m.group(1)]
            deps.append(k)
            return f"@{k}@"
        return _VAR.sub(sub, text)

    try:
        for line in lines:
            m = _ASSIGN.match(line)
            if m:
                deps = []
                rhs = rename(m.group(2), deps)
                kind = "load" if m.group(2).startswith("arg[") else "op"
                stmts.append([kind, rhs, sorted(set(deps)), _latency(m.group(2))])
                current[m.group(1)] = len(stmts) - 1
                continue
            if _STORE.match(line):
                deps = []
                stmts.append(["store", rename(line, deps), sorted(set(deps)), 1])
                continue
            return None
    except KeyError:
        return None
    return stmts


def _order(stmts, width: int) -> list[int]:
    n = len(stmts)
    loads = [i for i, s in enumerate(stmts) if s[0] == "load"]
    preds = [list(s[2]) + (loads if s[0] == "store" else []) for s in stmts]
    users = [[] for _ in range(n)]
    for i, p in enumerate(preds):
        for d in p:
            users[d].append(i)
    height = [0] * n
    for i in range(n - 1, -1, -1):
        height[i] = stmts[i][3] + max((height[u] for u in users[i]), default=0)
    missing = [len(p) for p in preds]
    earliest = [0] * n
    ready = [(-height[i], i) for i in range(n) if missing[i] == 0]
    heapq.heapify(ready)
    order, t = [], 0
    while len(order) < n:
        waiting, issued = [], 0
        while ready and issued < width:
            item = heapq.heappop(ready)
            i = item[1]
            if earliest[i] > t:
                waiting.append(item)
                continue
            order.append(i)
            issued += 1
            for u in users[i]:
                missing[u] -= 1
                earliest[u] = max(earliest[u], t + stmts[i][3])
                if missing[u] == 0:
                    waiting.append((-height[u], u))
        for item in waiting:
            heapq.heappush(ready, item)
        t += 1
    return order


def _sink_loads(stmts, order: list[int]) -> list[int]:
    """``order`` with every load moved down to just before its first reader (never past the first
    store, so inputs are still read before any output is written).  The list schedule issues a
    load as soon as it is ready, and a kernel that reads many inputs (a law reading the shared
    model) would then hold them all at once: GCC spills them to the stack and reads them back."""
    loads = {i for i in order if stmts[i][0] == "load"}
    pending = {}
    for i in order:
        for d in stmts[i][2]:
            if d in loads and d not in pending:
                pending[d] = i
    readers = {}
    for d, i in pending.items():
        readers.setdefault(i, []).append(d)
    out, done = [], set()
    for i in order:
        if i in loads:
            continue
        if stmts[i][0] == "store" and len(done) < len(loads):
            rest = [d for d in order if d in loads and d not in done]
            out += rest
            done.update(rest)
        for d in sorted(readers.get(i, ()), key=order.index):
            if d not in done:
                out.append(d)
                done.add(d)
        out.append(i)
    out += [d for d in order if d in loads and d not in done]
    return out


def _emit(stmts, order: list[int]) -> list[str]:
    """The statements in ``order``, their values in a few reused variables (a value's variable is
    free after its last read, the lowest free one is taken next), as CasADi's own work variables
    are: the source holds one declaration per variable live at a time, not one per statement."""
    pos = {i: p for p, i in enumerate(order)}
    last = {}
    for i in order:
        for d in stmts[i][2]:
            last[d] = max(last.get(d, -1), pos[i])
    names, free, count = {}, [], 0
    out = []
    for p, i in enumerate(order):
        kind, body, deps = stmts[i][0], stmts[i][1], stmts[i][2]
        text = re.sub(r"@(\d+)@", lambda m: names[int(m.group(1))], body)
        for d in deps:                      # operands read for the last time: their variables are free
            if last[d] == p:
                heapq.heappush(free, int(names[d][1:]))
        if kind == "store":
            out.append(text)
            continue
        if i not in last:                   # a value nobody reads (CasADi does not write those)
            raise ValueError("unused value")
        if free:
            k = heapq.heappop(free)
        else:
            k, count = count, count + 1
        names[i] = f"a{k}"
        out.append(f"  {names[i]}={text};")
    decl = [f"a{k}" for k in range(count)]
    head = ["  casadi_real " + ", ".join(decl[k:k + 16]) + ";" for k in range(0, len(decl), 16)]
    return head + out


def schedule_kernels(text: str, width: int = WIDTH) -> str:
    """Reorder the statements of every CasADi function body in a generated C file.

    Parameters
    ----------
    text : str
        C source written by CasADi's ``CodeGenerator`` (SX functions).
    width : int, optional
        Statements per step of the list schedule.

    Returns
    -------
    str
        The same source with each ``casadi_fN`` body in the scheduled order; bodies with
        an unrecognised statement are unchanged.
    """
    lines = text.split("\n")
    out, i = [], 0
    while i < len(lines):
        out.append(lines[i])
        if not _FUNC.match(lines[i]):
            i += 1
            continue
        i += 1
        head, body = [], []
        while i < len(lines) and (lines[i].startswith("  (void)") or _DECL.match(lines[i])):
            head.append(lines[i])
            i += 1
        while i < len(lines) and lines[i] != "  return 0;":
            body.append(lines[i])
            i += 1
        stmts = _parse(body) if i < len(lines) else None
        if stmts is None:
            out.extend(head + body)
            continue
        out.extend(line for line in head if line.startswith("  (void)"))
        out.extend(_emit(stmts, _sink_loads(stmts, _order(stmts, width))))
    return "\n".join(out)
