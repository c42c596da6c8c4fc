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
from types import MappingProxyType

from .base import Parameter, Surface, check_definition

__all__ = ["SHAPES", "Parameter", "Surface", "names", "register", "revision", "unregister"]

_shapes: dict[str, type[Surface]] = {}
_builtin: set[str] = set()
_revision = 0

SHAPES: Mapping[str, type[Surface]] = MappingProxyType(_shapes)
"""Every shape by name, in listing order (a live view: ``register`` adds to it)."""


def _add(cls: type[Surface]) -> None:
    global _revision
    _shapes[cls.name] = cls
    # Built-ins by their order, then the registered ones (by their order, then as they came).
    ordered = sorted(_shapes.values(), key=lambda shape: (shape.name not in _builtin, shape.order))
    _shapes.clear()
    _shapes.update((shape.name, shape) for shape in ordered)
    _revision += 1


def register(cls: type[Surface]) -> type[Surface]:
    """Add a shape defined outside this package; returns it (usable as a class decorator).

    Raises TypeError if it is not a complete Surface subclass, ValueError if its
    name is taken by another shape."""
    check_definition(cls)
    existing = _shapes.get(cls.name)
    if existing is not None and existing is not cls:
        raise ValueError(f"surface {cls.name!r} is already defined ({existing.__module__})")
    _add(cls)
    return cls


def unregister(name: str) -> None:
    """Remove a shape added by ``register`` (nothing if there is none); the
    built-in shapes stay."""
    global _revision
    if name in _builtin:
        raise ValueError(f"surface {name!r} is built in")
    if _shapes.pop(name, None) is not None:
        _revision += 1


def names() -> tuple[str, ...]:
    """The shapes' names in listing order."""
    return tuple(_shapes)


def revision() -> int:
    """A number that changes whenever a shape is registered or unregistered: what
    tables built from ``SHAPES`` (the scene loader's parsers) compare to stay current."""
    return _revision


def _discover() -> None:
    for module_info in pkgutil.iter_modules(__path__):
        module = importlib.import_module(f"{__name__}.{module_info.name}")
        for value in vars(module).values():
            if (isinstance(value, type) and issubclass(value, Surface) and value.__module__ == module.__name__
                    and "name" in vars(value)):
                check_definition(value)
                if _shapes.get(value.name, value) is not value:
                    raise ValueError(f"surface {value.name!r} is defined twice ({module.__name__})")
                _builtin.add(value.name)
                _add(value)


_discover()
