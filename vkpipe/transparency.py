"""Transparency modes: one :class:`Translucency` per ``[image] transparency`` value.

    from vkpipe import transparency
    transparency.MODES["oit"].pass_kind          # PASS_OIT
    transparency.register(transparency.Translucency("additive", pass_type=AdditivePass))

A mode's definition is its policy (how the plan orders and specializes the
translucent draws, whether it refuses MSAA) and the pass that records it
(a ``vkpipe.passes.Pass`` subclass). The policy is pure data: the scene
loader and the frame plan read it, and neither imports Vulkan. The built-in
modes name their pass by ``"module:Class"``, imported only when a renderer
first draws the mode; ``register`` takes a mode defined elsewhere with its
class, ``unregister`` takes it away again. A built-in mode is one entry of
``_BUILTIN`` below (its pass, if new, a module beside vkpipe/forward.py).

``MODES`` lists the built-in modes in the order of the scene's error
messages (sorted, unsorted, oit, peel), then the registered ones as they
came. The scene loader's ``transparency`` key, the plan and the renderer
all read it.
"""
from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass

from .gpu_layout import PASS_COLOUR, PASS_OIT, PASS_PEEL
from .registry import Registry

__all__ = ["MODES", "Translucency", "names", "pass_type", "register", "revision", "unregister"]


@dataclass(frozen=True)
class Translucency:
    """A transparency mode: how the plan orders and specializes its translucent
    draws, and the pass that records them."""
    name: str
    # The Pass subclass that records the mode, or its "module:Class" name (the
    # built-in passes import Vulkan, which loading and planning never do).
    pass_type: type | str
    back_to_front: bool = False          # sorted by bounding-sphere depth (stable: ties keep file order)
    two_sided_back_first: bool = False   # cull "none" drawn twice, back faces first (as three.js does)
    pass_kind: int = PASS_COLOUR         # the PASS constant: PASS_COLOUR, PASS_OIT or PASS_PEEL
    # Composites in extra single-sample passes: the scene refuses it with samples > 1.
    single_sample: bool = False


_BUILTIN = (
    Translucency("sorted", "vkpipe.forward:ForwardPass", back_to_front=True, two_sided_back_first=True),
    # File order: the failure sorting exists to avoid.
    Translucency("unsorted", "vkpipe.forward:ForwardPass"),
    Translucency("oit", "vkpipe.oit:OitPass", pass_kind=PASS_OIT, single_sample=True),
    Translucency("peel", "vkpipe.peel:PeelPass", pass_kind=PASS_PEEL, single_sample=True),
)

_registry: Registry[Translucency] = Registry("transparency", order=_BUILTIN.index)
for _mode in _BUILTIN:
    _registry.add_builtin(_mode.name, _mode)

MODES: Mapping[str, Translucency] = _registry.view
"""Every transparency mode by name, in listing order (a live view: ``register`` adds to it)."""


def register(mode: Translucency) -> Translucency:
    """Add a mode defined outside this package; returns it.

    Raises TypeError if it is not a Translucency whose pass is a class, ValueError
    if its name is taken by another mode."""
    if not isinstance(mode, Translucency):
        raise TypeError(f"expected a Translucency, got {type(mode).__name__}")
    if not isinstance(mode.pass_type, type):
        raise TypeError(f"transparency {mode.name!r}: pass_type must be a Pass subclass, got {mode.pass_type!r}")
    return _registry.register(mode.name, mode)


unregister = _registry.unregister       # (name): a registered mode goes; the built-ins stay
names = _registry.names                 # the modes' names in listing order
revision = _registry.revision           # changes whenever a mode comes or goes


def pass_type(name: str) -> type:
    """The Pass subclass that records mode ``name`` (imported on first use)."""
    cls = MODES[name].pass_type
    if isinstance(cls, str):
        module, _, qualname = cls.partition(":")
        cls = getattr(importlib.import_module(module), qualname)
    return cls
