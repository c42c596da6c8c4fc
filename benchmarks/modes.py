"""Each shading mode: error against the exact ray-cast reference and frame time.

    .venv/bin/python benchmarks/modes.py

Writes benchmarks/results/modes.md and modes.json. Scene: the unit sphere of
the reference tests at 512², seen from (0, 1.2, 4), point light (3, 4, 5),
tessellation [128, 64] (and a coarse [16, 8] row to show faceting). Frame
time = median of 20 renders on one warm Renderer (clear + draw + readback).
The reference for gouraud and flat is the exact Phong image: their error is
the method's own deviation from the continuous surface, which is the point.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from vkpipe.compare import compare_with_reference
from vkpipe.reference import RayCamera, RayLight, RayMaterial, RayObject, raycast_scene
from vkpipe.renderer import Renderer
from vkpipe.scene import scene_from_dict
from vkpipe.shading import MODELS

ROOT = Path(__file__).resolve().parent.parent

SIZE = 512
CAMERA = {"eye": [0.0, 1.2, 4.0], "lookat": [0.0, 0.0, 0.0], "fov": 40.0, "near": 1.0, "far": 20.0}
LIGHT = [3.0, 4.0, 5.0]
MATERIAL = {"kd": [0.8, 0.3, 0.2], "ks": [0.5, 0.5, 0.5], "ka": [0.2, 0.2, 0.2], "shininess": 50.0}
FRAMES = 20


def main() -> None:
    cam = RayCamera(width=SIZE, height=SIZE, **CAMERA)
    lights = [RayLight(position=tuple(LIGHT))]
    # Every shading model, grouped by the exact reference that is its truth.
    listed = list(MODELS)
    models = sorted(MODELS.values(), key=lambda m: (listed.index(m.reference), listed.index(m.name)))
    references = {reference: raycast_scene(cam, lights, [RayObject(
        "sphere", material=RayMaterial(**MATERIAL), shading=reference)])
        for reference in dict.fromkeys(m.reference for m in models)}
    rows = []
    with Renderer(validation=False) as renderer:
        for shading in (m.name for m in models):
            for tessellation in ([128, 64], [16, 8]):
                scene = scene_from_dict({"image": {"width": SIZE, "height": SIZE}, "camera": CAMERA,
                                         "light": [{"position": LIGHT}],
                                         "object": [{"surface": "sphere", "tessellation": tessellation,
                                                     "material": dict(MATERIAL, shading=shading)}]})
                image = renderer.render(scene)
                times = []
                for _ in range(FRAMES):
                    start = time.perf_counter()
                    renderer.render(scene)
                    times.append((time.perf_counter() - start) * 1e3)
                ref, mask = references[MODELS[shading].reference]
                result = compare_with_reference(image, ref, mask, background=(0, 0, 0))
                rows.append({"shading": shading, "tessellation": tessellation,
                             "mean_error_255": round(result["mean_abs_error"] * 255, 3),
                             "max_error_255": round(result["max_abs_error"] * 255, 1),
                             "iou": round(result["iou"], 4), "frame_ms_median": round(statistics.median(times), 2)})
                print(rows[-1], file=sys.stderr)
        device = renderer.device_name
    out = ROOT / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    (out / "modes.json").write_text(json.dumps({"device": device, "size": SIZE, "rows": rows}, indent=1))
    lines = [f"Shading modes at {SIZE}², {device}; error in 0–255 levels over covered pixels outside a ±1 px "
             "silhouette band, against the exact ray cast (Phong reference for phong/gouraud/flat, toon "
             "reference for npr); frame = median of 20 renders.", "",
             "| shading | tessellation | mean error | max error | IoU | frame ms |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['shading']} | {r['tessellation'][0]}×{r['tessellation'][1]} | {r['mean_error_255']} | "
              f"{r['max_error_255']} | {r['iou']} | {r['frame_ms_median']} |" for r in rows]
    (out / "modes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
