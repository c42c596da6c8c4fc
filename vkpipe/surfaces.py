"""Parametric surfaces r(u, v) over the unit square, and their tessellation.

Every surface gives its position, analytic first and second derivatives and
a unit normal ``normalize(orientation · r_u × r_v)`` oriented outward on
closed surfaces (see docs/surfaces.md for each r(u, v) and its orientation).
Where r_u × r_v vanishes (the sphere's poles) the normal is the limit, never
NaN or zero.

``tessellate`` samples an (M+1) × (N+1) grid (seam and pole vertices
duplicated so that (u, v) is continuous) into 2·M·N triangles whose winding
(p1 − p0) × (p2 − p0) points along the oriented normal.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import threading
from abc import ABC, abstractmethod
from collections import OrderedDict
from collections.abc import Mapping
from types import MappingProxyType
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from .errors import SceneError

__all__ = [
    "Surface", "Sphere", "Torus", "Flag", "Plane", "Cylinder", "Mobius", "Cone",
    "SURFACES", "SURFACE_PARAMS", "make_surface", "Mesh", "tessellate",
]

TWO_PI = 2.0 * math.pi
PI = math.pi

# Relative size below which |r_u × r_v| counts as vanished (poles, cone apexes).
_DEGENERATE = 1e-10
# Parameter step used to take the limit normal at a degenerate point.
_NUDGE = 1e-6


def _uv(u: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    return tuple(np.broadcast_arrays(np.asarray(u, dtype=np.float64),
                                     np.asarray(v, dtype=np.float64)))  # type: ignore[return-value]


def _stack(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> np.ndarray:
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1).astype(np.float64, copy=False)


class Surface(ABC):
    """A parametric surface r(u, v), (u, v) in [0, 1]²."""

    name: ClassVar[str]
    closed: ClassVar[bool]
    # +1 when r_u × r_v already points the chosen way (outward), −1 to flip it.
    orientation: ClassVar[int]
    # Smallest sensible (M, N): 3 segments per full turn of a periodic direction.
    min_segments: ClassVar[tuple[int, int]]

    @property
    def params(self) -> dict[str, float]:
        """The surface parameters by their scene-file names."""
        return dataclasses.asdict(self)  # type: ignore[call-overload]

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

    @abstractmethod
    def _position(self, u: np.ndarray, v: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def _derivatives(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    @abstractmethod
    def _second_derivatives(self, u: np.ndarray, v: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclasses.dataclass(frozen=True)
class Sphere(Surface):
    """R [cos 2πu sin πv, sin 2πu sin πv, cos πv]; r_u × r_v points inward."""

    radius: float = 1.0
    name: ClassVar[str] = "sphere"
    closed: ClassVar[bool] = True
    orientation: ClassVar[int] = -1
    min_segments: ClassVar[tuple[int, int]] = (3, 2)

    def _position(self, u, v):
        a, b = TWO_PI * u, PI * v
        return self.radius * _stack(np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b))

    def _derivatives(self, u, v):
        a, b = TWO_PI * u, PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        R = self.radius
        ru = (TWO_PI * R) * _stack(-sa * sb, ca * sb, 0.0 * u)
        rv = (PI * R) * _stack(ca * cb, sa * cb, -sb)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, b = TWO_PI * u, PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        R, zero = self.radius, 0.0 * u
        ruu = (-TWO_PI * TWO_PI * R) * _stack(ca * sb, sa * sb, zero)
        ruv = (TWO_PI * PI * R) * _stack(-sa * cb, ca * cb, zero)
        rvv = (-PI * PI * R) * _stack(ca * sb, sa * sb, cb)
        return ruu, ruv, rvv

    def normal(self, u, v):
        # −(r_u × r_v) ∝ sin(πv)·r, so the outward normal is r/R, poles included.
        u, v = _uv(u, v)
        a, b = TWO_PI * u, PI * v
        return _stack(np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b))

    def bounding_sphere(self):
        return np.zeros(3), float(self.radius)


@dataclasses.dataclass(frozen=True)
class Torus(Surface):
    """[(R + r cos 2πv) cos 2πu, (R + r cos 2πv) sin 2πu, r sin 2πv]; r_u × r_v outward."""

    R: float = 1.0
    r: float = 0.3
    name: ClassVar[str] = "torus"
    closed: ClassVar[bool] = True
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (3, 3)

    def _position(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        rho = self.R + self.r * np.cos(b)
        return _stack(rho * np.cos(a), rho * np.sin(a), self.r * np.sin(b))

    def _derivatives(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        rho = self.R + self.r * cb
        ru = TWO_PI * _stack(-rho * sa, rho * ca, 0.0 * u)
        rv = (TWO_PI * self.r) * _stack(-sb * ca, -sb * sa, cb)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        rho, zero, k = self.R + self.r * cb, 0.0 * u, TWO_PI * TWO_PI
        ruu = -k * _stack(rho * ca, rho * sa, zero)
        ruv = (k * self.r) * _stack(sb * sa, -sb * ca, zero)
        rvv = (-k * self.r) * _stack(cb * ca, cb * sa, sb)
        return ruu, ruv, rvv

    def bounding_sphere(self):
        return np.zeros(3), float(self.R + self.r)


@dataclasses.dataclass(frozen=True)
class Flag(Surface):
    """The seed's flag [u W, v H, D sin(K u + phase)]; r_u × r_v ∝ [−KD cos, 0, W] (+z)."""

    W: float = 2.0
    H: float = 1.2
    D: float = 0.1
    K: float = 10.0
    phase: float = 0.0
    name: ClassVar[str] = "flag"
    closed: ClassVar[bool] = False
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (1, 1)

    def sample_counts(self, su, sv):
        # At least 32 samples per wave of sin(K u) so its peaks are not missed.
        return max(su, math.ceil(32.0 * abs(self.K) / TWO_PI) + 1), sv

    def _position(self, u, v):
        return _stack(u * self.W, v * self.H, self.D * np.sin(self.K * u + self.phase))

    def _derivatives(self, u, v):
        zero = 0.0 * u
        ru = _stack(self.W + zero, zero, self.K * self.D * np.cos(self.K * u + self.phase))
        rv = _stack(zero, self.H + zero, zero)
        return ru, rv

    def _second_derivatives(self, u, v):
        zero = 0.0 * u
        ruu = _stack(zero, zero, -self.K * self.K * self.D * np.sin(self.K * u + self.phase))
        return ruu, _stack(zero, zero, zero), _stack(zero, zero, zero)

    def normal(self, u, v):
        # Closed form of normalize(r_u × r_v) = normalize([−K D cos(K u + φ), 0, W]) · H/H:
        # never degenerate (W > 0); the same formula as shaders_glsl/flag.glsl, which the
        # vertex shader evaluates for an animated flag.
        u, v = _uv(u, v)
        slope = -self.K * self.D * np.cos(self.K * u + self.phase)
        inverse_length = 1.0 / np.sqrt(slope * slope + self.W * self.W)
        n = np.empty(u.shape + (3,))
        n[..., 0] = slope * inverse_length
        n[..., 1] = 0.0
        n[..., 2] = self.W * inverse_length
        return n

    def bounding_sphere(self):
        centre = np.array([self.W / 2.0, self.H / 2.0, 0.0])
        return centre, float(math.sqrt((self.W / 2) ** 2 + (self.H / 2) ** 2 + self.D ** 2))


@dataclasses.dataclass(frozen=True)
class Plane(Surface):
    """[(u − ½) width, 0, (½ − v) height]; r_u × r_v = +y·width·height."""

    width: float = 2.0
    height: float = 2.0
    name: ClassVar[str] = "plane"
    closed: ClassVar[bool] = False
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (1, 1)

    def _position(self, u, v):
        return _stack((u - 0.5) * self.width, 0.0 * u, (0.5 - v) * self.height)

    def _derivatives(self, u, v):
        zero = 0.0 * u
        return _stack(self.width + zero, zero, zero), _stack(zero, zero, -self.height + zero)

    def _second_derivatives(self, u, v):
        z = _stack(0.0 * u, 0.0 * u, 0.0 * u)
        return z, z.copy(), z.copy()

    def normal(self, u, v):
        u, _ = _uv(u, v)
        return _stack(0.0 * u, 1.0 + 0.0 * u, 0.0 * u)

    def bounding_sphere(self):
        return np.zeros(3), float(math.hypot(self.width / 2, self.height / 2))


@dataclasses.dataclass(frozen=True)
class Cylinder(Surface):
    """[R cos 2πu, R sin 2πu, (v − ½) height], no caps; r_u × r_v outward."""

    radius: float = 1.0
    height: float = 2.0
    name: ClassVar[str] = "cylinder"
    closed: ClassVar[bool] = False
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (3, 1)

    def _position(self, u, v):
        a = TWO_PI * u
        return _stack(self.radius * np.cos(a), self.radius * np.sin(a), (v - 0.5) * self.height)

    def _derivatives(self, u, v):
        a, zero = TWO_PI * u, 0.0 * u
        ru = (TWO_PI * self.radius) * _stack(-np.sin(a), np.cos(a), zero)
        return ru, _stack(zero, zero, self.height + zero)

    def _second_derivatives(self, u, v):
        a, zero = TWO_PI * u, 0.0 * u
        ruu = (-TWO_PI * TWO_PI * self.radius) * _stack(np.cos(a), np.sin(a), zero)
        z = _stack(zero, zero, zero)
        return ruu, z, z.copy()

    def bounding_sphere(self):
        return np.zeros(3), float(math.hypot(self.radius, self.height / 2))


@dataclasses.dataclass(frozen=True)
class Mobius(Surface):
    """Möbius band: [(R + s cos πu) cos 2πu, (R + s cos πu) sin 2πu, s sin πu], s = (v − ½)·width.

    The centre line is the circle of radius R in the xy plane; the straight
    segment across the strip (length ``width``) turns half a turn about the
    tangent while going once around, so the edge v = 1 at u = 1 meets v = 0
    at u = 0. The band is not orientable: orientation is +1 (r_u × r_v) and
    the normal flips across the seam u = 0 ≡ 1.
    """

    radius: float = 1.0
    width: float = 0.4
    name: ClassVar[str] = "mobius"
    closed: ClassVar[bool] = False
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (3, 1)

    def _parts(self, u, v):
        a, c = TWO_PI * u, PI * u
        s = (v - 0.5) * self.width
        return a, c, s, self.radius + s * np.cos(c)

    def _position(self, u, v):
        a, c, s, rho = self._parts(u, v)
        return _stack(rho * np.cos(a), rho * np.sin(a), s * np.sin(c))

    def _derivatives(self, u, v):
        a, c, s, rho = self._parts(u, v)
        ca, sa, cc, sc = np.cos(a), np.sin(a), np.cos(c), np.sin(c)
        w = self.width
        rho_u, rho_v = -PI * s * sc, w * cc
        ru = _stack(rho_u * ca - TWO_PI * rho * sa, rho_u * sa + TWO_PI * rho * ca, PI * s * cc)
        rv = _stack(rho_v * ca, rho_v * sa, w * sc)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, c, s, rho = self._parts(u, v)
        ca, sa, cc, sc = np.cos(a), np.sin(a), np.cos(c), np.sin(c)
        w = self.width
        rho_u, rho_v = -PI * s * sc, w * cc
        rho_uu, rho_uv = -PI * PI * s * cc, -PI * w * sc
        k = TWO_PI * TWO_PI
        ruu = _stack(rho_uu * ca - 2 * TWO_PI * rho_u * sa - k * rho * ca,
                     rho_uu * sa + 2 * TWO_PI * rho_u * ca - k * rho * sa,
                     -PI * PI * s * sc)
        ruv = _stack(rho_uv * ca - TWO_PI * rho_v * sa,
                     rho_uv * sa + TWO_PI * rho_v * ca,
                     PI * w * cc)
        # s is linear in v and rho linear in s, so r is linear in v.
        rvv = _stack(0.0 * u, 0.0 * u, 0.0 * u)
        return ruu, ruv, rvv

    def bounding_sphere(self):
        # |r|² = R² + 2Rs cos πu + s², largest at |s| = width/2, cos πu = ±1.
        return np.zeros(3), float(self.radius + self.width / 2)


@dataclasses.dataclass(frozen=True)
class Cone(Surface):
    """[R (1 − v) cos 2πu, R (1 − v) sin 2πu, (v − ½) height], open base; r_u × r_v outward.

    The cylinder tapered to a point: axis z, base circle of radius R at
    z = −height/2 (v = 0, no cap), apex at z = +height/2 (v = 1). At the apex
    r_u = 0 and r_u × r_v vanishes; the normal there is the limit along each
    generator, which is the same as everywhere on that generator:
    normalize([h cos 2πu, h sin 2πu, R]). The apex vertices are duplicated
    per u, each with its own generator's normal (a cone has no single normal
    at its tip).
    """

    radius: float = 1.0
    height: float = 2.0
    name: ClassVar[str] = "cone"
    closed: ClassVar[bool] = False
    orientation: ClassVar[int] = 1
    min_segments: ClassVar[tuple[int, int]] = (3, 1)

    def _position(self, u, v):
        a, rho = TWO_PI * u, self.radius * (1.0 - v)
        return _stack(rho * np.cos(a), rho * np.sin(a), (v - 0.5) * self.height)

    def _derivatives(self, u, v):
        a, R = TWO_PI * u, self.radius
        ca, sa = np.cos(a), np.sin(a)
        ru = (TWO_PI * R) * (1.0 - v)[..., None] * _stack(-sa, ca, 0.0 * u)
        rv = _stack(-R * ca, -R * sa, self.height + 0.0 * u)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, R, zero = TWO_PI * u, self.radius, 0.0 * u
        ca, sa = np.cos(a), np.sin(a)
        ruu = (-TWO_PI * TWO_PI * R) * (1.0 - v)[..., None] * _stack(ca, sa, zero)
        ruv = (TWO_PI * R) * _stack(sa, -ca, zero)
        return ruu, ruv, _stack(zero, zero, zero)

    def normal(self, u, v):
        # r_u × r_v = 2πR(1 − v)·[h cos 2πu, h sin 2πu, R]: the direction does not
        # depend on v, so this is exact everywhere and the limit at the apex.
        u, v = _uv(u, v)
        a = TWO_PI * u
        h, R = self.height, self.radius
        return _stack(h * np.cos(a), h * np.sin(a), R + 0.0 * v) / math.hypot(h, R)

    def bounding_sphere(self):
        # The smallest sphere through the base circle and the apex, centred on
        # the axis at z = c: R² + (c + h/2)² = (h/2 − c)² gives c = −R²/(2h).
        # A flat cone (R ≥ h) fits in the base circle's own sphere instead.
        R, h = self.radius, self.height
        if R >= h:
            return np.array([0.0, 0.0, -h / 2.0]), float(R)
        c = -R * R / (2.0 * h)
        return np.array([0.0, 0.0, c]), float(h / 2.0 - c)


SURFACES: Mapping[str, type[Surface]] = MappingProxyType({
    cls.name: cls for cls in (Sphere, Torus, Flag, Plane, Cylinder, Mobius, Cone)
})

# Parameter names and defaults per surface, as the scene file spells them.
SURFACE_PARAMS: Mapping[str, Mapping[str, float]] = MappingProxyType({
    name: MappingProxyType({f.name: f.default for f in dataclasses.fields(cls)})
    for name, cls in SURFACES.items()
})

# Parameters that may be zero or negative (all others must be > 0).
_SIGNED = frozenset({("flag", "D"), ("flag", "K"), ("flag", "phase")})


def _hint(word: str, choices) -> str | None:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f"did you mean {close[0]!r}?" if close else None


def make_surface(name: str, params: Mapping[str, float]) -> Surface:
    """Build a surface from its scene-file name and parameters (defaults fill the rest).

    Raises ``SceneError`` (without a key path; the scene loader adds it) for an
    unknown surface or parameter, a non-number, NaN/inf, or a size ≤ 0.
    """
    cls = SURFACES.get(name)
    if cls is None:
        raise SceneError(f"unknown surface {name!r}; expected one of {', '.join(SURFACES)}",
                         hint=_hint(name, SURFACES))
    defaults = SURFACE_PARAMS[name]
    values: dict[str, float] = {}
    for key, value in params.items():
        if key not in defaults:
            raise SceneError(f"unknown parameter {key!r} for surface {name!r}; "
                             f"expected one of {', '.join(defaults)}", hint=_hint(key, defaults))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{name} parameter {key!r} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(f"{name} parameter {key!r} must be finite, got {value}")
        if (name, key) not in _SIGNED and value <= 0.0:
            raise SceneError(f"{name} parameter {key!r} must be > 0, got {value:g}")
        values[key] = value
    return cls(**values)


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """A tessellated surface: float32 vertex attributes and uint32 triangle indices.

    Vertex k = j·(M+1) + i sits at (u, v) = (i/M, j/N). ``eq=False`` because
    element-wise array comparison has no single truth value.
    """

    positions: np.ndarray   # (V, 3) float32
    normals: np.ndarray     # (V, 3) float32, unit
    uvs: np.ndarray         # (V, 2) float32
    indices: np.ndarray     # (3T,) uint32
    m: int
    n: int

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0] // 3)

    def interleaved(self) -> np.ndarray:
        """(V, 8) float32 rows px, py, pz, nx, ny, nz, u, v: the 32-byte vertex layout."""
        base = self.positions.base
        if (base is not None and base.shape == (self.vertex_count, 8) and self.normals.base is base
                and self.uvs.base is base):
            return base          # tessellate() already wrote the attributes interleaved
        out = np.empty((self.vertex_count, 8), dtype=np.float32)
        out[:, 0:3] = self.positions
        out[:, 3:6] = self.normals
        out[:, 6:8] = self.uvs
        return out


# Bytes each grid cache below may hold: a grid of a few million vertices is made
# once, drawn, and its arrays must not outlive its mesh (the memory is handed back).
GRID_CACHE_BYTES = 32 << 20


def _cache_bounded_by_bytes(max_bytes: int):
    """An LRU cache for functions that return read-only arrays (or tuples of them),
    bounded by the bytes it keeps rather than by entry count; a result larger than
    the bound is returned without being kept."""
    def wrap(function):
        entries: OrderedDict = OrderedDict()
        held = 0
        lock = threading.Lock()

        @functools.wraps(function)
        def cached(*args):
            nonlocal held
            with lock:
                entry = entries.get(args)
                if entry is not None:
                    entries.move_to_end(args)
                    return entry[0]
            value = function(*args)
            size = sum(a.nbytes for a in (value if isinstance(value, tuple) else (value,)))
            if size <= max_bytes:
                with lock:
                    if args not in entries:
                        entries[args] = (value, size)
                        held += size
                    while held > max_bytes:
                        held -= entries.popitem(last=False)[1][1]
            return value

        def cache_clear() -> None:
            nonlocal held
            with lock:
                entries.clear()
                held = 0

        cached.cache_clear = cache_clear
        cached.cache_bytes = lambda: held
        return cached
    return wrap


@_cache_bounded_by_bytes(GRID_CACHE_BYTES)
def grid_indices(m: int, n: int, flip: bool) -> np.ndarray:
    # Re-tessellating an animated surface reuses the same topology every frame.
    i = np.arange(m, dtype=np.uint32)
    j = np.arange(n, dtype=np.uint32)
    a = (j[:, None] * np.uint32(m + 1) + i[None, :]).ravel()
    b = a + np.uint32(1)
    d = a + np.uint32(m + 1)
    c = d + np.uint32(1)
    # (a, b, c) winds as r_u × r_v: (p_b − p_a) ≈ r_u Δu, (p_c − p_a) ≈ r_u Δu + r_v Δv.
    tris = np.stack([a, c, b, a, d, c] if flip else [a, b, c, a, c, d], axis=-1)
    out = tris.reshape(-1)
    out.flags.writeable = False
    return out


def tessellate(surface: Surface, m: int, n: int) -> Mesh:
    """Sample ``surface`` on an (m+1) × (n+1) grid into 2·m·n triangles."""
    m, n = int(m), int(n)
    if m < 1 or n < 1:
        raise ValueError(f"tessellation needs m, n >= 1, got {m} x {n}")
    if (m + 1) * (n + 1) > 2 ** 32:
        raise ValueError(f"tessellation {m} x {n} has too many vertices for uint32 indices")
    uu, vv, uvs = _grid(m, n)
    # Attributes go straight into the interleaved vertex layout (float64 -> float32
    # on assignment), so uploading needs no further copy.
    vertices = np.empty((uu.size, 8), dtype=np.float32)
    vertices[:, 0:3] = surface.position(uu, vv)
    vertices[:, 3:6] = surface.normal(uu, vv)
    vertices[:, 6:8] = uvs
    indices = grid_indices(m, n, surface.orientation < 0)
    return Mesh(vertices[:, 0:3], vertices[:, 3:6], vertices[:, 6:8], indices, m, n)


@_cache_bounded_by_bytes(GRID_CACHE_BYTES)
def _grid(m: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v) of every vertex (u varies fastest) and the same as float32 pairs."""
    uu, vv = np.meshgrid(np.linspace(0.0, 1.0, m + 1), np.linspace(0.0, 1.0, n + 1))
    uu, vv = uu.ravel(), vv.ravel()
    for array in (uu, vv):
        array.flags.writeable = False
    uvs = np.stack([uu, vv], axis=-1).astype(np.float32)
    uvs.flags.writeable = False
    return uu, vv, uvs
