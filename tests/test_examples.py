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
