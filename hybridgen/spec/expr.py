"""Safe expression language for user constraints, task coordinates and references.

A user string such as ``"atan2(p[1], p[0]) - 0.5*sin(t)"`` is parsed with
:func:`ast.parse` in ``eval`` mode and the resulting tree is walked with an
explicit whitelist; nothing is ever evaluated by Python itself (no ``eval``,
``exec`` or compiled code).  Every accepted node is translated to CasADi ``SX``
operations.

Accepted syntax: int/float literals, names (from the ``names`` mapping or
:data:`CONSTANTS`), unary ``+``/``-``, binary ``+ - * / **``, parentheses, calls
of :data:`FUNCTIONS` with positional arguments, constant non-negative integer
indexing of vector names (``p[2]``) and a top-level list/tuple literal of
scalars producing a column vector.  Everything else raises
:class:`~hybridgen.errors.ExpressionError` with a 1-based ``(line, column)``.
"""

from __future__ import annotations

import ast
import math
import numbers
from collections.abc import Mapping
from typing import Callable, NoReturn

import casadi

from hybridgen.errors import DimensionError, ExpressionError

__all__ = ["FUNCTIONS", "CONSTANTS", "MAX_LENGTH", "parse", "names_used"]

#: Maximum accepted length of an expression text, in characters.
MAX_LENGTH = 10_000

#: Whitelisted functions (name -> callable on ``casadi.SX``).
FUNCTIONS: dict[str, Callable[..., casadi.SX]] = {
    "sin": casadi.sin, "cos": casadi.cos, "tan": casadi.tan,
    "asin": casadi.asin, "acos": casadi.acos, "atan": casadi.atan,
    "atan2": casadi.atan2, "sinh": casadi.sinh, "cosh": casadi.cosh,
    "tanh": casadi.tanh, "exp": casadi.exp, "log": casadi.log,
    "sqrt": casadi.sqrt, "abs": casadi.fabs, "fabs": casadi.fabs,
    "min": casadi.fmin, "max": casadi.fmax, "pow": lambda a, b: a ** b,
    "floor": casadi.floor, "ceil": casadi.ceil, "sign": casadi.sign,
    "hypot": lambda a, b: casadi.sqrt(a * a + b * b),
}

#: Number of positional arguments of each function in :data:`FUNCTIONS`.
_ARITY = {name: 1 for name in FUNCTIONS}
_ARITY.update(atan2=2, min=2, max=2, pow=2, hypot=2)

#: Named constants.
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e, "tau": math.tau}

_BINOPS = {ast.Add: (lambda a, b: a + b), ast.Sub: (lambda a, b: a - b),
           ast.Mult: (lambda a, b: a * b), ast.Div: (lambda a, b: a / b),
           ast.Pow: (lambda a, b: a ** b)}
_REFUSED_OPS = {ast.BitXor: "^", ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@",
                ast.BitAnd: "&", ast.BitOr: "|", ast.LShift: "<<", ast.RShift: ">>"}
_NESTED = ("unsafe expression: nested list literal is not allowed; a list [a, b, ...] "
           "may only be the whole expression")
_REFUSED_NODES = {
    ast.Compare: "comparison", ast.BoolOp: "boolean operator", ast.Lambda: "lambda",
    ast.IfExp: "conditional expression", ast.ListComp: "comprehension",
    ast.SetComp: "comprehension", ast.DictComp: "comprehension",
    ast.GeneratorExp: "generator expression", ast.Dict: "dict literal",
    ast.Set: "set literal", ast.JoinedStr: "f-string", ast.Slice: "slicing",
    ast.NamedExpr: "assignment expression ':='", ast.Starred: "starred expression",
    ast.Await: "await", ast.Yield: "yield", ast.YieldFrom: "yield",
}


class _Builder:
    """Walk a whitelisted tree; ``names=None`` only validates and collects names."""

    def __init__(self, text: str, names: dict[str, casadi.SX] | None, what: str,
                 shift: tuple[int, int]):
        self.lines = [line.encode() for line in text.split("\n")]
        self.names, self.what, self.shift = names, what, shift
        self.used: set[str] = set()

    def fail(self, message: str, node: ast.AST) -> NoReturn:
        # ast offsets count UTF-8 bytes; report 1-based characters of the original text
        line = node.lineno
        col = len(self.lines[line - 1][: node.col_offset].decode(errors="replace")) + 1
        position = (line + self.shift[0], col + (self.shift[1] if line == 1 else 0))
        raise ExpressionError(f"{self.what}: {message}", position)

    def unsafe(self, construct: str, node: ast.AST) -> NoReturn:
        self.fail(f"unsafe expression: {construct} is not allowed", node)

    def top(self, node: ast.AST) -> casadi.SX:
        if isinstance(node, (ast.List, ast.Tuple)):
            if not node.elts:
                self.fail("empty list literal", node)
            items = []
            for elt in node.elts:
                if isinstance(elt, (ast.List, ast.Tuple)):
                    self.fail(_NESTED, elt)
                value = self.visit(elt)
                if value.shape != (1, 1):
                    self.fail(f"list elements must be scalars, got shape "
                              f"{value.shape[0]}x{value.shape[1]}", elt)
                items.append(value)
            return casadi.vertcat(*items)
        return self.visit(node)

    def visit(self, node: ast.AST) -> casadi.SX:
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                kind = {str: "string literal", bytes: "bytes literal",
                        complex: "complex number"}.get(type(value), f"constant {value!r}")
                self.unsafe(kind, node)
            try:
                return casadi.SX(float(value))
            except OverflowError:
                self.fail("number literal too large", node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return self.op(lambda a: -a, node, self.visit(node.operand))
            if isinstance(node.op, ast.UAdd):
                return self.visit(node.operand)
            symbol = "not" if isinstance(node.op, ast.Not) else "~"
            self.unsafe(f"unary operator '{symbol}'", node)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.Attribute):
            self.unsafe(f"attribute access '.{node.attr}'", node)
        if isinstance(node, (ast.List, ast.Tuple)):
            self.fail(_NESTED, node)
        self.unsafe(_REFUSED_NODES.get(type(node), f"construct {type(node).__name__}"), node)

    def op(self, func: Callable[..., casadi.SX], node: ast.AST, *args) -> casadi.SX:
        try:
            return casadi.SX(func(*args))
        except (RuntimeError, NotImplementedError, TypeError):
            shapes = " and ".join(f"{a.shape[0]}x{a.shape[1]}" for a in args)
            self.fail(f"shape mismatch between operands of shapes {shapes}", node)

    def name(self, node: ast.Name) -> casadi.SX:
        ident = node.id
        if ident in CONSTANTS:
            return casadi.SX(CONSTANTS[ident])
        if ident in FUNCTIONS:
            self.fail(f"function '{ident}' must be called, e.g. {ident}(...)", node)
        if self.names is None:
            self.used.add(ident)
            return casadi.SX.sym(ident)
        if ident not in self.names:
            known = ", ".join(sorted(set(self.names) | set(CONSTANTS)))
            self.fail(f"unknown name '{ident}'; known names: {known}", node)
        self.used.add(ident)
        return self.names[ident]

    def binop(self, node: ast.BinOp) -> casadi.SX:
        chain = [node]  # walk long left-associative chains (a + b + ...) iteratively
        while isinstance(chain[-1].left, ast.BinOp):
            chain.append(chain[-1].left)
        for link in chain:
            if type(link.op) not in _BINOPS:
                symbol = _REFUSED_OPS.get(type(link.op), type(link.op).__name__)
                hint = "; use ** for powers" if symbol == "^" else ""
                self.fail(f"unsafe expression: operator '{symbol}' is not allowed{hint}",
                          self._op_node(link, symbol))
        value = self.visit(chain[-1].left)
        for link in reversed(chain):
            value = self.op(_BINOPS[type(link.op)], link, value, self.visit(link.right))
        return value

    def _op_node(self, node: ast.BinOp, symbol: str) -> ast.AST:
        """A fake node located at the operator token (falls back to ``node``)."""
        left, right = node.left, node.right
        if left.end_lineno == right.lineno:
            segment = self.lines[left.end_lineno - 1][left.end_col_offset:right.col_offset]
            if symbol.encode() in segment:
                fake = ast.Constant(0)
                fake.lineno = left.end_lineno
                fake.col_offset = left.end_col_offset + segment.index(symbol.encode())
                return fake
        return node

    def call(self, node: ast.Call) -> casadi.SX:
        allowed = ", ".join(sorted(FUNCTIONS))
        func = node.func  # a parenthesised name, "(f)(x)", starts after the call
        if not isinstance(func, ast.Name) or (func.lineno, func.col_offset) != (
                node.lineno, node.col_offset):
            self.fail("unsafe expression: call of a non-name expression is not "
                      f"allowed; allowed functions: {allowed}", node)
        fname = node.func.id
        if fname not in FUNCTIONS:
            self.fail(f"unsafe expression: call of '{fname}' is not allowed; "
                      f"allowed functions: {allowed}", node)
        if node.keywords:
            kw = node.keywords[0]
            label = f"keyword argument '{kw.arg}='" if kw.arg else "'**' argument"
            self.unsafe(f"{label} in call of '{fname}'", kw)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                self.unsafe(f"starred argument in call of '{fname}'", arg)
        arity = _ARITY[fname]
        if len(node.args) != arity:
            plural = "s" if arity != 1 else ""
            self.fail(f"function '{fname}' takes {arity} argument{plural}, "
                      f"got {len(node.args)}", node)
        return self.op(FUNCTIONS[fname], node, *(self.visit(a) for a in node.args))

    def subscript(self, node: ast.Subscript) -> casadi.SX:
        if not isinstance(node.value, ast.Name):
            self.unsafe("subscript of a non-name expression", node)
        ident = node.value.id
        base = self.name(node.value)
        length = base.shape[0] if self.names is not None else None
        if length == 1:
            self.fail(f"'{ident}' is a scalar and cannot be indexed", node)
        valid = f"0..{length - 1}" if length else "0, 1, ..."
        of = f"'{ident}' of length {length}" if length else f"'{ident}'"
        index = node.slice
        if isinstance(index, ast.Slice):
            self.fail(f"unsafe expression: slicing {of} is not allowed; "
                      f"use an integer literal index {valid}", index)
        if (isinstance(index, ast.UnaryOp) and isinstance(index.op, ast.USub)
                and isinstance(index.operand, ast.Constant)
                and type(index.operand.value) is int):
            self.fail(f"negative index -{index.operand.value} for {of}; "
                      f"use an index in {valid}", index)
        if not (isinstance(index, ast.Constant) and type(index.value) is int):
            self.fail(f"index of {of} must be an integer literal in {valid}, "
                      f"got '{ast.unparse(index)}'", index)
        if length is not None and index.value >= length:
            self.fail(f"index {index.value} out of range for {of} "
                      f"(valid indices {valid})", index)
        return base[index.value] if length is not None else casadi.SX.sym(ident)


def _coerce_names(names: Mapping[str, object]) -> dict[str, casadi.SX]:
    """Check the ``names`` mapping and convert every value to a column ``SX``."""
    out = {}
    for key, value in names.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ExpressionError(f"invalid variable name {key!r}")
        if key in FUNCTIONS or key in CONSTANTS:
            raise ExpressionError(f"variable name '{key}' clashes with a built-in "
                                  "function or constant")
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            value = casadi.SX(float(value))
        elif isinstance(value, (casadi.SX, casadi.DM)):
            value = casadi.SX(value)
        else:
            raise TypeError(f"value of name '{key}' must be casadi.SX or a number, "
                            f"got {type(value).__name__}")
        if value.shape[1] != 1 or value.shape[0] < 1:
            raise DimensionError(f"value of name '{key}' must be a scalar or a column "
                                 f"vector, got shape {value.shape[0]}x{value.shape[1]}")
        out[key] = value
    return out


def _build(text: object, names: dict[str, casadi.SX] | None, what: str) -> _Builder:
    if not isinstance(text, str):
        raise ExpressionError(f"{what} must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{what} is too long ({len(text)} characters, "
                              f"maximum {MAX_LENGTH})")
    if not text.strip():
        raise ExpressionError(f"{what} is empty")
    # ast.parse rejects leading indentation: strip it and shift positions back.
    stripped = text.lstrip()
    head = text[: len(text) - len(stripped)]
    shift = (head.count("\n"), len(head) - (head.rfind("\n") + 1))
    try:
        tree = ast.parse(stripped, mode="eval")
    except SyntaxError as exc:
        line, col = exc.lineno or 1, exc.offset or 1
        position = (line + shift[0], col + (shift[1] if line == 1 else 0))
        raise ExpressionError(f"malformed {what}: {exc.msg}", position) from None
    except (RecursionError, MemoryError):
        raise ExpressionError(f"{what} is too deeply nested") from None
    except ValueError as exc:  # e.g. null bytes
        raise ExpressionError(f"malformed {what}: {exc}") from None
    builder = _Builder(stripped, names, what, shift)
    try:
        builder.result = builder.top(tree.body)
    except RecursionError:
        raise ExpressionError(f"{what} is too deeply nested") from None
    return builder


def parse(text: str, names: Mapping[str, casadi.SX | float | int], *,
          what: str = "expression") -> casadi.SX:
    """Translate a safe expression string into a CasADi ``SX`` expression.

    Parameters
    ----------
    text : str
        Expression text, e.g. ``"atan2(p[1], p[0])"`` or ``"[q[0] - 1, sin(t)]"``.
    names : Mapping[str, casadi.SX or float or int]
        Allowed variable names and their values: scalar or column-vector ``SX``
        (vectors may be indexed with a constant literal, ``p[2]``) or numbers.
        Names may not shadow :data:`FUNCTIONS` or :data:`CONSTANTS`.
    what : str, optional
        Description of the expression used in error messages, e.g.
        ``"constraint expression 'F'"``.

    Returns
    -------
    casadi.SX
        ``1 x 1`` for a scalar expression, ``n x 1`` for a vector-valued one
        (a list literal of ``k`` scalars gives ``k x 1``).

    Raises
    ------
    ExpressionError
        Malformed or unsafe syntax, unknown name, wrong arity, bad index,
        shape mismatch, empty or over-long text, non-string input.
    DimensionError
        A value in ``names`` is not a scalar or a column vector.
    TypeError
        A value in ``names`` is neither ``SX``/``DM`` nor a real number.
    """
    return _build(text, _coerce_names(names), what).result


def names_used(text: str) -> set[str]:
    """Free variable names referenced by ``text`` (not functions or constants).

    The text is fully validated (syntax, whitelist, arity, literal indices) but
    without knowing the variables, so unknown names and index ranges are not
    checked.

    Parameters
    ----------
    text : str
        Expression text.

    Returns
    -------
    set of str
        Names that :func:`parse` would look up in its ``names`` mapping.

    Raises
    ------
    ExpressionError
        As :func:`parse` for syntax and whitelist violations.
    """
    return _build(text, None, "expression").used
