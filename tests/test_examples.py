"""Every example scene loads and renders (small), validation-clean."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vkpipe.scene import load_scene, with_overrides

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("*.toml"))


def test_there_are_examples():
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_renders(renderer, path):
    scene = with_overrides(load_scene(path), width=96, height=72)
    image = renderer.render(scene)
    assert image.shape == (72, 96, 3)
    background = np.round(np.array(scene.image.background) * 255)
    covered = np.abs(image.astype(float) - background).max(axis=2) > 2
    assert covered.mean() > 0.05  # something was drawn


# name: (largest mean error in levels, smallest fraction of interior pixels within 3 levels).
# The formula's checker edges fall a little apart where its triangles' linear (u, v) differ
# from the exact (u, v) of the surface (full contrast on those pixels); the mesh example is
# its own triangles in both.
AGAINST_REFERENCE = {"formula": (3.0, 0.90), "mesh": (1.0, 0.99)}


@pytest.mark.parametrize("name", sorted(AGAINST_REFERENCE))
def test_the_formula_and_mesh_examples_agree_with_the_exact_reference(renderer, name):
    from vkpipe.compare import compare_with_reference, silhouette_band
    from vkpipe.reference.render import trace_scene

    scene = with_overrides(load_scene(Path(__file__).resolve().parent.parent / "examples" / f"{name}.toml"),
                           width=160, height=120)
    image = renderer.render(scene)
    reference = trace_scene(scene)
    mask = reference.coverage > 0.5
    result = compare_with_reference(image, reference.image, mask, band=1)
    interior = mask & ~silhouette_band(mask, 1)
    levels = np.abs(image.astype(float) / 255.0 - reference.image[..., :3]).max(axis=-1) * 255.0
    mean_limit, fraction = AGAINST_REFERENCE[name]
    assert result["iou"] > 0.98, result
    assert result["mean_abs_error"] * 255.0 <= mean_limit, result
    assert (levels[interior] <= 3.0).mean() >= fraction
