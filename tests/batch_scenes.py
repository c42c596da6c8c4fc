"""Small scenes for the batch tests: an animated flag (its parameter and an object's
position change every frame), a still sphere, and a sweepable camera."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``vkpipe ARGS`` in a process of its own, validation on, VKPIPE_DEBUG off."""
    full_env = dict(os.environ, VKPIPE_VALIDATION="1", **(env or {}))
    full_env.pop("VKPIPE_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "vkpipe", *args], capture_output=True, text=True,
                          env=full_env, cwd=ROOT, timeout=240)

ANIMATED_FLAG = """
[animation]
frames = [0, 12]

[image]
width = 64
height = 48
background = [0.55, 0.7, 0.9]

[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
near = 1.0
far = 20.0

[[light]]
position = [5.0, 5.0, 5.0]

[[object]]
surface = "flag"
W = 2.0
H = 1.2
D = 0.1
K = 10.0
phase = "0.4 * frame"
tessellation = [60, 20]
material = { kd = [0.15, 0.35, 0.8], ks = [0.3, 0.3, 0.3], shininess = 30.0 }

[[object]]
surface = "sphere"
radius = 0.25
translate = ["0.15 * frame", 0.6, 0.4]
tessellation = [24, 12]
material = { kd = [0.8, 0.3, 0.2] }
"""

STILL_SPHERE = """
[image]
width = 48
height = 40

[camera]
eye = [0.0, 0.0, 5.0]
fov = 40.0

[[object]]
surface = "sphere"
tessellation = [24, 12]
material = { kd = [0.2, 0.7, 0.3] }
"""


def write_scenes(folder: Path) -> dict[str, Path]:
    """flag.toml and sphere.toml in ``folder``."""
    paths = {"flag": folder / "flag.toml", "sphere": folder / "sphere.toml"}
    paths["flag"].write_text(ANIMATED_FLAG)
    paths["sphere"].write_text(STILL_SPHERE)
    return paths


def decoded(path: Path) -> np.ndarray:
    """A PNG decoded by Pillow (not vkpipe's code)."""
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


def files_of(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def submit_validation_message(renderer, text: str) -> None:
    """Send ``text`` through the renderer's Vulkan instance as the validation layer sends
    its messages (vkSubmitDebugUtilsMessageEXT), to the renderer's own messenger."""
    import vulkan as vk

    submit = vk.vkGetInstanceProcAddr(renderer.instance.handle, "vkSubmitDebugUtilsMessageEXT")
    data = vk.VkDebugUtilsMessengerCallbackDataEXT(
        sType=vk.VK_STRUCTURE_TYPE_DEBUG_UTILS_MESSENGER_CALLBACK_DATA_EXT,
        pMessageIdName="batch-test", messageIdNumber=0, pMessage=text)
    submit(renderer.instance.handle, vk.VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT,
           vk.VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT, data)


def message_on_every_render(on: bool, text: str = "a message from a batch test") -> None:
    """On a worker (``client.run``): with ``on``, every Renderer.render also sends ``text``
    through the instance's real messenger, as the validation layer sends its messages;
    without, Renderer.render is itself again."""
    from vkpipe.renderer import Renderer

    if not on:
        Renderer.render = getattr(Renderer.render, "__wrapped__", Renderer.render)
        return
    original = Renderer.render

    def render(self, scene, **options):
        pixels = original(self, scene, **options)
        submit_validation_message(self, text)
        return pixels

    render.__wrapped__ = original
    Renderer.render = render
