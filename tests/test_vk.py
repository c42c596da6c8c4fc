"""The thin Vulkan layer on its own: validation capture, memory, staging, timestamps."""
from __future__ import annotations

import pytest
import numpy as np
import vulkan as vk

from vkpipe.vk import Buffer, Device, Instance
from vkpipe.vk.memory import buffer_with_data


def test_validation_messenger_catches_a_real_error():
    """Proves that 'zero validation messages' in the suite means something."""
    with Instance(validation=True) as instance:
        with Device(instance, instance.choose_device()) as device:
            info = vk.VkBufferCreateInfo(sType=vk.VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO, size=0,
                                         usage=vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT,
                                         sharingMode=vk.VK_SHARING_MODE_EXCLUSIVE)
            try:
                handle = vk.vkCreateBuffer(device.handle, info, None)
                vk.vkDestroyBuffer(device.handle, handle, None)
            except vk.VkError:
                pass
        assert any("size" in text for text in instance.validation_errors()), instance.messages


def test_staging_upload_round_trip(renderer):
    device = renderer.device
    data = np.arange(1000, dtype=np.float32) * 0.5
    with buffer_with_data(device, data, vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT, staging=True) as gpu, \
            Buffer(device, data.nbytes, vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT) as back:
        assert gpu.mapped is None  # really went through the staging copy
        with device.one_time_commands() as cmd:
            vk.vkCmdCopyBuffer(cmd, gpu.handle, back.handle, 1,
                               [vk.VkBufferCopy(srcOffset=0, dstOffset=0, size=data.nbytes)])
        assert np.array_equal(back.array(np.float32, data.size), data)


def test_device_choice_prefers_lavapipe_and_accepts_substrings():
    with Instance(validation=False) as instance:
        assert "llvmpipe" in instance.choose_device().name
        assert "llvmpipe" in instance.choose_device("LLVM").name


def test_gpu_time_is_measured(renderer):
    from vkpipe.scene import scene_from_dict

    stats: dict = {}
    renderer.render(scene_from_dict({"image": {"width": 64, "height": 64},
                                     "object": [{"surface": "sphere", "tessellation": [8, 4]}]}),
                    stats=stats)
    # The frame's GPU work happens inside the render call it is reported by.
    assert 0 < stats["gpu_ms"] <= stats["total_ms"]


def test_rgba_to_rgb_packing_equals_the_plain_slice():
    from vkpipe.vk.target import rgba_to_rgb

    rng = np.random.default_rng(7)
    for shape in [(1, 1), (3, 5), (257, 129)]:
        rgba = rng.integers(0, 256, shape + (4,), dtype=np.uint8)
        packed = rgba_to_rgb(rgba.reshape(-1).view("<u4")).reshape(shape + (3,))
        assert np.array_equal(packed, rgba[..., :3])


def test_pipeline_cache_survives_corrupt_and_foreign_files(tmp_path, monkeypatch):
    import warnings

    from vkpipe.renderer import Renderer, pipeline_cache_path
    from vkpipe.scene import scene_from_dict
    from vkpipe.vk.pipeline import PipelineCache, VkpipeWarning

    monkeypatch.setenv("VKPIPE_CACHE_DIR", str(tmp_path))
    scene = scene_from_dict({"image": {"width": 32, "height": 32},
                             "object": [{"surface": "sphere", "tessellation": [8, 4]}]})
    with Renderer(validation=True) as first:
        expected = first.render(scene)
        path = pipeline_cache_path(first.device)
    assert path.is_file() and path.stat().st_size >= 32       # saved on close
    with Instance(validation=True) as instance, Device(instance, instance.choose_device()) as device:
        with warnings.catch_warnings():
            warnings.simplefilter("error")                    # a valid cache loads silently
            with PipelineCache(device, path) as cache:
                assert cache.loaded_bytes == path.stat().st_size
        for garbage in (b"", b"\x00" * 7, path.read_bytes()[:16] + b"\xff" * 64, b"x" * 4096):
            path.write_bytes(garbage)
            with pytest.warns(VkpipeWarning, match="ignoring pipeline cache"):
                with PipelineCache(device, path) as cache:
                    assert cache.loaded_bytes == 0
        assert instance.validation_errors() == []
    path.write_bytes(b"corrupt" * 100)
    with pytest.warns(VkpipeWarning):
        with Renderer(validation=True) as second:
            assert np.array_equal(second.render(scene), expected)
    assert second.validation_messages == []
    # The corrupt file was replaced by a valid one; a renderer that changes nothing
    # in it leaves it alone (no write per run), and no temporary file is left.
    saved = path.read_bytes()
    assert saved != b"corrupt" * 100 and len(saved) >= 32
    path.touch()
    before = path.stat().st_mtime_ns
    with Renderer(validation=True) as third:
        third.render(scene)
    assert path.stat().st_mtime_ns == before and path.read_bytes() == saved
    assert [p.name for p in path.parent.iterdir() if p.name.startswith(".")] == []


def test_pipeline_cache_saves_through_the_injected_writer_and_only_warns_on_failure(tmp_path):
    from vkpipe.errors import SceneError
    from vkpipe.pipelines import save_pipeline_cache
    from vkpipe.vk.pipeline import PipelineCache, VkpipeWarning

    path = tmp_path / "cache" / "pipelines.bin"
    written: list[tuple] = []
    with Instance(validation=True) as instance, Device(instance, instance.choose_device()) as device:
        with PipelineCache(device, path, save_file=lambda p, data: written.append((p, data))):
            pass
        assert [p for p, _ in written] == [path] and len(written[0][1]) >= 32   # an empty file was loaded
        with PipelineCache(device, path):
            pass                                                # no writer: loads, never saves
        assert not path.exists()
        with PipelineCache(device, path, save_file=save_pipeline_cache):
            pass                                                # the renderer's writer: imageio's atomic write
        assert path.read_bytes() == written[0][1]
        written.clear()
        with PipelineCache(device, path, save_file=lambda p, data: written.append((p, data))):
            pass
        assert written == []                                    # unchanged: not rewritten

        def refuse(error):
            def save_file(p, data):
                raise error
            return save_file

        path.unlink()
        for error in (OSError(28, "No space left on device"), SceneError(f"cannot write {str(path)!r}: denied")):
            with pytest.warns(VkpipeWarning, match="cannot save pipeline cache"):
                with PipelineCache(device, path, save_file=refuse(error)):
                    pass
        blocked = tmp_path / "a file" / "pipelines.bin"
        blocked.parent.write_bytes(b"")                         # its folder cannot be made
        with pytest.warns(VkpipeWarning, match="cannot save pipeline cache"):
            with PipelineCache(device, blocked, save_file=save_pipeline_cache):
                pass
        assert instance.validation_errors() == []
    assert [p.name for p in tmp_path.rglob(".*")] == []        # no temporary file left


def test_lavapipe_only_instance_loads_one_driver_and_restores_the_environment(monkeypatch, tmp_path):
    import os

    from vkpipe.vk import instance as instance_module

    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    manifest = instance_module.lavapipe_driver_file()
    assert manifest is not None and "lvp_icd" in manifest
    seen = []                       # the loader's view of the environment at each vkCreateInstance
    real_create = vk.vkCreateInstance

    def create(*args):
        seen.append(os.environ.get("VK_DRIVER_FILES"))
        return real_create(*args)

    monkeypatch.setattr(vk, "vkCreateInstance", create)
    with Instance(validation=False, lavapipe_only=True) as only:
        names = [d.name for d in only.physical_devices()]
    assert seen == [manifest]
    assert names and all("llvmpipe" in name for name in names)
    assert "VK_DRIVER_FILES" not in os.environ
    # A driver choice of the user's own is left alone.
    monkeypatch.setenv("VK_ICD_FILENAMES", manifest)
    with Instance(validation=False, lavapipe_only=True):
        pass
    assert seen[-1] is None and os.environ["VK_ICD_FILENAMES"] == manifest
    monkeypatch.delenv("VK_ICD_FILENAMES")
    # A manifest that loads nothing falls back to every driver, with no error.
    bogus = tmp_path / "lvp_icd.x86_64.json"
    bogus.write_text('{"file_format_version": "1.0.0", "ICD": {"library_path": "/nonexistent.so", '
                     '"api_version": "1.3.0"}}')
    monkeypatch.setattr(instance_module, "lavapipe_driver_file", lambda: str(bogus))
    with Instance(validation=False, lavapipe_only=True) as fallback:
        assert any("llvmpipe" in d.name for d in fallback.physical_devices())
    assert seen[-2:] == [str(bogus), None]          # tried the manifest, then every driver
    assert "VK_DRIVER_FILES" not in os.environ


@pytest.mark.parametrize("name", ["alpha", "srgb", "texture-image", "depth-d16-reversed"])
def test_reading_the_colour_image_in_place_equals_copying_it(name):
    """lavapipe renders into a linear host-mapped image read in place; the
    copy into a readback buffer (the GPU path) must give the same bytes."""
    from pathlib import Path

    from vkpipe.renderer import Renderer
    from vkpipe.scene import load_scene, with_overrides

    scene = load_scene(Path(__file__).parent / "scenes" / f"{name}.toml")
    scene = with_overrides(scene, width=scene.image.width + 3)     # rows not a multiple of 16 bytes
    with Renderer(validation=True) as direct, Renderer(validation=True, direct_readback=False) as copied:
        a, b = direct.render(scene), copied.render(scene)
        target = direct.targets.current
        assert target.direct and not copied.targets.current.direct
        # lavapipe pads linear rows (to 64 bytes): the padded-row read is the one tested.
        assert target.color.row_pitch > 4 * scene.image.width
    assert direct.validation_messages == [] and copied.validation_messages == []
    assert a.std() > 1.0 and np.array_equal(a, b)


@pytest.mark.parametrize("color_format", [vk.VK_FORMAT_R32G32B32A32_SFLOAT, vk.VK_FORMAT_R8G8B8A8_UNORM])
def test_a_target_is_read_in_place_only_where_linear_tiling_blends(renderer, monkeypatch, color_format):
    """Translucent draws and the composites blend into the target: a format that is a
    linear attachment but cannot blend there gets the copy into a readback buffer."""
    from vkpipe.vk.target import OffscreenTarget

    device = renderer.device
    depth = vk.VK_FORMAT_D32_SFLOAT
    with OffscreenTarget(device, 8, 4, color_format, depth, direct=True) as target:
        assert target.direct
    real = device.format_features

    def no_linear_blend(vk_format, tiling_optimal=True):
        features = real(vk_format, tiling_optimal)
        if vk_format == color_format and not tiling_optimal:
            features &= ~vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BLEND_BIT
        return features

    monkeypatch.setattr(device, "format_features", no_linear_blend)
    with OffscreenTarget(device, 8, 4, color_format, depth, direct=True) as target:
        assert not target.direct and target.readback is not None


def test_a_missing_format_is_named_in_the_error(renderer, monkeypatch):
    """The AOV pass's and the transparency passes' formats by name, not by number."""
    from vkpipe.errors import DeviceError
    from vkpipe.vk.aov_targets import AovTargets
    from vkpipe.vk.transparency import OitTargets

    device = renderer.device
    real = device.format_features
    missing = {vk.VK_FORMAT_R32G32B32A32_SFLOAT, vk.VK_FORMAT_R16G16B16A16_SFLOAT}
    monkeypatch.setattr(device, "format_features",
                        lambda vk_format, tiling_optimal=True: 0 if vk_format in missing else real(vk_format))
    with pytest.raises(DeviceError) as error:
        AovTargets(device, 4, 4)
    assert "VK_FORMAT_R32G32B32A32_SFLOAT" in str(error.value) and "\n" not in str(error.value)
    with pytest.raises(DeviceError) as error:
        OitTargets(device, renderer.layout, renderer.pass_sampler, 4, 4, vk.VK_FORMAT_R8G8B8A8_UNORM)
    assert "VK_FORMAT_R16G16B16A16_SFLOAT" in str(error.value)
