"""Safe arithmetic expressions of the frame number, for animated scenes.

``"0.1 * frame"``, ``"4 * sin(t)"``, ``"30 + 10 * cos(2 * pi * t)"``: parsed
with ``ast``, checked, and compiled into nested closures (one per node of the
checked tree), so only numbers, the names below, + − × / // % **, unary ±, and
the listed functions exist. Never ``eval``: a scene file is data, and data must
not run code.

The work is bounded whatever the text: at most MAX_LENGTH characters and
MAX_DEPTH levels of nesting, every value a float (so ``9 ** 999 ** 999`` is an
overflow at once, not a billion-digit integer), exponents of at most
MAX_EXPONENT, and every intermediate value must stay finite.
"""
from __future__ import annotations

import ast
import math
from functools import lru_cache
from typing import Callable, Mapping

FUNCTIONS: dict[str, Callable[..., float]] = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
    "atan": math.atan, "atan2": math.atan2, "sqrt": math.sqrt, "exp": math.exp, "log": math.log,
    "abs": abs, "min": min, "max": max, "floor": math.floor, "ceil": math.ceil,
    "radians": math.radians, "degrees": math.degrees,
}
CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau}
VARIABLES = ("frame", "t")
MAX_LENGTH = 500
MAX_DEPTH = 100              # levels of the syntax tree: the evaluator recurses once per level
MAX_EXPONENT = 1000          # |b| in a ** b
MAX_INTEGER = 2 ** 53        # integer literals beyond this have no exact float


def _power(a: float, b: float) -> float:
    if abs(b) > MAX_EXPONENT:
        raise ValueError(f"exponent {b:g} is too large (at most {MAX_EXPONENT})")
    # math.pow raises on overflow and on a negative base with a fractional exponent,
    # where ** would return inf or a complex number.
    return math.pow(a, b)


_BINARY: dict[type, Callable[[float, float], float]] = {
    ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b, ast.FloorDiv: lambda a, b: a // b, ast.Mod: lambda a, b: a % b,
    ast.Pow: _power,
}
_UNARY: dict[type, Callable[[float], float]] = {ast.UAdd: lambda a: +a, ast.USub: lambda a: -a}


class ExpressionError(ValueError):
    """A malformed or unsafe expression; the message says what is wrong."""


def syntax_tree(text: str) -> ast.expr:
    """The unchecked syntax tree of ``text``, within MAX_LENGTH (also the formula evaluator's
    first step: vkpipe.formulas)."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters")
    try:
        return ast.parse(text.strip(), mode="eval").body
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        # ValueError: a NUL character; MemoryError / RecursionError: the parser's own nesting limits.
        raise ExpressionError(f"is not an arithmetic expression: {text!r}") from None


@lru_cache(maxsize=1024)
def parse(text: str) -> ast.expr:
    """The checked syntax tree of ``text`` (cached: animations re-evaluate every frame)."""
    tree = syntax_tree(text)
    _check(tree, 0)
    return tree


def _check(node: ast.AST, depth: int) -> None:
    if depth > MAX_DEPTH:
        raise ExpressionError(f"is nested more than {MAX_DEPTH} levels deep")
    if isinstance(node, ast.BinOp):
        if type(node.op) not in _BINARY:
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        _check(node.left, depth + 1)
        _check(node.right, depth + 1)
    elif isinstance(node, ast.UnaryOp):
        if type(node.op) not in _UNARY:
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        _check(node.operand, depth + 1)
    elif isinstance(node, ast.Call):
        if not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS) or node.keywords:
            name = node.func.id if isinstance(node.func, ast.Name) else "this call"
            raise ExpressionError(f"unknown function {name!r} (known: {', '.join(sorted(FUNCTIONS))})")
        for argument in node.args:
            _check(argument, depth + 1)
    elif isinstance(node, ast.Name):
        if node.id in FUNCTIONS:
            raise ExpressionError(f"{node.id!r} is a function: call it, as in {node.id}(x)")
        if node.id not in VARIABLES and node.id not in CONSTANTS:
            raise ExpressionError(f"unknown name {node.id!r} (use {', '.join(VARIABLES)}, "
                                  f"{', '.join(CONSTANTS)})")
    elif isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ExpressionError(f"only numbers are allowed, got {value!r}")
        if isinstance(value, int) and abs(value) > MAX_INTEGER:
            raise ExpressionError("integer literal too large (at most 2**53; write it as a float, e.g. 1e20)")
        if isinstance(value, float) and not math.isfinite(value):
            raise ExpressionError("number literal is not finite")
    else:
        raise ExpressionError(f"{type(node).__name__} is not allowed in an expression")


Compiled = Callable[[Mapping[str, float]], float]


@lru_cache(maxsize=1024)
def compile_expression(text: str) -> Compiled:
    """``text`` checked and compiled: a function of the variables, for ``evaluate_compiled``
    (an animation compiles each expression once and evaluates it at every frame)."""
    return _compiled(parse(text))


def evaluate(text: str, variables: Mapping[str, float]) -> float:
    """The value of ``text`` with ``frame`` and ``t`` bound from ``variables``."""
    return evaluate_compiled(compile_expression(text), variables)


def evaluate_compiled(expression: Compiled, variables: Mapping[str, float]) -> float:
    """The value of an expression from ``compile_expression`` with ``frame`` and ``t``
    bound from ``variables``."""
    try:
        value = expression(variables)
    except (ArithmeticError, ValueError, TypeError) as error:
        # Python's own words for these are "math range error" and "float division by zero".
        reason = ("a value overflows" if isinstance(error, OverflowError) and "finite" not in str(error)
                  else "division by zero" if isinstance(error, ZeroDivisionError) else str(error))
        raise ExpressionError(f"cannot be evaluated at frame {variables.get('frame', 0):g}: {reason}") from None
    return value


def _finite(value: float) -> float:
    # Checked after every step: min(inf, 1) or a NaN compared away must not hide an overflow.
    if not math.isfinite(value):
        raise OverflowError("a value is not finite (overflow or undefined)")
    return value


def _compiled(node: ast.expr) -> Compiled:
    """The closure that computes ``node`` of a checked tree: the tree is walked once here,
    not at every evaluation. Each step is checked as it is computed, in the same order."""
    if isinstance(node, ast.Constant):
        constant = float(node.value)
        return lambda variables: constant
    if isinstance(node, ast.Name):
        name = node.id
        if name in VARIABLES:
            return lambda variables: _finite(float(variables[name]))
        constant = CONSTANTS[name]
        return lambda variables: constant
    if isinstance(node, ast.UnaryOp):
        unary, operand = _UNARY[type(node.op)], _compiled(node.operand)
        return lambda variables: unary(operand(variables))
    if isinstance(node, ast.BinOp):
        binary, left, right = _BINARY[type(node.op)], _compiled(node.left), _compiled(node.right)
        return lambda variables: _finite(float(binary(left(variables), right(variables))))
    if isinstance(node, ast.Call):
        function = FUNCTIONS[node.func.id]  # type: ignore[attr-defined]
        arguments = tuple(_compiled(a) for a in node.args)
        return lambda variables: _finite(float(function(*[a(variables) for a in arguments])))
    raise ExpressionError(f"{type(node).__name__} is not allowed")  # unreachable after parse()
