"""ShadingModel: what one shading model is, for everything that reads it.

A model names its GLSL stages (``shaders_glsl/``), whether it also has the
variant compiled with ``-DTEXTURED`` (``spirv/textured/``, the only pipelines
that interpolate texture coordinates), the :class:`vkpipe.scene.Material`
fields its shaders read, and the exact reference's shading that is its truth
(a name in ``vkpipe.reference.shade.SHADERS``).

This module imports nothing of vkpipe: the scene loader, the renderer, the
reference and the build of the SPIR-V all read it.
"""
from __future__ import annotations

from dataclasses import dataclass

TEXTURED_FOLDER = "textured"
"""Folder of ``spirv/`` holding the ``-DTEXTURED`` variants."""

TEXTURED_DEFINE = "TEXTURED"
"""The preprocessor name the textured variants are compiled with."""


@dataclass(frozen=True)
class ShadingModel:
    """One shading model (``material.shading = NAME``).

    name: the scene's word for it. vertex_shader / fragment_shader: GLSL
    sources in ``shaders_glsl/`` (``"surface.vert"``, ``"phong.frag"``).
    textured: whether both stages are also compiled with ``-DTEXTURED`` into
    ``spirv/textured/`` (used by textured materials). material_fields: the
    Material fields its shaders read. reference: the exact reference's shading
    of it (``"phong"`` or ``"npr"``); a rasterization method with no meaning
    on the continuous surface names the continuous truth it approximates.
    order: a built-in model's place in listings such as the scene's "one of
    ..." message (lower first; registered models follow). chart_colour: its colour in the accuracy
    sweep's charts (a matplotlib colour). deferred_fragment: the GLSL source in
    ``shaders_glsl/`` of its deferred shading pass (``"deferred_phong.frag"``), which
    shades a covered pixel once from the exact surface; None where the model has none
    (its objects are always drawn forward: vkpipe.path_choice).
    """

    name: str
    vertex_shader: str
    fragment_shader: str
    textured: bool
    material_fields: tuple[str, ...]
    reference: str
    order: int = 100
    chart_colour: str = "grey"
    deferred_fragment: str | None = None

    @property
    def shaders(self) -> tuple[str, str]:
        """The GLSL sources of its stages: (vertex, fragment)."""
        return self.vertex_shader, self.fragment_shader

    def program(self, textured: bool) -> tuple[str, str]:
        """The SPIR-V names of its (vertex, fragment) stages for ``vkpipe.shaders.read_spirv``,
        e.g. ``("textured/surface.vert", "textured/phong.frag")`` when textured."""
        if not textured:
            return self.shaders
        if not self.textured:
            raise ValueError(f"shading {self.name!r} has no textured variant")
        return tuple(f"{TEXTURED_FOLDER}/{stage}" for stage in self.shaders)  # type: ignore[return-value]

    def programs(self) -> tuple[tuple[str, str], ...]:
        """Every program it can be drawn with: untextured first, then textured (if any)."""
        return (self.program(False),) + ((self.program(True),) if self.textured else ())
