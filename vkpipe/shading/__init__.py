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
from typing import Mapping

from .base import TEXTURED_DEFINE, TEXTURED_FOLDER, ShadingModel

__all__ = ["MODELS", "ShadingModel", "TEXTURED_DEFINE", "TEXTURED_FOLDER", "names", "register", "unregister"]

_NOT_MODELS = frozenset({"base"})
_models: dict[str, ShadingModel] = {}

MODELS: Mapping[str, ShadingModel] = _models
"""Every shading model by name, in listing order (a live view: ``register`` adds to it)."""


def _sort() -> None:
    ordered = sorted(_models.values(), key=lambda model: (model.order, model.name))
    _models.clear()
    _models.update((model.name, model) for model in ordered)


def register(model: ShadingModel) -> ShadingModel:
    """Add a model defined outside this package (its SPIR-V must exist); returns it.

    Raises ValueError if its name is taken by another model."""
    if not isinstance(model, ShadingModel):
        raise TypeError(f"expected a ShadingModel, got {type(model).__name__}")
    existing = _models.get(model.name)
    if existing is not None and existing != model:
        raise ValueError(f"shading {model.name!r} is already defined")
    _models[model.name] = model
    _sort()
    return model


def unregister(name: str) -> None:
    """Remove a model added by ``register`` (nothing if there is none)."""
    _models.pop(name, None)


def names() -> tuple[str, ...]:
    """The models' names in listing order."""
    return tuple(_models)


def _discover() -> None:
    for module_info in pkgutil.iter_modules(__path__):
        if module_info.name in _NOT_MODELS or module_info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        model = getattr(module, "MODEL", None)
        if not isinstance(model, ShadingModel):
            raise TypeError(f"{module.__name__} defines no MODEL (a ShadingModel)")
        register(model)


_discover()
