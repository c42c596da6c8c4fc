"""Stability studies of shading: normals under non-uniform scaling, affine
texture coordinates, Gouraud's lost highlights, faceting (docs/stability.md)."""
from __future__ import annotations

import math
from pathlib import Path

from ..scene import scene_from_dict
from .study_common import (BACKGROUND, LIGHT, SPECULAR, error_vs_reference, log, log_floor, pyplot,
                           reference_of, save_figure, show_images, timed_render, write_csv)


# ---------------------------------------------------------------------------
# Normals under non-uniform scaling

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
    plt = pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for nt, style in (("inverse_transpose", "o-"), ("model", "s-")):
        sel = [r for r in rows if r["normal_transform"] == nt]
        ax.plot([r["stretch_x"] for r in sel], [log_floor(r["mean_255"]) for r in sel], style,
                label=f"{nt} mean")
        ax.plot([r["stretch_x"] for r in sel], [log_floor(r["max_255"]) for r in sel], style, alpha=0.4,
                label=f"{nt} max")
    ax.set_yscale("log")
    ax.set_xlabel("scale x (y = 0.7, z = 1)")
    ax.set_ylabel("error vs reference (1/255)")
    ax.legend(fontsize=6)
    ax.grid(True, lw=0.3)
    axes = [fig.add_subplot(1, 4, k) for k in (2, 3, 4)]
    show_images(axes, [last[0], last[1]["inverse_transpose"], last[1]["model"]],
                 ["reference", "normal_transform = inverse_transpose", "normal_transform = model"])
    fig.suptitle(f"normals under non-uniform scaling (scale x = {stretches[-1]:g})", fontsize=10)
    save_figure(fig, out_dir / "normals.png")
    worst = [r for r in rows if r["stretch_x"] == stretches[-1]]
    right = next(r for r in worst if r["normal_transform"] == "inverse_transpose")
    wrong = next(r for r in worst if r["normal_transform"] == "model")
    headline = (f"scale [{stretches[-1]:g}, 0.7, 1]: mean error M⁻ᵀ {right['mean_255']:.2f}/255, "
                f"M {wrong['mean_255']:.1f}/255 (max {right['max_255']:.0f} vs {wrong['max_255']:.0f})")
    return {"rows": rows, "headline": headline}



# ---------------------------------------------------------------------------
# Affine textures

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
    plt = pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for interp, style in (("perspective", "o-"), ("affine", "s-")):
        sel = [r for r in rows if r["interpolation"] == interp]
        ax.plot([r["elevation_deg"] for r in sel], [log_floor(r["mean_255"]) for r in sel], style, label=interp)
    ax.set_yscale("log")
    ax.set_xlabel("elevation above the plane (degrees)")
    ax.set_ylabel("mean error vs reference (1/255)")
    ax.legend(fontsize=7)
    ax.grid(True, lw=0.3)
    show = angles[len(angles) // 2 - 1] if len(angles) > 3 else angles[0]
    show_images([fig.add_subplot(1, 4, k) for k in (2, 3, 4)],
                 [pictures[(show, m)] for m in ("reference", "perspective", "affine")],
                 [f"reference {show}°", "perspective", "affine"])
    fig.suptitle("affine vs perspective-correct texture coordinates (a 2-triangle checker plane)", fontsize=10)
    save_figure(fig, out_dir / "affine.png")
    low = [r for r in rows if r["elevation_deg"] == angles[0]]
    aff = next(r for r in low if r["interpolation"] == "affine")
    per = next(r for r in low if r["interpolation"] == "perspective")
    high = next(r for r in rows if r["elevation_deg"] == angles[-1] and r["interpolation"] == "affine")
    headline = (f"at {angles[0]}° elevation: affine {aff['mean_255']:.1f}/255, perspective "
                f"{per['mean_255']:.2f}/255; affine at {angles[-1]}°: {high['mean_255']:.1f}/255")
    return {"rows": rows, "headline": headline}


# ---------------------------------------------------------------------------
# Gouraud's lost highlights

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
    plt = pyplot()
    fig = plt.figure(figsize=(11, 3.6))
    ax = fig.add_subplot(1, 4, 1)
    for shading, colour in (("gouraud", "tab:orange"), ("phong", "tab:blue")):
        sel = [r for r in rows if r["shading"] == shading]
        ax.plot([r["triangles"] for r in sel], [log_floor(r["max_255"]) for r in sel], "s--", color=colour,
                label=f"{shading} peak")
        ax.plot([r["triangles"] for r in sel], [log_floor(r["mean_255"]) for r in sel], "o-", color=colour,
                label=f"{shading} mean")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles")
    ax.set_ylabel("error vs reference (1/255)")
    ax.legend(fontsize=6)
    ax.grid(True, lw=0.3)
    show = 16 if 16 in ms_ else ms_[0]
    show_images([fig.add_subplot(1, 4, k) for k in (2, 3, 4)],
                 [ref[0], pictures[(show, "gouraud")], pictures[(show, "phong")]],
                 ["reference", f"gouraud [{show}, {show // 2}]", f"phong [{show}, {show // 2}]"])
    fig.suptitle("Gouraud's lost highlights: sphere, shininess 200", fontsize=10)
    save_figure(fig, out_dir / "gouraud.png")
    g = next(r for r in rows if r["m"] == show and r["shading"] == "gouraud")
    p = next(r for r in rows if r["m"] == show and r["shading"] == "phong")
    fine = next(r for r in rows if r["m"] == ms_[-1] and r["shading"] == "gouraud")
    headline = (f"[{show}, {show // 2}]: peak error gouraud {g['max_255']:.0f}/255 vs phong {p['max_255']:.0f}/255 "
                f"(mean {g['mean_255']:.1f} vs {p['mean_255']:.1f}); gouraud at [{ms_[-1]}, {ms_[-1] // 2}] "
                f"peak {fine['max_255']:.0f}")
    return {"rows": rows, "headline": headline}



# ---------------------------------------------------------------------------
# Faceting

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
                image, ms = timed_render(renderer, scene, frames)
                stats: dict = {}
                renderer.render(scene, stats=stats)
                rows.append({"scene": name, "shading": shading, "m": m, "triangles": stats["triangles"],
                             "ms_per_frame": ms, **error_vs_reference(image, scene, ref)})
        log(f"faceting: {name} done")
    write_csv(rows, out_dir / "faceting.csv")
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, colour in (("sphere", "tab:blue"), ("torus", "tab:orange")):
        for shading, style in (("flat", "s--"), ("phong", "o-")):
            sel = [r for r in rows if r["scene"] == name and r["shading"] == shading]
            axes[0].plot([r["triangles"] for r in sel], [log_floor(r["mean_255"]) for r in sel], style,
                         color=colour, label=f"{name} {shading}")
        sel = [r for r in rows if r["scene"] == name and r["shading"] == "phong"]
        axes[1].plot([r["triangles"] for r in sel], [log_floor(1 - r["iou"], 1e-5) for r in sel], "o-",
                     color=colour, label=name)
    for ax, label in ((axes[0], "shading: mean error (1/255)"), (axes[1], "silhouette: 1 − IoU")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("triangles")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
        ax.grid(True, lw=0.3)
    fig.suptitle("faceting: error against triangle count (fixed tessellation, N = M/2)", fontsize=10)
    save_figure(fig, out_dir / "faceting.png")
    coarse = next(r for r in rows if r["scene"] == "sphere" and r["shading"] == "phong" and r["m"] == ms_[0])
    fine = next(r for r in rows if r["scene"] == "sphere" and r["shading"] == "phong" and r["m"] == ms_[-1])
    headline = (f"sphere phong: {coarse['triangles']} triangles mean {coarse['mean_255']:.1f}/255, IoU "
                f"{coarse['iou']:.3f}; {fine['triangles']} triangles mean {fine['mean_255']:.2f}/255, IoU "
                f"{fine['iou']:.4f}")
    return {"rows": rows, "headline": headline}

