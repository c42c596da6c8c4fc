"""Depth and normal accuracy of the rasterizer's AOVs, raw and refined, against the exact reference.

    .venv/bin/python benchmarks/aov_accuracy.py                 # examples/*.toml
    .venv/bin/python benchmarks/aov_accuracy.py SCENE.toml ... [-o OUT.md]

For each scene (frame 0 of an animated one, at its own size): the raster's AOVs
(``Renderer.render_layers(..., exact=False)``), the refined ones (``exact=True``,
vkpipe.aov_exact) and the reference's (vkpipe.reference.layers: one ray through
each pixel centre, exact intersections). Compared on the pixels where the layers
and the reference see the same object; "interior" leaves out the silhouette band and
the edges (pixels whose 3 x 3 neighbourhood of reference ids is not uniform, or
holds a reference depth 2 % off: an object's silhouette over itself). Depth: the
relative error |d - d_ref| / d_ref; normal: the angle to the reference's, in
degrees. Writes a Markdown table (default benchmarks/results/aov_accuracy.md).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vkpipe.aov_exact import refine_layers  # noqa: E402
from vkpipe.aovs import AOV_NAMES  # noqa: E402
from vkpipe.compare import silhouette_band  # noqa: E402
from vkpipe.reference.layers import reference_aovs  # noqa: E402
from vkpipe.renderer import Renderer  # noqa: E402
from vkpipe.scene import load_scene, scene_at  # noqa: E402

AOVS = ("depth", "normal", "id")


def _angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between the rows of a and b: atan2(|a x b|, a . b), accurate near 0 (arccos
    of a float32 dot product would read 0.02 degrees into two equal normals)."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    if not values.size:
        return (float("nan"),) * 3
    return float(np.median(values)), float(np.percentile(values, 99)), float(values.max())


REPEATS = 3
"""The refinement is timed this many times (on copies of one raster's layers); the median is kept."""


def measure(renderer: Renderer, path: Path) -> dict:
    scene = load_scene(path)
    if scene.animation is not None:
        scene = scene_at(scene, scene.animation.start)
    raw = renderer.render_layers(scene, AOV_NAMES, exact=False)
    times = []
    for _ in range(REPEATS):
        refined = {name: layer.copy() for name, layer in raw.items()}
        started = time.perf_counter()
        refine_layers(scene, refined)
        times.append((time.perf_counter() - started) * 1e3)
    ref = reference_aovs(scene, AOVS)
    interior = ~silhouette_band(ref["id"] >= 0) & ~_edges(ref["id"], ref["depth"])
    row = {"scene": path.name, "size": f"{scene.image.width}x{scene.image.height}",
           "covered": int((ref["id"] >= 0).sum()),
           "id_mismatch": float(np.mean(raw["id"] != ref["id"])),
           "refined_id_mismatch": float(np.mean(refined["id"] != ref["id"])),
           "refine_ms": float(np.median(times))}
    for label, layers in (("raster", raw), ("refined", refined)):
        # Each compared where it sees the reference's object: the refined layers also on
        # the pixels their rings filled from the exact surface.
        same = (layers["id"] == ref["id"]) & (ref["id"] >= 0)
        for region, mask in (("all", same), ("interior", same & interior)):
            depth = np.abs(layers["depth"][mask].astype(np.float64) / ref["depth"][mask] - 1.0)
            normal = _angles(layers["normal"][mask], ref["normal"][mask])
            row[f"{label}_{region}_depth"] = _stats(depth)
            row[f"{label}_{region}_normal"] = _stats(normal)
            if label == "refined":
                row[f"refined_off_{region}"] = int((depth > 1e-4).sum())
    return row


EDGE_DEPTH = 0.02
"""A neighbour's reference depth this much (relative) off marks an edge: an object's
silhouette over another part of itself (the hole of a torus, a shell's whorls)."""


def _edges(ids: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Pixels beside another object's or beside a depth jump: left out of "interior"."""
    h, w = ids.shape
    padded_ids = np.pad(ids, 1, mode="edge")
    padded_depth = np.pad(np.where(np.isfinite(depth), depth, 0.0), 1, mode="edge")
    flat = np.where(np.isfinite(depth), depth, 0.0)
    edge = np.zeros_like(ids, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= padded_ids[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] != ids
            near = padded_depth[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            edge |= np.abs(near - flat) > EDGE_DEPTH * np.maximum(flat, 1e-12)
    return edge


def _cell(values: tuple[float, float, float], unit: str) -> str:
    if unit == "rel":
        return " / ".join(f"{v:.1e}" for v in values)
    return " / ".join(f"{v:.3g}" for v in values)


def report(rows: list[dict], device: str, load: tuple[float, float]) -> str:
    lines = [
        "# AOV accuracy: raster and refined against the exact reference",
        "",
        "Produced by `.venv/bin/python benchmarks/aov_accuracy.py` (the scenes of `examples/`, each at its",
        f"own size, frame 0 if animated) on {device}, Python {platform.python_version()}, {os.cpu_count()} cores,",
        f"load average {load[0]:.1f} before and {load[1]:.1f} after (other work on the cores slows *refine ms*).",
        "Each cell is median / 99th percentile / max over the pixels where the raster and the",
        "reference see the same object; *interior* leaves out the silhouette band, the pixels",
        "where two objects meet and those beside a reference depth jump of 2 % (an object's",
        "silhouette over itself). Depth: relative error; normal: angle in degrees. *id differs*:",
        "the pixels whose id is not the reference's, raster / refined (the refinement fills the empty",
        "pixels a coarse grid leaves inside a surface's outline, so its coverage is the exact",
        "surface's). *refined off*: matched pixels whose refined depth is more than 1e-4 (relative)",
        "off the reference's (a pixel the tessellation covers beyond the surface keeps the",
        "raster's values). *refine ms*: vkpipe.aov_exact.refine_layers on one raster's layers,",
        f"the median of {REPEATS} runs. The refined and the reference values come from the same",
        "intersectors, so their agreement checks which root and which ray the refinement takes;",
        "the independent checks are the analytic ones of tests/test_aov_exact.py.",
        "",
        "| scene | size | covered px | id differs | depth raster (interior) | depth refined (interior) "
        "| normal ° raster (interior) | normal ° refined (interior) | refined off (interior) | refine ms |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['size']} | {r['covered']} "
            f"| {r['id_mismatch'] * 100:.2f} / {r['refined_id_mismatch'] * 100:.2f} % "
            f"| {_cell(r['raster_interior_depth'], 'rel')} | {_cell(r['refined_interior_depth'], 'rel')} "
            f"| {_cell(r['raster_interior_normal'], 'deg')} | {_cell(r['refined_interior_normal'], 'deg')} "
            f"| {r['refined_off_all']} ({r['refined_off_interior']}) | {r['refine_ms']:.0f} |")
    lines += ["", "All matched pixels, silhouettes included:", "",
              "| scene | depth raster | depth refined | normal ° raster | normal ° refined |",
              "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {_cell(r['raster_all_depth'], 'rel')} | {_cell(r['refined_all_depth'], 'rel')} "
                     f"| {_cell(r['raster_all_normal'], 'deg')} | {_cell(r['refined_all_normal'], 'deg')} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenes", nargs="*", type=Path)
    parser.add_argument("-o", "--output", type=Path, default=ROOT / "benchmarks" / "results" / "aov_accuracy.md")
    args = parser.parse_args(argv)
    scenes = args.scenes or sorted((ROOT / "examples").glob("*.toml"))
    load_before = os.getloadavg()[0]
    with Renderer() as renderer:
        rows = []
        for path in scenes:
            print(f"{path.name} ...", file=sys.stderr, flush=True)
            rows.append(measure(renderer, path))
        device = renderer.device_name
    text = report(rows, device, (load_before, os.getloadavg()[0]))
    args.output.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
