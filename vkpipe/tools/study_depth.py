"""The z-fighting study: two parallel planes δ apart against the depth format's
resolution, measured and predicted (docs/stability.md)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..scene import scene_from_dict
from .study_common import log, pyplot, save_figure, write_csv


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
        log(f"zfight: {depth} {mode} done")
    write_csv(rows, out_dir / "zfight.csv")

    plt = pyplot()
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
    save_figure(fig, out_dir / "zfight.png")

    def at(depth, mode, ratio=1e4):
        return next(r["measured_wrong"] for r in rows if r["depth"] == depth and r["depth_mode"] == mode
                    and r["gap"] == gap0 and r["far_over_near"] == ratio)
    headline = (f"far/near 1e4, δ = {gap0:g} at z ≈ {ZF_DISTANCE:g}: wrong pixels standard d24 "
                f"{at('d24', 'standard'):.0%}, standard d32f {at('d32f', 'standard'):.0%}, reversed d32f "
                f"{at('d32f', 'reversed'):.0%}; theory Δz {zfight_theory_dz('d24', 'standard', 0.1):.3g} vs "
                f"{zfight_theory_dz('d32f', 'reversed', 0.1):.3g}")
    return {"rows": rows, "headline": headline}

