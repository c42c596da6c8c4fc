"""render_reference: a whole contract Scene ray cast exactly (the truth for accuracy).

    from vkpipe.reference import render_reference
    image = render_reference(scene)                 # float (H, W, 3|4) in [0, 1]
    image = render_reference(scene, supersample=4)  # 4×4 rays per pixel, box filter

What is exact and what is a choice (docs/accuracy.md has the measurements):

- Geometry: exact intersections with every contract surface
  (vkpipe.reference.geometry), analytic normals and (u, v).
- Shading: ``phong`` and ``npr`` are the contract's formulas evaluated at the
  exact hit point. ``gouraud`` and ``flat`` are rasterization methods (a
  colour interpolated across a triangle, a triangle's face normal); they have
  no meaning on the continuous surface, so they are rendered as ``phong``,
  the continuous-surface truth: their error against this reference is the
  method's own deviation, which is what an accuracy comparison wants.
- ``interpolation = "affine"`` is a rasterization failure mode too: the
  reference always uses the exact (u, v) of the hit.
- Textures: the checker is evaluated exactly at (u, v). Image textures are
  sampled bilinearly at the exact (u, v) from the full-resolution image
  (repeat addressing, texel centres at (i + ½)/w, row 0 at v = 0); the
  renderer's mipmapping (a filter footprint) is not modelled.
- Transparency: every translucent hit in front of the nearest opaque one is
  composited in exact per-ray depth order (the renderer sorts per object).
- Near/far planes clip on view depth, exactly as the rasterizer's depth range
  (no far plane with ``depth_mode = "reversed_infinite"``).
- ``[image] transparency`` (sorted, unsorted, oit, peel) and
  ``normal_transform = "model"`` choose a rasterizer method or its known
  failure; the reference is the truth they approximate, exact compositing and
  the inverse-transpose normals, whatever they say.
- ``[image] alpha``: background alpha 0, opaque hits 1, translucent layers
  blended like the renderer (a + α_dst (1 − a)). ``samples`` is ignored; use
  ``supersample``. ``srgb``: the linear result is sRGB-encoded at the end
  (after the box filter), as an sRGB target stores it.
- ``supersample = k``: k × k rays per pixel on a regular grid at offsets
  (i + ½)/k − ½, averaged with equal weights (a box filter over the pixel:
  the area average that MSAA approximates with its 4 samples). For odd k the
  middle ray is the pixel centre.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .raycast import RayCamera, RayLight, RayMaterial, RayObject, cast_scene

__all__ = ["ReferenceImage", "render_reference", "scene_to_rays", "trace_scene", "srgb_encode", "to_uint8"]


@dataclass
class ReferenceImage:
    """The result of :func:`trace_scene`.

    image: float (H, W, 3|4) in [0, 1], box-filtered over the k×k rays (what
    ``render_reference`` returns); centre: the same from the rays through the
    pixel centres alone (odd k; for even k it is None) and centre_mask its hit
    mask; coverage: (H, W) the fraction of rays with a hit; sample_masks: (k, k, H, W) bool per ray, the
    hit mask of ray (i, j) at offset ((i + ½)/k − ½, (j + ½)/k − ½) (only with
    keep_samples); seconds: the time it took.
    """

    image: np.ndarray
    centre: np.ndarray | None
    centre_mask: np.ndarray | None
    coverage: np.ndarray
    supersample: int
    sample_masks: np.ndarray | None
    seconds: float


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) applied to values in [0, 1]."""
    c = np.clip(linear, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def _texels(path: str, cache: dict) -> np.ndarray:
    if path not in cache:
        from ..imageio import read_image

        cache[path] = read_image(path)[:, :, :3].astype(np.float64) / 255.0
    return cache[path]


def scene_to_rays(scene) -> tuple[RayCamera, list[RayLight], list[RayObject], tuple]:
    """(camera, lights, objects, background) of a vkpipe.scene.Scene for the ray caster."""
    image, cam = scene.image, scene.camera
    # depth_mode = "reversed_infinite" draws everything beyond the near plane.
    far = float("inf") if getattr(image, "depth_mode", "") == "reversed_infinite" else cam.far
    camera = RayCamera(eye=tuple(cam.eye), lookat=tuple(cam.lookat), vup=tuple(cam.vup), fov=cam.fov,
                       near=cam.near, far=far, width=image.width, height=image.height)
    lights = [RayLight(position=None if li.position is None else tuple(li.position),
                       direction=None if li.direction is None else tuple(li.direction),
                       Le=tuple(li.Le), La=tuple(li.La)) for li in scene.lights]
    cache: dict = {}
    objects = []
    for obj in scene.objects:
        mat = obj.material
        if mat.texture is None:
            texture = None
        elif mat.texture == "checker":
            texture = ("checker", int(mat.checker[0]), int(mat.checker[1]))
        else:
            texture = ("image", _texels(mat.texture, cache))
        objects.append(RayObject(
            surface=obj.surface, params=dict(obj.params),
            material=RayMaterial(kd=tuple(mat.kd), ks=tuple(mat.ks), ka=tuple(mat.ka),
                                 shininess=float(mat.shininess), texture=texture),
            cull=obj.cull, opacity=float(mat.opacity),
            shading="npr" if mat.shading == "npr" else "phong",   # gouraud, flat: the phong truth
            scale=tuple(obj.scale), rotate=(tuple(obj.rotate.axis), float(obj.rotate.angle)),
            translate=tuple(obj.translate)))
    return camera, lights, objects, tuple(image.background)


def trace_scene(scene, supersample: int = 1, *, keep_samples: bool = False) -> ReferenceImage:
    """Ray cast ``scene`` with supersample × supersample rays per pixel; see the module doc."""
    k = int(supersample)
    if k < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    start = time.perf_counter()
    camera, lights, objects, background = scene_to_rays(scene)
    alpha_out = bool(scene.image.alpha)
    H, W = scene.image.height, scene.image.width
    acc = np.zeros((H, W, 4))
    coverage = np.zeros((H, W))
    centre = centre_mask = None
    masks = np.zeros((k, k, H, W), bool) if keep_samples else None
    offsets = (np.arange(k) + 0.5) / k - 0.5
    for j, dy in enumerate(offsets):
        for i, dx in enumerate(offsets):
            res = cast_scene(camera, lights, objects, background, offset=(float(dx), float(dy)),
                             background_alpha=0.0 if alpha_out else 1.0)
            rgba = np.concatenate([res.colour, res.alpha[..., None]], axis=2)
            acc += rgba
            coverage += res.mask
            if masks is not None:
                masks[j, i] = res.mask
            if k % 2 == 1 and i == j == k // 2:
                centre, centre_mask = rgba, res.mask
    n = k * k

    def finish(rgba: np.ndarray) -> np.ndarray:
        rgb = rgba[..., :3]
        if scene.image.srgb:
            rgb = srgb_encode(rgb)
        out = np.concatenate([rgb, rgba[..., 3:]], axis=2) if alpha_out else rgb
        return np.clip(out, 0.0, 1.0)

    return ReferenceImage(image=finish(acc / n), centre=None if centre is None else finish(centre),
                          centre_mask=centre_mask, coverage=coverage / n, supersample=k, sample_masks=masks,
                          seconds=time.perf_counter() - start)


def render_reference(scene, supersample: int = 1) -> np.ndarray:
    """Float image (H, W, 3), or (H, W, 4) with ``[image] alpha``, in [0, 1]: the exact
    render of a vkpipe.scene.Scene, with supersample × supersample rays per pixel."""
    return trace_scene(scene, supersample).image


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Round [0, 1] floats to 8-bit levels as a UNORM target stores them."""
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
