"""Second-order forward jets of scalars along a trajectory with ``q'' = 0`` (numpy + math only).

The oracle (:mod:`hybridgen.oracle.geometry`) evaluates angles and user expressions as
:class:`Jet` values -- value, gradient with respect to ``q``, first time derivative and
second time derivative at zero joint acceleration -- so that ``F``, ``J`` and ``Jdot q'``
(or ``s1``, ``S1`` and ``S1dot q'``) of one term come out of one evaluation.  User
expressions go through the one grammar of :mod:`hybridgen.spec.expr` with the jet
backend :data:`JETS`; :func:`compile_scalar` compiles one scalar expression.

>>> f = compile_scalar("sin(t) * t", "example")
>>> j = f(time_env(0.5))
>>> round(j.v, 6), round(j.d1, 6)
(0.239713, 0.918217)
"""

from __future__ import annotations

import math

import numpy as np

from hybridgen.errors import ExpressionError
from hybridgen.spec.expr import Backend, compile_expression

__all__ = ["Jet", "Vec", "JETS", "compile_scalar", "jet_rows", "time_env", "atan2", "sqrt"]


class Jet:
    """Second-order jet of a scalar along a trajectory with ``q'' = 0``.

    Arithmetic with floats and other jets follows the chain and product rules; the
    functions of :data:`JETS` accept floats and jets.

    Parameters
    ----------
    v : float
        Value.
    g : ndarray (n,) or float
        Gradient with respect to ``q`` (a float 0 for a constant direction).
    d1 : float
        First time derivative (``g . q'``).
    d2 : float
        Second time derivative at zero joint acceleration (``q'^T Hess q'``).
    """

    __slots__ = ("v", "g", "d1", "d2")

    def __init__(self, v, g, d1, d2):
        self.v, self.g, self.d1, self.d2 = v, g, d1, d2

    def chain(self, f, f1, f2):
        """Jet of ``h(self)`` given ``h = f``, ``h' = f1``, ``h'' = f2`` at ``self.v``.

        Parameters
        ----------
        f, f1, f2 : float
            Value, first and second derivative of ``h`` at ``self.v``.

        Returns
        -------
        Jet
        """
        return Jet(f, f1 * self.g, f1 * self.d1, f1 * self.d2 + f2 * self.d1 * self.d1)

    def __add__(self, o):
        if isinstance(o, Jet):
            return Jet(self.v + o.v, self.g + o.g, self.d1 + o.d1, self.d2 + o.d2)
        return Jet(self.v + o, self.g, self.d1, self.d2)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.g, -self.d1, -self.d2)

    def __pos__(self):
        return self

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, Jet):
            return Jet(self.v * o.v, self.g * o.v + o.g * self.v, self.d1 * o.v + o.d1 * self.v,
                        self.d2 * o.v + o.d2 * self.v + 2.0 * self.d1 * o.d1)
        return Jet(self.v * o, self.g * o, self.d1 * o, self.d2 * o)

    __rmul__ = __mul__

    def recip(self):
        """Jet of ``1 / self``.

        Returns
        -------
        Jet
        """
        r = 1.0 / self.v
        return self.chain(r, -r * r, 2.0 * r * r * r)

    def __truediv__(self, o):
        if isinstance(o, Jet):
            return self * o.recip()
        return self * (1.0 / o)

    def __rtruediv__(self, o):
        return self.recip() * o

    def __pow__(self, o):
        if isinstance(o, Jet):
            return _exp(o * _log(self))
        b = float(o)
        if b == 0.0:
            return 1.0
        v = self.v
        return self.chain(v ** b, b * v ** (b - 1.0), b * (b - 1.0) * v ** (b - 2.0) if b != 1.0 else 0.0)

    def __rpow__(self, o):  # constant ** jet
        a = float(o)
        f = a ** self.v
        la = math.log(a)
        return self.chain(f, f * la, f * la * la)


def _unary(fn, d1, d2, doc=None):
    """Function of a float or a jet, given its value, first and second derivative."""
    def f(x):
        if isinstance(x, Jet):
            return x.chain(fn(x.v), d1(x.v), d2(x.v))
        return fn(x)
    f.__doc__ = doc
    return f


def _sqrt_d1(x):
    return 0.5 / math.sqrt(x)


def _sign(x):
    return float(int(x > 0) - int(x < 0))


_sin = _unary(math.sin, math.cos, lambda x: -math.sin(x))
_cos = _unary(math.cos, lambda x: -math.sin(x), lambda x: -math.cos(x))
_tan = _unary(math.tan, lambda x: 1.0 + math.tan(x) ** 2, lambda x: 2.0 * math.tan(x) * (1.0 + math.tan(x) ** 2))
_asin = _unary(math.asin, lambda x: 1.0 / math.sqrt(1.0 - x * x), lambda x: x / (1.0 - x * x) ** 1.5)
_acos = _unary(math.acos, lambda x: -1.0 / math.sqrt(1.0 - x * x), lambda x: -x / (1.0 - x * x) ** 1.5)
_atan = _unary(math.atan, lambda x: 1.0 / (1.0 + x * x), lambda x: -2.0 * x / (1.0 + x * x) ** 2)
_sinh = _unary(math.sinh, math.cosh, math.sinh)
_cosh = _unary(math.cosh, math.sinh, math.cosh)
_tanh = _unary(math.tanh, lambda x: 1.0 - math.tanh(x) ** 2,
               lambda x: -2.0 * math.tanh(x) * (1.0 - math.tanh(x) ** 2))
_exp = _unary(math.exp, math.exp, math.exp)
_log = _unary(math.log, lambda x: 1.0 / x, lambda x: -1.0 / (x * x))
sqrt = _unary(math.sqrt, _sqrt_d1, lambda x: -0.25 / x ** 1.5, """``sqrt(x)`` of a float or a :class:`Jet`.

    Parameters
    ----------
    x : float or Jet

    Returns
    -------
    float or Jet
    """)
_abs = _unary(abs, _sign, lambda x: 0.0)
_floor = _unary(lambda x: float(math.floor(x)), lambda x: 0.0, lambda x: 0.0)
_ceil = _unary(lambda x: float(math.ceil(x)), lambda x: 0.0, lambda x: 0.0)
_signf = _unary(_sign, lambda x: 0.0, lambda x: 0.0)


def _val(x):
    return x.v if isinstance(x, Jet) else x


def atan2(y, x):
    """``atan2(y, x)`` of floats or :class:`Jet` values (a float when neither is a jet).

    Parameters
    ----------
    y, x : float or Jet

    Returns
    -------
    float or Jet
    """
    if not isinstance(y, Jet) and not isinstance(x, Jet):
        return math.atan2(y, x)
    yv, xv = _val(y), _val(x)
    r2 = xv * xv + yv * yv
    fy, fx = xv / r2, -yv / r2
    fyy, fxx, fxy = -2.0 * xv * yv / r2 ** 2, 2.0 * xv * yv / r2 ** 2, (yv * yv - xv * xv) / r2 ** 2
    f = math.atan2(yv, xv)
    if not isinstance(x, Jet):
        return y.chain(f, fy, fyy)
    if not isinstance(y, Jet):
        return x.chain(f, fx, fxx)
    return Jet(f, fy * y.g + fx * x.g, fy * y.d1 + fx * x.d1,
                fy * y.d2 + fx * x.d2 + fyy * y.d1 * y.d1 + 2.0 * fxy * y.d1 * x.d1 + fxx * x.d1 * x.d1)


def _fmin(a, b):
    return a if _val(a) <= _val(b) else b


def _fmax(a, b):
    return a if _val(a) >= _val(b) else b


def _hypot(a, b):
    return sqrt(a * a + b * b)


#: The jet backend of the task expression language (:mod:`hybridgen.spec.expr`): floats and jets.
JETS = Backend(
    functions={
        "sin": _sin, "cos": _cos, "tan": _tan, "asin": _asin, "acos": _acos, "atan": _atan,
        "atan2": atan2, "sinh": _sinh, "cosh": _cosh, "tanh": _tanh, "exp": _exp, "log": _log,
        "sqrt": sqrt, "abs": _abs, "fabs": _abs, "min": _fmin, "max": _fmax, "pow": lambda a, b: a ** b,
        "floor": _floor, "ceil": _ceil, "sign": _signf, "hypot": _hypot,
    },
    constant=float,
    vector=list,
    length=lambda v: len(v) if isinstance(v, Vec) else 1,
    index=lambda v, i: v[i],
    shape=lambda v: (len(v), 1) if isinstance(v, (Vec, list)) else (1, 1),
    errors=(TypeError,),
)


class Vec:
    """A vector name (``p``, ``q``) of user expressions whose entries are built lazily.

    Parameters
    ----------
    size : int
        Number of entries.
    entry : callable
        ``entry(i)``: entry ``i`` (a float or a :class:`Jet`).
    """

    __slots__ = ("size", "entry")

    def __init__(self, size, entry):
        self.size, self.entry = size, entry

    def __len__(self):
        return self.size

    def __getitem__(self, i):
        return self.entry(i)


def compile_scalar(text: str, what: str):
    """Compile a scalar expression of the task language (the shared grammar) for the jet backend.

    Parameters
    ----------
    text : str
        The expression.
    what : str
        What it is, for error messages.

    Returns
    -------
    callable
        ``fn(names) -> float or Jet``, ``names`` a mapping of the expression's names.

    Raises
    ------
    hybridgen.errors.ExpressionError
        If the text is not a valid expression, or not a scalar one.
    """
    expr = compile_expression(text, what).check()

    def fn(names):
        value = expr.evaluate(JETS, names)
        if isinstance(value, (list, Vec)):
            if len(value) != 1:
                raise ExpressionError(f"{what} must be a scalar expression, got {len(value)} entries")
            value = value[0]
        return value
    return fn


def time_env(t):
    """The names of reference expressions at time ``t``: ``t`` as a jet with ``t' = 1``, ``t'' = 0``.

    Parameters
    ----------
    t : float

    Returns
    -------
    dict
        ``{"t": Jet}``.
    """
    return {"t": Jet(float(t), np.ones(1), 1.0, 0.0)}


def jet_rows(jets, n):
    """Stack scalar jets (or constants) into arrays.

    Parameters
    ----------
    jets : sequence of Jet or float
    n : int
        Size of the gradients.

    Returns
    -------
    value : ndarray (k,)
    gradient : ndarray (k, n)
    d2 : ndarray (k,)
    """
    v = np.empty(len(jets))
    G = np.zeros((len(jets), n))
    d2 = np.zeros(len(jets))
    for k, j in enumerate(jets):
        if isinstance(j, Jet):
            v[k], G[k], d2[k] = j.v, j.g, j.d2
        else:
            v[k] = j
    return v, G, d2


