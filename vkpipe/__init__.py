"""vkpipe: the classic incremental 3D pipeline on Vulkan, offscreen.

    import vkpipe
    scene = vkpipe.load_scene("scene.toml")
    with vkpipe.Renderer() as renderer:
        image = renderer.render(scene)      # numpy uint8 (H, W, 3 or 4); or render("scene.toml")

A scene can also be made in code, with the file's keys, validated as a file is;
a surface may be a shape made from numpy arrays or formulas:

    mesh = vkpipe.Mesh(positions, indices)                  # (V, 3) floats, (T, 3) ints
    wave = vkpipe.Formula(["u", "v", "0.1 * sin(10 * u)"])
    scene = vkpipe.scene_from_dict({"camera": {"eye": [0, 0, 4]},
                                    "object": [{"surface": mesh}, {"surface": wave}]})

Heavy modules (Vulkan bindings, numpy) load on first use, so ``vkpipe --help``
and scene validation start fast.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import DeviceError, SceneError, VkpipeError

__version__ = "0.1.0"
__all__ = ["Renderer", "Scene", "load_scene", "parse_scene", "scene_from_dict", "Mesh", "Formula",
           "SceneError", "DeviceError", "VkpipeError", "__version__"]

if TYPE_CHECKING:
    from .renderer import Renderer
    from .scene import Scene, load_scene, parse_scene, scene_from_dict
    from .shapes.formula import FormulaSurface as Formula
    from .shapes.mesh import MeshShape as Mesh


def __getattr__(name: str) -> Any:
    if name == "Renderer":
        from .renderer import Renderer
        return Renderer
    if name in ("Scene", "load_scene", "parse_scene", "scene_from_dict"):
        from . import scene
        return getattr(scene, name)
    if name == "Mesh":
        from .shapes.mesh import MeshShape
        return MeshShape
    if name == "Formula":
        from .shapes.formula import FormulaSurface
        return FormulaSurface
    raise AttributeError(f"module 'vkpipe' has no attribute {name!r}")
