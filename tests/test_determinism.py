"""Determinism of lavapipe renders, measured and asserted bit for bit.

On one machine (Mesa lavapipe 22.3.6, llvmpipe, x86-64) every one of 43 renders was
bit-identical: the same scene twice in one renderer, a fresh renderer (a new
device and an empty VkPipelineCache: a cold cache), another process, and
LP_NUM_THREADS = 0, 1, 2, 4 and 8 (see docs/regression-testing.md for the
table). These tests hold the project to that. What differs between CPU
families (llvmpipe's generated code depends on the CPU's vector features)
cannot be seen on one machine: that is what the goldens' tolerance of 3
levels is for.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vkpipe.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
# Full-size examples (many 64x64 tiles for llvmpipe's threads to share) and small
# scenes covering alpha, sRGB, 16-bit reversed depth, MSAA, blending, an image texture.
SCENES = [ROOT / "examples" / f"{name}.toml" for name in ("surfaces", "torus", "flag")] + [
    ROOT / "tests" / "scenes" / f"{name}.toml"
    for name in ("alpha", "srgb", "depth-d16-reversed", "msaa", "transparency", "texture-image")]

RENDER_IN_SUBPROCESS = """
import sys
import numpy as np
from vkpipe.renderer import Renderer
from vkpipe.scene import load_scene
out, paths = sys.argv[1], sys.argv[2:]
with Renderer(validation=True) as renderer:
    images = {str(i): renderer.render(load_scene(p)) for i, p in enumerate(paths)}
if renderer.validation_messages:
    sys.exit("validation: " + "; ".join(renderer.validation_messages))
np.savez(out, **images)
"""


def _render_all(renderer) -> list[np.ndarray]:
    return [renderer.render(load_scene(path)) for path in SCENES]


def _assert_identical(expected: list[np.ndarray], actual: list[np.ndarray], what: str) -> None:
    for path, a, b in zip(SCENES, expected, actual):
        assert a.shape == b.shape, (what, path.name)
        if not np.array_equal(a, b):
            delta = np.abs(a.astype(int) - b.astype(int)).max(axis=2)
            pytest.fail(f"{what}: {path.name} not bit-identical: {int((delta > 0).sum())} pixels "
                        f"differ, by up to {int(delta.max())} levels")


@pytest.fixture(scope="module")
def reference(renderer):
    return _render_all(renderer)


def test_same_renderer_twice_is_bit_identical(renderer, reference):
    # In between, other scenes were drawn: pipelines, meshes and targets are reused.
    _assert_identical(reference, _render_all(renderer), "second render, same renderer")
    backwards = [renderer.render(load_scene(path)) for path in reversed(SCENES)]
    _assert_identical(reference, backwards[::-1], "same renderer, scenes in reverse order")


def test_fresh_renderer_with_a_cold_pipeline_cache_is_bit_identical(reference):
    from vkpipe.renderer import Renderer

    with Renderer(validation=True) as fresh:
        assert not fresh.pipelines                     # nothing compiled yet: a cold cache
        images = _render_all(fresh)
    assert fresh.validation_messages == []
    _assert_identical(reference, images, "fresh renderer (cold pipeline cache)")


def test_other_processes_and_thread_counts_are_bit_identical(reference, tmp_path):
    """Four processes at once: LP_NUM_THREADS unset (one per core), 1, 2 and 4."""
    runs = {"another process": None, "LP_NUM_THREADS=1": "1", "LP_NUM_THREADS=2": "2",
            "LP_NUM_THREADS=4": "4"}
    processes = {}
    for label, threads in runs.items():
        env = dict(os.environ, VKPIPE_VALIDATION="1")
        env.pop("LP_NUM_THREADS", None)
        if threads is not None:
            env["LP_NUM_THREADS"] = threads
        out = tmp_path / f"{len(processes)}.npz"
        command = [sys.executable, "-c", RENDER_IN_SUBPROCESS, str(out), *map(str, SCENES)]
        processes[label] = (subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True), out)
    for label, (process, out) in processes.items():
        _, stderr = process.communicate(timeout=120)
        assert process.returncode == 0, (label, stderr)
        with np.load(out) as saved:
            images = [saved[str(i)] for i in range(len(SCENES))]
        _assert_identical(reference, images, label)
