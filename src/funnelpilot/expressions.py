"""Safe time expressions for scenario references and disturbances.

Scenario configs give signals as text in the time variable ``t``, e.g. ``"15*sin(0.25*t)"`` or
``"-pi/4 + abs(t-3)"``.  :func:`parse_expression` validates the text against an explicit whitelist of
Python syntax (using :mod:`ast`; nothing is ever passed to ``eval``) and compiles it into a small symbolic
tree that evaluates quickly for a scalar ``t`` (via :mod:`math`) or for a numpy array (via numpy) and that
can be differentiated exactly with respect to ``t``.

Accepted: int/float literals, the name ``t``, the constant ``pi``, binary ``+ - * /`` and ``**`` with an
exponent that does not depend on ``t``, unary ``+``/``-``, parentheses, and the one-argument functions
``sin cos tan exp sqrt abs``.  Everything else raises :class:`ExpressionError`.

Derivatives may contain ``sign(u)`` (from ``d/dt abs(u)``); ``sign`` is accepted when an
:class:`Expression` is rebuilt from a derivative's text, but not by :func:`parse_expression`.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Expression", "ExpressionError", "parse_expression"]

MAX_LENGTH = 500
"""Longest accepted expression text, in characters."""

_FUNCTIONS = ("sin", "cos", "tan", "exp", "sqrt", "abs")
_INTERNAL_FUNCTIONS = (*_FUNCTIONS, "sign")
_ALLOWED = "t, pi, " + ", ".join(_FUNCTIONS)


class ExpressionError(ValueError):
    """An expression text was refused, or could not be evaluated or differentiated."""


# ---------------------------------------------------------------------------------------------------------
# Symbolic node tree
# ---------------------------------------------------------------------------------------------------------

# Rendering precedences (higher binds tighter).
_P_ADD, _P_MUL, _P_UNARY, _P_POW, _P_ATOM = 1, 2, 3, 4, 5


def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0 if x == 0.0 else math.nan


_MATH_FUNCS = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "exp": math.exp,
    "sqrt": math.sqrt,
    "abs": math.fabs,
    "sign": _sign,
}
_NUMPY_FUNCS = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "exp": np.exp,
    "sqrt": np.sqrt,
    "abs": np.abs,
    "sign": np.sign,
}


def _fmt(value: float) -> str:
    if value == math.pi:
        return "pi"
    if value == -math.pi:
        return "-pi"
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


class _Node:
    """Base class of the symbolic tree: ``scalar`` (math), ``evaluate_array`` (numpy), ``diff``."""

    __slots__ = ()

    def scalar(self) -> Callable[[float], float]:
        """The node's value as a function of a float ``t`` (with ``math``), made once of its children's: calling
        it costs about a quarter less than walking the tree at every call (no attribute lookups)."""
        raise NotImplementedError

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        raise NotImplementedError

    def diff(self) -> _Node:
        raise NotImplementedError

    def render(self) -> tuple[str, int]:
        """Return the text of the node and its precedence."""
        raise NotImplementedError

    def wrap(self, min_prec: int) -> str:
        text, prec = self.render()
        return text if prec >= min_prec else f"({text})"

    def __reduce__(self) -> tuple:
        """Pickled and copied through its constructor (a frozen slotted dataclass refuses ``copy``'s setattr):
        the same tree, so the same values to the bit."""
        return (type(self), tuple(getattr(self, name) for name in self.__slots__))


@dataclass(frozen=True)
class Const(_Node):
    __slots__ = ("value",)
    value: float

    def scalar(self) -> Callable[[float], float]:
        value = self.value
        return lambda t: value

    def evaluate_array(self, t: np.ndarray) -> float:
        return self.value

    def diff(self) -> _Node:
        return ZERO

    def render(self) -> tuple[str, int]:
        text = _fmt(self.value)
        return text, (_P_UNARY if text.startswith("-") else _P_ATOM)


@dataclass(frozen=True)
class Time(_Node):
    __slots__ = ()

    def scalar(self) -> Callable[[float], float]:
        return lambda t: t

    def evaluate_array(self, t: np.ndarray) -> np.ndarray:
        return t

    def diff(self) -> _Node:
        return ONE

    def render(self) -> tuple[str, int]:
        return "t", _P_ATOM


@dataclass(frozen=True)
class Add(_Node):
    __slots__ = ("a", "b")
    a: _Node
    b: _Node

    def scalar(self) -> Callable[[float], float]:
        a, b = self.a.scalar(), self.b.scalar()
        return lambda t: a(t) + b(t)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return self.a.evaluate_array(t) + self.b.evaluate_array(t)

    def diff(self) -> _Node:
        return add(self.a.diff(), self.b.diff())

    def render(self) -> tuple[str, int]:
        return f"{self.a.wrap(_P_ADD)} + {self.b.wrap(_P_ADD)}", _P_ADD


@dataclass(frozen=True)
class Sub(_Node):
    __slots__ = ("a", "b")
    a: _Node
    b: _Node

    def scalar(self) -> Callable[[float], float]:
        a, b = self.a.scalar(), self.b.scalar()
        return lambda t: a(t) - b(t)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return self.a.evaluate_array(t) - self.b.evaluate_array(t)

    def diff(self) -> _Node:
        return sub(self.a.diff(), self.b.diff())

    def render(self) -> tuple[str, int]:
        return f"{self.a.wrap(_P_ADD)} - {self.b.wrap(_P_MUL)}", _P_ADD


@dataclass(frozen=True)
class Mul(_Node):
    __slots__ = ("a", "b")
    a: _Node
    b: _Node

    def scalar(self) -> Callable[[float], float]:
        b = self.b.scalar()
        if isinstance(self.a, Const):  # c * f(t), the commonest product
            c = self.a.value
            return lambda t: c * b(t)
        a = self.a.scalar()
        return lambda t: a(t) * b(t)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return self.a.evaluate_array(t) * self.b.evaluate_array(t)

    def diff(self) -> _Node:
        return add(mul(self.a.diff(), self.b), mul(self.a, self.b.diff()))

    def render(self) -> tuple[str, int]:
        right = self.b.render()[0] if isinstance(self.b, Mul) else self.b.wrap(_P_POW)
        return f"{self.a.wrap(_P_MUL)}*{right}", _P_MUL


@dataclass(frozen=True)
class Div(_Node):
    __slots__ = ("a", "b")
    a: _Node
    b: _Node

    def scalar(self) -> Callable[[float], float]:
        a, b = self.a.scalar(), self.b.scalar()
        return lambda t: a(t) / b(t)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return self.a.evaluate_array(t) / self.b.evaluate_array(t)

    def diff(self) -> _Node:
        # d(a/b) = a'/b - a*b'/b**2 (terms vanish when a or b is constant)
        a, b = self.a, self.b
        return sub(div(a.diff(), b), div(mul(a, b.diff()), pow_(b, 2.0)))

    def render(self) -> tuple[str, int]:
        return f"{self.a.wrap(_P_MUL)}/{self.b.wrap(_P_POW)}", _P_MUL


@dataclass(frozen=True)
class Pow(_Node):
    """``base ** exponent`` with a constant exponent."""

    __slots__ = ("base", "exponent")
    base: _Node
    exponent: float

    def scalar(self) -> Callable[[float], float]:
        base, exponent, power = self.base.scalar(), self.exponent, math.pow
        return lambda t: power(base(t), exponent)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return np.power(self.base.evaluate_array(t), self.exponent)

    def diff(self) -> _Node:
        p = self.exponent
        return mul(mul(Const(p), pow_(self.base, p - 1.0)), self.base.diff())

    def render(self) -> tuple[str, int]:
        exponent = _fmt(self.exponent)
        if exponent.startswith("-"):
            exponent = f"({exponent})"
        return f"{self.base.wrap(_P_ATOM)}**{exponent}", _P_POW


@dataclass(frozen=True)
class Neg(_Node):
    __slots__ = ("a",)
    a: _Node

    def scalar(self) -> Callable[[float], float]:
        a = self.a.scalar()
        return lambda t: -a(t)

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return -self.a.evaluate_array(t)

    def diff(self) -> _Node:
        return neg(self.a.diff())

    def render(self) -> tuple[str, int]:
        if isinstance(self.a, Mul | Div):  # "-x*y" == (-x)*y exactly, so no parentheses are needed
            return f"-{self.a.render()[0]}", _P_MUL
        return f"-{self.a.wrap(_P_UNARY)}", _P_UNARY


@dataclass(frozen=True)
class Func(_Node):
    """One-argument function ``name(arg)``; ``name`` is a key of the function tables."""

    __slots__ = ("name", "arg")
    name: str
    arg: _Node

    def scalar(self) -> Callable[[float], float]:
        f, arg = _MATH_FUNCS[self.name], self.arg.scalar()
        return lambda t: f(arg(t))

    def evaluate_array(self, t: np.ndarray) -> np.ndarray | float:
        return _NUMPY_FUNCS[self.name](self.arg.evaluate_array(t))

    def diff(self) -> _Node:
        u, du = self.arg, self.arg.diff()
        name = self.name
        if name == "sin":
            outer = func("cos", u)
        elif name == "cos":
            outer = neg(func("sin", u))
        elif name == "tan":
            return div(du, pow_(func("cos", u), 2.0))
        elif name == "exp":
            outer = self
        elif name == "sqrt":
            return mul(Const(0.5), div(du, self))
        elif name == "abs":
            outer = func("sign", u)
        elif name == "sign":
            return ZERO
        else:  # pragma: no cover - the compiler only builds known functions
            raise ExpressionError(f"cannot differentiate unknown function '{name}'")
        return mul(du, outer)

    def render(self) -> tuple[str, int]:
        return f"{self.name}({self.arg.render()[0]})", _P_ATOM


ZERO = Const(0.0)
ONE = Const(1.0)
TIME = Time()


# Smart constructors: constant folding and trivial simplification keep derivative trees small.


def _const(value: float) -> Const:
    value = float(value)
    if not math.isfinite(value):
        raise OverflowError("result is not a finite number")
    return Const(value)


def _is(node: _Node, value: float) -> bool:
    return isinstance(node, Const) and node.value == value


def _split_sign(node: _Node) -> tuple[bool, _Node]:
    """Return ``(negative, magnitude)`` so that ``node == -magnitude`` when ``negative``."""
    if isinstance(node, Neg):
        return True, node.a
    if isinstance(node, Const) and node.value < 0.0:
        return True, Const(-node.value)
    if isinstance(node, Mul) and isinstance(node.a, Const) and node.a.value < 0.0:
        return True, mul(Const(-node.a.value), node.b)
    if isinstance(node, Div):
        negative, magnitude = _split_sign(node.a)
        if negative:
            return True, div(magnitude, node.b)
    return False, node


def add(a: _Node, b: _Node) -> _Node:
    if isinstance(a, Const) and isinstance(b, Const):
        return _const(a.value + b.value)
    if _is(a, 0.0):
        return b
    if _is(b, 0.0):
        return a
    if isinstance(b, Add):  # a + (x + y) -> (a + x) + y
        return add(add(a, b.a), b.b)
    if isinstance(b, Sub):  # a + (x - y) -> (a + x) - y
        return sub(add(a, b.a), b.b)
    negative, magnitude = _split_sign(b)
    if negative:
        return Sub(a, magnitude)
    return Add(a, b)


def sub(a: _Node, b: _Node) -> _Node:
    if isinstance(a, Const) and isinstance(b, Const):
        return _const(a.value - b.value)
    if _is(b, 0.0):
        return a
    if _is(a, 0.0):
        return neg(b)
    negative, magnitude = _split_sign(b)
    if negative:
        return Add(a, magnitude)
    return Sub(a, b)


def mul(a: _Node, b: _Node) -> _Node:
    if isinstance(a, Const) and isinstance(b, Const):
        return _const(a.value * b.value)
    if isinstance(b, Const):  # keep constants on the left: "2*t", not "t*2"
        a, b = b, a
    if isinstance(a, Const):
        if a.value == 0.0:
            return ZERO
        if a.value == 1.0:
            return b
        if a.value == -1.0:
            return neg(b)
        if isinstance(b, Mul) and isinstance(b.a, Const):
            return mul(_const(a.value * b.a.value), b.b)
        if isinstance(b, Neg):
            return mul(Const(-a.value), b.a)
        if isinstance(b, Div):
            return div(mul(a, b.a), b.b)
        return Mul(a, b)
    # Pull constant factors, signs and denominators of either operand outwards.
    if isinstance(a, Mul) and isinstance(a.a, Const):
        return mul(a.a, mul(a.b, b))
    if isinstance(b, Mul) and isinstance(b.a, Const):
        return mul(b.a, mul(a, b.b))
    if isinstance(a, Neg):
        return neg(mul(a.a, b))
    if isinstance(b, Neg):
        return neg(mul(a, b.a))
    if isinstance(a, Div):
        return div(mul(a.a, b), a.b)
    if isinstance(b, Div):
        return div(mul(a, b.a), b.b)
    return Mul(a, b)


def div(a: _Node, b: _Node) -> _Node:
    if isinstance(a, Const) and isinstance(b, Const):
        return _const(a.value / b.value)
    if _is(b, 0.0):
        raise ZeroDivisionError("division by zero")
    if _is(a, 0.0):
        return ZERO
    if _is(b, 1.0):
        return a
    if _is(b, -1.0):
        return neg(a)
    if isinstance(a, Div):  # (x/y)/b -> x/(y*b)
        return div(a.a, mul(a.b, b))
    if isinstance(b, Div):  # a/(x/y) -> (a*y)/x
        return div(mul(a, b.b), b.a)
    return Div(a, b)


def pow_(base: _Node, exponent: float) -> _Node:
    if isinstance(base, Const):
        return _const(math.pow(base.value, exponent))
    if exponent == 0.0:
        return ONE
    if exponent == 1.0:
        return base
    if isinstance(base, Pow) and float(exponent).is_integer():  # (u**a)**n == u**(a*n) for integer n
        return pow_(base.base, base.exponent * exponent)
    return Pow(base, float(exponent))


def neg(a: _Node) -> _Node:
    if isinstance(a, Const):
        return Const(-a.value)
    if isinstance(a, Neg):
        return a.a
    if isinstance(a, Mul) and isinstance(a.a, Const):
        return mul(Const(-a.a.value), a.b)
    if isinstance(a, Div) and isinstance(a.a, Const | Mul | Neg):
        return div(neg(a.a), a.b)
    return Neg(a)


def func(name: str, arg: _Node) -> _Node:
    if isinstance(arg, Const):
        return _const(_MATH_FUNCS[name](arg.value))
    return Func(name, arg)


# ---------------------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------------------

# Every node of the parsed tree must be one of these; anything else is refused before compiling.
_ALLOWED_NODES = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.Call,
    ast.Name,
    ast.Constant,
    ast.Load,
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.Pow,
    ast.UAdd,
    ast.USub,
)
_BINOPS = {ast.Add: add, ast.Sub: sub, ast.Mult: mul, ast.Div: div}
_OPERATOR_SYMBOLS = {
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.MatMult: "@",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.BitAnd: "&",
    ast.Not: "not",
    ast.Invert: "~",
    ast.And: "and",
    ast.Or: "or",
}
_DESCRIPTIONS = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Slice: "slice",
    ast.Lambda: "lambda",
    ast.Compare: "comparison",
    ast.BoolOp: "boolean operator",
    ast.IfExp: "conditional expression",
    ast.keyword: "keyword argument",
    ast.Starred: "starred argument",
    ast.List: "list",
    ast.Tuple: "tuple",
    ast.Dict: "dict",
    ast.Set: "set",
    ast.ListComp: "comprehension",
    ast.SetComp: "comprehension",
    ast.DictComp: "comprehension",
    ast.GeneratorExp: "generator expression",
    ast.NamedExpr: "assignment expression",
    ast.JoinedStr: "f-string",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
}


class _Compiler:
    """Turns a whitelisted :mod:`ast` tree into a :class:`_Node` tree."""

    def __init__(self, text: str, name: str, functions: tuple[str, ...]) -> None:
        self.text = text
        self.name = name
        self.functions = functions

    def error(self, problem: str) -> ExpressionError:
        shown = self.text if len(self.text) <= 80 else self.text[:77] + "..."
        return ExpressionError(f"{self.name}: {problem} in '{shown}' (allowed: {_ALLOWED})")

    def compile(self) -> _Node:
        if not self.text.strip():
            raise ExpressionError(f"{self.name}: empty expression (allowed: {_ALLOWED})")
        if len(self.text) > MAX_LENGTH:
            raise self.error(f"expression is too long ({len(self.text)} > {MAX_LENGTH} characters)")
        try:
            tree = ast.parse(self.text.strip(), mode="eval")
        except SyntaxError as exc:
            where = f" at column {exc.offset}" if exc.offset else ""
            raise self.error(f"invalid syntax ({exc.msg}){where}") from None
        except (RecursionError, MemoryError):
            raise self.error("expression is nested too deeply") from None
        for node in ast.walk(tree):
            if not isinstance(node, _ALLOWED_NODES):
                raise self.error(self.describe(node))
        try:
            return self.visit(tree.body)
        except RecursionError:
            raise self.error("expression is nested too deeply") from None

    @staticmethod
    def describe(node: ast.AST) -> str:
        symbol = _OPERATOR_SYMBOLS.get(type(node))
        if symbol is not None:
            hint = " (use ** for powers)" if symbol == "^" else ""
            return f"unsupported operator '{symbol}'{hint}"
        kind = _DESCRIPTIONS.get(type(node), type(node).__name__)
        try:
            segment = ast.unparse(node)
        except Exception:  # pragma: no cover - unparse handles every expression node
            segment = type(node).__name__
        return f"unsupported {kind} '{segment}'"

    def fold(self, node: ast.AST, build, *args):
        """Apply a smart constructor, reporting constant-folding failures (e.g. ``1/0``) clearly."""
        try:
            return build(*args)
        except ExpressionError:
            raise
        except (ArithmeticError, ValueError) as exc:
            raise self.error(f"cannot compute '{ast.unparse(node)}' ({exc})") from None

    def visit(self, node: ast.AST) -> _Node:
        if isinstance(node, ast.Constant):
            value = node.value
            if isinstance(value, bool) or not isinstance(value, int | float):
                kind = "string literal" if isinstance(value, str) else "constant"
                raise self.error(f"unsupported {kind} {value!r}")
            try:
                return _const(value)
            except OverflowError:
                raise self.error(f"number too large '{ast.unparse(node)}'") from None
        if isinstance(node, ast.Name):
            if node.id == "t":
                return TIME
            if node.id == "pi":
                return Const(math.pi)
            if node.id in self.functions:
                raise self.error(f"function '{node.id}' must be called with one argument")
            raise self.error(f"unknown name '{node.id}'")
        if isinstance(node, ast.UnaryOp):
            operand = self.visit(node.operand)
            if isinstance(node.op, ast.UAdd):
                return operand
            if isinstance(node.op, ast.USub):
                return neg(operand)
        elif isinstance(node, ast.BinOp):
            left = self.visit(node.left)
            right = self.visit(node.right)
            if isinstance(node.op, ast.Pow):
                if not isinstance(right, Const):
                    segment = ast.unparse(node)
                    raise self.error(f"exponent depending on t ('{segment}'; constant exponents only)")
                return self.fold(node, pow_, left, right.value)
            build = _BINOPS.get(type(node.op))
            if build is not None:
                return self.fold(node, build, left, right)
        elif isinstance(node, ast.Call):
            return self.visit_call(node)
        raise self.error(self.describe(node))

    def visit_call(self, node: ast.Call) -> _Node:
        if not isinstance(node.func, ast.Name):
            raise self.error(f"unsupported call of '{ast.unparse(node.func)}'")
        fname = node.func.id
        if fname not in self.functions:
            if fname in ("t", "pi"):
                raise self.error(f"'{fname}' is not a function")
            raise self.error(f"unknown function '{fname}'")
        if node.keywords:
            raise self.error(f"unsupported keyword argument '{ast.unparse(node.keywords[0])}' to '{fname}'")
        if len(node.args) != 1:
            raise self.error(f"function '{fname}' takes exactly one argument, got {len(node.args)}")
        arg = self.visit(node.args[0])
        return self.fold(node, func, fname, arg)


# ---------------------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Expression:
    """A validated expression in time ``t``; call it with a float or a numpy array.

    ``Expression(text)`` parses ``text`` (raising :class:`ExpressionError` when it is refused); prefer
    :func:`parse_expression`, which names the config key in its error messages, at parsing and at evaluation
    (``name``).  Equality and hashing use ``text`` only.
    """

    text: str
    _node: _Node | None = field(default=None, repr=False, compare=False)
    name: str = field(default="expression", repr=False, compare=False)  #: the config key, for error messages

    def __post_init__(self) -> None:
        if self._node is None:
            node = _Compiler(self.text, "expression", _INTERNAL_FUNCTIONS).compile()
            object.__setattr__(self, "_node", node)

    def __reduce__(self) -> tuple:
        """Pickled and copied as its text, tree and name; the scalar function (closures, which do not pickle) is
        made again at the first call."""
        return (Expression, (self.text, self._node, self.name))

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """Evaluate at ``t``: a float for scalar ``t``, else an array of ``t``'s shape.

        Scalar evaluation uses :mod:`math` and raises :class:`ExpressionError` on a domain error (e.g.
        ``sqrt`` of a negative number, division by zero); array evaluation follows numpy (nan/inf and a
        ``RuntimeWarning``).
        """
        if isinstance(t, float | int):
            try:
                return self.scalar_function()(float(t))
            except (ArithmeticError, ValueError) as exc:
                raise ExpressionError(f"{self.name}: cannot evaluate '{self.text}' at t={t!r}: {exc}") from None
        arr = np.asarray(t, dtype=float)
        if arr.ndim == 0:
            return self(float(arr))
        out = self._node.evaluate_array(arr)
        if out is arr:
            return arr.copy()
        if np.ndim(out) == 0:
            return np.full(arr.shape, out, dtype=float)
        return out

    def scalar_function(self) -> Callable[[float], float]:
        """The expression as a plain function of a float ``t``: ``self(t)`` without its checks, so a domain error
        is math's own (``ValueError``, ``ZeroDivisionError``), not an ``ExpressionError``. Made once."""
        scalar = self.__dict__.get("_scalar")
        if scalar is None:
            scalar = self._node.scalar()
            object.__setattr__(self, "_scalar", scalar)
        return scalar

    def derivative(self) -> Expression:
        """Return the exact derivative d/dt as a new :class:`Expression` (with a readable ``text``)."""
        try:
            node = self._node.diff()
        except RecursionError:
            raise ExpressionError(f"expression '{self.text}' is nested too deeply to differentiate") from None
        except (ArithmeticError, ValueError) as exc:
            raise ExpressionError(f"cannot differentiate '{self.text}': {exc}") from None
        return Expression(node.render()[0], node, f"d/dt of {self.name}")


def scalar_values(
    exprs: Sequence[Expression], functions: Sequence[Callable[[float], float]], t: float, scale: float = 1.0
) -> list[float]:
    """``[e(t) * scale for e in exprs]`` through their ``scalar_function()`` (``functions``, made once by the
    caller: a call skips ``Expression.__call__``'s checks); a domain error is raised as the expression's
    ``ExpressionError``, by evaluating them again."""
    try:
        return [f(t) * scale for f in functions]
    except (ArithmeticError, ValueError):
        return [e(t) * scale for e in exprs]


def degrees_to_radians(expr: Expression) -> Expression:
    """``expr``, a quantity in degrees (deg, deg/s or deg/s^2), converted to radians in its own tree: the tree
    ``parse_expression`` makes of ``(text)*pi/180``, so it evaluates as (e(t) * pi) / 180, with that text and
    ``expr``'s name. Parse ``expr`` from the user's text first: an error then quotes that text, never this one
    (an :class:`ExpressionError` here too, when a constant overflows in the conversion)."""
    try:
        node = div(mul(expr._node, Const(math.pi)), Const(180.0))
    except RecursionError:
        raise ExpressionError(f"{expr.name}: expression '{expr.text}' is nested too deeply") from None
    except (ArithmeticError, ValueError) as exc:
        raise ExpressionError(f"{expr.name}: cannot convert '{expr.text}' from degrees to radians ({exc})") from None
    return Expression(f"({expr.text})*pi/180", node, expr.name)


def parse_expression(text: str, name: str = "expression") -> Expression:
    """Parse and validate ``text`` as an expression in ``t``.

    ``name`` (e.g. the config key ``"scenario.reference_deg[0]"``) prefixes error messages.  A plain int or
    float (as YAML gives for ``5``) is accepted as a constant.  Raises :class:`ExpressionError`.
    """
    if isinstance(text, int | float) and not isinstance(text, bool):
        text = repr(text)
    if not isinstance(text, str):
        raise ExpressionError(f"{name}: expected an expression string, got {type(text).__name__} {text!r}")
    node = _Compiler(text, name, _FUNCTIONS).compile()
    return Expression(text, node, name)
