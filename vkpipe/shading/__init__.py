"""Shading models: one file per model, each defining ``MODEL``, a :class:`ShadingModel`.

    from vkpipe.shading import MODELS
    MODELS["phong"].program(textured=True)   # ("textured/surface.vert", "textured/phong.frag")

``MODELS`` maps each name to its model in listing order (phong, gouraud, npr,
flat: the scene's error messages list them so), filled by importing every
module of this package. Adding a built-in model is adding one file here
(plus its GLSL); ``register`` adds one defined elsewhere.

The scene loader's list of shadings, the renderer's programs, the exact
reference's shading, the accuracy sweep and the SPIR-V build list
(``vkpipe.shaders.spirv_targets``) all read ``MODELS``.
"""
from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Mapping

from ..registry import Registry
from .base import TEXTURED_DEFINE, TEXTURED_FOLDER, ShadingModel

__all__ = ["MODELS", "ShadingModel", "TEXTURED_DEFINE", "TEXTURED_FOLDER", "names", "register", "revision",
           "unregister"]

_registry: Registry[ShadingModel] = Registry("shading", order=lambda model: model.order)

MODELS: Mapping[str, ShadingModel] = _registry.view
"""Every shading model by name, in listing order (a live view: ``register`` adds to it)."""


def register(model: ShadingModel) -> ShadingModel:
    """Add a model defined outside this package (its SPIR-V must exist); returns it.

    Raises TypeError if it is not a ShadingModel, ValueError if its name is
    taken by another model."""
    if not isinstance(model, ShadingModel):
        raise TypeError(f"expected a ShadingModel, got {type(model).__name__}")
    return _registry.register(model.name, model)


unregister = _registry.unregister       # (name): a registered model goes; the built-ins stay
names = _registry.names                 # the models' names in listing order
revision = _registry.revision           # changes whenever a model comes or goes


def _discover() -> None:
    for module_info in pkgutil.iter_modules(__path__):
        if module_info.name == "base":
            continue
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        model = getattr(module, "MODEL", None)
        if not isinstance(model, ShadingModel):
            raise TypeError(f"{module.__name__} defines no MODEL (a ShadingModel)")
        _registry.add_builtin(model.name, model, module.__name__)


_discover()
