"""Speed against accuracy: the sweep behind ``vkpipe bench SCENE``.

For one scene, every combination of

- tessellation: fixed [M, N] on a geometric series (N = M/2, each clamped to
  the surface's minimum) and ``auto`` at tolerances 4, 2, 1, 0.5, 0.25 px;
- shading: every model of vkpipe.shading.MODELS whose exact truth is the
  Phong reference, now gouraud, flat, phong (every object of the scene gets it);
- samples: 1 and 4 (MSAA);
- path (``[image] path``): every point by the forward pipeline, and the points
  at 1 sample of each model with a deferred shading pass (phong) by the
  deferred one too (column ``path``; ``deferred_objects`` counts the objects
  that pass shaded);

is rendered on one warm Renderer and measured: triangles, ``gpu_ms`` and the
total frame time (medians of ``frames`` renders), and the error against the
exact reference (vkpipe.reference, traced once per scene with k × k rays per
pixel, k odd): samples = 1 is compared with the rays through the pixel
centres, samples = 4 with the k × k box filter (the area average MSAA
approximates). Errors (colour in [0, 1]; docs/accuracy.md):

- ``mean_abs``: mean |render − reference| over every channel of every pixel
  (both in 8-bit levels, the reference rounded as a UNORM target stores it);
  ``mean_abs_covered`` the same over the pixels either image covers;
- ``max_abs``, ``p99_abs``: the largest and the 99th percentile of the
  per-pixel largest channel difference;
- ``iou``: coverage intersection over union (render coverage from its alpha
  channel; with MSAA both are fractions, Σmin / Σmax);
- ``flip_mean``: the LDR-FLIP mean (vkpipe.compare.flip_mean), computed on the
  bounding box of both coverages plus a 32 px margin and scaled to the whole
  image (FLIP is 0 where the images agree beyond its filter radius);
- ``silhouette_px`` (auto, samples = 1): the largest distance from the centre
  of a pixel whose coverage differs from the reference to the true silhouette,
  found by ray casting the reference along 16 directions from that centre and
  bisecting the first change of coverage to 0.002 px.

The summary also gives, per scene, the fewest triangles a fixed or grid point
needs to reach 0.5/255 mean error by each path (triangles_to_reach), and the
paths' errors at the same [M, N] (same_tessellation).

For the Pareto proof the ``grid`` points add fixed [M, N] over a 2-D
geometric grid (N ≤ M; samples = 1, each shading; one render, no timing, no
FLIP): auto at each tolerance must use at most 1.25 × the triangles of the
cheapest fixed or grid point whose mean error is at most auto's, and its
silhouette deviation must stay within the tolerance (plus the 0.002 px of the
measurement).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from ..compare import image_errors
from ..imageio import write_atomically
from .accuracy_report import (pareto_front, proof, proof_markdown, reach_markdown, read_csv,
                              same_tessellation, same_tessellation_markdown, triangles_to_reach,
                              write_chart, write_csv)
from .accuracy_sweep import (FIELDS, FRONT_FACTOR, PATHS, SAMPLES, SHADINGS, SILHOUETTE_SLACK_PX, TOLERANCES,
                             SweepConfig, measure, sweep, variant, versus, with_path)
from .silhouette import silhouette_deviation

__all__ = ["FIELDS", "FRONT_FACTOR", "PATHS", "SAMPLES", "SHADINGS", "SILHOUETTE_SLACK_PX", "TOLERANCES",
           "SweepConfig", "image_errors", "measure", "pareto_front", "proof", "proof_markdown",
           "reach_markdown", "read_csv", "run", "same_tessellation", "same_tessellation_markdown",
           "silhouette_deviation", "sweep", "triangles_to_reach", "variant", "versus", "with_path",
           "write_chart", "write_csv"]


def run(scene_paths: Sequence[str], out_dir: str, *, quick: bool = False, frames: int = 10,
        width: int | None = None, height: int | None = None, device: str | None = None,
        versus_grid: tuple[int, int] | None = None, echo: Callable[[str], None] = print,
        client=None) -> dict:
    """``vkpipe bench``: sweep each scene, write <name>.csv and <name>.png per scene and
    summary.md (the Pareto proof) in ``out_dir``; returns {"rows", "proof", "versus"}.

    With ``client`` (a distributed.Client), each scene's sweep (and its ``versus``) is one
    task on the workers, each on the Renderer its worker keeps (made on ``device`` unless
    the worker has one already); the files are written here, the
    same rows and numbers as without a client apart from the timing columns (gpu_ms,
    frame_ms, and versus' times: measured while the other workers render too)."""
    from ..extras import check
    from ..scene import load_scene, with_overrides

    # Before the sweep, which takes minutes: it ends in charts and reports FLIP.
    check("matplotlib", "flip_evaluator", purpose="vkpipe bench")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = SweepConfig.quick(frames) if quick else SweepConfig.full(frames)
    scenes = [(Path(p).stem, with_overrides(load_scene(p), width=width, height=height)) for p in scene_paths]
    all_rows: list[dict] = []
    head_to_head = {}
    messages: list[str] = []
    device_name = ""
    for index, measured in enumerate(_measured(scenes, config, versus_grid, frames, device, client)):
        name, scene = scenes[index]
        rows, device_name = measured["rows"], measured["device_name"]
        messages += measured["messages"]
        all_rows += rows
        write_csv(rows, out / f"{name}.csv")
        image = scene.image
        write_chart(rows, out / f"{name}.png",
                    title=f"{name}: {image.width}x{image.height}, {len(scene.objects)} object(s), "
                          f"{device_name}")
        echo(f"wrote {out / (name + '.csv')} and {out / (name + '.png')}")
        if measured["versus"] is not None:
            head_to_head[name] = measured["versus"]
    table = proof(all_rows)
    text = [f"# Accuracy sweep: {', '.join(n for n, _ in scenes)}\n\n",
            f"Device: {device_name}. Points per scene: {len(config.points())}; frames per "
            f"timed point: {frames}; reference: {config.supersample}x{config.supersample} rays per pixel.\n\n",
            "Auto against the cheapest fixed [M, N] (diagonal series and 2-D grid) whose mean error is at "
            "most auto's, samples = 1; silhouette: the largest distance of a wrongly covered pixel from "
            "the true silhouette (docs/accuracy.md).\n\n", proof_markdown(table)]
    reach, same = triangles_to_reach(all_rows), same_tessellation(all_rows)
    if reach:
        text += ["\n## Triangles to reach 0.5/255 mean error, forward against deferred phong\n\n",
                 "The fewest triangles of any fixed or grid point (samples = 1) whose mean error against "
                 "the exact reference is at most 0.5 levels, by each path.\n\n", reach_markdown(reach)]
    if same:
        text += ["\n## The same tessellation by both paths (phong, samples = 1)\n\n",
                 same_tessellation_markdown(same)]
    for name, v in head_to_head.items():
        text.append(f"\n## {name}: auto at {v['tolerance']:g} px against fixed {v['fixed_grid']} per object "
                    f"(phong, 1 sample, {frames} interleaved frames)\n\n"
                    "| | triangles | frame ms | gpu ms | mean abs error (levels) |\n|---|---:|---:|---:|---:|\n"
                    f"| auto | {v['auto']['triangles']:,} | {v['auto']['total_ms']:.1f} | {v['auto']['gpu_ms']:.1f} "
                    f"| {v['auto']['mean_abs'] * 255:.3f} |\n"
                    f"| fixed | {v['fixed']['triangles']:,} | {v['fixed']['total_ms']:.1f} | "
                    f"{v['fixed']['gpu_ms']:.1f} | {v['fixed']['mean_abs'] * 255:.3f} |\n\n"
                    f"Frame time ratio: {v['speedup']:.1f}x.\n")
    summary = "".join(text).encode("utf-8")
    write_atomically(out / "summary.md", lambda handle: handle.write(summary))
    echo(f"wrote {out / 'summary.md'}")
    if messages:
        from ..errors import VkpipeError
        raise VkpipeError(f"{len(messages)} Vulkan validation message(s)")
    return {"rows": all_rows, "proof": table, "versus": head_to_head}


def measure_scene(renderer, name: str, scene, config: SweepConfig, versus_grid: tuple[int, int] | None,
                  frames: int, *, progress: bool = True, since: int | None = None) -> dict:
    """One scene's sweep (and versus) on ``renderer``: {"rows", "versus", "device_name",
    "messages"}, the messages being the validation layer's during this scene (or since
    message number ``since``)."""
    before = len(renderer.validation_messages) if since is None else since
    rows = sweep(scene, renderer, config, name=name, progress=progress)
    head_to_head = None
    if versus_grid is not None:
        head_to_head = versus(renderer, scene, versus_grid, tolerance=0.5, frames=max(frames, 1))
    return {"rows": rows, "versus": head_to_head, "device_name": renderer.device_name,
            "messages": renderer.validation_messages[before:]}


def scene_task(name: str, scene, config: SweepConfig, versus_grid: tuple[int, int] | None,
               frames: int) -> dict:
    """measure_scene on a Dask worker, on the Renderer that worker keeps."""
    from .on_client import checked, unchecked_from, worker_renderer

    renderer = worker_renderer()
    try:
        return measure_scene(renderer, name, scene, config, versus_grid, frames, progress=False,
                             since=unchecked_from(renderer))
    finally:
        checked(renderer)


def _measured(scenes, config: SweepConfig, versus_grid, frames: int, device: str | None, client):
    """Each scene's measure_scene result, in order: here on one Renderer, or as tasks on
    ``client``'s workers."""
    if client is not None:
        from .on_client import run_in_order

        yield from run_in_order(client, scene_task, [(name, scene, config, versus_grid, frames)
                                                     for name, scene in scenes], label="bench", device=device)
        return
    from ..renderer import Renderer

    with Renderer(device) as renderer:
        for index, (name, scene) in enumerate(scenes):
            # The first scene's messages include the renderer's own creation.
            yield measure_scene(renderer, name, scene, config, versus_grid, frames,
                                since=0 if index == 0 else None)
