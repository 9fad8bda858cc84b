"""Safe expression language for user constraints, task coordinates and references: ONE grammar.

A user string such as ``"atan2(p[1], p[0]) - 0.5*sin(t)"`` is parsed with
:func:`ast.parse` in ``eval`` mode and the resulting tree is walked with an
explicit whitelist; nothing is ever evaluated by Python itself (no ``eval``,
``exec`` or compiled code).  :func:`compile_expression` validates the text and
returns a backend-independent :class:`Expression`; :meth:`Expression.evaluate`
runs it against a :class:`Backend` (the function table of a numeric or symbolic
library plus how to make constants and vectors).  The CasADi backend lives on the
symbolic side (:mod:`hybridgen.symbolic.expression`), the numeric jet backend in
the oracle (:mod:`hybridgen.oracle.jets`); this module imports neither.

Accepted syntax: int/float literals, ASCII names (from the ``names`` mapping or
:data:`CONSTANTS`), unary ``+``/``-``, binary ``+ - * / **``, parentheses, calls
of :data:`FUNCTIONS` with positional arguments, constant non-negative integer
indexing of vector names (``p[2]``) and a top-level list/tuple literal of
scalars producing a column vector.  Everything else raises
:class:`~hybridgen.errors.ExpressionError` with a 1-based ``(line, column)``.
Non-ASCII characters are refused before Python's identifier normalisation (NFKC),
so that a full-width ``ｓｉｎ`` is not silently read as ``sin``.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Callable, NoReturn

from hybridgen.errors import ExpressionError

__all__ = ["FUNCTIONS", "CONSTANTS", "MAX_LENGTH", "Backend", "Expression", "compile_expression", "names_used",
           "atan2_arguments"]

#: Maximum accepted length of an expression text, in characters.
MAX_LENGTH = 10_000

#: Whitelisted functions of the language and their number of positional arguments.
FUNCTIONS: dict[str, int] = {
    "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2, "sinh": 1, "cosh": 1,
    "tanh": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1, "fabs": 1, "min": 2, "max": 2, "pow": 2,
    "floor": 1, "ceil": 1, "sign": 1, "hypot": 2,
}

#: Named constants.
CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e, "tau": math.tau}

_BINOPS = {ast.Add: (lambda a, b: a + b), ast.Sub: (lambda a, b: a - b),
           ast.Mult: (lambda a, b: a * b), ast.Div: (lambda a, b: a / b),
           ast.Pow: (lambda a, b: a ** b)}
_NEG = operator.neg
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


@dataclass(frozen=True)
class Backend:
    """How to evaluate the language in one library.

    Attributes
    ----------
    functions : Mapping[str, Callable]
        One callable per name of :data:`FUNCTIONS` (checked).
    constant : Callable[[float], Any]
        Makes a constant (literals and :data:`CONSTANTS`).
    vector : Callable[[list], Any]
        Makes a column of the scalar items of a top-level list literal.
    length : Callable[[Any], int]
        Number of rows of a value (1 for a scalar).
    index : Callable[[Any, int], Any]
        Entry ``i`` of a vector value.
    wrap : Callable[[Any], Any]
        Applied to the result of every operation (e.g. ``casadi.SX``).
    shape : Callable[[Any], tuple]
        ``(rows, cols)`` of a value, for messages.
    errors : tuple of exception types
        Raised by an operation on operands of incompatible shapes.
    """

    functions: Mapping[str, Callable]
    constant: Callable[[float], Any] = float
    vector: Callable[[list], Any] = list
    length: Callable[[Any], int] = (lambda v: 1)
    index: Callable[[Any, int], Any] = (lambda v, i: v[i])
    wrap: Callable[[Any], Any] = (lambda v: v)
    shape: Callable[[Any], tuple] = (lambda v: (1, 1))
    errors: tuple = ()

    def __post_init__(self):
        if set(self.functions) != set(FUNCTIONS):
            missing = sorted(set(FUNCTIONS) - set(self.functions))
            extra = sorted(set(self.functions) - set(FUNCTIONS))
            raise ValueError(f"backend functions differ from the language: missing {missing}, extra {extra}")


class _Eval:
    """State of one evaluation: backend, names, the expression (for messages)."""

    __slots__ = ("backend", "names", "expr")

    def __init__(self, backend, names, expr):
        self.backend, self.names, self.expr = backend, names, expr

    def fail(self, message: str, position) -> NoReturn:
        raise ExpressionError(f"{self.expr.what}: {message}", position)

    def op(self, func, position, *args):
        b = self.backend
        try:
            return b.wrap(func(*args))
        except b.errors:
            shapes = " and ".join("x".join(str(d) for d in b.shape(a)) for a in args)
            self.fail(f"shape mismatch between operands of shapes {shapes}", position)

    def lookup(self, ident: str, position):
        try:
            return self.names[ident]
        except KeyError:
            known = ", ".join(sorted(set(self.names) | set(CONSTANTS)))
            self.fail(f"unknown name '{ident}'; known names: {known}", position)


@dataclass(frozen=True)
class Expression:
    """A validated expression, independent of any backend.

    Attributes
    ----------
    text : str
        The original text.
    what : str
        Description used in error messages.
    names : frozenset of str
        Free variable names it uses (not functions or constants).
    """

    text: str
    what: str
    names: frozenset
    _run: Callable = field(repr=False, compare=False)
    _pending: tuple = field(repr=False, compare=False, default=())

    def check(self) -> "Expression":
        """Raise the errors that need no variables but were deferred for a better message
        (a non-literal, negative or slice index, refused once the vector's length is known)."""
        for refuse in self._pending:
            refuse()
        return self

    def evaluate(self, backend: Backend, names: Mapping[str, Any]):
        """Value of the expression with ``names`` (a mapping name -> backend value).

        Raises
        ------
        ExpressionError
            Unknown name, index out of range, indexing a scalar, non-scalar list
            element, shape mismatch -- with the line and column.
        """
        try:
            return self._run(_Eval(backend, names, self))
        except RecursionError:
            raise ExpressionError(f"{self.what} is too deeply nested") from None


@dataclass(frozen=True)
class _Described:
    what: str


class _Compiler:
    """Walk a whitelisted tree into a closure ``run(ev)``; static errors are raised here."""

    def __init__(self, text: str, what: str, shift: tuple[int, int]):
        self.lines = [line.encode() for line in text.split("\n")]
        self.what, self.shift = what, shift
        self.used: set[str] = set()
        self.pending: list[Callable[[], NoReturn]] = []

    def pos(self, node: ast.AST) -> tuple[int, int]:
        # ast offsets count UTF-8 bytes; report 1-based characters of the original text
        line = node.lineno
        col = len(self.lines[line - 1][: node.col_offset].decode(errors="replace")) + 1
        return (line + self.shift[0], col + (self.shift[1] if line == 1 else 0))

    def fail(self, message: str, node: ast.AST) -> NoReturn:
        raise ExpressionError(f"{self.what}: {message}", self.pos(node))

    def unsafe(self, construct: str, node: ast.AST) -> NoReturn:
        self.fail(f"unsafe expression: {construct} is not allowed", node)

    def top(self, node: ast.AST):
        if isinstance(node, (ast.List, ast.Tuple)):
            if not node.elts:
                self.fail("empty list literal", node)
            items = []
            for elt in node.elts:
                if isinstance(elt, (ast.List, ast.Tuple)):
                    self.fail(_NESTED, elt)
                items.append((self.visit(elt), self.pos(elt)))

            def run(ev):
                values = []
                for item, position in items:
                    value = item(ev)
                    shape = ev.backend.shape(value)
                    if tuple(shape) != (1, 1):
                        ev.fail(f"list elements must be scalars, got shape {shape[0]}x{shape[1]}", position)
                    values.append(value)
                return ev.backend.vector(values)
            return run
        return self.visit(node)

    def visit(self, node: ast.AST):
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                kind = {str: "string literal", bytes: "bytes literal",
                        complex: "complex number"}.get(type(value), f"constant {value!r}")
                self.unsafe(kind, node)
            try:
                number = float(value)
            except OverflowError:
                self.fail("number literal too large", node)
            return lambda ev: ev.backend.constant(number)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                operand, position = self.visit(node.operand), self.pos(node)
                return lambda ev: ev.op(_NEG, position, operand(ev))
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

    def name(self, node: ast.Name):
        ident = node.id
        if ident in CONSTANTS:
            value = CONSTANTS[ident]
            return lambda ev: ev.backend.constant(value)
        if ident in FUNCTIONS:
            self.fail(f"function '{ident}' must be called, e.g. {ident}(...)", node)
        self.used.add(ident)
        position = self.pos(node)
        return lambda ev: ev.lookup(ident, position)

    def binop(self, node: ast.BinOp):
        chain = [node]  # walk long left-associative chains (a + b + ...) iteratively
        while isinstance(chain[-1].left, ast.BinOp):
            chain.append(chain[-1].left)
        for link in chain:
            if type(link.op) not in _BINOPS:
                symbol = _REFUSED_OPS.get(type(link.op), type(link.op).__name__)
                hint = "; use ** for powers" if symbol == "^" else ""
                self.fail(f"unsafe expression: operator '{symbol}' is not allowed{hint}",
                          self._op_node(link, symbol))
        first = self.visit(chain[-1].left)
        links = [(_BINOPS[type(link.op)], self.visit(link.right), self.pos(link)) for link in reversed(chain)]

        def run(ev):
            value = first(ev)
            for func, right, position in links:
                value = ev.op(func, position, value, right(ev))
            return value
        return run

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

    def call(self, node: ast.Call):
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
        arity = FUNCTIONS[fname]
        if len(node.args) != arity:
            plural = "s" if arity != 1 else ""
            self.fail(f"function '{fname}' takes {arity} argument{plural}, "
                      f"got {len(node.args)}", node)
        args = [self.visit(a) for a in node.args]
        position = self.pos(node)
        return lambda ev: ev.op(ev.backend.functions[fname], position, *(a(ev) for a in args))

    def subscript(self, node: ast.Subscript):
        if not isinstance(node.value, ast.Name):
            self.unsafe("subscript of a non-name expression", node)
        ident = node.value.id
        base = self.name(node.value)
        index, ipos, npos = node.slice, self.pos(node.slice), self.pos(node)

        def describe(length):
            valid = f"0..{length - 1}" if length else "0, 1, ..."
            of = f"'{ident}' of length {length}" if length else f"'{ident}'"
            return valid, of

        # static checks first (a length-free message), then the length-dependent ones at evaluation
        kind = None
        if isinstance(index, ast.Slice):
            kind = "slice"
        elif (isinstance(index, ast.UnaryOp) and isinstance(index.op, ast.USub)
              and isinstance(index.operand, ast.Constant) and type(index.operand.value) is int):
            kind = "negative"
        elif not (isinstance(index, ast.Constant) and type(index.value) is int):
            kind = "literal"
        text = ast.unparse(index)

        def refuse(ev, length):
            valid, of = describe(length)
            if length == 1:
                ev.fail(f"'{ident}' is a scalar and cannot be indexed", npos)
            if kind == "slice":
                ev.fail(f"unsafe expression: slicing {of} is not allowed; use an integer literal index {valid}", ipos)
            if kind == "negative":
                ev.fail(f"negative index -{index.operand.value} for {of}; use an index in {valid}", ipos)
            ev.fail(f"index of {of} must be an integer literal in {valid}, got '{text}'", ipos)

        if kind is not None:
            # without the names (names_used, the task-file check) the length is unknown
            self.pending.append(lambda: refuse(_Eval(None, {}, _Described(self.what)), None))

            def bad(ev):
                refuse(ev, ev.backend.length(base(ev)))
            return bad
        i = index.value

        def run(ev):
            value = base(ev)
            length = ev.backend.length(value)
            if length == 1:
                ev.fail(f"'{ident}' is a scalar and cannot be indexed", npos)
            if i >= length:
                valid, of = describe(length)
                ev.fail(f"index {i} out of range for {of} (valid indices {valid})", ipos)
            return ev.backend.index(value, i)
        return run


def _ascii(text: str, what: str) -> None:
    for lineno, line in enumerate(text.split("\n"), 1):
        for col, ch in enumerate(line, 1):
            if ord(ch) > 127:
                raise ExpressionError(f"{what}: non-ASCII character {ch!r} (U+{ord(ch):04X}) is not allowed; "
                                      f"names and operators are ASCII", (lineno, col))


def compile_expression(text: object, what: str = "expression") -> Expression:
    """Parse and validate ``text`` into a backend-independent :class:`Expression`.

    The checks that need no variables are done here: syntax, whitelist, arity, literal
    indices, ASCII, length.  Unknown names, index ranges and shapes are checked by
    :meth:`Expression.evaluate`.

    Raises
    ------
    ExpressionError
        With the 1-based ``(line, column)`` where known.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"{what} must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"{what} is too long ({len(text)} characters, "
                              f"maximum {MAX_LENGTH})")
    if not text.strip():
        raise ExpressionError(f"{what} is empty")
    _ascii(text, what)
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
    compiler = _Compiler(stripped, what, shift)
    try:
        run = compiler.top(tree.body)
    except RecursionError:
        raise ExpressionError(f"{what} is too deeply nested") from None
    return Expression(text, what, frozenset(compiler.used), run, tuple(compiler.pending))


def names_used(text: str) -> set[str]:
    """Free variable names referenced by ``text`` (not functions or constants).

    The text is fully validated (syntax, whitelist, arity, literal indices) but
    without knowing the variables, so unknown names and index ranges are not
    checked.

    Raises
    ------
    ExpressionError
        As :func:`compile_expression`.
    """
    return set(compile_expression(text).check().names)


def atan2_arguments(text: str) -> tuple[str, str] | None:
    """The two argument texts of an expression that is ``atan2(a, b)`` as a whole, else None.

    Such an expression is an angle (its values live on the circle, with the branch cut at
    ``+-pi``), and its chart is singular where ``a`` and ``b`` are both 0.

    Parameters
    ----------
    text : str
        An expression of the language (validated by :func:`compile_expression`).

    Returns
    -------
    tuple of str or None
        ``(a, b)`` as source texts, or None when the expression is not a top-level ``atan2``.
    """
    compile_expression(text).check()
    tree = ast.parse(text.strip(), mode="eval").body
    if (isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "atan2"
            and len(tree.args) == 2 and not tree.keywords):
        return ast.unparse(tree.args[0]), ast.unparse(tree.args[1])
    return None
