"""What a shape is: :class:`Surface`, a parametric surface r(u, v) over the unit
square, and :class:`Parameter`, one entry of its parameter schema.

Every surface gives its position, analytic first and second derivatives and
a unit normal ``normalize(orientation · r_u × r_v)`` oriented outward on
closed surfaces (see docs/surfaces.md for each r(u, v) and its orientation).
Where r_u × r_v vanishes (the sphere's poles) the normal is the limit, never
NaN or zero.

A concrete surface is a class that declares its schema and the rest of its
definition as class attributes and implements r(u, v); declaring
``parameters`` makes those parameters, in that order, its only fields: an
instance is immutable, hashable and equal to another exactly when the class
and every parameter are the same (caches key on it), as a frozen dataclass
would be, without a dataclass's code generation per class at import.
"""
from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Parameter", "Surface", "ParameterError", "check_definition", "TWO_PI", "PI"]

TWO_PI = 2.0 * math.pi
PI = math.pi

# Relative size below which |r_u × r_v| counts as vanished (poles, cone apexes).
_DEGENERATE = 1e-10
# Parameter step used to take the limit normal at a degenerate point.
_NUDGE = 1e-6


class ParameterError(ValueError):
    """``with_params`` refusing values, with the key path (relative to the object) of
    what is wrong, where there is one, and a hint."""

    def __init__(self, message: str, key_path: str | None = None, hint: str | None = None) -> None:
        super().__init__(message)
        self.key_path, self.hint = key_path, hint


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One parameter of a shape, as the scene file spells it.

    ``positive``: a length, > 0 (the scene loader also keeps it within
    [limits.MIN_SIZE, limits.MAX_SIZE]). Otherwise any finite real, at most
    ``magnitude`` in absolute value when that is set.
    """

    default: float
    positive: bool = False
    magnitude: float | None = None


def _uv(u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    return tuple(np.broadcast_arrays(np.asarray(u, dtype=np.float64),
                                     np.asarray(v, dtype=np.float64)))  # type: ignore[return-value]


def _stack(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> np.ndarray:
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1).astype(np.float64, copy=False)


class Surface(ABC):
    """A parametric surface r(u, v), (u, v) in [0, 1]², and everything else about it."""

    name: ClassVar[str]
    # The parameter schema, in the order the scene format lists the parameters.
    parameters: ClassVar[Mapping[str, Parameter]]
    # Encloses a volume: the scene's cull default is "back" for closed surfaces, else "none".
    closed: ClassVar[bool]
    # +1 when r_u × r_v already points the chosen way (outward), −1 to flip it.
    orientation: ClassVar[int]
    # Smallest sensible grid (M, N): 3 segments per full turn of a periodic direction.
    min_grid: ClassVar[tuple[int, int]]
    # Device evaluation: the compute kernel (a shaders_glsl/ file) that writes the
    # vertices, and common.glsl's VERTEX_SOURCE value for the vertex shader (0: none;
    # gpu_layout names the values).
    device_kernel: ClassVar[str | None] = None
    vertex_source: ClassVar[int] = 0
    # The exact surface a deferred shading pass evaluates per pixel (shaders_glsl/surfaces.glsl's
    # SURFACE_KIND, read with ``shading_values``); 0: none, the shape is shaded forward.
    shading_kind: ClassVar[int] = 0
    # Place in the registry's listing (error messages list the shapes in this order).
    order: ClassVar[float] = math.inf
    # Keys of an [[object]] table beyond the common ones and ``parameters`` (a formula's
    # r, constants, closed; a mesh's file, normals): ``from_object`` reads them.
    object_keys: ClassVar[tuple[str, ...]] = ()
    # An r(u, v) tessellated on an m × n grid (tessellation applies); False for a shape
    # that brings its own triangles (a mesh).
    gridded: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "parameters" not in cls.__dict__:
            return
        parameters = MappingProxyType(dict(cls.__dict__["parameters"]))
        for key, spec in parameters.items():
            if not (isinstance(key, str) and key.isidentifier() and isinstance(spec, Parameter)):
                raise TypeError(f"{cls.__name__}.parameters must map identifiers to Parameter, "
                                f"got {key!r}: {spec!r}")
        cls.parameters = parameters
        # The parameters become the fields (and nothing else does); a class attribute
        # holds each default.
        for key, spec in parameters.items():
            setattr(cls, key, float(spec.default))
        cls._fields = tuple(parameters)

    def __init__(self, *args: float, **params: float) -> None:
        fields = self._fields
        if len(args) > len(fields):
            raise TypeError(f"{type(self).__name__} takes at most {len(fields)} parameters, got {len(args)}")
        values = dict(zip(fields, args))
        for key, value in params.items():
            if key not in self.parameters or key in values:
                raise TypeError(f"{type(self).__name__} got an unexpected or repeated parameter {key!r}")
            values[key] = value
        for key in fields:
            object.__setattr__(self, key, values.get(key, getattr(type(self), key)))

    def _values(self) -> tuple:
        return tuple(getattr(self, key) for key in self._fields)

    def __eq__(self, other: object):
        if other.__class__ is not self.__class__:
            return NotImplemented
        return self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __repr__(self) -> str:
        return f"{type(self).__qualname__}({', '.join(f'{k}={getattr(self, k)!r}' for k in self._fields)})"

    def __setattr__(self, name: str, value) -> None:
        raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")

    def __delattr__(self, name: str) -> None:
        raise dataclasses.FrozenInstanceError(f"cannot delete field {name!r}")

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> "Surface":
        """An instance from already-valid parameters (defaults fill the rest)."""
        return cls(**params)

    @classmethod
    def from_object(cls, reader, path: str, table: Mapping[str, object], params: dict[str, float],
                    owner: tuple[str, int]) -> tuple["Surface", dict[str, float]]:
        """The shape of one [[object]] whose table holds ``object_keys`` (``table``: those of
        them given; ``params``: the parsed ``parameters``), and the object's ``params``.

        ``reader`` is the scene loader's (vkpipe.scene_text._Reader): errors are
        ``reader.error(key_path, message, hint)``; a value that is an expression of frame / t
        is recorded with ``reader.bind(owner, Binding(key_path, name, parser, raw, "params"))``
        so that each frame evaluates it again into ``params[name]`` and calls ``with_params``."""
        return cls.from_params(params), params

    def given(self, reader, path: str, owner: tuple[str, int]) -> tuple["Surface", dict[str, float]]:
        """This shape, made in code and given as an object's ``surface`` (``path`` is that
        key), and the object's ``params``; a shape whose values change with the frame other
        than by its parameters (a formula of frame / t) binds them here, as ``from_object``."""
        return self, dict(self.params)

    def with_params(self, params: Mapping[str, float]) -> "Surface":
        """This shape with other parameter values (an animation's frame): what is not a
        parameter (a formula's expressions, a mesh's triangles) stays. Raises ValueError
        (a one-line reason) if the shape is not valid with them."""
        return type(self).from_params(params)

    @property
    def params(self) -> dict[str, float]:
        """The surface parameters by their scene-file names, every one of them."""
        return {key: getattr(self, key) for key in self.parameters}

    def position(self, u: ArrayLike, v: ArrayLike) -> np.ndarray:
        """r(u, v), shape (..., 3)."""
        return self._position(*_uv(u, v))

    def derivatives(self, u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Analytic (∂r/∂u, ∂r/∂v), each (..., 3)."""
        return self._derivatives(*_uv(u, v))

    def second_derivatives(self, u: ArrayLike, v: ArrayLike
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Analytic (r_uu, r_uv, r_vv), each (..., 3)."""
        return self._second_derivatives(*_uv(u, v))

    def check_grid(self, m: int, n: int) -> None:
        """Raise SceneError (key path relative to the object) if the surface cannot be
        tessellated on the m × n grid; every parametric built-in can."""

    def write_grid(self, vertices: np.ndarray, m: int, n: int) -> None:
        """Positions and normals of the (m+1) × (n+1) grid (u_i = i/m, v_j = j/n, u fastest)
        into columns 0:3 and 3:6 of ``vertices`` ((m+1)(n+1), 8), as tessellate lays them
        out. A shape may evaluate faster on the grid's rows and columns."""
        uu, vv = (g.ravel() for g in np.meshgrid(np.linspace(0.0, 1.0, m + 1), np.linspace(0.0, 1.0, n + 1)))
        vertices[:, 0:3] = self.position(uu, vv)
        vertices[:, 3:6] = self.normal(uu, vv)

    def sample_counts(self, su: int, sv: int) -> tuple[int, int]:
        """Grid size for sampling derivative maxima, given the default (su, sv)."""
        return su, sv

    def normal(self, u: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Unit oriented normal normalize(orientation · r_u × r_v), limit where it vanishes."""
        u, v = _uv(u, v)
        shape = u.shape
        u, v = u.reshape(-1), v.reshape(-1)
        n, bad = self._cross(u, v)
        if np.any(bad):
            # Take the limit by stepping toward the middle of the square,
            # first in v (poles are rows of constant v), then in u as well.
            ub, vb = u[bad], v[bad]
            vn = vb + np.where(vb < 0.5, _NUDGE, -_NUDGE)
            nb, still = self._cross(ub, vn)
            if np.any(still):
                un = ub[still] + np.where(ub[still] < 0.5, _NUDGE, -_NUDGE)
                nb[still] = self._cross(un, vn[still])[0]
            n[bad] = nb
        return n.reshape(*shape, 3)

    def _cross(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ru, rv = self._derivatives(u, v)
        # Written out (and with squared lengths) because np.cross and np.linalg.norm
        # dominate re-tessellating an animated surface every frame.
        c = np.empty(np.broadcast_shapes(ru.shape, rv.shape))
        c[..., 0] = ru[..., 1] * rv[..., 2] - ru[..., 2] * rv[..., 1]
        c[..., 1] = ru[..., 2] * rv[..., 0] - ru[..., 0] * rv[..., 2]
        c[..., 2] = ru[..., 0] * rv[..., 1] - ru[..., 1] * rv[..., 0]
        if self.orientation < 0:
            np.negative(c, out=c)
        length2 = np.einsum("...k,...k->...", c, c)
        scale2 = np.einsum("...k,...k->...", ru, ru) * np.einsum("...k,...k->...", rv, rv)
        bad = ~(length2 > (_DEGENERATE * _DEGENERATE) * scale2) | (scale2 == 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            c /= np.sqrt(length2)[..., None]
        return c, bad

    @abstractmethod
    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Model-space (centre, radius) of a sphere containing the surface."""

    def reference_bounding_sphere(self) -> tuple[np.ndarray, float]:
        """The sphere the exact reference drops rays by (before any root finding):
        the bounding sphere unless a shape's reference computes its own."""
        return self.bounding_sphere()

    @abstractmethod
    def reference_roots(self, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray
                        ) -> np.ndarray:
        """Every s in [smin, smax] where the model-space rays o + s d (N, 3 each, d of unit
        length) meet the surface: (N, K) sorted per ray, NaN-padded. Exact: a method that
        cannot miss a root, each converged to double precision (vkpipe.shapes.roots)."""

    @abstractmethod
    def reference_geometry(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """At points q (M, 3) on the surface: the oriented normal (M, 3), any length,
        pointing as orientation · r_u × r_v, and (u, v) (M, 2), in closed form."""

    def reference_hits(self, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every hit in [smin, smax] of the model-space rays o + s d (N, 3 each, d of unit
        length): s (N, K) sorted per ray and NaN-padded, the oriented normal (N, K, 3), any
        length, and (u, v) (N, K, 2), NaN in unused slots. By default the roots, then the
        geometry at their points; a shape whose (u, v) or normal does not follow from the
        point alone (a formula, a mesh) finds them with the roots."""
        s = self.reference_roots(o, d, smin, smax)
        n = np.full(s.shape + (3,), np.nan)
        uv = np.full(s.shape + (2,), np.nan)
        rows, k = np.nonzero(np.isfinite(s))
        if len(rows):
            n[rows, k], uv[rows, k] = self.reference_geometry(o[rows] + s[rows, k, None] * d[rows])
        return s, n, uv

    def device_values(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(shape, motion): the four-float vectors the device evaluation reads (the
        kernel's parameter block, the vertex shader's object block), for a shape
        with a ``device_kernel``."""
        raise ValueError(f"no device evaluation for surface {self.name!r}")

    def shading_values(self) -> tuple[tuple[float, float, float, float], float]:
        """(surface_shape, phase): ObjectData's surface_shape vec4 and params.z as
        surfaces.glsl reads them for this shape's ``shading_kind``."""
        raise ValueError(f"no exact device surface for surface {self.name!r}")

    @abstractmethod
    def _position(self, u: np.ndarray, v: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _derivatives(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def _second_derivatives(self, u: np.ndarray, v: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def check_definition(cls: type) -> None:
    """Raise TypeError unless ``cls`` is a concrete Surface that declares its whole
    definition (the registry checks every shape it lists)."""
    if not (isinstance(cls, type) and issubclass(cls, Surface)):
        raise TypeError(f"a shape must be a Surface subclass, got {cls!r}")
    if getattr(cls, "_fields", None) is None or getattr(cls, "__abstractmethods__", None):
        missing = ", ".join(sorted(getattr(cls, "__abstractmethods__", ()))) or "parameters"
        raise TypeError(f"{cls.__name__} is not a complete shape: it lacks {missing}")
    name = getattr(cls, "name", None)
    if not (isinstance(name, str) and name.isidentifier()):
        raise TypeError(f"{cls.__name__}.name must be an identifier, got {name!r}")
    if not isinstance(getattr(cls, "closed", None), bool):
        raise TypeError(f"{cls.__name__}.closed must be True or False")
    if getattr(cls, "orientation", None) not in (1, -1):
        raise TypeError(f"{cls.__name__}.orientation must be +1 or -1")
    grid = getattr(cls, "min_grid", None)
    if not (isinstance(grid, tuple) and len(grid) == 2
            and all(isinstance(k, int) and k >= 1 for k in grid)):
        raise TypeError(f"{cls.__name__}.min_grid must be two integers >= 1, got {grid!r}")
    if (cls.device_kernel is None) != (cls.vertex_source == 0):
        raise TypeError(f"{cls.__name__}: device_kernel and vertex_source go together")
