"""What every stability study shares: its scenes' light and materials, the
reference and the error against it, timing, the CSV and the chart helpers.

Errors are in 8-bit levels (1/255): the mean absolute error per channel over
the pixels both images cover, outside a ±1 px band around the reference
silhouette (``vkpipe.compare.compare_with_reference``), unless a study says
otherwise.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ..compare import compare_with_reference
from ..imageio import write_atomically
from ..reference import trace_scene
from .tables import write_csv

__all__ = ["BACKGROUND", "LIGHT", "SPECULAR", "error_vs_reference", "log", "log_floor", "pyplot",
           "reference_of", "save_figure", "show_images", "timed_render", "write_csv"]

LIGHT = [3.0, 4.0, 5.0]
BACKGROUND = [0.1, 0.1, 0.12]
SPECULAR = {"ks": [0.5, 0.5, 0.5], "ka": [0.2, 0.2, 0.2], "shininess": 50.0}


def log(message: str) -> None:
    """One progress line on stderr."""
    print(f"vkpipe study: {message}", file=sys.stderr, flush=True)


def reference_of(scene) -> tuple[np.ndarray, np.ndarray]:
    """(image (H, W, 3) float, mask (H, W) bool): one ray per pixel centre."""
    ref = trace_scene(scene, 1)
    return ref.image[..., :3], ref.centre_mask


def error_vs_reference(image: np.ndarray, scene, ref=None) -> dict:
    """compare_with_reference() of a render with the scene's reference, errors in 1/255."""
    ref_image, ref_mask = reference_of(scene) if ref is None else ref
    result = compare_with_reference(image, ref_image, ref_mask, background=tuple(scene.image.background))
    return {"mean_255": result["mean_abs_error"] * 255.0, "max_255": result["max_abs_error"] * 255.0,
            "iou": result["iou"], "n_compared": result["n_compared"]}


def timed_render(renderer, scene, frames: int) -> tuple[np.ndarray, float]:
    """The image and the median wall time of ``frames`` renders (ms), after one warm-up."""
    image = renderer.render(scene)
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        renderer.render(scene)
        times.append((time.perf_counter() - start) * 1e3)
    return image, statistics.median(times) if times else float("nan")


def pyplot():
    """matplotlib.pyplot (Agg), or SceneError naming the tools extra."""
    from ..extras import pyplot as extras_pyplot

    return extras_pyplot(purpose="vkpipe study (charts)")


def save_figure(fig, path: Path) -> Path:
    """Lay out ``fig``, write it to ``path`` as PNG (atomically) and close it."""
    plt = pyplot()
    fig.tight_layout()
    try:
        return write_atomically(path, lambda handle: fig.savefig(handle, format="png", dpi=72))
    finally:
        plt.close(fig)


def show_images(axes, images: Sequence[np.ndarray], titles: Sequence[str]) -> None:
    """Each image on its axes, titled, without ticks."""
    for ax, image, title in zip(axes, images, titles):
        ax.imshow(image, interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])


def log_floor(x: float, lo: float = 1e-2) -> float:
    """``x`` raised to ``lo``: where a zero is drawn on a log axis."""
    return max(float(x), lo)
