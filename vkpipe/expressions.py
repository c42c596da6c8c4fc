"""Safe arithmetic expressions of the frame number, for animated scenes.

``"0.1 * frame"``, ``"4 * sin(t)"``, ``"30 + 10 * cos(2 * pi * t)"``: parsed
with ``ast`` and evaluated by walking the tree, so only numbers, the names
below, + − × / // % **, unary ±, and the listed functions exist. Never
``eval``: a scene file is data, and data must not run code.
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
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.FloorDiv: lambda a, b: a // b, ast.Mod: lambda a, b: a % b,
           ast.Pow: lambda a, b: a ** b}
_UNARY = {ast.UAdd: lambda a: +a, ast.USub: lambda a: -a}
MAX_LENGTH = 500


class ExpressionError(ValueError):
    """A malformed or unsafe expression; the message says what is wrong."""


@lru_cache(maxsize=1024)
def parse(text: str) -> ast.expr:
    """The checked syntax tree of ``text`` (cached: animations re-evaluate every frame)."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except SyntaxError:
        raise ExpressionError(f"is not an arithmetic expression: {text!r}") from None
    for node in ast.walk(tree):
        _check(node)
    return tree


def _check(node: ast.AST) -> None:
    if isinstance(node, (ast.BinOp, ast.UnaryOp)):
        if type(getattr(node, "op")) not in (*_BINARY, *_UNARY):
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
    elif isinstance(node, ast.Call):
        if not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS) or node.keywords:
            name = node.func.id if isinstance(node.func, ast.Name) else "this call"
            raise ExpressionError(f"unknown function {name!r} (known: {', '.join(sorted(FUNCTIONS))})")
    elif isinstance(node, ast.Name):
        if node.id not in VARIABLES and node.id not in CONSTANTS and node.id not in FUNCTIONS:
            raise ExpressionError(f"unknown name {node.id!r} (use {', '.join(VARIABLES)}, "
                                  f"{', '.join(CONSTANTS)})")
    elif isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"only numbers are allowed, got {node.value!r}")
    elif not isinstance(node, (ast.operator, ast.unaryop, ast.expr_context, ast.Load)):
        raise ExpressionError(f"{type(node).__name__} is not allowed in an expression")


def evaluate(text: str, variables: Mapping[str, float]) -> float:
    """The value of ``text`` with ``frame`` and ``t`` bound from ``variables``."""
    tree = parse(text)
    try:
        value = float(_evaluate(tree, variables))
    except (ArithmeticError, ValueError, TypeError) as error:
        raise ExpressionError(f"cannot be evaluated at frame {variables.get('frame', 0):g}: {error}") from None
    if not math.isfinite(value):
        raise ExpressionError(f"is not finite at frame {variables.get('frame', 0):g}")
    return value


def _evaluate(node: ast.expr, variables: Mapping[str, float]) -> float:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name):
        if node.id in VARIABLES:
            return variables[node.id]
        return CONSTANTS[node.id]
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_evaluate(node.operand, variables))
    if isinstance(node, ast.BinOp):
        left, right = _evaluate(node.left, variables), _evaluate(node.right, variables)
        if isinstance(node.op, ast.Pow) and abs(right) > 1000:
            raise ValueError("exponent too large")
        return _BINARY[type(node.op)](left, right)
    if isinstance(node, ast.Call):
        return FUNCTIONS[node.func.id](*(_evaluate(a, variables) for a in node.args))
    raise ExpressionError(f"{type(node).__name__} is not allowed")  # unreachable after parse()
