"""Shading of the exact reference: lights, materials, textures and the contract's
formulas (Phong and the NPR toon shader), evaluated at exact hit points.

Written from the scene contract, like the rest of vkpipe.reference: it shares
no code with the shaders. A shading model (``vkpipe.shading.MODELS``) names
the shading here that is its truth (its ``reference``): gouraud and flat are
rasterization methods with no meaning on the continuous surface, so their
truth is ``phong``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..shading import MODELS

Vec = Sequence[float]


@dataclass
class RayLight:
    """A point light (``position``) or a directional one (``direction``): exactly one is set."""
    position: Vec | None = None
    direction: Vec | None = None  # toward the light
    Le: Vec = (1.0, 1.0, 1.0)
    La: Vec = (0.1, 0.1, 0.1)


@dataclass
class RayMaterial:
    """The Blinn-Phong coefficients and texture the shadings read."""
    kd: Vec = (0.8, 0.3, 0.2)
    ks: Vec = (0.5, 0.5, 0.5)
    ka: Vec = (0.2, 0.2, 0.2)
    shininess: float = 50.0
    texture: tuple | None = None  # ("checker", nu, nv) or ("image", texels (h, w, 3) float)


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    # A zero vector (e.g. L + V = 0) stays zero instead of becoming NaN.
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


def lights_or_default(lights: Sequence[RayLight] | None, eye: Vec) -> list[RayLight]:
    """The lights to shade with: the scene contract's default, one point light at the eye,
    when there are none."""
    if not lights:
        return [RayLight(position=tuple(eye))]
    for li in lights:
        if (li.position is None) == (li.direction is None):
            raise ValueError("RayLight needs exactly one of position / direction")
    return list(lights)


CHECKER_A = (1.0, 1.0, 1.0)      # (floor(u nu) + floor(v nv)) even
CHECKER_B = (0.25, 0.25, 0.25)   # odd


def checker_cells(uv: np.ndarray, nu: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Square indices (iu, iv) of texture coordinates uv (..., 2) in [0, 1];
    u = 1 (v = 1) is clamped into the last square."""
    uv = np.asarray(uv, float)
    iu = np.clip(np.floor(uv[..., 0] * nu), 0, nu - 1).astype(np.int64)
    iv = np.clip(np.floor(uv[..., 1] * nv), 0, nv - 1).astype(np.int64)
    return iu, iv


def checker_colour(uv: np.ndarray, nu: int, nv: int) -> np.ndarray:
    """The procedural checker's colour (..., 3): CHECKER_A on even iu + iv, CHECKER_B on odd."""
    iu, iv = checker_cells(uv, nu, nv)
    return np.where(((iu + iv) % 2 == 0)[..., None], np.asarray(CHECKER_A), np.asarray(CHECKER_B))


def checker_index(uv: np.ndarray, nu: int, nv: int) -> np.ndarray:
    """Square number iv * nu + iu per pixel of a uv image (H,W,2); -1 where uv is NaN."""
    uv = np.asarray(uv, float)
    ok = np.all(np.isfinite(uv), axis=-1)
    iu, iv = checker_cells(np.where(ok[..., None], uv, 0.0), nu, nv)
    return np.where(ok, iv * nu + iu, -1)


def checker_interior(index: np.ndarray) -> np.ndarray:
    """Pixels away from square edges: covered (index >= 0) and the whole 3x3
    neighbourhood (image borders padded by edge) has the same index."""
    Hh, Ww = index.shape
    pad = np.pad(index, 1, mode="edge")
    same = index >= 0
    for dy in range(3):
        for dx in range(3):
            same &= pad[dy:dy + Hh, dx:dx + Ww] == index
    return same


def bilinear(texels: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample float texels (h, w, C) at uv (..., 2) bilinearly, repeat addressing.

    Texel (i, j) has its centre at u = (i + ½)/w, v = (j + ½)/h; row 0 of the
    image is v = 0 (as Vulkan samples an image uploaded top row first). This
    is the exact value of the bilinearly reconstructed texture at (u, v): no
    mip level, no filter footprint."""
    texels = np.asarray(texels, float)
    h, w = texels.shape[:2]
    x = np.asarray(uv[..., 0], float) * w - 0.5
    y = np.asarray(uv[..., 1], float) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    i0, j0 = np.mod(x0.astype(np.int64), w), np.mod(y0.astype(np.int64), h)
    i1, j1 = np.mod(i0 + 1, w), np.mod(j0 + 1, h)
    top = texels[j0, i0] * (1 - fx) + texels[j0, i1] * fx
    bottom = texels[j1, i0] * (1 - fx) + texels[j1, i1] * fx
    return top * (1 - fy) + bottom * fy


def texture_colour(material: RayMaterial, uv: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """Per-point texture colour multiplying kd and ka (ones without a texture).

    Textures: ("checker", nu, nv), or ("image", texels) with float RGB texels
    (h, w, 3) in [0, 1], sampled by :func:`bilinear`."""
    if material.texture is None:
        return np.ones(shape)
    if uv is None:
        raise ValueError("a textured material needs uv")
    kind = material.texture[0]
    if kind == "checker":
        _, nu, nv = material.texture
        return checker_colour(uv, int(nu), int(nv))
    if kind == "image":
        return bilinear(material.texture[1], np.asarray(uv, float))[..., :3]
    raise ValueError(f"unknown texture {kind!r}")


def _viewer_side(normals: np.ndarray, front_facing: np.ndarray) -> np.ndarray:
    n = normalize(np.asarray(normals, float))
    return np.where(np.asarray(front_facing)[..., None], n, -n)


def _light_dir(li: RayLight, p: np.ndarray) -> np.ndarray:
    if li.position is not None:
        return normalize(np.asarray(li.position, float) - p)
    return np.broadcast_to(normalize(np.asarray(li.direction, float)), p.shape)


def shade_phong(points: np.ndarray, normals: np.ndarray, eye: Vec,
                lights: Sequence[RayLight] | None, material: RayMaterial,
                front_facing: np.ndarray, uv: np.ndarray | None = None) -> np.ndarray:
    """Contract Phong formula summed over lights, two-sided, clamped to [0, 1].

    `normals` are the surface's oriented normals; where `front_facing` is
    False the flipped normal is used. With a textured material, kd and ka are
    multiplied by the texture colour at `uv`.
    """
    p = np.asarray(points, float)
    n = _viewer_side(normals, front_facing)
    V = normalize(np.asarray(eye, float) - p)
    tex = texture_colour(material, uv, p.shape)
    kd, ks, ka = (np.asarray(c, float) for c in (material.kd, material.ks, material.ka))
    kd, ka = kd * tex, ka * tex
    col = np.zeros(p.shape, float)
    for li in lights_or_default(lights, eye):
        L = _light_dir(li, p)
        Hv = normalize(L + V)
        ndl = np.maximum(np.sum(n * L, axis=-1, keepdims=True), 0.0)
        ndh = np.maximum(np.sum(n * Hv, axis=-1, keepdims=True), 0.0)
        col += ka * np.asarray(li.La, float) + (kd * ndl + ks * ndh ** material.shininess) * np.asarray(li.Le, float)
    return np.clip(col, 0.0, 1.0)


def shade_npr(points: np.ndarray, normals: np.ndarray, eye: Vec,
              lights: Sequence[RayLight] | None, material: RayMaterial,
              front_facing: np.ndarray, uv: np.ndarray | None = None) -> np.ndarray:
    """The contract's toon shader, first light only (default: at the eye).

    N flipped on back faces; black where |N.V| < 0.2, else y kd (kd times the
    texture colour if textured) with y = 1 if N.L > 0.5 else 0.5.
    """
    p = np.asarray(points, float)
    n = _viewer_side(normals, front_facing)
    V = normalize(np.asarray(eye, float) - p)
    L = _light_dir(lights_or_default(lights, eye)[0], p)
    kd = np.asarray(material.kd, float) * texture_colour(material, uv, p.shape)
    y = np.where(np.sum(n * L, axis=-1, keepdims=True) > 0.5, 1.0, 0.5)
    sil = np.abs(np.sum(n * V, axis=-1, keepdims=True)) < 0.2
    return np.clip(np.where(sil, 0.0, y * kd), 0.0, 1.0)


Shader = Callable[..., np.ndarray]
"""(points, normals, eye, lights, material, front_facing, uv) -> colours (N, 3) in [0, 1]."""

SHADERS: dict[str, Shader] = {"phong": shade_phong, "npr": shade_npr}
"""The reference's shadings by name: what a shading model's ``reference`` names."""


def shader_for(shading: str) -> Shader:
    """The exact shading of ``shading``: a shading model's name (``vkpipe.shading.MODELS``,
    read through its ``reference``) or a reference shading's (``"phong"``, ``"npr"``)."""
    model = MODELS.get(shading)
    name = model.reference if model is not None else shading
    if name not in SHADERS:
        raise ValueError(f"shading must be one of {sorted(SHADERS)}, got {shading!r}")
    return SHADERS[name]
