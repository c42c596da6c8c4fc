"""GLSL from formula expressions: r(u, v) with its exact first derivatives, for the device.

``kernel_source(texts, variables)`` turns the three expressions of a formula surface
(``r = [x, y, z]``, checked by vkpipe.formulas) into a compute shader that writes the
interleaved vertex buffer of an (M + 1) × (N + 1) grid, like shaders_glsl/flag.comp:
vertex k = j (M + 1) + i at (u, v) = (i / M, j / N), two vec4 per vertex (px py pz nx,
ny nz u v). The generated source depends only on the expressions and on the names of
the variables, never on their values: an object's constants, ``frame`` and ``t`` are
read from the kernel's uniform block (``values``, in the order of ``value_names``), so an
animated constant changes one uniform, not the shader.

**Derivatives.** Forward mode, first order, by the rules of vkpipe.formulas (the same
chain, product and quotient rules and the same conventions at kinks: ``abs`` has
sign(a)·a', ``min`` / ``max`` take the derivatives of the selected argument, the first
on a tie, ``floor``, ``ceil`` and ``//`` have none, ``a % b`` those of a − floor(a/b)·b
with the quotient held constant; ``a ** c`` with c independent of u, v is c·a^(c−1)·a',
exactly 0 where c = 0). Every node is one temporary; equal subtrees are computed once;
a subtree that does not depend on u or v carries no derivative at all.

**Values.** float32, as every shader computes; asin and acos by the two-argument atan
(more accurate on lavapipe than its own). ``a ** b`` follows numpy's ``power``: an
integer exponent written as a literal is expanded into multiplications (a negative base
is fine), otherwise a negative base gives the real power only for an integer exponent
(NaN else), and 0 ** 0 is 1 — GLSL's ``pow`` leaves those cases undefined.

**The normal** is normalize(orientation · r_u × r_v). A point is degenerate (a pole, an
apex, a pinch) where the sine of the angle between r_u and r_v is at most
``DEGENERATE_SINE`` or the shorter of them is at most ``DEGENERATE_RATIO`` times the
longer: numpy's float64 test (vkpipe/shapes/formula_geometry.py) looks at the angle
alone, but in float32 a derivative that is exactly zero comes out as rounding noise of
either sign (sin(π·v) at v = 1 is −8.7e-8 in float32), which would flip the normal.
There the normal is the limit normal along a grid line into the square, the first
directions numpy tries: toward the middle in v (a row that collapses), in u, then in
both. numpy takes that limit from the exact second derivatives; the kernel, which has
first derivatives only, takes the normals n(h) and n(2h) at points stepped h and 2h that
way and extrapolates 2 n(h) − n(2h) (Richardson: the error of n(h) is first order in h,
of the extrapolation second order), for the smallest of ``STEPS`` where both are
regular: with h = 1e-3, about 1e-6 from numpy's limit. Where no step is regular, the
normal is the point's own cross product if finite, else ±z (the orientation's sign),
never NaN.
"""
from __future__ import annotations

import ast
import math
import re
from functools import lru_cache
from typing import Dict, List, Optional, Sequence, Tuple

from .expressions import CONSTANTS, syntax_tree
from .formulas import compile_formula

LOCAL_SIZE = 64                  # local_size_x of the generated kernel (vkpipe/evaluation.py's)
DEGENERATE_SINE = 1e-5           # sin(angle(r_u, r_v)) at or below which a point is degenerate
DEGENERATE_RATIO = 1e-5          # |r_u| / |r_v| (or its inverse) at or below which likewise
STEPS = (1e-3, 1e-2, 0.1)        # parameter steps into the square for the limit normal
MAX_EXPANDED_POWER = 16          # a ** k with a literal integer |k| up to this: multiplications
FLOAT32_MAX = 3.4028234663852886e38

# A name or a literal (a negative one in parentheses): used as it is, without a temporary.
_ATOM = re.compile(r"^(?:[A-Za-z_][A-Za-z0-9_]*|[0-9.]+(?:e[-+]?[0-9]+)?|\(-[0-9.]+(?:e[-+]?[0-9]+)?\))$")
# A derivative that is exactly zero (the node does not depend on that variable) is None.
Jet = Tuple[str, Optional[str], Optional[str]]


class Unsupported(ValueError):
    """An expression the generated shader cannot compute as numpy would (e.g. a number that
    float32 cannot hold): the caller evaluates it on the host instead."""


def value_names(variables: Sequence[str], wrt: Sequence[str] = ("u", "v")) -> Tuple[str, ...]:
    """The variables read from the uniform block (all but ``wrt``), in block order."""
    return tuple(name for name in variables if name not in wrt)


def value_vectors(count: int) -> int:
    """The number of vec4 ``values`` in the block for ``count`` values (at least one)."""
    return max(1, -(-count // 4))


def _literal(value: float) -> str:
    value = float(value)
    if not (math.isfinite(value) and abs(value) <= FLOAT32_MAX):
        raise Unsupported(f"the number {value!r} does not fit a float32")
    text = repr(value)
    if "e" not in text and "." not in text:
        text += ".0"
    return f"({text})" if value < 0 else text


class _Emitter:
    """Emits one GLSL statement per node of the trees, in dependency order."""

    def __init__(self, variables: Sequence[str], wrt: Sequence[str]) -> None:
        self.wrt = tuple(wrt)
        names = value_names(variables, wrt)
        self.slots = {name: k for k, name in enumerate(names)}
        self.lines: List[str] = []
        self.reads: Dict[str, str] = {}           # variable -> its local
        self.memo: Dict[str, Jet] = {}               # subtree (ast.dump) -> its jet
        self.named: Dict[str, str] = {}              # expression -> its temporary
        self.count = 0

    def temporary(self, expression: str) -> str:
        if _ATOM.match(expression):
            return expression                      # a literal or a name: no temporary
        name = self.named.get(expression)
        if name is None:
            name = self.named[expression] = f"t{self.count}"
            self.count += 1
            self.lines.append(f"    float {name} = {expression};")
        return name

    def jet(self, value: str, du: Optional[str], dv: Optional[str]) -> Jet:
        value = self.temporary(value)
        return (value, None if du is None else self.temporary(du), None if dv is None else self.temporary(dv))

    def node(self, node: ast.expr) -> Jet:
        key = ast.dump(node)
        found = self.memo.get(key)
        if found is None:
            found = self.memo[key] = self._node(node)
        return found

    def _node(self, node: ast.expr) -> Jet:
        if isinstance(node, ast.Constant):
            return (_literal(node.value), None, None)
        if isinstance(node, ast.Name):
            name = node.id
            if name in CONSTANTS:
                return (_literal(CONSTANTS[name]), None, None)
            if name == self.wrt[0]:
                return ("u", "1.0", None)
            if name == self.wrt[1]:
                return ("v", None, "1.0")
            local = self.reads.get(name)
            if local is None:
                slot = self.slots[name]
                local = self.reads[name] = f"c{slot}"
                self.lines.append(f"    float {local} = formula.values[{slot >> 2}][{slot & 3}];")
            return (local, None, None)
        if isinstance(node, ast.UnaryOp):
            a = self.node(node.operand)
            if isinstance(node.op, ast.UAdd):
                return a
            return self.jet(f"-{a[0]}", _neg(a[1]), _neg(a[2]))
        if isinstance(node, ast.BinOp):
            return self._binary(type(node.op), node.left, node.right)
        if isinstance(node, ast.Call):
            return self._call(node.func.id, node.args)  # type: ignore[attr-defined]
        raise Unsupported(f"{type(node).__name__} is not allowed")   # unreachable after the check

    def _binary(self, op: type, left: ast.expr, right: ast.expr) -> Jet:
        if op is ast.Pow:
            return self._power(left, right)
        a, b = self.node(left), self.node(right)
        if op is ast.Add or op is ast.Sub:
            sign = "+" if op is ast.Add else "-"
            return self.jet(f"{a[0]} {sign} {b[0]}", _sum(a[1], b[1], sign), _sum(a[2], b[2], sign))
        if op is ast.Mult:
            return self.jet(f"{a[0]} * {b[0]}", _sum(_mul(a[1], b[0]), _mul(a[0], b[1]), "+"),
                            _sum(_mul(a[2], b[0]), _mul(a[0], b[2]), "+"))
        if op is ast.Div:
            f = self.temporary(f"{a[0]} / {b[0]}")
            # f b = a: f' = (a' - f b') / b.
            return self.jet(f, _div(_sum(a[1], _mul(f, b[1]), "-"), b[0]),
                            _div(_sum(a[2], _mul(f, b[2]), "-"), b[0]))
        if op is ast.FloorDiv:
            return self.jet(f"floor({a[0]} / {b[0]})", None, None)
        if op is ast.Mod:
            if b[1] is None and b[2] is None:
                return self.jet(f"mod({a[0]}, {b[0]})", a[1], a[2])
            q = self.temporary(f"floor({a[0]} / {b[0]})")
            return self.jet(f"{a[0]} - {q} * {b[0]}", _sum(a[1], _mul(q, b[1]), "-"),
                            _sum(a[2], _mul(q, b[2]), "-"))
        raise Unsupported(f"operator {op.__name__} is not allowed")

    def _power(self, left: ast.expr, right: ast.expr) -> Jet:
        a, b = self.node(left), self.node(right)
        if b[1] is None and b[2] is None:
            exponent = _number(right)
            if exponent is not None and float(exponent).is_integer() and abs(exponent) <= MAX_EXPANDED_POWER:
                k = int(exponent)
                f = self.temporary(_integer_power(a[0], k))
                if a[1] is None and a[2] is None:
                    return (f, None, None)
                g1 = self.temporary(f"{_literal(k)} * {_integer_power(a[0], k - 1)}") if k else None
                return self.jet(f, _mul(g1, a[1]), _mul(g1, a[2]))
            f = self.temporary(f"formula_pow({a[0]}, {b[0]})")
            if a[1] is None and a[2] is None:
                return (f, None, None)
            g1 = self.temporary(f"({b[0]} == 0.0 ? 0.0 : {b[0]} * formula_pow({a[0]}, {b[0]} - 1.0))")
            return self.jet(f, _mul(g1, a[1]), _mul(g1, a[2]))
        # a ** b = exp(b ln a): (a ** b)' = a ** b · (b' ln a + b a' / a).
        f = self.temporary(f"formula_pow({a[0]}, {b[0]})")
        log_a = self.temporary(f"log({a[0]})")
        g = []
        for da, db in ((a[1], b[1]), (a[2], b[2])):
            g.append(_mul(f, _sum(_mul(db, log_a), _div(_mul(b[0], da), a[0]), "+")))
        return self.jet(f, g[0], g[1])

    def _call(self, name: str, arguments: Sequence[ast.expr]) -> Jet:
        if name == "log" and len(arguments) == 2:          # log(a, base) = ln a / ln base
            return self._binary(ast.Div, _call("log", arguments[0]), _call("log", arguments[1]))
        jets = [self.node(argument) for argument in arguments]
        if name in ("min", "max"):
            result = jets[0]
            for other in jets[1:]:
                value = self.temporary(f"{name}({result[0]}, {other[0]})")
                keep = f"{value} == {result[0]}"
                result = self.jet(value, _select(keep, result[1], other[1]), _select(keep, result[2], other[2]))
            return result
        if name == "atan2":
            (y, yu, yv), (x, xu, xv) = jets
            f = self.temporary(f"formula_atan2({y}, {x})")
            if yu is yv is xu is xv is None:
                return (f, None, None)
            r2 = self.temporary(f"{x} * {x} + {y} * {y}")
            # f' = (x y' - y x') / (x² + y²)
            return self.jet(f, _div(_sum(_mul(x, yu), _mul(y, xu), "-"), r2),
                            _div(_sum(_mul(x, yv), _mul(y, xv), "-"), r2))
        (a,) = jets
        x = a[0]
        if name in ("floor", "ceil"):
            return self.jet(f"{name}({x})", None, None)
        if name in ("radians", "degrees"):
            k = _literal(math.pi / 180 if name == "radians" else 180 / math.pi)
            return self.jet(f"{k} * {x}", _mul(k, a[1]), _mul(k, a[2]))
        if name == "abs":
            s = self.temporary(f"sign({x})") if a[1] is not None or a[2] is not None else None
            return self.jet(f"abs({x})", _mul(s, a[1]), _mul(s, a[2]))
        w = ""
        if name in ("asin", "acos"):
            # By the two-argument atan: lavapipe's asin and acos are off by ~1e-4.
            w = self.temporary(f"sqrt((1.0 - {x}) * (1.0 + {x}))")
            f = self.temporary(f"atan({x}, {w})" if name == "asin" else f"atan({w}, {x})")
        else:
            f = self.temporary(f"{name}({x})")
        if a[1] is None and a[2] is None:
            return (f, None, None)
        g1 = self.temporary({
            "sin": f"cos({x})", "cos": f"-sin({x})", "tan": f"1.0 + {f} * {f}",
            "asin": f"1.0 / {w}", "acos": f"-1.0 / {w}",
            "atan": f"1.0 / (1.0 + {x} * {x})", "sqrt": f"0.5 / {f}", "exp": f, "log": f"1.0 / {x}",
        }[name])
        return self.jet(f, _mul(g1, a[1]), _mul(g1, a[2]))


def _number(node: ast.expr) -> Optional[float]:
    """The value of a literal number, signed or not (``2``, ``-2``, ``+0.5``), else None."""
    sign = 1.0
    while isinstance(node, ast.UnaryOp):
        sign = -sign if isinstance(node.op, ast.USub) else sign
        node = node.operand
    return sign * float(node.value) if isinstance(node, ast.Constant) else None


def _call(name: str, argument: ast.expr) -> ast.expr:
    return ast.Call(func=ast.Name(id=name, ctx=ast.Load()), args=[argument], keywords=[])


def _neg(d: Optional[str]) -> Optional[str]:
    return None if d is None else f"-({d})"


def _sum(a: Optional[str], b: Optional[str], sign: str) -> Optional[str]:
    if b is None:
        return a
    if a is None:
        return b if sign == "+" else f"-({b})"
    return f"{a} {sign} ({b})"


def _mul(a: Optional[str], b: Optional[str]) -> Optional[str]:
    if a is None or b is None:
        return None
    if a == "1.0":
        return b
    if b == "1.0":
        return a
    return f"({a}) * ({b})"


def _div(a: Optional[str], b: str) -> Optional[str]:
    return None if a is None else f"({a}) / {b}"


def _select(keep: str, a: Optional[str], b: Optional[str]) -> Optional[str]:
    if a is None and b is None:
        return None
    return f"({keep} ? {a or '0.0'} : {b or '0.0'})"


def _integer_power(x: str, k: int) -> str:
    if k == 0:
        return "1.0"
    product = " * ".join([x] * abs(k))
    return f"({product})" if k > 0 else f"(1.0 / ({product}))"


_HELPERS = """\
// numpy's power for the cases GLSL's pow leaves undefined: a negative base with an
// integer exponent, and a zero base.
float formula_pow(float a, float b) {
    if (b == 0.0) return 1.0;
    if (a == 0.0) return b > 0.0 ? 0.0 : uintBitsToFloat(0x7f800000u);
    float magnitude = pow(abs(a), b);
    if (a > 0.0) return magnitude;
    if (b != floor(b)) return uintBitsToFloat(0x7fc00000u);
    return mod(b, 2.0) == 0.0 ? magnitude : -magnitude;
}

// numpy's arctan2 at the origin (0), which GLSL's atan(y, x) leaves undefined.
float formula_atan2(float y, float x) {
    return (x == 0.0 && y == 0.0) ? 0.0 : atan(y, x);
}
"""

_KERNEL = """\
#version 450
// Generated by vkpipe/formula_glsl.py from a formula surface's expressions:
// {texts}
layout(local_size_x = {local_size}) in;

layout(std430, set = 0, binding = 0) writeonly buffer Vertices {{ vec4 vertices[]; }};   // two per vertex
layout(std140, set = 0, binding = 1) uniform Formula {{
    uvec4 grid;              // M, N, vertex count, 1 where the normal is flipped (orientation -1)
    vec4 values[{vectors}];        // {names}
}} formula;

{helpers}
// r(u, v) and its exact first derivatives.
void formula_jet(float u, float v, out vec3 r, out vec3 r_u, out vec3 r_v) {{
{body}
}}

// normalize(orientation r_u x r_v); false where r_u and r_v are (nearly) parallel, or one
// (nearly) vanishes beside the other: float32 rounding leaves such a vector where the
// exact one is zero, pointing either way.
bool unit_normal(vec3 r_u, vec3 r_v, out vec3 normal) {{
    float length_u = length(r_u), length_v = length(r_v);
    vec3 c = cross(r_u / length_u, r_v / length_v);
    float sine2 = dot(c, c);
    normal = (formula.grid.w != 0u ? -c : c) * inversesqrt(sine2);
    return sine2 > {sine2} && min(length_u, length_v) > {ratio} * max(length_u, length_v);
}}

// The limit normal at a degenerate (u, v): from the normals n(h), n(2h) at points stepped
// h and 2h into the square (toward the middle in v, in u, then in both), extrapolated
// to h = 0 as 2 n(h) - n(2h), for the smallest step where both are regular.
vec3 limit_normal(vec2 uv, vec3 plain) {{
    const float steps[{step_count}] = float[]({steps});
    vec2 inward = vec2(uv.x < 0.5 ? 1.0 : -1.0, uv.y < 0.5 ? 1.0 : -1.0);
    vec3 r, r_u, r_v, near, far;
    for (int i = 0; i < {step_count}; ++i) {{
        for (int d = 0; d < 3; ++d) {{
            vec2 step = steps[i] * (d == 0 ? vec2(0.0, inward.y) : d == 1 ? vec2(inward.x, 0.0) : inward);
            formula_jet(uv.x + step.x, uv.y + step.y, r, r_u, r_v);
            if (!unit_normal(r_u, r_v, near)) continue;
            formula_jet(uv.x + 2.0 * step.x, uv.y + 2.0 * step.y, r, r_u, r_v);
            if (unit_normal(r_u, r_v, far)) return normalize(2.0 * near - far);
        }}
    }}
    // Degenerate all around (or a parametrization far more stretched one way than the other).
    return all(equal(plain, plain)) ? plain : vec3(0.0, 0.0, formula.grid.w != 0u ? -1.0 : 1.0);
}}

void main() {{
    uint k = gl_GlobalInvocationID.x;
    if (k >= formula.grid.z) return;
    uint columns = formula.grid.x + 1u;
    vec2 uv = vec2(float(k % columns) / float(formula.grid.x), float(k / columns) / float(formula.grid.y));
    vec3 position, r_u, r_v, normal;
    formula_jet(uv.x, uv.y, position, r_u, r_v);
    if (!unit_normal(r_u, r_v, normal)) normal = limit_normal(uv, normal);
    vertices[2u * k] = vec4(position, normal.x);
    vertices[2u * k + 1u] = vec4(normal.yz, uv);
}}
"""


def jet_body(texts: Sequence[str], variables: Sequence[str], wrt: Sequence[str] = ("u", "v")) -> str:
    """The statements of ``formula_jet``: r, r_u, r_v of the three expressions."""
    emitter = _Emitter(variables, wrt)
    jets = [emitter.node(syntax_tree(text)) for text in texts]
    components = [", ".join(jet[i] or "0.0" for jet in jets) for i in range(3)]
    return "\n".join(emitter.lines + [f"    r = vec3({components[0]});", f"    r_u = vec3({components[1]});",
                                      f"    r_v = vec3({components[2]});"])


@lru_cache(maxsize=64)
def _kernel_source(texts: Tuple[str, ...], variables: Tuple[str, ...], wrt: Tuple[str, str],
                   steps: Tuple[float, ...]) -> str:
    for text in texts:
        compile_formula(text, variables, wrt)          # the grammar's checks (cached)
    names = value_names(variables, wrt)
    # The expressions go into a line comment: on one line each.
    shown = " | ".join(" ".join(text.split()) for text in texts)
    return _KERNEL.format(texts=shown, local_size=LOCAL_SIZE, vectors=value_vectors(len(names)),
                          names=", ".join(names) or "(none)", helpers=_HELPERS,
                          body=jet_body(texts, variables, wrt), sine2=_literal(DEGENERATE_SINE ** 2),
                          ratio=_literal(DEGENERATE_RATIO),
                          step_count=len(steps), steps=", ".join(_literal(h) for h in steps))


def kernel_source(texts: Sequence[str], variables: Sequence[str], wrt: Sequence[str] = ("u", "v"),
                  steps: Sequence[float] = STEPS) -> str:
    """The compute shader (GLSL 450) that writes the vertex buffer of the surface
    r = [texts[0], texts[1], texts[2]] over ``variables`` (u, v and the names read from the
    uniform block, see ``value_names``). Raises vkpipe.formulas.ExpressionError for a bad
    expression, Unsupported for one float32 cannot compute (the host then evaluates it)."""
    texts, variables, wrt = tuple(texts), tuple(variables), tuple(wrt)
    if len(texts) != 3:
        raise ValueError(f"a formula surface has three expressions, got {len(texts)}")
    if not steps or not all(0.0 < h < 0.25 for h in steps):
        raise ValueError(f"the limit normal's steps must lie in (0, 0.25), got {steps!r}")
    return _kernel_source(texts, variables, wrt, tuple(float(h) for h in steps))
