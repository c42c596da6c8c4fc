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
from types import MappingProxyType

from .base import TEXTURED_DEFINE, TEXTURED_FOLDER, ShadingModel

__all__ = ["MODELS", "ShadingModel", "TEXTURED_DEFINE", "TEXTURED_FOLDER", "names", "register", "revision",
           "unregister"]

_models: dict[str, ShadingModel] = {}
_builtin: set[str] = set()
_revision = 0

MODELS: Mapping[str, ShadingModel] = MappingProxyType(_models)
"""Every shading model by name, in listing order (a live view: ``register`` adds to it)."""


def _add(model: ShadingModel) -> None:
    global _revision
    _models[model.name] = model
    # Built-ins by their order, then the registered ones in the order they came (a stable sort).
    ordered = sorted(_models.values(), key=lambda m: (0, m.order) if m.name in _builtin else (1, 0))
    _models.clear()
    _models.update((m.name, m) for m in ordered)
    _revision += 1


def register(model: ShadingModel) -> ShadingModel:
    """Add a model defined outside this package (its SPIR-V must exist); returns it.

    Raises TypeError if it is not a ShadingModel, ValueError if its name is
    taken by another model."""
    if not isinstance(model, ShadingModel):
        raise TypeError(f"expected a ShadingModel, got {type(model).__name__}")
    existing = _models.get(model.name)
    if existing is not None and existing != model:
        raise ValueError(f"shading {model.name!r} is already defined")
    _add(model)
    return model


def unregister(name: str) -> None:
    """Remove a model added by ``register`` (nothing if there is none); the
    built-in models stay."""
    global _revision
    if name in _builtin:
        raise ValueError(f"shading {name!r} is built in")
    if _models.pop(name, None) is not None:
        _revision += 1


def names() -> tuple[str, ...]:
    """The models' names in listing order."""
    return tuple(_models)


def revision() -> int:
    """A number that changes whenever a model is registered or unregistered: what
    tables built from ``MODELS`` (the scene loader's list of shadings) compare to stay current."""
    return _revision


def _discover() -> None:
    for module_info in pkgutil.iter_modules(__path__):
        if module_info.name == "base":
            continue
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        model = getattr(module, "MODEL", None)
        if not isinstance(model, ShadingModel):
            raise TypeError(f"{module.__name__} defines no MODEL (a ShadingModel)")
        if model.name in _models:
            raise ValueError(f"shading {model.name!r} is defined twice ({module.__name__})")
        _builtin.add(model.name)
        _add(model)


_discover()
