"""The C text of the kernels: CasADi's output made warning-free, in float, with trusted model pointers.

:func:`postprocess` turns what ``casadi.CodeGenerator`` writes into the kernels of a package
(the statements scheduled by :mod:`hybridgen.codegen.schedule`, warning-free under ``-Wall
-Wextra -pedantic``, single-precision math for ``real = "float"``); :func:`trust_model_pointers`
drops CasADi's NULL tests on a shared model buffer (:mod:`hybridgen.codegen.sharing`).
"""

from __future__ import annotations

import re

from hybridgen.codegen.schedule import schedule_kernels
from hybridgen.interface import kernel_name

__all__ = ["postprocess", "trust_model_pointers", "compact"]


_EXPORT = re.compile(r"^(?:CASADI_SYMBOL_EXPORT )?int (\w+)\(const casadi_real\*\* arg.*\)\{\n  return (casadi_f\d+)\(",
                     re.M)


def trust_model_pointers(text: str, prefix: str, users: dict) -> str:
    """Drop CasADi's NULL tests on the shared model: the ``model`` kernel's output and the
    ``model`` input of the kernels that read it (``users``: kernel short name -> input index).

    The wrapper always passes the model buffer, and CasADi tests the pointer at every entry
    (``arg[i]? arg[i][k] : 0``, ``if (res[0]!=0) ...``): a compare and a branch per value
    passed.  Only the bodies of those functions change.
    """
    impl = {name[len(kernel_name(prefix, "")):]: f for name, f in _EXPORT.findall(text)}
    edits = {impl[k]: lambda body: body.replace("if (res[0]!=0) res[0][", "res[0][")
             for k in ("model", "plant_model") if k in impl}
    for short, i in users.items():
        if short in impl:
            pat = re.compile(rf"arg\[{i}\]\? arg\[{i}\]\[(\d+)\] : 0")
            edits[impl[short]] = lambda body, pat=pat, i=i: pat.sub(rf"arg[{i}][\1]", body)
    out, cur = [], None
    for line in text.splitlines(keepends=True):
        m = re.match(r"^static int (casadi_f\d+)\(", line)
        if m:
            cur = m.group(1)
        elif line.startswith("}"):
            cur = None
        out.append(edits[cur](line) if cur in edits else line)
    return "".join(out)


_FUNC_DEF = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )?"
                       r"(?:int|void|casadi_int|casadi_real|const char\*|const casadi_int\*)"
                       r" \w+\()([^)]*)\) \{\s*$")


#: A statement of a kernel body whose right-hand side CasADi wrapped in one pair of parentheses.
_WRAPPED = re.compile(r"^(\s+[aw]\d+(?:\[\d+\])?=)\((.*)\);$")
#: A numeric constant as CasADi prints it (17 significant digits).
_CONST = re.compile(r"(?<![\w.])(\d\.\d{16}e[-+]\d{2,3})(?![\w.])")


def _outer_parens(inner: str) -> bool:
    """True when ``(inner)`` is one parenthesised group (its first parenthesis closes at its end)."""
    depth = 0
    for ch in inner:
        depth += ch == "("
        depth -= ch == ")"
        if depth < 0:
            return False
    return depth == 0


def _shortest(m) -> str:
    """The shortest decimal that reads back as the same double (Python's ``repr``), as a C literal."""
    x = float(m.group(1))
    r = repr(x)
    return r if ("." in r or "e" in r) else r + ".0"


def compact(text: str) -> str:
    """CasADi's kernel text, the same C in fewer bytes: every constant in the shortest decimal that
    reads back as the same double (``8.2500000000000004e-02`` -> ``0.0825``), and no parentheses
    around a whole right-hand side (``a1=(a2*a3);`` -> ``a1=a2*a3;``).  The operations, their order
    and every value are unchanged (``tests/test_codegen.py`` compiles both and compares bitwise)."""
    out = []
    for line in text.split("\n"):
        m = _WRAPPED.match(line)
        if m and _outer_parens(m.group(2)):
            line = f"{m.group(1)}{m.group(2)};"
        if "e" in line and line.startswith("  "):
            line = _CONST.sub(_shortest, line)
        out.append(line)
    return "\n".join(out)


_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt",
         "fabs", "fmin", "fmax", "pow", "floor", "ceil", "fmod", "erf")
_MATH_CALL = re.compile(r"\b(" + "|".join(_MATH) + r")\(")


def postprocess(text: str, real: str = "double", schedule: bool = False) -> str:
    """Make CasADi's output warning-free under ``-Wall -Wextra -pedantic``, and single precision for float.

    With ``schedule``, the kernel bodies are first put in the order of
    :func:`hybridgen.codegen.schedule.schedule_kernels`; then :func:`compact` prints the
    constants and statements in fewer bytes.

    Adds ``(void)param;`` for every parameter of every function definition (CasADi
    leaves ``iw``, ``w`` and ``mem`` unused) and drops trailing whitespace.  For
    ``real = "float"`` the C99 math calls become their ``f`` versions (``sinf``...),
    so that a single-precision FPU never falls back to software double.
    """
    if schedule:
        text = schedule_kernels(text)
    text = compact(text)
    # CasADi's casadi_fmin/fmax call libm's fmin/fmax, which GCC does not inline without
    # -ffinite-math-only: a call in the middle of straight-line code, and every live
    # register spilled around it.  The same C99 semantics inline (the non-NaN operand if one
    # is NaN; only the sign of an equal zero may differ, which C99 leaves open):
    # bench/README.md, VSC 5-8 % faster.
    text = text.replace("return fmin(x, y);", "return (x < y || y != y) ? x : y;")
    text = text.replace("return fmax(x, y);", "return (x > y || y != y) ? x : y;")
    if real == "float":
        text = _MATH_CALL.sub(lambda m: m.group(1) + "f(", text)
    # state the CasADi minor version only: pyproject pins the minor version, so the
    # checked-in packages stay byte-identical across its patch releases
    text = re.sub(r"generated by CasADi (\d+\.\d+)\.\d+\S*\.", r"generated by CasADi \1.", text, count=1)
    out = []
    for line in text.splitlines():
        out.append(line.rstrip())
        m = _FUNC_DEF.match(line)
        if m and m.group(2).strip() not in ("", "void"):
            names = [p.strip().split()[-1].lstrip("*") for p in m.group(2).split(",")]
            out.append("  " + " ".join(f"(void){n};" for n in names))
    return "\n".join(out) + "\n"
