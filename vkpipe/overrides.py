"""``-D key.path=value``: a scene key set from the command line, as if the file said it.

An override names any key of a scene file by its key path, the one errors print
(``camera.fov``, ``object[1].material.kd``, ``light[0].position``,
``material.gold.shininess``), and gives its value in TOML syntax (``30``,
``[1, 0, 0]``, ``"checker"``, ``{ axis = [0, 0, 1], angle = 45 }``); a bare word
(``checker``, ``phong``) is taken as the string it spells. The overrides are
applied to the file's tables before the loader reads them, so an overridden scene
is validated exactly as the edited file would be, and its errors name the override.
"""
from __future__ import annotations

import copy
import re
import tomllib
from typing import Any, NamedTuple, Sequence

from .errors import SceneError

__all__ = ["Override", "parse_override", "apply_overrides", "blame"]

_PART = re.compile(r"([A-Za-z0-9_-]+)(?:\[(\d+)\])?")
_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_./-]*")


class Override(NamedTuple):
    """One ``-D``: its key path as written, the path's parts ((name, index or None), ...),
    the value and the text it came from."""
    path: str
    parts: tuple[tuple[str, int | None], ...]
    value: Any
    text: str


def parse_override(text: str) -> Override:
    """``key.path=value`` -> Override; SceneError (naming the override) if it is not one."""
    where = f"-D {text}"
    key, equals, raw = text.partition("=")
    key = key.strip()
    if not equals or not key:
        raise SceneError(f"{where}: must be KEY.PATH=VALUE", hint='e.g. -D camera.fov=30 -D "object[0].material.kd=[1, 0, 0]"')
    parts = []
    for piece in key.split("."):
        match = _PART.fullmatch(piece.strip())
        if match is None:
            raise SceneError(f"{where}: {key!r} is not a key path",
                             hint="names joined by dots, an array's entry by its index: object[1].material.kd")
        parts.append((match.group(1), None if match.group(2) is None else int(match.group(2))))
    raw = raw.strip()
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        if not _BARE_WORD.fullmatch(raw):
            raise SceneError(f"{where}: the value {raw!r} is not a TOML value",
                             hint='numbers, [x, y, z], "text", true/false or { key = value }') from None
        value = raw
    return Override(key, tuple(parts), value, text)


def apply_overrides(data: dict[str, Any], overrides: Sequence[Override]) -> dict[str, Any]:
    """The scene's tables with each override set in turn (``data`` itself is not changed);
    missing tables on the way are made. SceneError where a path cannot be followed (an
    index past the end of an array, a value where a table should be)."""
    data = copy.deepcopy(data)
    for override in overrides:
        where = f"-D {override.text}"
        node: Any = data
        walked = ""
        for position, (name, index) in enumerate(override.parts):
            last = position == len(override.parts) - 1
            walked += ("." if walked else "") + name
            if not isinstance(node, dict):
                raise SceneError(f"{where}: {walked.rsplit('.', 1)[0]} is not a table")
            if index is None:
                if last:
                    node[name] = override.value
                elif isinstance(node.get(name), list):
                    raise SceneError(f"{where}: {walked} is an array of tables: give the entry's index",
                                     hint=f"{walked}[0]")
                else:
                    node = node.setdefault(name, {})
                continue
            entries = node.get(name)
            count = len(entries) if isinstance(entries, list) else 0
            if index >= count:
                raise SceneError(f"{where}: {walked}[{index}] does not exist: the scene has {count} "
                                 f"[[{name}]] {'entry' if count == 1 else 'entries'}")
            walked += f"[{index}]"
            if last:
                entries[index] = override.value
            else:
                node = entries[index]
    return data


def blame(error: SceneError, overrides: Sequence[Override]) -> SceneError:
    """``error`` naming the override that set the key it is about (its line is then not
    the file's), or ``error`` itself when no override touched that key."""
    key_path = error.key_path or ""
    for override in reversed(overrides):
        if key_path == override.path or key_path.startswith((override.path + ".", override.path + "[")):
            return SceneError(f"{error.message} (set by -D {override.text})", file=error.file,
                              key_path=error.key_path, hint=error.hint)
    return error
