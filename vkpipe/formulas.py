"""Formula expressions of named variables, vectorized over numpy arrays, with exact derivatives.

The building block of formula surfaces: ``r = [x, y, z]``, three expressions of ``u``, ``v``,
an object's named constants and ``frame`` / ``t``. ``compile_formula(text, variables)`` checks
one expression and compiles it; ``Formula.evaluate(values, order)`` computes it over whole
arrays (numpy broadcasting, float64, no Python loop over elements).

**Grammar.** That of ``vkpipe.expressions``, whose parser checks are reused as they are:
numbers, + − × / // % **, unary ±, the functions of ``expressions.FUNCTIONS`` (sin cos tan
asin acos atan atan2 sqrt exp log abs min max floor ceil radians degrees), the constants pi,
e, tau, and here the given variable names instead of only ``frame`` / ``t``. Any other name is
refused with a did-you-mean hint; texts over ``MAX_LENGTH`` characters or ``MAX_DEPTH``
levels are refused, as are calls with the wrong number of arguments. A variable may not be
named like a function, a constant or a Python keyword. The work of one evaluation is one numpy
operation per node of the checked tree (a few per node for derivatives).

**Values.** Plain IEEE float64 arithmetic: an overflow, a division by zero or a function
outside its domain gives inf or NaN in that element, not an exception, so that a grid is
evaluated in one pass. The caller must check: ``first_non_finite`` says where (the u, v).

**Derivatives.** Forward-mode automatic differentiation of second order with respect to two
chosen variables (``wrt``, default u and v): every node of the tree carries the arrays
(f, f_u, f_v, f_uu, f_uv, f_vv), combined by the exact chain, product and quotient rules.
Nothing is approximated: the derivatives are those of the expression, rounded like any
float64 computation; no finite differences. Subexpressions that do not depend on u or v
carry no derivative arrays at all, and a derivative that is zero by construction (∂/∂v of
an expression of u only) stays an exact 0 with no array: a zero factor then gives 0 even
against an infinite one.

- ``a ** c`` with c independent of u, v: c a^(c−1) a', c(c−1) a^(c−2) a'² + c a^(c−1) a''
  (a term whose coefficient is zero is zero, so u ** 2 at u = 0 is exact). With an exponent
  that depends on u or v: with g = b ln a, a^b g' and a^b (g'' + g'²), defined only where
  the base is positive (elsewhere NaN, like the derivative in the exponent itself).
- abs, min, max, floor, ceil, // and % are differentiated almost everywhere: abs(a) has the
  derivatives sign(a)·a (0 at a = 0), min/max those of the selected argument (the first on a
  tie), floor, ceil and // have zero derivatives, and a % b those of a − floor(a / b)·b with
  floor(a / b) held constant. At the kinks themselves the one-sided value is given.
- ``log(a, base)`` is ln a / ln base.
"""
from __future__ import annotations

import ast
import difflib
import keyword
from functools import lru_cache
from typing import Callable, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .expressions import (CONSTANTS, FUNCTIONS, MAX_DEPTH, MAX_LENGTH, VARIABLES,  # noqa: F401
                          ExpressionError, _check, syntax_tree)

__all__ = ["Formula", "Derivatives", "compile_formula", "first_non_finite", "ExpressionError",
           "MAX_LENGTH", "MAX_DEPTH"]

ARITY = {"atan2": (2, 2), "min": (2, None), "max": (2, None), "log": (1, 2)}  # others: (1, 1)


class Derivatives(NamedTuple):
    """A formula's value and its partial derivatives with respect to the two ``wrt`` variables
    (named u and v here). Second derivatives are None when evaluated with order 1."""
    value: np.ndarray
    u: np.ndarray
    v: np.ndarray
    uu: Optional[np.ndarray] = None
    uv: Optional[np.ndarray] = None
    vv: Optional[np.ndarray] = None


# A node compiled for one order: (function of the environment, depends on u or v). A node that
# does not depend returns its value; one that does returns its jet, a tuple of 3 (order 1:
# f, f_u, f_v) or 6 (order 2: ..., f_uu, f_uv, f_vv) arrays.
Node = Tuple[Callable[[Mapping[str, np.ndarray]], object], bool]


def _lift(x, n: int) -> tuple:
    """A jet from a jet or from a value that does not depend on u, v."""
    return x if isinstance(x, tuple) else (x,) + (0.0,) * (n - 1)


# Derivative terms that are zero by construction (a variable's seed, the derivatives of what
# does not depend on u or v) are the Python float 0.0, and stay so through these three: so
# with u a row and v a column, a derivative that is zero costs nothing, and one of u only
# stays a row. A zero factor gives 0 even against inf, as the derivative is exactly 0 there.
def _zero(x) -> bool:
    return type(x) is float and x == 0.0


def _times(x, y):
    return 0.0 if _zero(x) or _zero(y) else x * y


def _plus(x, y):
    return y if _zero(x) else x if _zero(y) else x + y


def _minus(x, y):
    return x if _zero(y) else -y if _zero(x) else x - y


def _over(x, y):
    return 0.0 if _zero(x) else x / y


def _chain(a: tuple, f, g1, g2) -> tuple:
    """The jet of g(a) from g(a) = f, g'(a) = g1 and g''(a) = g2 (g2 unused at order 1)."""
    if len(a) == 3:
        return f, _times(g1, a[1]), _times(g1, a[2])
    _, au, av, auu, auv, avv = a
    return (f, _times(g1, au), _times(g1, av), _plus(_times(_times(g2, au), au), _times(g1, auu)),
            _plus(_times(_times(g2, au), av), _times(g1, auv)), _plus(_times(_times(g2, av), av), _times(g1, avv)))


def _add(a: tuple, b: tuple, sign: float) -> tuple:
    combine = _plus if sign > 0 else _minus
    return (a[0] + sign * b[0],) + tuple(combine(x, y) for x, y in zip(a[1:], b[1:]))


def _mul(a: tuple, b: tuple) -> tuple:
    f = a[0] * b[0]
    first = (f, _plus(_times(a[1], b[0]), _times(a[0], b[1])), _plus(_times(a[2], b[0]), _times(a[0], b[2])))
    if len(a) == 3:
        return first
    return first + (_plus(_plus(_times(a[3], b[0]), _times(_times(2.0, a[1]), b[1])), _times(a[0], b[3])),
                    _plus(_plus(_plus(_times(a[4], b[0]), _times(a[1], b[2])), _times(a[2], b[1])),
                          _times(a[0], b[4])),
                    _plus(_plus(_times(a[5], b[0]), _times(_times(2.0, a[2]), b[2])), _times(a[0], b[5])))


def _div(a: tuple, b: tuple) -> tuple:
    # f b = a, differentiated once and twice.
    f = a[0] / b[0]
    fu, fv = _over(_minus(a[1], _times(f, b[1])), b[0]), _over(_minus(a[2], _times(f, b[2])), b[0])
    if len(a) == 3:
        return f, fu, fv
    return (f, fu, fv, _over(_minus(_minus(a[3], _times(_times(2.0, fu), b[1])), _times(f, b[3])), b[0]),
            _over(_minus(_minus(_minus(a[4], _times(fu, b[2])), _times(fv, b[1])), _times(f, b[4])), b[0]),
            _over(_minus(_minus(a[5], _times(_times(2.0, fv), b[2])), _times(f, b[5])), b[0]))


def _exp_of(f, g: tuple) -> tuple:
    """The jet of F with F = f = exp(g) (value given, for accuracy): F' = F g', F'' = F (g'' + g' g')."""
    if len(g) == 3:
        return f, _times(f, g[1]), _times(f, g[2])
    return (f, _times(f, g[1]), _times(f, g[2]), _times(f, _plus(g[3], _times(g[1], g[1]))),
            _times(f, _plus(g[4], _times(g[1], g[2]))), _times(f, _plus(g[5], _times(g[2], g[2]))))


def _scaled(coefficient, power):
    """coefficient × power, exactly 0 where the coefficient is 0 (even if power is inf)."""
    if _zero(coefficient):
        return 0.0
    return np.where(np.equal(coefficient, 0), 0.0, coefficient * power)


def _power(a, b, n: int) -> tuple:
    f = np.power(a[0] if isinstance(a, tuple) else a, b[0] if isinstance(b, tuple) else b)
    if not isinstance(b, tuple):                                   # a ** c
        g1 = _scaled(b, np.power(a[0], b - 1))
        g2 = _scaled(b * (b - 1), np.power(a[0], b - 2)) if n == 6 else None
        return _chain(a, f, g1, g2)
    log_a = _unary("log", _lift(a, n)) if isinstance(a, tuple) else np.log(a)
    return _exp_of(f, _mul(b, _lift(log_a, n)) if isinstance(log_a, tuple) else
                   tuple(_times(x, log_a) for x in b))


def _unary(name: str, a: tuple) -> tuple:
    x = a[0]
    if name == "sin":
        s, c = np.sin(x), np.cos(x)
        return _chain(a, s, c, -s)
    if name == "cos":
        s, c = np.sin(x), np.cos(x)
        return _chain(a, c, -s, -c)
    if name == "tan":
        f = np.tan(x)
        g1 = 1 + f * f
        return _chain(a, f, g1, 2 * f * g1)
    if name in ("asin", "acos"):
        w = 1 - x * x
        g1 = 1 / np.sqrt(w)
        sign = 1.0 if name == "asin" else -1.0
        return _chain(a, np.arcsin(x) if name == "asin" else np.arccos(x), sign * g1, sign * x * g1 / w)
    if name == "atan":
        w = 1 / (1 + x * x)
        return _chain(a, np.arctan(x), w, -2 * x * w * w)
    if name == "sqrt":
        f = np.sqrt(x)
        g1 = 0.5 / f
        return _chain(a, f, g1, -0.5 * g1 / x)
    if name == "exp":
        f = np.exp(x)
        return _chain(a, f, f, f)
    if name == "log":
        g1 = 1 / x
        return _chain(a, np.log(x), g1, -g1 * g1)
    if name == "abs":
        s = np.sign(x)
        return (s * x,) + tuple(_times(s, d) for d in a[1:])
    if name in ("floor", "ceil"):
        return ((np.floor if name == "floor" else np.ceil)(x),) + (0.0,) * (len(a) - 1)
    if name in ("radians", "degrees"):
        k = np.pi / 180 if name == "radians" else 180 / np.pi
        return (k * x,) + tuple(_times(k, d) for d in a[1:])
    raise AssertionError(name)  # unreachable: arity and names are checked at compile time


def _atan2(y: tuple, x: tuple) -> tuple:
    # f_i = N_i / r2 with N_i = x y_i − y x_i, r2 = x² + y².
    r2 = x[0] * x[0] + y[0] * y[0]
    f = np.arctan2(y[0], x[0])
    nu, nv = _minus(_times(x[0], y[1]), _times(y[0], x[1])), _minus(_times(x[0], y[2]), _times(y[0], x[2]))
    fu, fv = _over(nu, r2), _over(nv, r2)
    if len(y) == 3:
        return f, fu, fv
    r2u = _times(2.0, _plus(_times(x[0], x[1]), _times(y[0], y[1])))
    r2v = _times(2.0, _plus(_times(x[0], x[2]), _times(y[0], y[2])))
    nuu = _minus(_times(x[0], y[3]), _times(y[0], x[3]))
    nuv = _minus(_minus(_plus(_times(x[2], y[1]), _times(x[0], y[4])), _times(y[2], x[1])), _times(y[0], x[4]))
    nvv = _minus(_times(x[0], y[5]), _times(y[0], x[5]))
    return (f, fu, fv, _over(_minus(nuu, _times(fu, r2u)), r2), _over(_minus(nuv, _times(fu, r2v)), r2),
            _over(_minus(nvv, _times(fv, r2v)), r2))


def _select(values: list, n: int, pick) -> object:
    """min / max: the jet of the selected argument, elementwise (the first on a tie)."""
    result = values[0]
    for other in values[1:]:
        if not isinstance(result, tuple) and not isinstance(other, tuple):
            result = pick(result, other)
            continue
        r, o = _lift(result, n), _lift(other, n)
        value = pick(r[0], o[0])                  # NaN-propagating, as the value must be
        keep = np.equal(value, r[0])
        result = (value,) + tuple(0.0 if _zero(x) and _zero(y) else np.where(keep, x, y)
                                  for x, y in zip(r[1:], o[1:]))
    return result


_VALUE_BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide,
                 ast.FloorDiv: np.floor_divide, ast.Mod: np.mod, ast.Pow: np.power}
_VALUE_UNARY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
                "atan": np.arctan, "sqrt": np.sqrt, "exp": np.exp, "log": np.log, "abs": np.abs,
                "floor": np.floor, "ceil": np.ceil, "radians": np.radians, "degrees": np.degrees}


def _binary_jet(op: type, a, b, n: int) -> tuple:
    if op is ast.Pow:
        return _power(a, b, n)
    if op is ast.FloorDiv:
        return (np.floor_divide(_lift(a, n)[0], _lift(b, n)[0]),) + (0.0,) * (n - 1)
    a, b = _lift(a, n), _lift(b, n)
    if op is ast.Add or op is ast.Sub:
        return _add(a, b, 1.0 if op is ast.Add else -1.0)
    if op is ast.Mult:
        return _mul(a, b)
    if op is ast.Div:
        return _div(a, b)
    q = np.floor(a[0] / b[0])                      # ast.Mod: a − floor(a / b) b
    return (np.mod(a[0], b[0]),) + tuple(_minus(x, _times(q, y)) for x, y in zip(a[1:], b[1:]))


def _compile_node(node: ast.expr, n: int, wrt: Tuple[str, str]) -> Node:
    """The closure computing ``node`` (of a checked tree) with jets of n components (n = 1:
    values only)."""
    if isinstance(node, ast.Constant):
        constant = float(node.value)
        return (lambda env: constant), False
    if isinstance(node, ast.Name):
        name = node.id
        if name in CONSTANTS:
            constant = CONSTANTS[name]
            return (lambda env: constant), False
        if n == 1 or name not in wrt:
            return (lambda env: env[name]), False
        seed = ((0.0, 1.0, 0.0) if name == wrt[0] else (0.0, 0.0, 1.0)) + (0.0,) * (n - 3)
        return (lambda env: (env[name],) + seed[1:]), True
    if isinstance(node, ast.UnaryOp):
        (operand, depends), sign = _compile_node(node.operand, n, wrt), type(node.op) is ast.USub
        if not sign:
            return operand, depends
        if depends:
            return (lambda env: tuple(0.0 if _zero(x) else -x for x in operand(env))), True
        return (lambda env: -operand(env)), False
    if isinstance(node, ast.BinOp):
        return _compile_binop(type(node.op), _compile_node(node.left, n, wrt),
                              _compile_node(node.right, n, wrt), n)
    if isinstance(node, ast.Call):
        name = node.func.id  # type: ignore[attr-defined]
        compiled = [_compile_node(argument, n, wrt) for argument in node.args]
        arguments = [c for c, _ in compiled]
        depends = any(d for _, d in compiled)
        if name == "log" and len(arguments) == 2:            # log(a, base) = ln a / ln base
            logs = [_compile_call("log", [a], d, n) for a, d in compiled]
            return _compile_binop(ast.Div, logs[0], logs[1], n)
        return _compile_call(name, arguments, depends, n)
    raise ExpressionError(f"{type(node).__name__} is not allowed")  # unreachable after the check


def _compile_binop(op: type, left: Node, right: Node, n: int) -> Node:
    (lf, dl), (rf, dr) = left, right
    if not (dl or dr):
        value = _VALUE_BINARY[op]
        return (lambda env: value(lf(env), rf(env))), False
    return (lambda env: _binary_jet(op, lf(env), rf(env), n)), True


def _compile_call(name: str, arguments: list, depends: bool, n: int) -> Node:
    if name in ("min", "max"):
        pick = np.minimum if name == "min" else np.maximum
        return (lambda env: _select([a(env) for a in arguments], n, pick)), depends
    if name == "atan2":
        y, x = arguments
        if not depends:
            return (lambda env: np.arctan2(y(env), x(env))), False
        return (lambda env: _atan2(_lift(y(env), n), _lift(x(env), n))), True
    (argument,) = arguments
    if not depends:
        value = _VALUE_UNARY[name]
        return (lambda env: value(argument(env))), False
    return (lambda env: _unary(name, argument(env))), True


def _hint(name: str, candidates: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, candidates, n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def _checked_tree(text: str, variables: Tuple[str, ...]) -> ast.expr:
    """The syntax tree of ``text``, checked by ``expressions._check`` (operators, functions,
    literals, depth) and for names (``variables``, with hints) and the arity of calls."""
    tree, shadow = syntax_tree(text), syntax_tree(text)
    # expressions._check knows only frame and t as variables: in a copy of the tree, every
    # other plain name stands in as t, and the names are checked here, with hints.
    called = {id(n.func) for n in ast.walk(shadow) if isinstance(n, ast.Call)}
    for node in ast.walk(shadow):
        if isinstance(node, ast.Name) and id(node) not in called and node.id not in FUNCTIONS \
                and node.id not in CONSTANTS:
            node.id = VARIABLES[-1]
    _check(shadow, 0)
    known = list(variables) + list(CONSTANTS)
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            name = node.func.id  # type: ignore[attr-defined]
            low, high = ARITY.get(name, (1, 1))
            if len(node.args) < low or (high is not None and len(node.args) > high):
                wanted = f"{low}" if low == high else f"{low} to {high}" if high else f"at least {low}"
                raise ExpressionError(f"{name}() takes {wanted} argument{'s' * (wanted != '1')}, "
                                      f"got {len(node.args)}")
        elif isinstance(node, ast.Name) and node.id not in FUNCTIONS and node.id not in known:
            raise ExpressionError(f"unknown name {node.id!r} ({_hint(node.id, known)}"
                                  f"use {', '.join(known)})")
    return tree


class Formula:
    """A checked, compiled expression of ``variables``, differentiable in the two ``wrt``."""

    def __init__(self, text: str, variables: Tuple[str, ...], wrt: Tuple[str, str]):
        self.text, self.variables, self.wrt = text, variables, wrt
        tree = _checked_tree(text, variables)
        self.names = frozenset(n.id for n in ast.walk(tree)
                               if isinstance(n, ast.Name) and n.id in variables)
        self._compiled = {order: _compile_node(tree, (1, 3, 6)[order], wrt) for order in (0, 1, 2)}

    def __repr__(self) -> str:
        return f"Formula({self.text!r}, variables={self.variables!r}, wrt={self.wrt!r})"

    def evaluate(self, values: Mapping[str, "np.typing.ArrayLike"], order: int = 0, errors: str = "ignore",
                 broadcast: bool = True):
        """The formula over arrays: ``values`` binds the variables it uses (arrays that
        broadcast together, or numbers). Order 0: the value, an array; order 1: Derivatives
        with the first partial derivatives in the ``wrt`` variables; order 2: the second too.
        Every array has the broadcast shape of all given values of the formula's variables
        (so a constant formula fills the grid), float64; elements may be inf or NaN
        (see ``first_non_finite``). ``errors = "raise"`` raises FloatingPointError at the
        first operation that divides by zero, overflows or leaves its domain instead (to
        say why an element is not finite; an underflow to 0 is not an error).
        ``broadcast = False`` leaves each array in the shape its own computation gave (a
        part that depends on u only, with u a row, stays a row; a zero derivative is a 0-d
        array): they still broadcast together."""
        if order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, not {order!r}")
        env = {}
        for name in self.variables:
            if name not in values:
                if name in self.names:
                    raise ExpressionError(f"no value for {name!r} in {self.text!r}")
                continue
            try:
                env[name] = np.asarray(values[name], dtype=np.float64)
            except (TypeError, ValueError):
                raise ExpressionError(f"the value of {name!r} is not a real number or array") from None
        try:
            shape = np.broadcast_shapes(*(a.shape for a in env.values()))
        except ValueError:
            raise ExpressionError(f"the values of {', '.join(env)} do not broadcast together") from None
        function, depends = self._compiled[order]
        with np.errstate(all=errors, under="ignore"):       # an underflow is a fine 0
            result = function(env)
        parts = result if depends else _lift(result, (1, 3, 6)[order])
        if broadcast:
            arrays = [np.array(np.broadcast_to(p, shape), dtype=np.float64) for p in parts]
        else:
            arrays = [np.asarray(p, dtype=np.float64) for p in parts]
        return arrays[0] if order == 0 else Derivatives(*arrays)


@lru_cache(maxsize=1024)
def _compile_cached(text: str, variables: Tuple[str, ...], wrt: Tuple[str, str]) -> Formula:
    return Formula(text, variables, wrt)


def compile_formula(text: str, variables: Sequence[str], wrt: Sequence[str] = ("u", "v")) -> Formula:
    """``text``, an expression of ``variables`` (e.g. u, v, t, frame and an object's constants),
    checked and compiled (cached); its derivatives are taken with respect to the two ``wrt``."""
    variables, wrt = tuple(variables), tuple(wrt)
    for name in variables:
        if not (isinstance(name, str) and name.isidentifier()) or keyword.iskeyword(name):
            raise ExpressionError(f"{name!r} cannot name a variable: it is not a plain name")
        if name in FUNCTIONS or name in CONSTANTS:
            kind = "function" if name in FUNCTIONS else "constant"
            raise ExpressionError(f"{name!r} cannot name a variable: it is a built-in {kind}")
    if len(wrt) != 2 or wrt[0] == wrt[1] or any(w not in variables for w in wrt):
        raise ValueError(f"wrt must be two distinct names among the variables, not {wrt!r}")
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, not {type(text).__name__}")
    return _compile_cached(text, variables, wrt)


def first_non_finite(array: "np.typing.ArrayLike", u: "np.typing.ArrayLike",
                     v: "np.typing.ArrayLike") -> Optional[Tuple[float, float]]:
    """The (u, v) of the first element of ``array`` (in C order) that is NaN or infinite, or
    None if all are finite; ``u`` and ``v`` broadcast to its shape (a stack such as (3, M, N)
    against (M, N) grids works)."""
    array = np.asarray(array, dtype=np.float64)
    bad = ~np.isfinite(array)
    if not bad.any():
        return None
    index = np.unravel_index(int(np.argmax(bad)), array.shape)
    return (float(np.broadcast_to(np.asarray(u, dtype=np.float64), array.shape)[index]),
            float(np.broadcast_to(np.asarray(v, dtype=np.float64), array.shape)[index]))
