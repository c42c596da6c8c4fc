"""vkpipe: the classic incremental 3D pipeline on Vulkan, offscreen.

    import vkpipe
    scene = vkpipe.load_scene("scene.toml")
    with vkpipe.Renderer() as renderer:
        image = renderer.render(scene)      # numpy uint8 (H, W, 3 or 4)

Heavy modules (Vulkan bindings, numpy) load on first use, so ``vkpipe --help``
and scene validation start fast.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import DeviceError, SceneError, VkpipeError

__version__ = "0.1.0"
__all__ = ["Renderer", "Scene", "load_scene", "parse_scene", "SceneError", "DeviceError",
           "VkpipeError", "__version__"]

if TYPE_CHECKING:
    from .renderer import Renderer
    from .scene import Scene, load_scene, parse_scene


def __getattr__(name: str) -> Any:
    if name == "Renderer":
        from .renderer import Renderer
        return Renderer
    if name in ("Scene", "load_scene", "parse_scene"):
        from . import scene
        return getattr(scene, name)
    raise AttributeError(f"module 'vkpipe' has no attribute {name!r}")
