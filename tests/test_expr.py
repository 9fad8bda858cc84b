"""Tests of the safe expression language :mod:`hybridgen.expr`."""

from __future__ import annotations

import math

import casadi
import numpy as np
import pytest

from hybridgen.errors import DimensionError, ExpressionError
from hybridgen.spec.expr import CONSTANTS, FUNCTIONS, MAX_LENGTH, names_used
from hybridgen.symbolic.expression import parse

RNG = np.random.default_rng(12345)


@pytest.fixture()
def sym():
    """Scalar symbols x, y, t, a 3-vector p, a 2-vector q and a numeric r."""
    return {"x": casadi.SX.sym("x"), "y": casadi.SX.sym("y"), "t": casadi.SX.sym("t"),
            "p": casadi.SX.sym("p", 3), "q": casadi.SX.sym("q", 2), "r": 2.5}


def evaluate(expr, names, values):
    """Evaluate ``expr`` numerically with ``values`` for the symbolic ``names``."""
    keys = [k for k, v in names.items() if isinstance(v, casadi.SX)]
    fun = casadi.Function("f", [names[k] for k in keys], [expr])
    return np.array(fun(*[values[k] for k in keys])).reshape(-1)


def random_values(n=1):
    for _ in range(n):
        yield {"x": RNG.uniform(0.2, 2.0), "y": RNG.uniform(-2.0, 2.0),
               "t": RNG.uniform(-3.0, 3.0), "p": RNG.uniform(-1.0, 1.0, 3),
               "q": RNG.uniform(0.1, 1.0, 2)}


# --------------------------------------------------------------------------- values

SCALAR_CASES = [
    ("atan2(y, x)*r**2 - sqrt(x**2 + y**2)",
     lambda v: math.atan2(v["y"], v["x"]) * 2.5 ** 2 - math.hypot(v["x"], v["y"])),
    ("sin(t) + cos(2*t) - tan(x/4)",
     lambda v: math.sin(v["t"]) + math.cos(2 * v["t"]) - math.tan(v["x"] / 4)),
    ("asin(p[0]) + acos(p[1]) + atan(p[2])",
     lambda v: math.asin(v["p"][0]) + math.acos(v["p"][1]) + math.atan(v["p"][2])),
    ("sinh(y) * cosh(x) / (1 + tanh(t))",
     lambda v: math.sinh(v["y"]) * math.cosh(v["x"]) / (1 + math.tanh(v["t"]))),
    ("exp(-t**2/2) + log(x) + abs(y) - fabs(p[1])",
     lambda v: math.exp(-v["t"] ** 2 / 2) + math.log(v["x"]) + abs(v["y"])
     - abs(v["p"][1])),
    ("min(x, y) + 2*max(p[0], q[1]) + pow(x, 1.5)",
     lambda v: min(v["x"], v["y"]) + 2 * max(v["p"][0], v["q"][1]) + v["x"] ** 1.5),
    ("floor(3*t) - ceil(2*y) + sign(y) + hypot(x, y)",
     lambda v: math.floor(3 * v["t"]) - math.ceil(2 * v["y"])
     + math.copysign(1.0, v["y"]) + math.hypot(v["x"], v["y"])),
    ("-x + +y - -t * pi / tau + e", lambda v: -v["x"] + v["y"] + v["t"] * 0.5 + math.e),
    ("2**-1 * x ** 2 ** 0.5", lambda v: 0.5 * v["x"] ** (2 ** 0.5)),
    ("(x - 1) * (y + 2) / (p[2] + 3)",
     lambda v: (v["x"] - 1) * (v["y"] + 2) / (v["p"][2] + 3)),
    ("1e-3 * 7 + .5 + 0x10", lambda v: 0.007 + 0.5 + 16),
]


@pytest.mark.parametrize("text, reference", SCALAR_CASES, ids=[c[0] for c in SCALAR_CASES])
def test_scalar_expressions_match_math(sym, text, reference):
    expr = parse(text, sym)
    assert isinstance(expr, casadi.SX) and expr.shape == (1, 1)
    for values in random_values(5):
        got = evaluate(expr, sym, values)
        assert got.shape == (1,)
        assert got[0] == pytest.approx(reference(values), rel=1e-12, abs=1e-12)


def test_list_literal_gives_column_vector(sym):
    expr = parse("[p[0] - x, sin(t), 3, q[1]*y]", sym)
    assert expr.shape == (4, 1)
    for v in random_values(5):
        ref = [v["p"][0] - v["x"], math.sin(v["t"]), 3.0, v["q"][1] * v["y"]]
        np.testing.assert_allclose(evaluate(expr, sym, v), ref, rtol=1e-12)


def test_tuple_and_single_element_list(sym):
    assert parse("x, y", sym).shape == (2, 1)
    single = parse("[x*y]", sym)
    assert single.shape == (1, 1)
    v = next(random_values())
    assert evaluate(single, sym, v)[0] == pytest.approx(v["x"] * v["y"])


def test_vector_broadcasting_and_elementwise(sym):
    expr = parse("sin(p) * x + p**2 - 1", sym)
    assert expr.shape == (3, 1)
    vec = parse("atan2(q, x) + q*q", sym)
    assert vec.shape == (2, 1)
    for v in random_values(5):
        np.testing.assert_allclose(evaluate(expr, sym, v),
                                   np.sin(v["p"]) * v["x"] + v["p"] ** 2 - 1, rtol=1e-12)
        np.testing.assert_allclose(evaluate(vec, sym, v),
                                   np.arctan2(v["q"], v["x"]) + v["q"] ** 2, rtol=1e-12)


def test_indexing_picks_components(sym):
    for i in range(3):
        expr = parse(f"p[{i}]", sym)
        v = next(random_values())
        assert expr.shape == (1, 1)
        assert evaluate(expr, sym, v)[0] == v["p"][i]


def test_numbers_and_constants_return_sx():
    for text, ref in [("1", 1.0), ("2.5*pi", 2.5 * math.pi), ("tau - 2*pi", 0.0),
                      ("e**2", math.e ** 2), ("k*3", 12.0)]:
        expr = parse(text, {"k": 4})
        assert isinstance(expr, casadi.SX) and expr.shape == (1, 1)
        assert float(casadi.DM(expr)) == pytest.approx(ref, abs=1e-15)


def test_dm_value_and_whitespace_multiline(sym):
    names = {"x": sym["x"], "g": casadi.DM([1.0, 2.0])}
    expr = parse("\n   [g[1] * x,\n    g[0]]\n", names)
    assert expr.shape == (2, 1)
    np.testing.assert_allclose(evaluate(expr, names, {"x": 3.0}), [6.0, 1.0])


def test_whitelist_contents():
    expected = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh",
                "tanh", "exp", "log", "sqrt", "abs", "fabs", "min", "max", "pow",
                "floor", "ceil", "sign", "hypot"}
    assert set(FUNCTIONS) == expected
    assert CONSTANTS == {"pi": math.pi, "e": math.e, "tau": math.tau}


def test_names_used():
    assert names_used("atan2(p[1], x) + pi*e*tau + sin(y)") == {"p", "x", "y"}
    assert names_used("[1, 2.5]") == set()
    assert names_used("  q[7] - lam") == {"q", "lam"}  # no ranges known: not checked
    with pytest.raises(ExpressionError, match="unsafe expression"):
        names_used("x.__class__")
    with pytest.raises(ExpressionError, match="malformed"):
        names_used("sin(x")
    with pytest.raises(ExpressionError, match="takes 2 arguments"):
        names_used("atan2(x)")


# --------------------------------------------------------------------------- errors


def error_of(text, names, **kw):
    with pytest.raises(ExpressionError) as info:
        parse(text, names, **kw)
    assert isinstance(info.value, ValueError)
    return info.value


def test_malformed_syntax_position(sym):
    err = error_of("sin(x", sym, what="constraint expression 'F'")
    assert "malformed constraint expression 'F'" in str(err)
    assert err.position == (1, 4)
    assert str(err).endswith("(line 1, column 4)")
    err = error_of("x +* 1", sym)
    assert "malformed expression" in str(err) and err.position == (1, 4)


def test_positions_account_for_stripped_leading_whitespace(sym):
    assert error_of("   x < 1", sym).position == (1, 4)
    assert error_of("\n\n  [x,\n  y.real]", sym).position == (4, 3)
    assert error_of("  \n   x +* 1", sym).position == (2, 7)


@pytest.mark.parametrize("text, fragment, position", [
    ("x.__class__", "attribute access '.__class__' is not allowed", (1, 1)),
    ("1 + y.real", "attribute access '.real' is not allowed", (1, 5)),
    ("x ^ 2", "operator '^' is not allowed; use ** for powers", (1, 3)),
    ("x % 2", "operator '%' is not allowed", (1, 3)),
    ("x < 1", "comparison is not allowed", (1, 1)),
    ("x > 0 and y > 0", "boolean operator is not allowed", (1, 1)),
    ("not x", "unary operator 'not' is not allowed", (1, 1)),
    ("lambda: 1", "lambda is not allowed", (1, 1)),
    ("x + 'abc'", "string literal is not allowed", (1, 5)),
    ("f'{x}'", "f-string is not allowed", (1, 1)),
    ("True + x", "constant True is not allowed", (1, 1)),
    ("2j", "complex number is not allowed", (1, 1)),
    ("sin(x=1)", "keyword argument 'x=' in call of 'sin' is not allowed", (1, 5)),
    ("sin(*p)", "starred argument in call of 'sin' is not allowed", (1, 5)),
    ("[i for i in p]", "comprehension is not allowed", (1, 1)),
    ("(y := 2)", "assignment expression ':=' is not allowed", (1, 2)),
    ("x if y else t", "conditional expression is not allowed", (1, 1)),
    ("{1: x}", "dict literal is not allowed", (1, 1)),
    ("(p + p)[0]", "subscript of a non-name expression is not allowed", (1, 1)),
    ("(sin)(x)", "call of a non-name expression is not allowed", (1, 1)),
    ("x + sin(x)(y)", "call of a non-name expression is not allowed", (1, 5)),
])
def test_refused_constructs(sym, text, fragment, position):
    err = error_of(text, sym)
    assert "unsafe expression: " + fragment in str(err)
    assert err.position == position


@pytest.mark.parametrize("func", ["eval", "open", "__import__", "exec", "getattr", "x"])
def test_call_of_non_whitelisted_name(sym, func):
    err = error_of(f"1 + {func}('os')", sym)
    assert f"unsafe expression: call of '{func}' is not allowed" in str(err)
    assert "allowed functions: abs, acos, asin, atan, atan2, ceil," in str(err)
    assert err.position == (1, 5)


def test_unknown_name_lists_known_names_sorted(sym):
    err = error_of("x + foo", sym, what="task coordinate 's1'")
    assert "task coordinate 's1': unknown name 'foo'" in str(err)
    assert "known names: e, p, pi, q, r, t, tau, x, y" in str(err)
    assert err.position == (1, 5)


def test_bare_function_name_is_refused(sym):
    assert "function 'sin' must be called" in str(error_of("sin + 1", sym))


@pytest.mark.parametrize("text, arity, got", [
    ("atan2(x)", 2, 1), ("sin(x, y)", 1, 2), ("min(x, y, t)", 2, 3), ("exp()", 1, 0),
])
def test_wrong_arity(sym, text, arity, got):
    err = error_of(text, sym)
    fname = text.split("(")[0]
    plural = "s" if arity != 1 else ""
    assert f"function '{fname}' takes {arity} argument{plural}, got {got}" in str(err)
    assert err.position == (1, 1)


def test_index_out_of_range(sym):
    err = error_of("x + p[3]", sym)
    assert "index 3 out of range for 'p' of length 3" in str(err)
    assert err.position == (1, 7)


def test_negative_index(sym):
    err = error_of("p[-1]", sym)
    assert "negative index -1 for 'p' of length 3" in str(err)
    assert err.position == (1, 3)


@pytest.mark.parametrize("index", ["x", "1.0", "True", "1 + 1", "0:2"])
def test_non_literal_index_and_slicing(sym, index):
    msg = str(error_of(f"q[{index}]", sym))
    assert "'q' of length 2" in msg and "0..1" in msg


def test_slicing_is_named(sym):
    assert "slicing 'q' of length 2 is not allowed" in str(error_of("q[0:1]", sym))


def test_indexing_a_scalar(sym):
    for text in ["x[0]", "r[0]"]:
        err = error_of(text, sym)
        assert f"'{text[0]}' is a scalar and cannot be indexed" in str(err)
        assert err.position == (1, 1)


@pytest.mark.parametrize("text, position", [("[[x, y]]", (1, 2)), ("[x, [y]]", (1, 5)),
                                            ("x + [1, 2]", (1, 5))])
def test_nested_list(sym, text, position):
    err = error_of(text, sym)
    assert "nested list literal is not allowed" in str(err)
    assert err.position == position


def test_list_elements_must_be_scalars(sym):
    assert "list elements must be scalars, got shape 3x1" in str(error_of("[x, p]", sym))
    assert "empty list literal" in str(error_of("[]", sym))


def test_shape_mismatch_is_expression_error(sym):
    err = error_of("x + p + q", sym)
    assert "shape mismatch between operands of shapes 3x1 and 2x1" in str(err)
    assert err.position == (1, 1)
    assert "shapes 3x1 and 2x1" in str(error_of("1 + atan2(p, q)", sym))


@pytest.mark.parametrize("text", ["", "   ", "\n\t \n"])
def test_empty_text(sym, text):
    assert "is empty" in str(error_of(text, sym, what="reference 'z1d'"))


def test_too_long_and_non_string(sym):
    assert "too long" in str(error_of("x+" * (MAX_LENGTH // 2) + "x", sym))
    long_sum = parse("+".join(["x"] * 2000), sym)  # deep left-associative chain
    zeros = {"y": 0, "t": 0, "p": [0] * 3, "q": [0] * 2}
    assert evaluate(long_sum, sym, {"x": 0.5, **zeros})[0] == 1000
    for bad in [None, 3, b"x", ["x"]]:
        assert "must be a string" in str(error_of(bad, sym))


def test_deep_nesting_is_expression_error(sym):
    with pytest.raises(ExpressionError, match="too many nested parentheses"):
        parse("(" * 300 + "x" + ")" * 300, sym)
    for text in ["-" * 5000 + "x", "+".join(["x"] * 4500), "x**" * 2000 + "x"]:
        with pytest.raises(ExpressionError, match="too deeply nested"):
            parse(text, sym)
    with pytest.raises(ExpressionError, match="malformed"):
        parse("x\0", sym)


def test_bad_names_mapping(sym):
    with pytest.raises(ExpressionError, match="clashes"):
        parse("pi", {"pi": 3.0})
    with pytest.raises(DimensionError, match="column vector"):
        parse("A", {"A": casadi.SX.sym("A", 2, 2)})
    with pytest.raises(TypeError, match="casadi.SX or a number"):
        parse("v", {"v": "1"})


def test_non_ascii_is_refused_with_its_column():
    """Identifiers are ASCII: a full-width or Greek letter is refused before NFKC folds it."""
    err = error_of("x + \u03b8", {"x": casadi.SX.sym("x")})
    assert err.position == (1, 5) and "non-ASCII character" in str(err) and "U+03B8" in str(err)
    # full-width 'sin(t)' would be NFKC-normalised to sin(t) by Python's parser
    err = error_of("\uff53\uff49\uff4e(t)", {"t": casadi.SX.sym("t")})
    assert err.position == (1, 1) and "U+FF53" in str(err)
    with pytest.raises(ExpressionError, match="non-ASCII"):
        names_used("t\n + \u00e9")


def test_backend_independent_form():
    """One grammar: compile once, evaluate with any backend that has the language's functions."""
    from hybridgen.spec.expr import Backend, compile_expression
    expr = compile_expression("atan2(p[1], 2) + max(t, 1)", "test")
    assert expr.names == {"p", "t"}
    numeric = Backend(functions={**{f: None for f in FUNCTIONS}, "atan2": math.atan2, "max": max},
                      length=lambda v: len(v) if isinstance(v, list) else 1)
    assert expr.evaluate(numeric, {"p": [0.0, 2.0], "t": 0.5}) == pytest.approx(math.pi / 4 + 1)
    with pytest.raises(ExpressionError, match="out of range"):
        compile_expression("p[2]").evaluate(numeric, {"p": [0.0, 1.0]})
    with pytest.raises(ValueError, match="missing"):
        Backend(functions={"sin": math.sin})
    with pytest.raises(ExpressionError, match="integer literal"):
        compile_expression("q[x]").check()
