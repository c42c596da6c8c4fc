"""Registry: the definitions of one kind (surfaces, shading models, transparency
modes) by name, for everything that reads them.

The built-in definitions come first, in their declared order (the order the
scene's "one of ..." messages list them); those registered from outside the
package follow in the order they came. ``view`` is a read-only live mapping;
``revision()`` changes whenever a definition comes or goes, so a table built
from the registry (the scene loader's parsers) can tell it is stale.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Generic, TypeVar

Definition = TypeVar("Definition")


class Registry(Generic[Definition]):
    def __init__(self, kind: str, order: Callable[[Definition], float]) -> None:
        self.kind = kind                  # the word in messages: "surface", "shading", ...
        self._order = order               # a built-in's place in the listing
        self._definitions: dict[str, Definition] = {}
        self._builtin: set[str] = set()
        self._revision = 0
        self.view: Mapping[str, Definition] = MappingProxyType(self._definitions)

    def add_builtin(self, name: str, definition: Definition, where: str = "") -> None:
        """A definition of the package itself (found by discovery)."""
        existing = self._definitions.get(name)
        if existing is not None and existing is not definition:
            raise ValueError(f"{self.kind} {name!r} is defined twice{f' ({where})' if where else ''}")
        self._builtin.add(name)
        self._put(name, definition)

    def register(self, name: str, definition: Definition) -> Definition:
        """Add a definition made outside the package; registering the same one again
        changes nothing. Raises ValueError if another definition has the name."""
        existing = self._definitions.get(name)
        if existing is not None:
            if existing is definition or existing == definition:
                return existing
            raise ValueError(f"{self.kind} {name!r} is already defined")
        self._put(name, definition)
        return definition

    def unregister(self, name: str) -> None:
        """Remove a registered definition (nothing if there is none); built-ins stay."""
        if name in self._builtin:
            raise ValueError(f"{self.kind} {name!r} is built in")
        if self._definitions.pop(name, None) is not None:
            self._revision += 1

    def names(self) -> tuple[str, ...]:
        """The names in listing order."""
        return tuple(self._definitions)

    def revision(self) -> int:
        return self._revision

    def _put(self, name: str, definition: Definition) -> None:
        self._definitions[name] = definition
        # Built-ins by their order, then the registered ones as they came (a stable sort).
        ordered = sorted(self._definitions.items(),
                         key=lambda item: (0, self._order(item[1])) if item[0] in self._builtin else (1, 0))
        self._definitions.clear()
        self._definitions.update(ordered)
        self._revision += 1
