"""The CasADi backend of the task expression language (:mod:`hybridgen.spec.expr`).

:func:`parse` translates a user expression into CasADi ``SX``; the grammar, the
whitelist and the error positions are those of :mod:`hybridgen.spec.expr`.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import casadi

from hybridgen.errors import DimensionError, ExpressionError
from hybridgen.spec.expr import CONSTANTS, FUNCTIONS as _LANGUAGE, Backend, Expression, compile_expression

__all__ = ["FUNCTIONS", "CASADI", "parse", "evaluate"]

#: The language's functions on ``casadi.SX``.
FUNCTIONS = {
    "sin": casadi.sin, "cos": casadi.cos, "tan": casadi.tan,
    "asin": casadi.asin, "acos": casadi.acos, "atan": casadi.atan,
    "atan2": casadi.atan2, "sinh": casadi.sinh, "cosh": casadi.cosh,
    "tanh": casadi.tanh, "exp": casadi.exp, "log": casadi.log,
    "sqrt": casadi.sqrt, "abs": casadi.fabs, "fabs": casadi.fabs,
    "min": casadi.fmin, "max": casadi.fmax, "pow": lambda a, b: a ** b,
    "floor": casadi.floor, "ceil": casadi.ceil, "sign": casadi.sign,
    "hypot": lambda a, b: casadi.sqrt(a * a + b * b),
}

#: The CasADi backend: every operation's result is a ``casadi.SX``.
CASADI = Backend(
    functions=FUNCTIONS,
    constant=lambda v: casadi.SX(v),
    vector=lambda items: casadi.vertcat(*items),
    length=lambda v: v.shape[0],
    index=lambda v, i: v[i],
    wrap=casadi.SX,
    shape=lambda v: v.shape,
    errors=(RuntimeError, NotImplementedError, TypeError),
)


def _coerce_names(names: Mapping[str, object]) -> dict[str, casadi.SX]:
    """Check the ``names`` mapping and convert every value to a column ``SX``."""
    out = {}
    for key, value in names.items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ExpressionError(f"invalid variable name {key!r}")
        if key in _LANGUAGE or key in CONSTANTS:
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


def evaluate(expr: Expression, names: Mapping[str, casadi.SX | float | int]) -> casadi.SX:
    """An already compiled :class:`~hybridgen.spec.expr.Expression` as ``SX``."""
    return expr.evaluate(CASADI, _coerce_names(names))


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
        Names may not shadow the language's functions or constants.
    what : str, optional
        Description of the expression used in error messages.

    Returns
    -------
    casadi.SX
        ``1 x 1`` for a scalar expression, ``k x 1`` for a list literal of ``k`` scalars
        or a vector-valued one.

    Raises
    ------
    ExpressionError
        Malformed or unsafe syntax, unknown name, wrong arity, bad index,
        shape mismatch, empty or over-long text, non-ASCII, non-string input.
    DimensionError
        A value in ``names`` is not a scalar or a column vector.
    TypeError
        A value in ``names`` is neither ``SX``/``DM`` nor a real number.
    """
    expr = compile_expression(text, what)
    return expr.evaluate(CASADI, _coerce_names(names))
