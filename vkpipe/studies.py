"""Stability studies: where the seed's methods fail, measured.

``vkpipe study NAME [-o DIR] [--quick]`` runs one study, ``vkpipe study all``
every one. Each renders its sweep on one warm Renderer, compares every image
with the exact ray-cast reference (vkpipe.reference) -- or, for z-fighting,
with the known answer (the nearer plane must win everywhere) -- and writes
``NAME.csv`` and ``NAME.png`` into the output folder (default
``benchmarks/results/stability``). docs/stability.md collects the results.

Errors are in 8-bit levels (1/255): the mean absolute error per channel over
the pixels both images cover, outside a ±1 px band around the reference
silhouette (``vkpipe.reference.compare``), unless a study says otherwise.

Studies, in the order ``all`` runs them:

- ``zfight``: two parallel planes δ apart, tilted 30°, around view distance
  z = 500 with far = 1000, far/near 10 … 10⁶, depth d16/d24/d32f × standard /
  reversed / reversed_infinite: the fraction of pixels where the far plane
  wins, against the prediction from the format's depth step (per pixel,
  P(both depths round to the same value) = max(0, 1 − ΔD/q)).
- ``normals``: an ellipsoid with M⁻ᵀ and with M against the reference.
- ``translucency``: unsorted / sorted / oit / peel on two intersecting
  spheres and a self-overlapping torus: error and ms per frame.
- ``affine``: a checker plane at grazing angles 10°–80°, affine and
  perspective-correct texture coordinates.
- ``gouraud``: a sphere with shininess 200: peak and mean error against
  tessellation, gouraud vs phong.
- ``degenerate``: NaN/non-unit normals in every surface's vertex buffer
  (sphere poles, cone apex, Möbius seam) and the error near those points
  against elsewhere.
- ``behind``: the camera flying through a sphere and a torus (both faces
  drawn, the near plane cutting them): every frame against the reference.
- ``culling``: the flag with cull back/front/none from both sides: which
  pixels vanish.
- ``faceting``: silhouette (IoU) and shading error against triangle count.
"""
from __future__ import annotations

import csv
import difflib
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .errors import SceneError
from .reference import trace_scene
from .reference.raycast import cast_scene, compare, silhouette_band
from .reference.render import scene_to_rays
from .scene import scene_from_dict

DEFAULT_OUT = "benchmarks/results/stability"
LIGHT = [3.0, 4.0, 5.0]
BACKGROUND = [0.1, 0.1, 0.12]
SPECULAR = {"ks": [0.5, 0.5, 0.5], "ka": [0.2, 0.2, 0.2], "shininess": 50.0}


def _log(message: str) -> None:
    print(f"vkpipe study: {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------
# Shared machinery

def reference_of(scene) -> tuple[np.ndarray, np.ndarray]:
    """(image (H, W, 3) float, mask (H, W) bool): one ray per pixel centre."""
    ref = trace_scene(scene, 1)
    return ref.image[..., :3], ref.centre_mask


def error_vs_reference(image: np.ndarray, scene, ref=None) -> dict:
    """compare() of a render with the scene's reference, errors in 1/255."""
    ref_image, ref_mask = reference_of(scene) if ref is None else ref
    result = compare(image, ref_image, ref_mask, background=tuple(scene.image.background))
    return {"mean_255": result["mean_abs_error"] * 255.0, "max_255": result["max_abs_error"] * 255.0,
            "iou": result["iou"], "n_compared": result["n_compared"]}


def _timed_render(renderer, scene, frames: int) -> tuple[np.ndarray, float]:
    """The image and the median wall time of ``frames`` renders (ms), after one warm-up."""
    image = renderer.render(scene)
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        renderer.render(scene)
        times.append((time.perf_counter() - start) * 1e3)
    return image, statistics.median(times) if times else float("nan")


def write_csv(rows: Sequence[dict], path: Path) -> Path:
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return path


def _pyplot():
    from .extras import pyplot

    return pyplot(purpose="vkpipe study (charts)")


def _save(fig, path: Path) -> Path:
    plt = _pyplot()
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return path


def _show_images(axes, images: Sequence[np.ndarray], titles: Sequence[str]) -> None:
    for ax, image, title in zip(axes, images, titles):
        ax.imshow(image, interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])


def _floor(x: float, lo: float = 1e-2) -> float:
    return max(float(x), lo)


# ---------------------------------------------------------------------------
# 1. z-fighting

ZF_DISTANCE = 500.0      # view distance of the planes' centre
ZF_FAR = 1000.0
ZF_TILT = 30.0           # degrees the planes are tilted about x (depth varies across the image)
ZF_FORMATS = (("d16", "standard"), ("d16", "reversed"), ("d24", "standard"), ("d24", "reversed"),
              ("d32f", "standard"), ("d32f", "reversed"), ("d32f", "reversed_infinite"))
ZF_RATIOS = (10.0, 1e2, 1e3, 1e4, 1e5, 1e6)
ZF_GAPS = (1e-3, 1e-2, 1e-1, 1.0)
ZF_QUICK_RATIOS = (10.0, 1e4, 1e6)
ZF_QUICK_GAPS = (1e-3,)


def _zf_normal() -> np.ndarray:
    a = math.radians(ZF_TILT)
    return np.array([0.0, math.sin(a), math.cos(a)])   # the planes' normal, toward the camera side


def zfight_scene(depth: str, depth_mode: str, near: float, gap: float, size: int = 64,
                 far: float = ZF_FAR, distance: float = ZF_DISTANCE):
    """A red plane through (0, 0, −distance) drawn first, a green one ``gap`` nearer
    (along the normal) drawn second, both tilted ZF_TILT° about x; the camera at the
    origin looks down −z. Every pixel must be green."""
    n = _zf_normal()

    def plane(offset, kd):
        centre = np.array([0.0, 0.0, -distance]) + offset * n
        return {"surface": "plane", "width": 4 * distance, "height": 4 * distance, "tessellation": [1, 1],
                # the plane's normal +y rotated by (90° − tilt) about x gives n
                "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0 - ZF_TILT},
                "translate": [float(c) for c in centre],
                "material": {"kd": kd, "ks": [0.0, 0.0, 0.0], "ka": [0.0, 0.0, 0.0]}}
    return scene_from_dict({
        "image": {"width": size, "height": size, "depth": depth, "depth_mode": depth_mode},
        "camera": {"eye": [0.0, 0.0, 0.0], "lookat": [0.0, 0.0, -1.0], "near": near, "far": far},
        "light": [{"direction": [0.0, 0.0, 1.0], "La": [0.0, 0.0, 0.0]}],
        "object": [plane(0.0, [1.0, 0.0, 0.0]), plane(gap, [0.0, 1.0, 0.0])]})


def zfight_wrong_fraction(image: np.ndarray) -> float:
    """Pixels where the far (red) plane shows instead of the near (green) one."""
    return float((image[..., 0].astype(int) >= image[..., 1].astype(int)).mean())


def _depth_value(z: np.ndarray, near: float, far: float, mode: str) -> np.ndarray:
    if mode == "standard":
        return far * (z - near) / (z * (far - near))
    if mode == "reversed":
        return near * (far - z) / (z * (far - near))
    return near / z


def _depth_step(value: np.ndarray, depth: str) -> np.ndarray:
    if depth == "d16":
        return np.full_like(value, 2.0 ** -16)
    if depth == "d24":
        return np.full_like(value, 2.0 ** -24)
    return np.spacing(np.abs(value).astype(np.float32)).astype(np.float64)


def zfight_prediction(scene, gap: float) -> tuple[float, float]:
    """(predicted wrong fraction, resolvable Δz at the centre) for zfight_scene.

    Per pixel: the exact view depths of both planes along the pixel-centre ray,
    their depth values D1, D2 and the format's step q at D; if the phase of the
    rounding is uniform, both round to one value (the far plane wins the tie)
    with probability max(0, 1 − |D1 − D2|/q)."""
    image, cam = scene.image, scene.camera
    h, w = image.height, image.width
    t = math.tan(math.radians(cam.fov) / 2.0)
    xs = ((np.arange(w) + 0.5) / w * 2.0 - 1.0) * t * (w / h)
    ys = (1.0 - (np.arange(h) + 0.5) / h * 2.0) * t
    dx, dy = np.meshgrid(xs, ys)
    d = np.stack([dx, dy, -np.ones_like(dx)], axis=-1)
    n = _zf_normal()
    mode, fmt = image.depth_mode, image.depth
    zs = []
    for offset in (0.0, gap):
        c = float(np.dot(n, np.array([0.0, 0.0, -ZF_DISTANCE]) + offset * n))
        tt = c / (d @ n)
        zs.append(tt)                       # view depth = t · 1 (d_z = −1)
    d1 = _depth_value(zs[0], cam.near, cam.far, mode)
    d2 = _depth_value(zs[1], cam.near, cam.far, mode)
    q = _depth_step(d1, fmt)
    wrong = np.clip(1.0 - np.abs(d1 - d2) / q, 0.0, 1.0)
    # resolvable separation at the distance: q / |dD/dz|
    z = ZF_DISTANCE
    eps = z * 1e-6
    slope = abs(_depth_value(np.array(z + eps), cam.near, cam.far, mode)
                - _depth_value(np.array(z - eps), cam.near, cam.far, mode)) / (2 * eps)
    dz = float(_depth_step(np.array(_depth_value(np.array(z), cam.near, cam.far, mode)), fmt) / slope)
    return float(wrong.mean()), dz


def zfight_theory_dz(depth: str, depth_mode: str, near: float, z: float = ZF_DISTANCE) -> float:
    """The textbook resolution: z²/(near·2^bits) (UNORM, standard float), z·2⁻²³ (reversed float)."""
    if depth == "d32f" and depth_mode != "standard":
        return z * 2.0 ** -23
    bits = 16 if depth == "d16" else 24
    return z * z / (near * 2.0 ** bits)


def study_zfight(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (24 if quick else 96)
    ratios = ZF_QUICK_RATIOS if quick else ZF_RATIOS
    gaps = ZF_QUICK_GAPS if quick else ZF_GAPS
    rows = []
    for depth, mode in ZF_FORMATS:
        for gap in gaps:
            for ratio in ratios:
                near = ZF_FAR / ratio
                scene = zfight_scene(depth, mode, near, gap, size)
                measured = zfight_wrong_fraction(renderer.render(scene))
                predicted, dz = zfight_prediction(scene, gap)
                rows.append({"depth": depth, "depth_mode": mode, "far_over_near": ratio, "near": near,
                             "far": ZF_FAR, "distance": ZF_DISTANCE, "gap": gap,
                             "measured_wrong": measured, "predicted_wrong": predicted,
                             "resolvable_dz": dz, "theory_dz": zfight_theory_dz(depth, mode, near)})
        _log(f"zfight: {depth} {mode} done")
    write_csv(rows, out_dir / "zfight.csv")

    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    gap0 = gaps[0]
    colours = plt.get_cmap("tab10")
    markers = ("o", "v", "s", "^", "D", "P", "x")
    for k, (depth, mode) in enumerate(ZF_FORMATS):
        sel = [r for r in rows if r["depth"] == depth and r["depth_mode"] == mode and r["gap"] == gap0]
        xs = [r["far_over_near"] * (1.0 + 0.06 * (k - 3)) for r in sel]   # spread overlapping markers
        style = dict(color=colours(k), marker=markers[k], ms=6, mfc="none", lw=0)
        axes[0].plot(xs, [r["measured_wrong"] for r in sel], label=f"{depth} {mode}", **style)
        axes[0].plot(xs, [r["predicted_wrong"] for r in sel], "-", color=colours(k), lw=1, alpha=0.6)
        mine = [r for r in rows if r["depth"] == depth and r["depth_mode"] == mode]
        axes[1].plot([r["predicted_wrong"] for r in mine], [r["measured_wrong"] for r in mine], **style)
        axes[2].plot([r["far_over_near"] for r in sel], [r["resolvable_dz"] for r in sel], color=colours(k),
                     marker=markers[k], mfc="none", lw=1)
    ratios_line = np.array(ratios)
    axes[2].plot(ratios_line, ZF_DISTANCE ** 2 / (ZF_FAR / ratios_line * 2.0 ** 24), "k--", lw=0.8,
                 label="z²/(near·2²⁴)")
    axes[2].plot(ratios_line, np.full_like(ratios_line, ZF_DISTANCE * 2.0 ** -23), "k:", lw=0.8, label="z·2⁻²³")
    axes[2].axhline(gap0, color="grey", lw=0.6)
    axes[2].set_xscale("log")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("far / near")
    axes[2].set_ylabel("resolvable Δz at z = 500 (scene units)")
    axes[2].legend(fontsize=7)
    axes[2].grid(True, lw=0.3)
    axes[0].set_xscale("log")
    axes[0].set_xlabel("far / near (far = 1000, planes at ~500)")
    axes[0].set_ylabel(f"wrong pixels (δ = {gap0:g}); dots measured, lines predicted")
    axes[0].legend(fontsize=7)
    axes[0].grid(True, lw=0.3)
    axes[1].plot([0, 1], [0, 1], "k--", lw=0.8)
    axes[1].set_xlabel("predicted wrong fraction")
    axes[1].set_ylabel("measured wrong fraction")
    axes[1].set_title(f"all δ in {', '.join(f'{g:g}' for g in gaps)}", fontsize=8)
    axes[1].grid(True, lw=0.3)
    fig.suptitle("z-fighting: two planes δ apart, measured vs predicted", fontsize=10)
    _save(fig, out_dir / "zfight.png")

    def at(depth, mode, ratio=1e4):
        return next(r["measured_wrong"] for r in rows if r["depth"] == depth and r["depth_mode"] == mode
                    and r["gap"] == gap0 and r["far_over_near"] == ratio)
    headline = (f"far/near 1e4, δ = {gap0:g} at z ≈ {ZF_DISTANCE:g}: wrong pixels standard d24 "
                f"{at('d24', 'standard'):.0%}, standard d32f {at('d32f', 'standard'):.0%}, reversed d32f "
                f"{at('d32f', 'reversed'):.0%}; theory Δz {zfight_theory_dz('d24', 'standard', 0.1):.3g} vs "
                f"{zfight_theory_dz('d32f', 'reversed', 0.1):.3g}")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 7. normals under non-uniform scaling

NORMAL_STRETCH = (1.0, 1.25, 1.6, 2.0, 3.0)


def ellipsoid_scene(stretch: float, normal_transform: str, size: int = 96):
    return scene_from_dict({
        "image": {"width": size, "height": size, "normal_transform": normal_transform},
        "camera": {"eye": [0.0, 0.0, 4.5 + stretch]}, "light": [{"position": LIGHT}],
        "object": [{"surface": "sphere", "tessellation": [128, 64], "scale": [stretch, 0.7, 1.0],
                    "rotate": {"axis": [0.0, 0.0, 1.0], "angle": 30.0}, "material": SPECULAR}]})


def study_normals(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 160)
    stretches = (1.0, 1.6) if quick else NORMAL_STRETCH
    rows, last = [], None
    for s in stretches:
        ref = reference_of(ellipsoid_scene(s, "inverse_transpose", size))
        images = {}
        for nt in ("inverse_transpose", "model"):
            scene = ellipsoid_scene(s, nt, size)
            images[nt] = renderer.render(scene)
            rows.append({"stretch_x": s, "scale": f"{s:g} 0.7 1", "normal_transform": nt,
                         **error_vs_reference(images[nt], scene, ref)})
        last = (ref[0], images)
    write_csv(rows, out_dir / "normals.csv")
    plt = _pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for nt, style in (("inverse_transpose", "o-"), ("model", "s-")):
        sel = [r for r in rows if r["normal_transform"] == nt]
        ax.plot([r["stretch_x"] for r in sel], [_floor(r["mean_255"]) for r in sel], style,
                label=f"{nt} mean")
        ax.plot([r["stretch_x"] for r in sel], [_floor(r["max_255"]) for r in sel], style, alpha=0.4,
                label=f"{nt} max")
    ax.set_yscale("log")
    ax.set_xlabel("scale x (y = 0.7, z = 1)")
    ax.set_ylabel("error vs reference (1/255)")
    ax.legend(fontsize=6)
    ax.grid(True, lw=0.3)
    axes = [fig.add_subplot(1, 4, k) for k in (2, 3, 4)]
    _show_images(axes, [last[0], last[1]["inverse_transpose"], last[1]["model"]],
                 ["reference", "normal_transform = inverse_transpose", "normal_transform = model"])
    fig.suptitle(f"normals under non-uniform scaling (scale x = {stretches[-1]:g})", fontsize=10)
    _save(fig, out_dir / "normals.png")
    worst = [r for r in rows if r["stretch_x"] == stretches[-1]]
    right = next(r for r in worst if r["normal_transform"] == "inverse_transpose")
    wrong = next(r for r in worst if r["normal_transform"] == "model")
    headline = (f"scale [{stretches[-1]:g}, 0.7, 1]: mean error M⁻ᵀ {right['mean_255']:.2f}/255, "
                f"M {wrong['mean_255']:.1f}/255 (max {right['max_255']:.0f} vs {wrong['max_255']:.0f})")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 8. translucency order

TRANSPARENCY_MODES = ("unsorted", "sorted", "oit", "peel")
_SPHERES = [({"radius": 0.8}, [-0.45, 0.0, 0.0], [0.9, 0.25, 0.2], 0.5),
            ({"radius": 0.8}, [0.45, 0.1, 0.3], [0.2, 0.35, 0.9], 0.6)]


def translucent_scene(name: str, transparency: str, size: int = 128):
    """The scenes of tests/test_transparency_modes.py: two intersecting translucent
    spheres (both faces), or a translucent torus tilted 60° toward the camera."""
    if name == "spheres":
        objects = [{"surface": "sphere", **p, "translate": t, "cull": "none", "tessellation": [128, 64],
                    "material": dict(SPECULAR, kd=kd, opacity=a)} for p, t, kd, a in _SPHERES]
    else:
        objects = [{"surface": "torus", "R": 1.0, "r": 0.35, "cull": "none", "tessellation": [192, 96],
                    "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 60.0},
                    "material": dict(SPECULAR, kd=[0.8, 0.5, 0.2], opacity=0.5)}]
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND, "transparency": transparency},
        "camera": {"eye": [0.0, 0.6, 4.0], "near": 1.0, "far": 20.0}, "light": [{"position": LIGHT}],
        "object": objects})


def study_translucency(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 256)
    frames = 1 if quick else 10
    rows, pictures = [], {}
    for name in ("spheres", "torus"):
        ref = reference_of(translucent_scene(name, "sorted", size))
        pictures[(name, "reference")] = ref[0]
        for mode in TRANSPARENCY_MODES:
            scene = translucent_scene(name, mode, size)
            image, ms = _timed_render(renderer, scene, frames)
            stats: dict = {}
            renderer.render(scene, stats=stats)
            pictures[(name, mode)] = image
            rows.append({"scene": name, "transparency": mode, "width": size, "height": size,
                         "ms_per_frame": ms, "peel_layers_drawn": stats.get("peel_layers_drawn"),
                         **error_vs_reference(image, scene, ref)})
        _log(f"translucency: {name} done")
    write_csv(rows, out_dir / "translucency.csv")
    plt = _pyplot()
    fig, axes = plt.subplots(2, 6, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1.6, 1, 1, 1, 1, 1]})
    for i, name in enumerate(("spheres", "torus")):
        sel = [r for r in rows if r["scene"] == name]
        ax = axes[i, 0]
        x = np.arange(len(sel))
        ax.bar(x, [r["mean_255"] for r in sel], color="tab:red")
        ax.set_xticks(x)
        ax.set_xticklabels([f"{r['transparency']}\n{r['ms_per_frame']:.0f} ms" for r in sel], fontsize=7)
        ax.set_ylabel("mean error (1/255)", fontsize=8)
        ax.set_title(f"{name}: error and ms/frame at {size}²", fontsize=8)
        labels = ("reference",) + TRANSPARENCY_MODES
        _show_images(axes[i, 1:], [pictures[(name, m)] for m in labels],
                     [m if m == "reference" else f"{m} {r['mean_255']:.1f}"
                      for m, r in zip(labels, [None] + sel)])
    fig.suptitle("translucency order against the exact per-ray composite", fontsize=10)
    _save(fig, out_dir / "translucency.png")
    parts = []
    for name in ("spheres", "torus"):
        parts.append(f"{name}: " + ", ".join(
            f"{r['transparency']} {r['mean_255']:.1f}/255 {r['ms_per_frame']:.0f} ms"
            for r in rows if r["scene"] == name))
    return {"rows": rows, "headline": "; ".join(parts)}


# ---------------------------------------------------------------------------
# 4. affine textures

AFFINE_ANGLES = (10, 20, 30, 40, 50, 60, 70, 80)


def checker_plane_scene(angle: float, interpolation: str, size: int = 128, tessellation=(1, 1)):
    """A 2 × 2 checker plane (y = 0) seen from elevation ``angle`` degrees at distance 3."""
    a = math.radians(angle)
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND},
        "camera": {"eye": [0.0, 3.0 * math.sin(a), 3.0 * math.cos(a)], "fov": 40.0, "near": 0.5, "far": 20.0},
        "light": [{"direction": [0.0, 1.0, 0.0], "La": [1.0, 1.0, 1.0]}],
        "object": [{"surface": "plane", "tessellation": list(tessellation),
                    "material": {"kd": [0.6, 0.6, 0.6], "ka": [0.3, 0.3, 0.3], "ks": [0.0, 0.0, 0.0],
                                 "texture": "checker", "checker": [8, 8],
                                 "interpolation": interpolation}}]})


def study_affine(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 160)
    angles = (10, 45, 80) if quick else AFFINE_ANGLES
    rows, pictures = [], {}
    for angle in angles:
        ref = reference_of(checker_plane_scene(angle, "perspective", size))
        pictures[(angle, "reference")] = ref[0]
        for interp in ("perspective", "affine"):
            scene = checker_plane_scene(angle, interp, size)
            image = renderer.render(scene)
            pictures[(angle, interp)] = image
            rows.append({"elevation_deg": angle, "interpolation": interp, "tessellation": "1 1",
                         **error_vs_reference(image, scene, ref)})
    write_csv(rows, out_dir / "affine.csv")
    plt = _pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for interp, style in (("perspective", "o-"), ("affine", "s-")):
        sel = [r for r in rows if r["interpolation"] == interp]
        ax.plot([r["elevation_deg"] for r in sel], [_floor(r["mean_255"]) for r in sel], style, label=interp)
    ax.set_yscale("log")
    ax.set_xlabel("elevation above the plane (degrees)")
    ax.set_ylabel("mean error vs reference (1/255)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    show = angles[len(angles) // 2 - 1] if len(angles) > 3 else angles[0]
    _show_images([fig.add_subplot(1, 4, k) for k in (2, 3, 4)],
                 [pictures[(show, m)] for m in ("reference", "perspective", "affine")],
                 [f"reference {show}°", "perspective", "affine"])
    fig.suptitle("affine vs perspective-correct texture coordinates (a 2-triangle checker plane)", fontsize=10)
    _save(fig, out_dir / "affine.png")
    low = [r for r in rows if r["elevation_deg"] == angles[0]]
    aff = next(r for r in low if r["interpolation"] == "affine")
    per = next(r for r in low if r["interpolation"] == "perspective")
    high = next(r for r in rows if r["elevation_deg"] == angles[-1] and r["interpolation"] == "affine")
    headline = (f"at {angles[0]}° elevation: affine {aff['mean_255']:.1f}/255, perspective "
                f"{per['mean_255']:.2f}/255; affine at {angles[-1]}°: {high['mean_255']:.1f}/255")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 2. Gouraud's lost highlights

GOURAUD_M = (4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)


def highlight_sphere_scene(m: int, shading: str, size: int = 128):
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND},
        "camera": {"eye": [0.0, 0.0, 4.0]}, "light": [{"position": [2.0, 3.0, 5.0]}],
        "object": [{"surface": "sphere", "tessellation": [m, max(2, m // 2)],
                    "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0},
                    "material": {"kd": [0.6, 0.25, 0.2], "ks": [0.8, 0.8, 0.8], "shininess": 200.0,
                                 "shading": shading}}]})


def study_gouraud(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 160)
    ms_ = (4, 16) if quick else GOURAUD_M
    ref = reference_of(highlight_sphere_scene(8, "phong", size))
    rows, pictures = [], {}
    for m in ms_:
        for shading in ("gouraud", "phong"):
            scene = highlight_sphere_scene(m, shading, size)
            image = renderer.render(scene)
            pictures[(m, shading)] = image
            rows.append({"m": m, "n": max(2, m // 2), "triangles": 2 * m * max(2, m // 2), "shading": shading,
                         "shininess": 200, **error_vs_reference(image, scene, ref)})
    write_csv(rows, out_dir / "gouraud.csv")
    plt = _pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for shading, colour in (("gouraud", "tab:orange"), ("phong", "tab:blue")):
        sel = [r for r in rows if r["shading"] == shading]
        ax.plot([r["triangles"] for r in sel], [_floor(r["max_255"]) for r in sel], "s--", color=colour,
                label=f"{shading} peak")
        ax.plot([r["triangles"] for r in sel], [_floor(r["mean_255"]) for r in sel], "o-", color=colour,
                label=f"{shading} mean")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles")
    ax.set_ylabel("error vs reference (1/255)")
    ax.legend(fontsize=6)
    ax.grid(True, lw=0.3)
    show = 16 if 16 in ms_ else ms_[0]
    _show_images([fig.add_subplot(1, 4, k) for k in (2, 3, 4)],
                 [ref[0], pictures[(show, "gouraud")], pictures[(show, "phong")]],
                 ["reference", f"gouraud [{show}, {show // 2}]", f"phong [{show}, {show // 2}]"])
    fig.suptitle("Gouraud's lost highlights: sphere, shininess 200", fontsize=10)
    _save(fig, out_dir / "gouraud.png")
    g = next(r for r in rows if r["m"] == show and r["shading"] == "gouraud")
    p = next(r for r in rows if r["m"] == show and r["shading"] == "phong")
    fine = next(r for r in rows if r["m"] == ms_[-1] and r["shading"] == "gouraud")
    headline = (f"[{show}, {show // 2}]: peak error gouraud {g['max_255']:.0f}/255 vs phong {p['max_255']:.0f}/255 "
                f"(mean {g['mean_255']:.1f} vs {p['mean_255']:.1f}); gouraud at [{ms_[-1]}, {ms_[-1] // 2}] "
                f"peak {fine['max_255']:.0f}")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 6. degenerate normals

DEGENERATE_SIZES = ((3, 2), (3, 3), (4, 2), (5, 3), (8, 4), (16, 8), (64, 32), (257, 129))


def normal_defects(surface_name: str, m: int, n: int) -> dict:
    """NaN/inf anywhere in the tessellated vertex buffer, and normals off unit length."""
    from .surfaces import make_surface, tessellate

    mesh = tessellate(make_surface(surface_name, {}), m, n)
    vertices = mesh.interleaved()
    length = np.linalg.norm(mesh.normals.astype(np.float64), axis=1)
    return {"surface": surface_name, "m": m, "n": n, "vertices": mesh.vertex_count,
            "non_finite": int((~np.isfinite(vertices)).sum()),
            "max_unit_error": float(np.nanmax(np.abs(length - 1.0))) if length.size else 0.0}


def _degenerate_scenes(size: int):
    """(name, scene, region function of (uv) -> near-the-degenerate-point mask)."""
    def scene(obj, eye):
        return scene_from_dict({"image": {"width": size, "height": size, "background": BACKGROUND},
                                "camera": {"eye": eye}, "light": [{"position": LIGHT}], "object": [obj]})
    return [
        ("sphere pole", scene({"surface": "sphere", "tessellation": [32, 16], "material": SPECULAR},
                              [0.0, 1.5, 3.6]),
         lambda uv: (uv[..., 1] < 0.12) | (uv[..., 1] > 0.88)),
        ("cone apex", scene({"surface": "cone", "tessellation": [32, 8], "material": SPECULAR},
                            [0.0, -2.0, 4.0]),
         lambda uv: uv[..., 1] > 0.8),
        ("mobius seam", scene({"surface": "mobius", "tessellation": [64, 8], "material": SPECULAR,
                               "rotate": {"axis": [1.0, 0.0, 0.0], "angle": -60.0}},
                              [0.0, 0.0, 3.0]),
         lambda uv: (uv[..., 0] < 0.06) | (uv[..., 0] > 0.94)),
    ]


def study_degenerate(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    from .surfaces import SURFACES

    size = size or (32 if quick else 160)
    sizes = DEGENERATE_SIZES[:4] if quick else DEGENERATE_SIZES
    rows = []
    for name in SURFACES:
        for m, n in sizes:
            rows.append({"kind": "buffer", **normal_defects(name, m, n)})
    pictures = []
    for name, scene, region_of in _degenerate_scenes(size):
        camera, lights, objects, background = scene_to_rays(scene)
        cast = cast_scene(camera, lights, objects, background)
        image = renderer.render(scene)
        mask = cast.mask
        covered = np.any(np.abs(image.astype(float) / 255.0 - np.asarray(BACKGROUND)) > 1 / 255, axis=-1)
        keep = mask & covered & ~silhouette_band(mask)
        region = np.zeros_like(mask)
        finite = np.isfinite(cast.uv).all(axis=-1)
        region[finite] = region_of(cast.uv[finite])
        err = np.abs(image.astype(float) / 255.0 - cast.colour).max(axis=-1) * 255.0
        near, rest = err[keep & region], err[keep & ~region]
        rows.append({"kind": "render", "surface": name, "pixels_near": int(near.size),
                     "pixels_elsewhere": int(rest.size),
                     "mean_near_255": float(near.mean()) if near.size else 0.0,
                     "mean_elsewhere_255": float(rest.mean()) if rest.size else 0.0,
                     "max_near_255": float(near.max()) if near.size else 0.0,
                     "max_elsewhere_255": float(rest.max()) if rest.size else 0.0})
        pictures.append((name, image, np.where(keep, err, 0.0), region & keep))
    write_csv(rows, out_dir / "degenerate.csv")
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(9, 6))
    for k, (name, image, err, region) in enumerate(pictures):
        axes[0, k].imshow(image)
        axes[0, k].contour(region, levels=[0.5], colors="cyan", linewidths=0.6)
        axes[0, k].set_title(f"{name} (cyan: the region near it)", fontsize=8)
        im = axes[1, k].imshow(err, cmap="magma", vmin=0, vmax=max(8.0, float(err.max())))
        axes[1, k].set_title("|render − reference| (1/255)", fontsize=8)
        fig.colorbar(im, ax=axes[1, k], fraction=0.046)
        for ax in axes[:, k]:
            ax.set_xticks([])
            ax.set_yticks([])
    bad = sum(r["non_finite"] for r in rows if r["kind"] == "buffer")
    fig.suptitle(f"degenerate normals: {bad} non-finite values in {len(SURFACES)} surfaces × {len(sizes)} grids",
                 fontsize=10)
    _save(fig, out_dir / "degenerate.png")
    worst = max(r["max_unit_error"] for r in rows if r["kind"] == "buffer")
    rend = [r for r in rows if r["kind"] == "render"]
    headline = (f"{bad} NaN/inf values in every vertex buffer (max |‖n‖ − 1| {worst:.1e}); mean error near vs "
                "elsewhere: " + ", ".join(f"{r['surface']} {r['mean_near_255']:.2f} vs {r['mean_elsewhere_255']:.2f}"
                                          for r in rend))
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 5. geometry behind the eye

def flythrough_scene(name: str, eye_z: float, size: int = 96):
    """The camera on the z axis at ``eye_z`` looking down −z, through a sphere
    (radius 1 at the origin) or along a torus' tube cross-section, both faces drawn."""
    if name == "sphere":
        obj = {"surface": "sphere", "tessellation": [256, 128], "cull": "none", "material": SPECULAR}
        eye = [0.05, 0.1, eye_z]
    else:
        obj = {"surface": "torus", "R": 1.0, "r": 0.4, "tessellation": [256, 128], "cull": "none",
               "rotate": {"axis": [0.0, 1.0, 0.0], "angle": 90.0}, "material": SPECULAR}
        eye = [0.0, 1.0, eye_z]   # through the tube at (0, 1, 0)
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND},
        "camera": {"eye": eye, "lookat": [eye[0], eye[1], eye_z - 1.0], "near": 0.1, "far": 20.0},
        "light": [{"position": LIGHT}], "object": [obj]})


FLY_EYES = tuple(np.round(np.linspace(2.5, -2.5, 21), 3))
FLY_QUICK_EYES = (1.5, 1.05, 0.5, -0.95)


def study_behind(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 128)
    eyes = FLY_QUICK_EYES if quick else FLY_EYES
    rows, pictures = [], []
    for name in ("sphere", "torus"):
        for z in eyes:
            scene = flythrough_scene(name, float(z), size)
            image = renderer.render(scene)
            ref = reference_of(scene)
            result = error_vs_reference(image, scene, ref)
            rows.append({"object": name, "eye_z": float(z), **result})
            pictures.append((name, float(z), ref[0], image))
        _log(f"behind: {name} done")
    write_csv(rows, out_dir / "behind.csv")
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 4.4))
    ax = fig.add_subplot(1, 3, 1)
    for name, colour in (("sphere", "tab:blue"), ("torus", "tab:orange")):
        sel = [r for r in rows if r["object"] == name]
        ax.plot([r["eye_z"] for r in sel], [r["mean_255"] for r in sel], "o-", color=colour, label=f"{name} mean")
        ax.plot([r["eye_z"] for r in sel], [(1 - r["iou"]) * 100 for r in sel], "x:", color=colour,
                label=f"{name} (1 − IoU) × 100")
    ax.axvspan(-1.0, 1.0, color="grey", alpha=0.12, lw=0)
    ax.set_xlabel("eye z (object spans −1 … 1; near = 0.1)")
    ax.set_ylabel("mean error (1/255) / (1 − IoU)·100")
    ax.legend(fontsize=6)
    ax.grid(True, lw=0.3)
    # the near-plane cut entering the sphere, the eye inside it, the torus tube from outside and inside
    show = []
    for name, target in (("sphere", 1.0), ("sphere", 0.5), ("torus", 1.25), ("torus", 0.0)):
        mine = [p for p in pictures if p[0] == name]
        pick = min(mine, key=lambda p: abs(p[1] - target))
        show.append((f"{pick[0]} z={pick[1]:g}", pick[2], pick[3]))
    for k, (title, ref_img, image) in enumerate(show):
        a1 = fig.add_subplot(2, 6, 3 + k)
        a2 = fig.add_subplot(2, 6, 9 + k)
        _show_images([a1, a2], [ref_img, image], [f"ref {title}", "render"])
    fig.suptitle("camera flying through objects (both faces, near-plane cut): every frame vs the reference",
                 fontsize=10)
    _save(fig, out_dir / "behind.png")
    worst_mean = max(r["mean_255"] for r in rows)
    worst_iou = min(r["iou"] for r in rows)
    headline = (f"{len(rows)} frames: worst mean error {worst_mean:.2f}/255, worst IoU {worst_iou:.4f}, "
                f"worst max {max(r['max_255'] for r in rows):.0f}/255")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 9. culling open surfaces

def flag_scene(cull: str, side: str, size: int = 96):
    z = 3.2 if side == "front" else -3.2
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND},
        "camera": {"eye": [1.6, 0.4, z], "lookat": [0.0, 0.0, 0.0]},
        "light": [{"position": [0.0, 3.0, 4.0]}, {"position": [0.0, 3.0, -4.0]}],
        "object": [{"surface": "flag", "tessellation": [96, 8], "D": 0.25, "K": 8.0, "cull": cull,
                    "translate": [-1.0, -0.6, 0.0], "material": {"kd": [0.8, 0.3, 0.2], "texture": "checker"}}]})


def study_culling(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 128)
    rows, pictures = [], {}
    for side in ("front", "back"):
        truth_scene = flag_scene("none", side, size)
        ref = reference_of(truth_scene)
        for cull in ("none", "back", "front"):
            scene = flag_scene(cull, side, size)
            image = renderer.render(scene)
            pictures[(side, cull)] = image
            covered = np.any(np.abs(image.astype(float) / 255.0 - np.asarray(BACKGROUND)) > 1 / 255, axis=-1)
            truth = ref[1]
            vanished = truth & ~covered
            rows.append({"seen_from": side, "cull": cull, "flag_pixels": int(truth.sum()),
                         "vanished_pixels": int(vanished.sum()),
                         "vanished_fraction": float(vanished.sum() / max(1, truth.sum())),
                         **error_vs_reference(image, truth_scene, ref)})
    write_csv(rows, out_dir / "culling.csv")
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(8, 5.6))
    for i, side in enumerate(("front", "back")):
        sel = {r["cull"]: r for r in rows if r["seen_from"] == side}
        _show_images(axes[i], [pictures[(side, c)] for c in ("none", "back", "front")],
                     [f"from the {side}, cull {c}: {sel[c]['vanished_fraction']:.0%} gone"
                      for c in ("none", "back", "front")])
    fig.suptitle("back-face culling on an open surface (the waving flag)", fontsize=10)
    _save(fig, out_dir / "culling.png")
    headline = "; ".join(f"from the {r['seen_from']}, cull {r['cull']}: {r['vanished_fraction']:.0%} vanish"
                         for r in rows)
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# 3. faceting

FACET_M = (4, 6, 8, 12, 16, 24, 32, 64, 128)


def facet_scene(name: str, m: int, shading: str, size: int = 128):
    if name == "sphere":
        obj = {"surface": "sphere", "tessellation": [m, max(2, m // 2)]}
    else:
        obj = {"surface": "torus", "tessellation": [m, max(3, m // 2)],
               "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 60.0}}
    obj["material"] = dict(SPECULAR, shading=shading)
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": BACKGROUND},
        "camera": {"eye": [0.0, 0.0, 4.0]}, "light": [{"position": LIGHT}], "object": [obj]})


def study_faceting(renderer, out_dir: Path, quick: bool = False, size: int | None = None) -> dict:
    size = size or (32 if quick else 160)
    ms_ = (4, 16) if quick else FACET_M
    frames = 1 if quick else 5
    rows = []
    for name in ("sphere", "torus"):
        ref = reference_of(facet_scene(name, 8, "phong", size))
        for shading in ("flat", "phong"):
            for m in ms_:
                scene = facet_scene(name, m, shading, size)
                image, ms = _timed_render(renderer, scene, frames)
                stats: dict = {}
                renderer.render(scene, stats=stats)
                rows.append({"scene": name, "shading": shading, "m": m, "triangles": stats["triangles"],
                             "ms_per_frame": ms, **error_vs_reference(image, scene, ref)})
        _log(f"faceting: {name} done")
    write_csv(rows, out_dir / "faceting.csv")
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, colour in (("sphere", "tab:blue"), ("torus", "tab:orange")):
        for shading, style in (("flat", "s--"), ("phong", "o-")):
            sel = [r for r in rows if r["scene"] == name and r["shading"] == shading]
            axes[0].plot([r["triangles"] for r in sel], [_floor(r["mean_255"]) for r in sel], style,
                         color=colour, label=f"{name} {shading}")
        sel = [r for r in rows if r["scene"] == name and r["shading"] == "phong"]
        axes[1].plot([r["triangles"] for r in sel], [_floor(1 - r["iou"], 1e-5) for r in sel], "o-",
                     color=colour, label=name)
    for ax, label in ((axes[0], "shading: mean error (1/255)"), (axes[1], "silhouette: 1 − IoU")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("triangles")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
        ax.grid(True, lw=0.3)
    fig.suptitle("faceting: error against triangle count (fixed tessellation, N = M/2)", fontsize=10)
    _save(fig, out_dir / "faceting.png")
    coarse = next(r for r in rows if r["scene"] == "sphere" and r["shading"] == "phong" and r["m"] == ms_[0])
    fine = next(r for r in rows if r["scene"] == "sphere" and r["shading"] == "phong" and r["m"] == ms_[-1])
    headline = (f"sphere phong: {coarse['triangles']} triangles mean {coarse['mean_255']:.1f}/255, IoU "
                f"{coarse['iou']:.3f}; {fine['triangles']} triangles mean {fine['mean_255']:.2f}/255, IoU "
                f"{fine['iou']:.4f}")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# Command line

STUDIES: dict[str, Callable] = {
    "zfight": study_zfight,
    "normals": study_normals,
    "translucency": study_translucency,
    "affine": study_affine,
    "gouraud": study_gouraud,
    "degenerate": study_degenerate,
    "behind": study_behind,
    "culling": study_culling,
    "faceting": study_faceting,
}


def resolve(name: str) -> list[str]:
    """The study names ``name`` stands for (``all`` = every one); SceneError otherwise."""
    if name == "all":
        return list(STUDIES)
    if name in STUDIES:
        return [name]
    close = difflib.get_close_matches(name, list(STUDIES) + ["all"], n=1)
    raise SceneError(f"unknown study {name!r}; expected one of {', '.join(STUDIES)}, all",
                     hint=f"did you mean {close[0]!r}?" if close else None)


def run(names: Sequence[str], out_dir: str | Path = DEFAULT_OUT, *, quick: bool = False,
        size: int | None = None, renderer=None) -> dict[str, dict]:
    """Run the named studies on one warm Renderer (made here unless given)."""
    selected = [s for name in names for s in resolve(name)]
    from .extras import check

    # Before the first study renders anything: each ends in a chart.
    check("matplotlib", purpose="vkpipe study")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}

    def go(r) -> None:
        for name in selected:
            start = time.perf_counter()
            _log(f"{name}: running{' (quick)' if quick else ''}")
            results[name] = STUDIES[name](r, out, quick=quick, size=size)
            _log(f"{name}: {results[name]['headline']} ({time.perf_counter() - start:.1f} s) -> "
                 f"{out / (name + '.csv')}, {out / (name + '.png')}")

    if renderer is not None:
        go(renderer)
    else:
        from .renderer import Renderer

        with Renderer() as r:
            go(r)
    return results


def add_arguments(parser) -> None:
    parser.add_argument("name", help=f"the study: {', '.join(STUDIES)}, or all")
    parser.add_argument("-o", "--output", default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--quick", action="store_true", help="a small sweep at a small size")
    parser.add_argument("--size", type=int, default=None, help="image width and height (default per study)")


def main(argv: Sequence[str] | None = None) -> int:
    """``vkpipe study NAME [-o DIR] [--quick]``: argv are the arguments after ``study``.

    Raises SceneError for an unknown study (the CLI prints it as one line, exit 2)."""
    import argparse

    parser = argparse.ArgumentParser(prog="vkpipe study", description="stability studies (docs/stability.md)")
    add_arguments(parser)
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.size is not None and not 8 <= args.size <= 4096:
        raise SceneError(f"--size must be in [8, 4096], got {args.size}")
    run([args.name], args.output, quick=args.quick, size=args.size)
    return 0


if __name__ == "__main__":
    sys.exit(main())
