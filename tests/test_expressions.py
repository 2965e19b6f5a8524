"""Tests for funnelpilot.expressions: safe parsing, evaluation and exact derivatives."""

import math
import random
import re
import sys
import timeit
from pathlib import Path

import numpy as np
import pytest

try:
    from funnelpilot.expressions import Expression, ExpressionError, degrees_to_radians, parse_expression
except ModuleNotFoundError:  # running from a checkout without an installed package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from funnelpilot.expressions import Expression, ExpressionError, degrees_to_radians, parse_expression

KEY = "scenario.reference_deg[0]"
ALLOWED = "(allowed: t, pi, sin, cos, tan, exp, sqrt, abs)"
T = np.linspace(0.05, 9.95, 41)

# text -> numpy reference implementation
EVAL_CASES = {
    "15*sin(0.25*t)": lambda t: 15 * np.sin(0.25 * t),
    "2*(cos(t) + sin(0.5*t)*cos(0.8*t))": lambda t: 2 * (np.cos(t) + np.sin(0.5 * t) * np.cos(0.8 * t)),
    "5": lambda t: np.full_like(t, 5.0),
    "0.3*exp(-t/2)*sqrt(1+t)": lambda t: 0.3 * np.exp(-t / 2) * np.sqrt(1 + t),
    "-pi/4 + abs(t-3)": lambda t: -np.pi / 4 + np.abs(t - 3),
    "1e-3*t**2 - 2.5e1": lambda t: 1e-3 * t**2 - 25.0,
    "tan(0.1*t) / (1 + t**2)": lambda t: np.tan(0.1 * t) / (1 + t**2),
    "+t - -t": lambda t: 2 * t,
    "2**-1 * t ** 0.5": lambda t: 0.5 * np.sqrt(t),
    "-t**2": lambda t: -(t**2),
    "(-t)**2": lambda t: t**2,
    "2**3**2": lambda t: np.full_like(t, 512.0),
    "pi": lambda t: np.full_like(t, np.pi),
    "sin(cos(tan(0.1*t)))": lambda t: np.sin(np.cos(np.tan(0.1 * t))),
    "exp(-t) * (t - 1) / 3": lambda t: np.exp(-t) * (t - 1) / 3,
}

# text -> domain (low, high) where the expression is smooth; kinks of abs are filtered out below
DERIV_CASES = {
    "15*sin(0.25*t)": (0.0, 10.0),
    "2*(cos(t) + sin(0.5*t)*cos(0.8*t))": (0.0, 10.0),
    "5": (0.0, 10.0),
    "-pi/4": (0.0, 10.0),
    "0.3*exp(-t/2)*sqrt(1+t)": (0.0, 10.0),
    "-pi/4 + abs(t-3)": (0.0, 10.0),
    "abs(sin(t))*t": (0.0, 10.0),
    "sqrt(t**2 + 1)": (-5.0, 5.0),
    "sqrt(t)": (0.5, 10.0),
    "tan(0.3*t)": (0.0, 4.5),
    "tan(0.2*t + 0.1)*exp(-t)": (0.0, 6.0),
    "exp(sin(t))*cos(2*t)": (0.0, 10.0),
    "t**3 - 2*t**2 + t - 7": (-3.0, 3.0),
    "1/(1 + t**2)": (-3.0, 3.0),
    "t/(2 + cos(t))": (0.0, 10.0),
    "(1 + t)**-1.5": (0.0, 10.0),
    "(t**2 + 1)**0.5 * (2 - t)**2": (-2.0, 4.0),
    "sin(cos(tan(0.1*t)))": (0.0, 10.0),
    "exp(-t/pi)/(3 + sin(t))**2": (0.0, 10.0),
    "-(-t)*pi + 1e-3*t**4": (-3.0, 3.0),
    "sqrt(1 + abs(t - 1))": (-2.0, 4.0),
}


def _points(text: str, low: float, high: float) -> np.ndarray:
    t = np.linspace(low, high, 29)
    if "abs" in text:  # keep away from the kinks of abs(...)
        t = t[(np.abs(t - 3) > 0.05) & (np.abs(t - 1) > 0.05)]
        t = t[np.abs(np.sin(t)) > 0.05]
    return t


# ------------------------------------------------------------------------------------------ evaluation


@pytest.mark.parametrize("text", list(EVAL_CASES))
def test_evaluate_matches_numpy(text):
    expr = parse_expression(text)
    expected = EVAL_CASES[text](T)
    np.testing.assert_allclose(expr(T), expected, rtol=1e-12, atol=1e-12)
    for t in T[::5]:
        value = expr(float(t))
        assert type(value) is float
        assert value == pytest.approx(float(EVAL_CASES[text](np.array([t]))[0]), rel=1e-12, abs=1e-12)


def test_expression_text_and_equality():
    expr = parse_expression("15*sin(0.25*t)")
    assert expr.text == "15*sin(0.25*t)"
    assert expr == Expression("15*sin(0.25*t)")
    assert hash(expr) == hash(Expression("15*sin(0.25*t)"))
    assert Expression("sin(t)")(0.5) == pytest.approx(math.sin(0.5))


def test_numeric_config_values_accepted():
    assert parse_expression(5)(3.0) == 5.0
    assert parse_expression(-0.25)(np.zeros(3)).tolist() == [-0.25] * 3


@pytest.mark.parametrize("text", ["t", "5", "pi", "sin(t)", "3*t + 1", "-2**2"])
@pytest.mark.parametrize("shape", [(0,), (1,), (7,), (3, 4), (2, 1, 3)])
def test_array_shapes(text, shape):
    expr = parse_expression(text)
    t = np.arange(math.prod(shape), dtype=float).reshape(shape)
    out = expr(t)
    assert isinstance(out, np.ndarray)
    assert out.shape == shape
    assert out.dtype == np.float64
    if out.size:
        assert out.ravel()[-1] == pytest.approx(expr(float(t.ravel()[-1])))


def test_scalar_inputs_give_float():
    expr = parse_expression("3*t + 1")
    for t in (2, 2.0, np.float64(2.0), np.float32(2.0), np.int64(2), np.array(2.0), True):
        value = expr(t)
        assert type(value) is float
    assert expr(2) == 7.0
    assert type(parse_expression("5")(1)) is float


def test_array_input_is_not_aliased_or_modified():
    t = np.linspace(0.0, 1.0, 5)
    before = t.copy()
    out = parse_expression("t")(t)
    assert out is not t
    out[:] = -1.0
    np.testing.assert_array_equal(t, before)
    const = parse_expression("5")(t)
    const[0] = 0.0  # writable, not a broadcast view
    np.testing.assert_array_equal(t, before)


def test_an_evaluation_error_names_the_config_key_and_a_derivatives_too():
    expr = parse_expression("sqrt(t - 3)", "scenario.disturbance[2]")
    with pytest.raises(
        ExpressionError, match=r"^scenario\.disturbance\[2\]: cannot evaluate 'sqrt\(t - 3\)' at t=1\.0"
    ):
        expr(1.0)
    with pytest.raises(ExpressionError, match=r"^d/dt of scenario\.disturbance\[2\]: cannot evaluate"):
        expr.derivative()(1.0)
    assert expr == parse_expression("sqrt(t - 3)", "another.key")  # the key is not part of its identity


def test_list_input_is_treated_as_array():
    np.testing.assert_allclose(parse_expression("2*t")([0.0, 1.0, 2.0]), [0.0, 2.0, 4.0])


def test_scalar_domain_errors_are_clear():
    with pytest.raises(ExpressionError, match=r"sqrt\(t - 3\).*t=1\.0"):
        parse_expression("sqrt(t - 3)")(1.0)
    with pytest.raises(ExpressionError, match="t=0"):
        parse_expression("1/t")(0)
    with pytest.raises(ExpressionError):
        parse_expression("exp(t)")(1e6)
    # arrays follow numpy semantics
    with np.errstate(invalid="ignore"):
        assert np.isnan(parse_expression("sqrt(t - 3)")(np.array([1.0, 4.0]))[0])


def test_scalar_evaluation_runs_closures_made_once_at_a_few_times_a_hand_written_function():
    """A float goes through the closures ``scalar_function`` made once from the tree (not a walk of the tree), and
    costs a few times the same formula written by hand in Python: a ratio in this process, not a wall time."""
    expr = parse_expression("15*sin(0.25*t)")
    scalar = expr.scalar_function()
    assert expr.scalar_function() is scalar and expr(1.234) == scalar(1.234) == 15 * math.sin(0.25 * 1.234)

    def by_hand(t: float) -> float:
        return 15 * math.sin(0.25 * t)

    n, ours, theirs = 20000, [], []
    for _ in range(5):  # alternating rounds, the best of each: a slow spell of the machine lands on both
        ours.append(min(timeit.repeat(lambda: expr(1.234), number=n, repeat=1)))
        theirs.append(min(timeit.repeat(lambda: by_hand(1.234), number=n, repeat=1)))
    ratio = min(ours) / min(theirs)
    assert ratio < 10.0, f"{ratio:.1f}x a hand-written function (4.5x when written)"


def test_long_but_valid_expression():
    text = "+".join(["t"] * 250)  # 499 characters
    assert len(text) <= 500
    expr = parse_expression(text)
    assert expr(2.0) == pytest.approx(500.0)
    assert expr.derivative()(0.0) == pytest.approx(250.0)
    deep = "-" * 499 + "t"
    assert parse_expression(deep)(2.0) == -2.0


# ------------------------------------------------------------------------------------------ derivatives


@pytest.mark.parametrize("text", list(DERIV_CASES))
def test_first_derivative_matches_finite_differences(text):
    expr = parse_expression(text)
    d1 = expr.derivative()
    t = _points(text, *DERIV_CASES[text])
    h = 1e-6
    fd = (expr(t + h) - expr(t - h)) / (2 * h)
    scale = 1.0 + np.max(np.abs(expr(t)))
    np.testing.assert_allclose(d1(t), fd, rtol=1e-6, atol=1e-6 * scale)
    for ti in t[::4]:  # the scalar (math) path agrees with the array (numpy) path
        assert d1(float(ti)) == pytest.approx(float(d1(np.array([ti]))[0]), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("text", list(DERIV_CASES))
def test_second_derivative_matches_finite_differences(text):
    expr = parse_expression(text)
    d1 = expr.derivative()
    d2 = d1.derivative()
    t = _points(text, *DERIV_CASES[text])
    scale = 1.0 + np.max(np.abs(expr(t)))
    h = 1e-6
    fd_of_d1 = (d1(t + h) - d1(t - h)) / (2 * h)
    np.testing.assert_allclose(d2(t), fd_of_d1, rtol=1e-5, atol=1e-5 * scale)
    h2 = 1e-4
    fd2 = (expr(t + h2) - 2 * expr(t) + expr(t - h2)) / h2**2
    np.testing.assert_allclose(d2(t), fd2, rtol=1e-4, atol=1e-4 * scale)


def test_derivative_texts_are_simplified():
    expr = parse_expression("15*sin(0.25*t)")
    assert expr.derivative().text == "3.75*cos(0.25*t)"
    assert expr.derivative().derivative().text == "-0.9375*sin(0.25*t)"
    assert parse_expression("5").derivative().text == "0"
    assert parse_expression("-pi/4 + abs(t-3)").derivative().text == "sign(t - 3)"
    assert parse_expression("-pi/4 + abs(t-3)").derivative().derivative().text == "0"
    assert parse_expression("t**3 - 2*t**2 + t - 7").derivative().text == "3*t**2 - 4*t + 1"
    assert parse_expression("t**3 - 2*t**2 + t - 7").derivative().derivative().text == "6*t - 4"
    assert parse_expression("0*sin(t) + t*1 + 0").derivative().text == "1"


def test_constant_derivative_broadcasts():
    d = parse_expression("2*pi").derivative()
    assert d(1.0) == 0.0
    assert d(np.ones((2, 3))).shape == (2, 3)
    assert parse_expression("t").derivative().derivative()(np.ones(4)).tolist() == [0.0] * 4


def test_abs_derivative_uses_sign():
    d = parse_expression("abs(t - 3)").derivative()
    np.testing.assert_array_equal(d(np.array([1.0, 3.0, 5.0])), [-1.0, 0.0, 1.0])
    assert d(3.0) == 0.0
    assert d(1.0) == -1.0


@pytest.mark.parametrize("text", list(DERIV_CASES))
def test_derivative_text_round_trips(text):
    d1 = parse_expression(text).derivative()
    rebuilt = Expression(d1.text)  # Expression() also accepts the internal sign() of derivatives
    t = _points(text, *DERIV_CASES[text])
    np.testing.assert_allclose(rebuilt(t), d1(t), rtol=1e-12, atol=1e-12)


def _random_expression(rng: random.Random, depth: int) -> str:
    if depth == 0 or rng.random() < 0.2:
        return rng.choice(["t", "0.5*t", "1.5", "pi", "(t + 2)", "2"])
    kind = rng.randrange(8)
    a = _random_expression(rng, depth - 1)
    if kind < 4:
        b = _random_expression(rng, depth - 1)
        return f"({a} {'+-*+'[kind]} {b})"
    if kind == 4:
        return f"({a})/(2 + cos({_random_expression(rng, depth - 1)}))"
    if kind == 5:
        return f"({a})**{rng.choice([2, 3, -1, 0.5])}" if "-" not in a else f"-({a})"
    return f"{rng.choice(['sin', 'cos', 'exp'])}(0.3*({a}))"


def test_random_expressions_differentiate_correctly():
    rng = random.Random(1234)
    t = np.linspace(0.2, 2.0, 9)
    checked = 0
    while checked < 60:
        text = _random_expression(rng, 3)
        if len(text) > 500:
            continue
        expr = parse_expression(text)
        with np.errstate(all="ignore"):
            values = expr(t)
            if not np.all(np.isfinite(values)) or np.max(np.abs(values)) > 1e3:
                continue
            h = 1e-6
            fd = (expr(t + h) - expr(t - h)) / (2 * h)
            d1 = expr.derivative()
            scale = 1.0 + np.max(np.abs(values))
            np.testing.assert_allclose(d1(t), fd, rtol=1e-5, atol=1e-5 * scale, err_msg=text)
            fd2 = (d1(t + h) - d1(t - h)) / (2 * h)
            np.testing.assert_allclose(d1.derivative()(t), fd2, rtol=1e-4, atol=1e-4 * scale, err_msg=text)
        checked += 1


# ------------------------------------------------------------------------------------------ refusals

REFUSED = [
    # (text, fragment that must appear in the message)
    ("sin(x)", "unknown name 'x'"),
    ("e", "unknown name 'e'"),
    ("e**t", "unknown name 'e'"),
    ("2*T", "unknown name 'T'"),
    ("log(t)", "unknown function 'log'"),
    ("__import__('os')", "unknown function '__import__'"),
    ("__import__('os').system('ls')", "__import__"),
    ("getattr(t, 'real')", "unknown function 'getattr'"),
    ("t.real", "t.real"),
    ("t.__class__", "t.__class__"),
    ("sin.__call__(t)", "sin.__call__"),
    ("(lambda: 1)()", "lambda"),
    ("[1][0]", "[1][0]"),
    ("[t]", "list"),
    ("(t, 1)", "tuple"),
    ("{1: t}", "dict"),
    ("[t for t in [1]]", "comprehension"),
    ("(y := t)", "y := t"),
    ("t if t else 1", "t if t else 1"),
    ("t < 1", "comparison"),
    ("t and 1", "and"),
    ("not t", "not"),
    ("~t", "~"),
    ("t // 2", "//"),
    ("t % 2", "%"),
    ("t ^ 2", "use **"),
    ("t @ t", "@"),
    ("sin(t, t)", "'sin' takes exactly one argument, got 2"),
    ("sin()", "'sin' takes exactly one argument, got 0"),
    ("sin(x=t)", "x=t"),
    ("sin(*[t])", "*[t]"),
    ("sin", "function 'sin' must be called"),
    ("sign(t)", "unknown function 'sign'"),
    ("t(1)", "'t' is not a function"),
    ("pi(1)", "'pi' is not a function"),
    ("abs(t)(t)", "unsupported call"),
    ("'a'", "string literal 'a'"),
    ("b'a'", "b'a'"),
    ("f'{t}'", "f-string"),
    ("True", "True"),
    ("None", "None"),
    ("1j", "1j"),
    ("...", "Ellipsis"),
    ("2**t", "exponent depending on t"),
    ("t**t", "exponent depending on t"),
    ("exp(1)**(t/2)", "exponent depending on t"),
    ("1/0", "division by zero"),
    ("t/(0*t)", "division by zero"),
    ("sqrt(-1)", "sqrt(-1)"),
    ("10**400", "10 ** 400"),
    ("1e400", "number too large"),
    ("sin(t", "invalid syntax"),
    ("t +", "invalid syntax"),
    ("x = 1", "invalid syntax"),
    ("import os", "invalid syntax"),
    ("t\n+1", "invalid syntax"),
    ("", "empty expression"),
    ("   ", "empty expression"),
]


@pytest.mark.parametrize(("text", "fragment"), REFUSED)
def test_refused(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, KEY)
    message = str(info.value)
    assert message.startswith(f"{KEY}: "), message
    assert fragment in message, message
    assert message.endswith(ALLOWED), message
    if text.strip():
        assert f"in '{text}'" in message, message


@pytest.mark.parametrize(("text", "fragment"), REFUSED)
def test_refused_by_expression_constructor(text, fragment):
    if text == "sign(t)":  # derivatives may contain sign(), so Expression() accepts it
        return
    with pytest.raises(ExpressionError):
        Expression(text)


def test_exact_message_format():
    with pytest.raises(ExpressionError) as info:
        parse_expression("sin(x)", KEY)
    assert str(info.value) == f"{KEY}: unknown name 'x' in 'sin(x)' {ALLOWED}"
    with pytest.raises(ExpressionError, match=r"^expression: unknown name 'x'"):
        parse_expression("sin(x)")


def test_expression_error_is_value_error():
    assert issubclass(ExpressionError, ValueError)
    with pytest.raises(ValueError):
        parse_expression("x")


def test_too_long_refused():
    text = "+".join(["t"] * 251)  # 501 characters
    with pytest.raises(ExpressionError, match=r"too long \(501 > 500") as info:
        parse_expression(text, KEY)
    assert str(info.value).startswith(KEY)
    assert len(str(info.value)) < 300  # the text is abbreviated in the message


@pytest.mark.parametrize("value", [None, True, ["t"], b"t"])
def test_non_string_refused(value):
    with pytest.raises(ExpressionError, match=re.escape(KEY)):
        parse_expression(value, KEY)


def test_deep_nesting_refused_cleanly():
    with pytest.raises(ExpressionError, match=re.escape(KEY)):
        parse_expression("(" * 240 + "t" + ")" * 240, KEY)


def test_an_expression_pickles_and_copies_to_the_same_values():
    """Copied or pickled (a parsed one and its derivatives), an expression keeps its text, its key and its values to
    the bit: its tree goes through the nodes' constructors, its closures are made again."""
    import copy
    import pickle

    t = np.linspace(0.1, 7.0, 50)
    for text in ("0.05*sin(1.3*t) + 0.02", "15*sin(0.25*t)**3 - abs(t - 2)/(1 + t**2)", "exp(-t)*sqrt(t)", "5"):
        expr = parse_expression(text, "scenario.disturbance[1]")
        expr(1.0)  # its scalar function made (closures, which pickle refuses)
        for level in (expr, expr.derivative(), expr.derivative().derivative()):
            for clone in (copy.deepcopy(level), pickle.loads(pickle.dumps(level)), copy.copy(level)):
                assert clone == level and clone.name == level.name
                assert [clone(x) for x in t.tolist()] == [level(x) for x in t.tolist()]
                assert np.array_equal(clone(t), level(t))
    from funnelpilot.scenario import ReferenceSignal

    ref = ReferenceSignal(["10*sin(0.5*t)", "0", "t/2"])
    assert copy.deepcopy(ref)(1.5).euler_rad.tolist() == ref(1.5).euler_rad.tolist()


@pytest.mark.parametrize("text", [*EVAL_CASES, "t", "-t/3", "1/(1+t)", "-(t/2)/3", "3/(t/2)", "(-t)/(-3)", 7])
def test_degrees_to_radians_is_the_tree_of_the_rewritten_text(text):
    """The mock's conversion of a deg/s^2 disturbance: the tree (and so the values, to the bit) that
    ``(text)*pi/180`` parses to, made from the text's own parse, so that parse errors quote the text given."""
    key = "scenario.disturbance_deg_s2[0]"
    got, rewritten = degrees_to_radians(parse_expression(text, key)), parse_expression(f"({text})*pi/180", key)
    assert repr(got._node) == repr(rewritten._node) and (got.text, got.name) == (rewritten.text, key)
    assert np.array_equal(got(T), rewritten(T)) and [got(t) for t in T] == [rewritten(t) for t in T]


def test_degrees_to_radians_quotes_the_text_given_when_a_constant_overflows():
    with pytest.raises(ExpressionError, match=r"^k: cannot convert '1e308' from degrees to radians \(result is not a"):
        degrees_to_radians(parse_expression("1e308", "k"))
