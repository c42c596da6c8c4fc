"""The Python surface of the package: a renderer takes a scene file's path as well as a Scene,
and scenes made in code (dicts with the file's keys, shapes made from numpy arrays or formulas)
are validated as files are."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vkpipe
from vkpipe.scene import load_scene, with_overrides

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_render_takes_a_path_as_well_as_a_scene(renderer, tmp_path):
    small = tmp_path / "small.toml"
    small.write_text((EXAMPLES / "torus.toml").read_text().replace("width = 640", "width = 64")
                     .replace("height = 480", "height = 48"))
    from_path = renderer.render(small)
    from_str = renderer.render(str(small))
    from_scene = renderer.render(load_scene(small))
    assert from_path.shape == (48, 64, 3)
    assert np.array_equal(from_path, from_scene) and np.array_equal(from_str, from_scene)


def test_render_of_a_missing_path_is_a_scene_error(renderer, tmp_path):
    with pytest.raises(vkpipe.SceneError, match="missing.toml"):
        renderer.render(tmp_path / "missing.toml")
    # and the renderer is still right afterwards
    scene = with_overrides(load_scene(EXAMPLES / "sphere.toml"), width=32, height=24)
    assert renderer.render(scene).shape == (24, 32, 3)
