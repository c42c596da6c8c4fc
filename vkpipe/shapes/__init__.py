"""Shapes: one file per parametric surface, each a :class:`Surface` subclass.

    from vkpipe.shapes import SHAPES
    torus = SHAPES["torus"](R=1.0, r=0.25)       # or .from_params({"R": 1.0})
    torus.position(u, v), torus.reference_roots(o, d, smin, smax)

``SHAPES`` maps each name to its class in listing order (sphere, torus, flag,
plane, cylinder, mobius, cone: the scene's error messages list them so, by each
class's ``order``), filled by importing every module of this package. Adding a
built-in shape is adding one file here; ``register`` adds one defined
elsewhere, ``unregister`` takes it away again.

The scene loader (parameter schema, cull default, minimum grid), tessellation
and the auto rule, device evaluation and the exact reference
(vkpipe.reference.geometry) all read these definitions. A built-in shape's file
needs no ``register`` call: importing this package finds it.
"""
from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Mapping

from ..registry import Registry
from .base import Parameter, Surface, check_definition

__all__ = ["SHAPES", "Parameter", "Surface", "names", "register", "revision", "unregister"]

_registry: Registry[type[Surface]] = Registry("surface", order=lambda shape: shape.order)

SHAPES: Mapping[str, type[Surface]] = _registry.view
"""Every shape by name, in listing order (a live view: ``register`` adds to it)."""


def register(cls: type[Surface]) -> type[Surface]:
    """Add a shape defined outside this package; returns it (usable as a class decorator).

    Raises TypeError if it is not a complete Surface subclass, ValueError if its
    name is taken by another shape."""
    check_definition(cls)
    return _registry.register(cls.name, cls)


unregister = _registry.unregister       # (name): a registered shape goes; the built-ins stay
names = _registry.names                 # the shapes' names in listing order
revision = _registry.revision           # changes whenever a shape comes or goes


def _discover() -> None:
    for module_info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, Surface) and value.__module__ == module.__name__
                    and "name" in vars(value)):
                check_definition(value)
                _registry.add_builtin(value.name, value, module.__name__)


_discover()
