"""Your own surface: r(u, v) = [x, y, z], three expressions of u, v, named constants
and frame / t (``surface = "formula"``; docs/surfaces.md#formula-surfaces).

The expressions are compiled by vkpipe.formulas, which evaluates them over whole
arrays and differentiates them exactly (forward-mode automatic differentiation of
second order), so the normal and the ``auto`` rule's second derivatives are those of
the expressions, never finite differences. A shape is checked when it is made, on a
CHECK × CHECK grid: every value finite (else the u, v where one is not), the surface
not degenerate everywhere; a closed one takes the orientation that makes its normals
point outward (the sign of the volume it encloses).
"""
from __future__ import annotations

import keyword
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import SceneError
from ..expressions import CONSTANTS, FUNCTIONS
from ..formulas import ExpressionError, compile_formula, first_non_finite
from ..limits import MAX_MAGNITUDE
from . import formula_geometry as geometry
from .base import ParameterError, Surface, _uv

__all__ = ["FormulaSurface", "MAX_CONSTANTS", "CHECK"]

MAX_CONSTANTS = 64
CHECK = 129                     # the check grid: CHECK × CHECK points, edges included
COARSE = 8                      # the stride of its subgrid for the first test of degeneracy
_CHECK_U = np.linspace(0.0, 1.0, CHECK)[None, :]       # a row of u, a column of v
_CHECK_V = _CHECK_U.T.copy()
for _array in (_CHECK_U, _CHECK_V):
    _array.flags.writeable = False
_TIME = ("frame", "t")
_RESERVED = ("u", "v") + _TIME
# The auto rule's sampling (docs/surfaces.md#formula-surfaces): at least the built-ins'
# 129 × 65, and PER_WAVE samples per oscillation of the second derivatives found on a
# probe of PROBE points along each direction, at most MAX_SAMPLES.
PER_WAVE = 32
PROBE = 1025
MAX_SAMPLES = 4097


def _parts(error: Exception) -> tuple[str, str | None]:
    """An ExpressionError's text as (message, hint): "unknown name 'phi' (did you ...)"."""
    text = str(error)
    head, sep, tail = text.partition(" (")
    return (head, tail[:-1]) if sep and text.endswith(")") else (text, None)


def _expressions(r: Any) -> tuple[str, str, str]:
    if isinstance(r, str) or not isinstance(r, Sequence) or len(r) != 3:
        raise SceneError(f"must be a list of three expressions [x, y, z], got {_show(r)}", key_path="r",
                         hint='e.g. r = ["cos(tau * u)", "sin(tau * u)", "v"]')
    for i, text in enumerate(r):
        if not isinstance(text, str):
            raise SceneError(f"must be an expression (a string), got {_show(text)}", key_path=f"r[{i}]",
                             hint=f'write it in quotes: "{text}"' if isinstance(text, (int, float)) else None)
    return tuple(r)  # type: ignore[return-value]


def _constant_name(name: Any) -> None:
    path = f"constants.{name}"
    if not (isinstance(name, str) and name.isidentifier()) or keyword.iskeyword(name):
        raise SceneError("is not a name: a constant is named by an identifier (letters, digits, _)",
                         key_path=path)
    for names, what in ((_RESERVED, "a variable"), (FUNCTIONS, "a function"), (CONSTANTS, "a built-in constant")):
        if name in names:
            raise SceneError(f"cannot name a constant: {name!r} is {what}", key_path=path,
                             hint="choose another name")


def _constant_value(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise SceneError(f"must be a number, got {_show(value)}", key_path=f"constants.{name}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not (math.isfinite(x) and abs(x) <= MAX_MAGNITUDE):
        raise SceneError(f"must be a finite number of magnitude at most {MAX_MAGNITUDE:g}, got {_show(value)}",
                         key_path=f"constants.{name}")
    return x


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value) if not isinstance(value, str) else f'"{value}"'
    return text if len(text) <= 60 else text[:57] + "..."


def _read_constant(reader, path: str, value: Any) -> float:
    """A constant of a scene file: a number, or an expression of frame and t (the
    reader evaluates it at the frame it reads)."""
    if isinstance(value, str):
        x = reader.expression(path, value)
        if not abs(x) <= MAX_MAGNITUDE:
            raise reader.error(path, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {_show(value)} = {x:g}")
        return x
    try:
        return _constant_value(path.rpartition(".")[2], value)
    except SceneError as error:
        raise reader.error(path, error.message.replace("must be a number", "must be a number or an "
                                                       "expression of frame and t"), error.hint) from None


# numpy's names of the operations, as a formula spells them.
_OPERATIONS = {"divide": "a division", "true_divide": "a division", "floor_divide": "a division",
               "remainder": "a division", "multiply": "a product", "add": "a sum", "subtract": "a difference",
               "power": "a power", "arcsin": "asin", "arccos": "acos", "arctan": "atan", "arctan2": "atan2"}


def _floating_point_reason(text: str) -> str:
    """numpy's "divide by zero encountered in log" as what the formula did there."""
    kind, _, name = text.partition(" encountered in ")
    operation = _OPERATIONS.get(name, name)
    if kind.startswith("divide by zero"):
        if operation == "a division":
            return "a division by zero"
        return "zero to a negative power" if name == "power" else f"{operation} of zero"
    if kind.startswith("overflow"):
        return f"{operation} overflows"
    if operation == "a division":
        return "a division 0/0 or inf/inf"
    if operation in ("a product", "a sum", "a difference"):
        return f"{operation} of infinities (0 × inf or inf − inf)"
    if name == "power":
        return "a negative number to a fractional power"
    return f"{operation} outside its domain"


def _read_variable(reader, path: str, name: str) -> float:
    """frame or t at the frame the reader reads (r uses it directly)."""
    return reader.variables[name]


def _remade(r: tuple, constants: dict, closed: bool, frame: float, t: float) -> "FormulaSurface":
    return FormulaSurface(r, constants, closed, frame=frame, t=t)


class FormulaSurface(Surface):
    """r(u, v) = [x, y, z] given as three expressions; immutable, hashable, equal by its
    expressions, constants, closedness (and frame / t where the expressions use them)."""

    name = "formula"
    parameters = {}
    closed = False
    orientation = 1
    min_grid = (1, 1)
    order = 80
    object_keys = ("r", "constants", "closed")

    def __init__(self, r: Sequence[str], constants: Mapping[str, float] | None = None,
                 closed: bool = False, *, frame: float = 0.0, t: float = 0.0) -> None:
        expressions = _expressions(r)
        if constants is None:
            constants = {}
        if not isinstance(constants, Mapping):
            raise SceneError(f"must be a table of names and numbers, got {_show(constants)}",
                             key_path="constants", hint="constants = { R = 1.0, K = 10 }")
        if len(constants) > MAX_CONSTANTS:
            raise SceneError(f"has {len(constants)} constants: at most {MAX_CONSTANTS}", key_path="constants")
        values: dict[str, float] = {}
        for key, value in constants.items():
            _constant_name(key)
            values[key] = _constant_value(key, value)
        if not isinstance(closed, bool):
            raise SceneError(f"must be true or false, got {_show(closed)}", key_path="closed")
        variables = ("u", "v", *values, *_TIME)
        formulas = []
        for i, text in enumerate(expressions):
            try:
                formulas.append(compile_formula(text, variables))
            except ExpressionError as error:
                message, hint = _parts(error)
                raise SceneError(message, key_path=f"r[{i}]", hint=hint) from None
        uses_time = any(f.names & set(_TIME) for f in formulas)
        time = {"frame": float(frame), "t": float(t)} if uses_time else {"frame": 0.0, "t": 0.0}
        for key, value in time.items():
            if not math.isfinite(value):
                raise SceneError(f"must be finite, got {value}", key_path=key)
        state = {"expressions": expressions, "constants": values, "closed": closed,
                 "formulas": tuple(formulas), "uses_time": uses_time, "_time": time,
                 "_key": (expressions, tuple(values.items()), closed,
                          tuple(time.values()) if uses_time else ())}
        for key, value in state.items():
            object.__setattr__(self, key, value)
        self._check()

    # -- identity ---------------------------------------------------------------------------

    def _values(self) -> tuple:
        return self._key

    def __repr__(self) -> str:
        extra = f", frame={self._time['frame']!r}, t={self._time['t']!r}" if self.uses_time else ""
        return (f"FormulaSurface({list(self.expressions)!r}, constants={self.constants!r}, "
                f"closed={self.closed!r}{extra})")

    def __reduce__(self):
        # The compiled closures do not pickle; the text does, and compiles again (cached).
        return (_remade, (self.expressions, self.constants, self.closed, self._time["frame"], self._time["t"]))

    def values(self) -> dict[str, float]:
        """The values of the variables other than u, v to pass to Formula.evaluate."""
        return {**self.constants, **self._time}

    @property
    def params(self) -> dict[str, float]:
        """The constants, and frame / t where the expressions use them: what an animation
        sets at each frame (``with_params``)."""
        return {**self.constants, **(self._time if self.uses_time else {})}

    @classmethod
    def from_object(cls, reader, path: str, table: Mapping[str, Any], params: dict[str, float],
                    owner: tuple[str, int]) -> tuple["FormulaSurface", dict[str, float]]:
        """The shape of an [[object]] with ``surface = "formula"``: ``r`` (three expressions),
        ``constants`` (a table of names and numbers or expressions of frame / t) and
        ``closed``. An animated constant, and frame / t where r uses them, are bound to
        the object's params, so each frame makes the shape again with ``with_params``."""
        if "r" not in table:
            raise reader.error(f"{path}.r", 'is required for surface = "formula"',
                               hint='r = ["x", "y", "z"], three expressions of u and v')
        raw = table.get("constants", {})
        if not isinstance(raw, Mapping):
            raise reader.error(f"{path}.constants", f"must be a table of names and numbers, got {_show(raw)}",
                               hint="constants = { R = 1.0, K = 10 }")
        constants: dict[str, float] = {}
        for name, value in raw.items():
            key_path = f"{path}.constants.{name}"
            try:
                _constant_name(name)
            except SceneError as error:
                raise reader.error(key_path, error.message, error.hint) from None
            before = reader.expressions
            constants[name] = _read_constant(reader, key_path, value)
            if reader.expressions != before:
                reader.bind_value(owner, key_path, name, _read_constant, value, "params")
        closed = table.get("closed", False)
        r = table["r"]
        key = (tuple(r) if isinstance(r, list) and all(isinstance(x, str) for x in r) else None,
               tuple(constants.items()), closed if isinstance(closed, bool) else None,
               reader.variables["frame"], reader.variables["t"])
        made = reader.shapes.setdefault(cls, {})
        shape = made.get(key) if None not in key else None
        if shape is None:
            try:
                shape = cls(r, constants, closed, frame=reader.variables["frame"], t=reader.variables["t"])
            except SceneError as error:
                where = f"{path}.{error.key_path}" if error.key_path else path
                raise reader.error(where, error.message, error.hint) from None
            made[key] = shape
        if shape.uses_time:
            for name in _TIME:
                reader.bind_value(owner, f"{path}.r", name, _read_variable, name, "params")
        return shape, shape.params

    def given(self, reader, path: str, owner: tuple[str, int]) -> tuple["FormulaSurface", dict[str, float]]:
        """Made in code: a formula of frame / t is bound to them, and is the scene's first frame's."""
        if not self.uses_time:
            return self, self.params
        for name in _TIME:
            reader.bind_value(owner, path, name, _read_variable, name, "params")
        try:
            shape = self.with_params({name: reader.variables[name] for name in _TIME})
        except ParameterError as error:
            raise reader.error(f"{path.rsplit('.', 1)[0]}.{error.key_path}" if error.key_path else path,
                               str(error), error.hint) from None
        return shape, shape.params

    def check_grid(self, m: int, n: int) -> None:
        """SceneError (key path r[i]) unless every value is finite on the m × n grid."""
        u = np.linspace(0.0, 1.0, m + 1)[None, :]
        v = np.linspace(0.0, 1.0, n + 1)[:, None]
        self._check_finite(self.jets(u, v, 0, broadcast=False), u, v, f"on the {m} x {n} grid")

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> "FormulaSurface":
        raise TypeError("a formula surface is made from its expressions: FormulaSurface(r, constants, closed)")

    def with_params(self, params: Mapping[str, float]) -> "FormulaSurface":
        """The same expressions with other constant values (and frame / t); ValueError if
        a name is not a constant or the surface is not valid with them."""
        unknown = [key for key in params if key not in self.constants and key not in _TIME]
        if unknown:
            raise ValueError(f"{unknown[0]!r} is not a constant of this formula")
        constants = {key: params.get(key, value) for key, value in self.constants.items()}
        time = {key: params.get(key, value) for key, value in self._time.items()}
        try:
            return type(self)(self.expressions, constants, self.closed, **time)
        except SceneError as error:
            raise ParameterError(error.message, error.key_path, error.hint) from None

    # -- evaluation ---------------------------------------------------------------------------

    def jets(self, u, v, order: int, broadcast: bool = True) -> list:
        """Formula.evaluate of x, y, z at (u, v) (arrays that broadcast: with u a row and v a
        column, what depends on one of them only costs a row or a column; ``broadcast =
        False`` keeps those shapes in the results)."""
        env = self.values()
        env["u"], env["v"] = u, v
        return [f.evaluate(env, order, broadcast=broadcast) for f in self.formulas]

    def _position(self, u, v):
        return np.stack(self.jets(u, v, 0), axis=-1)

    def _derivatives(self, u, v):
        jets = self.jets(u, v, 1)
        return np.stack([j.u for j in jets], axis=-1), np.stack([j.v for j in jets], axis=-1)

    def _second_derivatives(self, u, v):
        jets = self.jets(u, v, 2)
        return tuple(np.stack([getattr(j, k) for j in jets], axis=-1) for k in ("uu", "uv", "vv"))

    def normal(self, u, v):
        """normalize(orientation · r_u × r_v); at degenerate points the limit from inside the
        square (formula_geometry.limit_normals), never NaN or zero."""
        u, v = _uv(u, v)
        shape = u.shape
        u, v = u.reshape(-1), v.reshape(-1)
        c, bad = geometry.unit_normals(self.jets(u, v, 1), self.orientation)
        n = np.stack(c, axis=-1)
        if bad.any():
            n[bad] = self._limit_normals(u[bad], v[bad])
        return n.reshape(shape + (3,))

    def _limit_normals(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return geometry.limit_normals(lambda a, b: self.jets(a, b, 2), lambda a, b: self.jets(a, b, 1),
                                      u, v, self.orientation)

    def write_grid(self, vertices: np.ndarray, m: int, n: int) -> None:
        """Positions and normals of the (m+1) × (n+1) grid into ``vertices`` ((V, 8), u fastest),
        evaluated with u as a row and v as a column. SceneError (key path r[i]) if a value
        is not finite there."""
        u = np.linspace(0.0, 1.0, m + 1)[None, :]
        v = np.linspace(0.0, 1.0, n + 1)[:, None]
        jets = self.jets(u, v, 1, broadcast=False)
        self._check_finite([j.value for j in jets], u, v, f"on the {m} x {n} grid")
        grid = vertices.reshape(n + 1, m + 1, 8)
        for k, j in enumerate(jets):
            grid[..., k] = j.value
        c, bad = geometry.unit_normals(jets, self.orientation)
        for k in range(3):
            grid[..., 3 + k] = c[k]
        bad = np.broadcast_to(bad, (n + 1, m + 1))
        if bad.any():
            rows, columns = np.nonzero(bad)
            grid[rows, columns, 3:6] = self._limit_normals(u[0, columns], v[rows, 0])

    # -- checks made once per shape -------------------------------------------------------------

    def _check_finite(self, values: Sequence[np.ndarray], u, v, where: str) -> None:
        for i, value in enumerate(values):
            if np.isfinite(value).all():
                big = np.abs(value) > MAX_MAGNITUDE
                if big.any():       # finite, but past what a float32 vertex holds well
                    at = first_non_finite(np.where(np.broadcast_to(big, np.broadcast_shapes(
                        np.shape(value), np.shape(u), np.shape(v))), np.inf, 0.0), u, v)
                    raise SceneError(f"is over {MAX_MAGNITUDE:g} in magnitude at u = {at[0]:.6g}, "
                                     f"v = {at[1]:.6g} ({where})", key_path=f"r[{i}]",
                                     hint="scale the surface down and the object up with scale")
                continue
            shape = np.broadcast_shapes(np.shape(value), np.shape(u), np.shape(v))
            at = first_non_finite(np.broadcast_to(value, shape), u, v)
            raise SceneError(f"is {self._why(i, *at)} at u = {at[0]:.6g}, v = {at[1]:.6g} ({where})",
                             key_path=f"r[{i}]")

    def _why(self, i: int, u: float, v: float) -> str:
        """What r[i] is at (u, v) (NaN or infinite) and why: the first floating-point error there."""
        env = {**self.values(), "u": u, "v": v}
        kind = "NaN" if np.isnan(self.formulas[i].evaluate(env, 0)) else "infinite"
        try:
            self.formulas[i].evaluate(env, 0, errors="raise")
        except ZeroDivisionError:
            return f"{kind}: a division by zero"
        except FloatingPointError as error:
            return f"{kind}: {_floating_point_reason(str(error))}"
        return kind

    def _check(self) -> None:
        u, v = _CHECK_U, _CHECK_V
        shape = (CHECK, CHECK)
        jets = self.jets(u, v, 1, broadcast=False)
        points = [j.value for j in jets]
        self._check_finite(points, u, v, f"on the {CHECK} x {CHECK} check grid")
        # Any point that is not degenerate will do: a coarse subgrid first, the whole grid
        # only if every point of that one is.
        coarse = [type(j)(*(np.asarray(a)[..., ::COARSE, ::COARSE] if np.ndim(a) == 2 else a for a in j))
                  for j in jets]
        if geometry.degenerate(coarse).all() and np.broadcast_to(geometry.degenerate(jets), shape).all():
            raise SceneError("is degenerate everywhere: r_u × r_v = 0 on the whole square (a curve or a "
                             "point, not a surface)", key_path="r",
                             hint="make x, y, z depend on both u and v")
        step = 1.0 / (CHECK - 1)
        centre, radius = geometry.bounding_sphere(points, [j.u for j in jets], [j.v for j in jets], step, step)
        object.__setattr__(self, "_sphere", (centre, max(radius, 1e-12)))
        object.__setattr__(self, "min_grid", self._min_grid(points, radius))
        if self.closed and min(self.min_grid) < 2:
            edges = "u = 0 and u = 1" if self.min_grid[0] < 2 else "v = 0 and v = 1"
            raise SceneError(f"is true, but the surface has a boundary: its edges {edges} neither meet "
                             "nor shrink to points (a closed surface's do, as a sphere's and a torus's)",
                             key_path="closed", hint="set closed = false: an open surface is lit two-sided "
                             "and not culled")
        if self.closed:
            weights = np.full((CHECK,), step)
            weights[[0, -1]] = step / 2          # the trapezoid rule on the nodes
            volume, area = geometry.signed_volume(points, jets, weights[:, None] * weights[None, :])
            if not abs(volume) > geometry.MIN_VOLUME * area * radius:
                raise SceneError("is true, but the surface encloses no volume (signed volume "
                                 f"{volume:.3g}): it has no outside to orient to", key_path="closed",
                                 hint="set closed = false (a one-sided surface such as a Klein bottle)")
            object.__setattr__(self, "orientation", 1 if volume > 0 else -1)

    @staticmethod
    def _min_grid(points: Sequence[np.ndarray], radius: float) -> tuple[int, int]:
        """3 segments along a periodic direction (r(0, ·) = r(1, ·)), 2 between two rows that
        collapse to points (a sphere's poles), else 1."""
        grid = [np.broadcast_to(x, (CHECK, CHECK)) for x in points]
        tolerance = 1e-9 * max(radius, 1e-300)

        def spread(edge: list) -> float:
            return math.sqrt(float(np.max(sum((x - x[0]) ** 2 for x in edge))))

        def least(first: list, last: list) -> int:
            if math.sqrt(float(np.max(sum((a - b) ** 2 for a, b in zip(first, last))))) <= tolerance:
                return 3
            return 2 if spread(first) <= tolerance and spread(last) <= tolerance else 1

        return (least([x[:, 0] for x in grid], [x[:, -1] for x in grid]),
                least([x[0, :] for x in grid], [x[-1, :] for x in grid]))

    def sample_counts(self, su: int, sv: int) -> tuple[int, int]:
        """The auto rule's samples: PER_WAVE per oscillation of the second derivatives."""
        counts = self.__dict__.get("_sample_counts")
        if counts is None:
            probe = np.linspace(0.0, 1.0, PROBE)
            lines = np.linspace(0.0, 1.0, 9)
            along_u = self.jets(probe[None, :], lines[:, None], 2)
            along_v = self.jets(lines[None, :], probe[:, None], 2)
            counts = (_waves(along_u, axis=1), _waves(along_v, axis=0))
            object.__setattr__(self, "_sample_counts", counts)
        return max(su, counts[0]), max(sv, counts[1])

    def bounding_sphere(self):
        centre, radius = self._sphere
        return centre.copy(), radius

    # -- the exact reference --------------------------------------------------------------------

    def reference_hits(self, o, d, smin, smax):
        try:
            from .formula_reference import formula_hits
        except ImportError:
            raise NotImplementedError("the exact reference of formula surfaces "
                                      "(vkpipe.shapes.formula_reference) is not available") from None
        return formula_hits(self, o, d, smin, smax)

    def reference_roots(self, o, d, smin, smax):
        raise TypeError("a formula surface's hits come with their (u, v) and normals: use reference_hits")

    def reference_geometry(self, q):
        raise TypeError("a formula surface's (u, v) does not follow from a point: use reference_hits")


def _waves(jets: list, axis: int) -> int:
    """Samples along ``axis`` for PER_WAVE per oscillation of any second-derivative
    component that varies (by more than rounding) along it."""
    profiles = [np.asarray(getattr(j, k)) for j in jets for k in ("uu", "uv", "vv")]
    scale = max((float(np.max(np.abs(p))) for p in profiles if p.size), default=0.0)
    wanted = 0
    for p in profiles:
        p = np.broadcast_to(p, np.broadcast_shapes(*(q.shape for q in profiles)))
        if not np.isfinite(p).all() or np.ptp(p) <= 1e-9 * scale:
            continue
        wanted = max(wanted, geometry.oscillation_samples(p, axis, PER_WAVE))
    return min(wanted, MAX_SAMPLES)
