"""Fault injection: a render that fails at any stage never leaves the renderer
returning a wrong image.

Each case makes one call the renderer depends on fail once (shader load,
pipeline creation, buffer and image allocation, upload, recording, submit,
fence wait, readback), then checks the renderer's next renders against a fresh
renderer's images of the same scenes, byte for byte. A failed submission or
fence wait leaves the device untrustworthy: then every later render must raise
DeviceError instead. Cold cases fail the first render of a scene; warm cases
fail a later one (the same scene again: the steady-state reuse path; the next
frame of an animation: in-place mesh rewrites and device evaluation)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import vulkan as vk

from vkpipe.errors import DeviceError
from vkpipe.renderer import Renderer
from vkpipe.scene import load_scene, parse_scene, scene_at, with_overrides
from vkpipe.vk.memory import Buffer
from vkpipe.vk.target import OffscreenTarget

SCENES_DIR = Path(__file__).resolve().parent / "scenes"
SIZE = (64, 48)

FLAG = """
[animation]
frames = [0, 10]
[image]
width = 64
height = 48
[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
[[object]]
surface = "flag"
phase = "0.37 * frame"
tessellation = [30, 15]
cull = "none"
[[object]]
surface = "sphere"
radius = "0.3 + 0.01 * frame"
tessellation = [16, 8]
translate = [1.0, 0.6, -1.0]
"""


def _file(name: str):
    return with_overrides(load_scene(SCENES_DIR / name), width=SIZE[0], height=SIZE[1])


def _clustered():
    """A sphere fine enough for cluster culling: its bounds and indirect buffers come on its second frame."""
    scene = _file("sphere.toml")
    return dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, tessellation=(96, 48))
                                                    for o in scene.objects))


def _flag(frame: int):
    return scene_at(parse_scene(FLAG), frame)


# name -> (renderer options, the scenes rendered in turn). Scenes are built once:
# a scene object rendered twice in a row takes the reuse path.
CASES = {
    "opaque": ({}, lambda: [_file("transforms.toml"), _file("sphere.toml")]),
    "textured": ({}, lambda: [_file("texture-image.toml"), _file("texture-checker.toml")]),
    "oit": ({}, lambda: [_file("transparency-oit.toml"), _file("transparency.toml")]),
    "peel": ({}, lambda: [_file("transparency-peel.toml"), _file("msaa.toml")]),
    "clustered": ({}, lambda: [_clustered(), _file("torus.toml")]),
    "flag-compute": ({"surface_evaluation": "compute"}, lambda: [_flag(0), _flag(1), _flag(2)]),
    "flag-vertex": ({}, lambda: [_flag(0), _flag(1), _flag(2)]),
}


@pytest.fixture(scope="module")
def cases():
    """Each case's scenes, and each scene rendered by a fresh renderer of its own."""
    built = {}
    for name, (options, make) in CASES.items():
        scenes = make()
        references = []
        for scene in scenes:
            with Renderer(validation=True, **options) as fresh:
                references.append(fresh.render(scene))
                assert fresh.validation_messages == []
        built[name] = (options, scenes, references)
    return built


class Fault:
    """Replaces ``owner.name`` so that its ``nth`` call raises ``error()``; every
    other call goes through to the original."""

    def __init__(self, monkeypatch, owner, name: str, error, nth: int = 1) -> None:
        self.original = getattr(owner, name)
        self.error, self.nth, self.calls, self.fired = error, nth, 0, False
        original = self.original

        def replacement(*args, **kwargs):
            self.calls += 1
            if self.calls == self.nth:
                self.fired = True
                raise self.error()
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, replacement)


def _injected_spirv_failure():
    return DeviceError("injected: SPIR-V module could not be read")


# stage -> (what to patch: a module or class, or None for the renderer itself;
#           the attribute; the exception; whether the device is untrusted afterwards)
STAGES = {
    "shader load": (None, "_read_spirv", _injected_spirv_failure, False),
    "pipeline creation": (vk, "vkCreateGraphicsPipelines", vk.VkErrorOutOfHostMemory, False),
    "compute pipeline creation": (vk, "vkCreateComputePipelines", vk.VkErrorOutOfHostMemory, False),
    "buffer allocation": (vk, "vkAllocateMemory", vk.VkErrorOutOfDeviceMemory, False),
    "image allocation": (vk, "vkCreateImage", vk.VkErrorOutOfDeviceMemory, False),
    "upload": (Buffer, "write", MemoryError, False),
    "recording": (vk, "vkCmdBeginRendering", vk.VkErrorOutOfHostMemory, False),
    "recording end": (vk, "vkEndCommandBuffer", vk.VkErrorOutOfHostMemory, False),
    "submit": (vk, "vkQueueSubmit", vk.VkErrorDeviceLost, True),
    "fence wait": (vk, "vkWaitForFences", vk.VkTimeout, True),
    "readback": (OffscreenTarget, "read", MemoryError, False),
}
EVERY_CASE = [name for name in CASES if not name.startswith("flag-")]
# Which calls of a stage fail: a frame allocates several buffers (meshes, targets) and images.
NTH = {"buffer allocation": (1, 3), "upload": (1, 3), "image allocation": (1, 2)}
COLD = [(stage, case, nth) for stage in STAGES for case in CASES for nth in NTH.get(stage, (1,))
        if (stage == "compute pipeline creation") == (case == "flag-compute")]
# Later renders run fewer stages: only those each one runs are failed.
WARM = ([(stage, case) for stage in ("submit", "fence wait", "readback") for case in CASES]
        + [("upload", case) for case in ("flag-compute", "flag-vertex")]
        # Multi-pass frames record every frame; a mesh's cluster bounds come on its second.
        + [("recording", "oit"), ("recording", "peel"), ("buffer allocation", "clustered")])


def _check_recovery(renderer: Renderer, stage: str, fault: Fault, failing, follow_up) -> None:
    """``failing`` must raise; then each (scene, expected) of ``follow_up`` renders
    right, or, after a submission or wait failure, every render raises DeviceError."""
    with pytest.raises((DeviceError, MemoryError)) as raised:
        renderer.render(failing)
    assert fault.fired
    assert "\n" not in str(raised.value)
    untrusted = STAGES[stage][3]
    for scene, expected in follow_up:
        if untrusted:
            with pytest.raises(DeviceError, match="create a new Renderer") as later:
                renderer.render(scene)
            assert "\n" not in str(later.value)
        else:
            assert np.array_equal(renderer.render(scene), expected)
    assert renderer.validation_messages == []


@pytest.mark.parametrize("stage, case, nth", COLD, ids=[f"{s}-{c}-{n}" for s, c, n in COLD])
def test_a_failed_first_render_leaves_no_wrong_image(cases, monkeypatch, stage, case, nth):
    options, scenes, references = cases[case]
    with Renderer(validation=True, **options) as renderer:
        owner, name, error, _ = STAGES[stage]
        fault = Fault(monkeypatch, owner or renderer, name, error, nth)
        # The same scene again (the reported failure: the reuse path after an
        # error), again (steady state), then the next scene.
        follow_up = [(scenes[0], references[0]), (scenes[0], references[0]), (scenes[1], references[1])]
        _check_recovery(renderer, stage, fault, scenes[0], follow_up)


@pytest.mark.parametrize("stage, case", WARM, ids=[f"{s}-{c}" for s, c in WARM])
def test_a_failed_later_render_leaves_no_wrong_image(cases, monkeypatch, stage, case):
    options, scenes, references = cases[case]
    animated = case.startswith("flag-")
    with Renderer(validation=True, **options) as renderer:
        assert np.array_equal(renderer.render(scenes[0]), references[0])
        owner, name, error, _ = STAGES[stage]
        fault = Fault(monkeypatch, owner or renderer, name, error)
        if animated:       # the next frame fails, is rendered again, then the one after
            failing, follow_up = scenes[1], [(scenes[1], references[1]), (scenes[2], references[2])]
        else:              # the same scene again fails (its second frame), then again, then another
            failing = scenes[0]
            follow_up = [(scenes[0], references[0]), (scenes[0], references[0]), (scenes[1], references[1])]
        _check_recovery(renderer, stage, fault, failing, follow_up)


def test_every_stage_is_failed_somewhere():
    """The tables above fail every stage, in every case where it applies."""
    assert {stage for stage, _, _ in COLD} == set(STAGES)
    assert all(any(c == case for _, c, _ in COLD) for case in CASES)
    assert set(EVERY_CASE) <= {case for _, case in WARM}


def test_bad_input_found_half_way_through_a_frame_leaves_no_wrong_image(cases):
    """A texture file that has gone missing is found after the frame's first
    meshes were made: a SceneError, then the same renderer renders right."""
    from vkpipe.errors import SceneError

    options, scenes, references = cases["textured"]
    broken = scenes[0]
    last = broken.objects[-1]
    missing = dataclasses.replace(last, material=dataclasses.replace(last.material, texture="/nonexistent/t.png"))
    broken = dataclasses.replace(broken, objects=broken.objects[:-1] + (missing,))
    with Renderer(validation=True, **options) as renderer:
        assert np.array_equal(renderer.render(scenes[1]), references[1])
        with pytest.raises(SceneError, match="cannot be read"):
            renderer.render(broken)
        for scene, expected in [(scenes[0], references[0]), (scenes[1], references[1]), (scenes[0], references[0])]:
            assert np.array_equal(renderer.render(scene), expected)
        assert renderer.validation_messages == []


def test_a_renderer_survives_many_failures_in_turn(cases, monkeypatch):
    """One renderer through every recoverable stage's failure, one after the
    other, each followed by right images of every scene so far."""
    options, scenes, references = cases["opaque"]
    _, textured, textured_references = cases["textured"]
    with Renderer(validation=True) as renderer:
        for stage, (owner, name, error, untrusted) in STAGES.items():
            if untrusted or stage == "compute pipeline creation":
                continue
            with monkeypatch.context() as patch:
                fault = Fault(patch, owner or renderer, name, error)
                # A new scene object each time: the failing render prepares it anew.
                failing = dataclasses.replace(textured[0])
                try:
                    image = renderer.render(failing)
                except (DeviceError, MemoryError):
                    pass
                else:           # this stage ran only before (a cached shader): the image must be right
                    assert not fault.fired and np.array_equal(image, textured_references[0])
            for scene, expected in zip(scenes + textured, references + textured_references):
                assert np.array_equal(renderer.render(scene), expected), stage
        assert renderer.validation_messages == []
