"""Stability studies of geometry and visibility: translucency order, degenerate
normals, geometry behind the eye, culling open surfaces (docs/stability.md)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..compare import silhouette_band
from ..reference.raycast import cast_scene
from ..reference.render import scene_to_rays
from ..scene import TRANSPARENCY_MODES, Scene, scene_from_dict, with_overrides
from ..shapes import SHAPES, Surface
from .study_common import (BACKGROUND, LIGHT, SPECULAR, error_vs_reference, log, pyplot, reference_of,
                           save_figure, show_images, timed_render, write_csv)


# ---------------------------------------------------------------------------
# Translucency order

def translucency_modes() -> tuple[str, ...]:
    """Every transparency mode (vkpipe.transparency's registry, as the scene lists
    them), "unsorted" first: the failure the others fix is the baseline."""
    return ("unsorted",) + tuple(mode for mode in TRANSPARENCY_MODES if mode != "unsorted")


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


def with_transparency(scene: Scene, transparency: str) -> Scene:
    """``scene`` drawn with ``transparency`` (one of translucency_modes()) at one
    sample: the single-sample modes refuse MSAA, and all four are compared alike."""
    return with_overrides(scene, samples=1, transparency=transparency)


def study_translucency(renderer, out_dir: Path, quick: bool = False, size: int | None = None,
                       scene: Scene | None = None) -> dict:
    """Every transparency mode against the exact per-ray composite, on the two
    built-in scenes or on ``scene`` (the user's, named by its file)."""
    if scene is None:
        size = size or (32 if quick else 256)
        cases = {name: functools.partial(translucent_scene, name, size=size) for name in ("spheres", "torus")}
    else:
        if size is not None:
            scene = with_overrides(scene, width=size, height=size)
        name = Path(scene.source).stem if scene.source else "scene"
        cases = {name: functools.partial(with_transparency, scene)}
    frames = 1 if quick else 10
    modes = translucency_modes()
    rows, pictures = [], {}
    for name, scene_with in cases.items():
        ref = reference_of(scene_with("sorted"))
        pictures[(name, "reference")] = ref[0]
        for mode in modes:
            case = scene_with(mode)
            image, ms = timed_render(renderer, case, frames)
            stats: dict = {}
            renderer.render(case, stats=stats)
            pictures[(name, mode)] = image
            rows.append({"scene": name, "transparency": mode, "width": case.image.width,
                         "height": case.image.height, "ms_per_frame": ms,
                         "peel_layers_drawn": stats.get("peel_layers_drawn"),
                         **error_vs_reference(image, case, ref)})
        log(f"translucency: {name} done")
    write_csv(rows, out_dir / "translucency.csv")
    plt = pyplot()
    fig, axes = plt.subplots(len(cases), 2 + len(modes), figsize=(4 + 2 * len(modes), 2.3 * len(cases)),
                             squeeze=False, gridspec_kw={"width_ratios": [1.6] + [1] * (1 + len(modes))})
    for i, name in enumerate(cases):
        sel = [r for r in rows if r["scene"] == name]
        ax = axes[i, 0]
        x = np.arange(len(sel))
        ax.bar(x, [r["mean_255"] for r in sel], color="tab:red")
        ax.set_xticks(x)
        ax.set_xticklabels([f"{r['transparency']}\n{r['ms_per_frame']:.0f} ms" for r in sel], fontsize=7)
        ax.set_ylabel("mean error (1/255)", fontsize=8)
        size_text = f"{sel[0]['width']}²" if sel[0]["width"] == sel[0]["height"] else \
            f"{sel[0]['width']}x{sel[0]['height']}"
        ax.set_title(f"{name}: error and ms/frame at {size_text}", fontsize=8)
        labels = ("reference",) + modes
        show_images(axes[i, 1:], [pictures[(name, m)] for m in labels],
                     [m if m == "reference" else f"{m} {r['mean_255']:.1f}"
                      for m, r in zip(labels, [None] + sel)])
    fig.suptitle("translucency order against the exact per-ray composite", fontsize=10)
    save_figure(fig, out_dir / "translucency.png")
    parts = []
    for name in cases:
        parts.append(f"{name}: " + ", ".join(
            f"{r['transparency']} {r['mean_255']:.1f}/255 {r['ms_per_frame']:.0f} ms"
            for r in rows if r["scene"] == name))
    return {"rows": rows, "headline": "; ".join(parts)}


# ---------------------------------------------------------------------------
# Degenerate normals

DEGENERATE_SIZES = ((3, 2), (3, 3), (4, 2), (5, 3), (8, 4), (16, 8), (64, 32), (257, 129))


# Formula surfaces with the degenerate points of the built-ins and one they lack (the
# label, r, constants, closed): a sphere's poles, a cone's apex, the horn torus's pinch
# (its tube touches the axis, where r_u and r_uv vanish).
DEGENERATE_FORMULAS = (
    ("formula sphere", ("cos(tau * u) * sin(pi * v)", "sin(tau * u) * sin(pi * v)", "cos(pi * v)"), {}, True),
    ("formula cone", ("R * (1 - v) * cos(tau * u)", "R * (1 - v) * sin(tau * u)", "(v - 0.5) * h"),
     {"R": 1.0, "h": 2.0}, False),
    ("formula horn torus", ("(1 + cos(tau * v)) * cos(tau * u)", "(1 + cos(tau * v)) * sin(tau * u)",
                            "sin(tau * v)"), {}, True),
)


def degenerate_shapes() -> dict:
    """The shapes the degenerate-normal check tessellates, by label: every registered
    gridded shape that its parameters make (defaults), and DEGENERATE_FORMULAS. (A mesh
    brings its own normals: nothing is tessellated.)"""
    from ..shapes.formula import FormulaSurface

    shapes = {name: cls() for name, cls in SHAPES.items() if cls.gridded and not cls.object_keys}
    for label, r, constants, closed in DEGENERATE_FORMULAS:
        shapes[label] = FormulaSurface(r, constants, closed)
    return shapes


def normal_defects(surface: "str | Surface", m: int, n: int, label: str | None = None) -> dict:
    """NaN/inf anywhere in the tessellated vertex buffer, and normals off unit length;
    ``surface`` is a shape or the name of one that its parameters make."""
    from ..surfaces import make_surface, tessellate

    shape = make_surface(surface, {}) if isinstance(surface, str) else surface
    mesh = tessellate(shape, m, n)
    vertices = mesh.interleaved()
    length = np.linalg.norm(mesh.normals.astype(np.float64), axis=1)
    if label is None:
        label = surface if isinstance(surface, str) else shape.name
    return {"surface": label, "m": m, "n": n, "vertices": mesh.vertex_count,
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
    size = size or (32 if quick else 160)
    sizes = DEGENERATE_SIZES[:4] if quick else DEGENERATE_SIZES
    rows = []
    shapes = degenerate_shapes()
    for label, shape in shapes.items():
        for m, n in sizes:
            rows.append({"kind": "buffer", **normal_defects(shape, m, n, label=label)})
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
    plt = pyplot()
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
    fig.suptitle(f"degenerate normals: {bad} non-finite values in {len(shapes)} surfaces × {len(sizes)} grids",
                 fontsize=10)
    save_figure(fig, out_dir / "degenerate.png")
    worst = max(r["max_unit_error"] for r in rows if r["kind"] == "buffer")
    rend = [r for r in rows if r["kind"] == "render"]
    headline = (f"{bad} NaN/inf values in every vertex buffer (max |‖n‖ − 1| {worst:.1e}); mean error near vs "
                "elsewhere: " + ", ".join(f"{r['surface']} {r['mean_near_255']:.2f} vs {r['mean_elsewhere_255']:.2f}"
                                          for r in rend))
    return {"rows": rows, "headline": headline}



# ---------------------------------------------------------------------------
# Geometry behind the eye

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
        log(f"behind: {name} done")
    write_csv(rows, out_dir / "behind.csv")
    plt = pyplot()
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
        show_images([a1, a2], [ref_img, image], [f"ref {title}", "render"])
    fig.suptitle("camera flying through objects (both faces, near-plane cut): every frame vs the reference",
                 fontsize=10)
    save_figure(fig, out_dir / "behind.png")
    worst_mean = max(r["mean_255"] for r in rows)
    worst_iou = min(r["iou"] for r in rows)
    headline = (f"{len(rows)} frames: worst mean error {worst_mean:.2f}/255, worst IoU {worst_iou:.4f}, "
                f"worst max {max(r['max_255'] for r in rows):.0f}/255")
    return {"rows": rows, "headline": headline}



# ---------------------------------------------------------------------------
# Culling open surfaces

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
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(8, 5.6))
    for i, side in enumerate(("front", "back")):
        sel = {r["cull"]: r for r in rows if r["seen_from"] == side}
        show_images(axes[i], [pictures[(side, c)] for c in ("none", "back", "front")],
                     [f"from the {side}, cull {c}: {sel[c]['vanished_fraction']:.0%} gone"
                      for c in ("none", "back", "front")])
    fig.suptitle("back-face culling on an open surface (the waving flag)", fontsize=10)
    save_figure(fig, out_dir / "culling.png")
    headline = "; ".join(f"from the {r['seen_from']}, cull {r['cull']}: {r['vanished_fraction']:.0%} vanish"
                         for r in rows)
    return {"rows": rows, "headline": headline}

