"""The memory budget of a scene: bytes of its fixed tessellations, checked at load.

Part of the scene loader (``vkpipe.scene``); the renderer checks the same
budget again with ``fixed_tessellations`` for scenes built in code.
"""
from __future__ import annotations

import functools
import math
import numbers
import os
import re
from collections.abc import Iterable
from typing import Any

from .errors import SceneError
from .gpu_layout import INDEX_BYTES, VERTEX_BYTES
from .scene_text import _did_you_mean, _Reader, _show, format_bytes
from .scene_types import (
    DEFAULT_MEMORY_BUDGET, MAX_VERTEX_BYTES, MIN_TESSELLATION, SceneObject,
)


_BYTE_UNITS = {"": 1, "b": 1, "kb": 10 ** 3, "mb": 10 ** 6, "gb": 10 ** 9, "tb": 10 ** 12,
               "kib": 1 << 10, "mib": 1 << 20, "gib": 1 << 30, "tib": 1 << 40}
_BYTES_RE = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*([A-Za-z]{0,3})\s*")
MAX_MEMORY_BUDGET = 1 << 50     # any larger figure is a typo, and past float's exact integers


def parse_memory_budget(value: Any) -> int:
    """Bytes from an integer or a string with a unit (``"512MiB"``, ``"2GiB"``, ``"1.5 GB"``);
    ValueError saying what is wrong otherwise."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number of bytes or a size such as \"512MiB\", got {_show(value)}")
    match = _BYTES_RE.fullmatch(value) if isinstance(value, str) and len(value) <= 100 else None
    if isinstance(value, numbers.Integral):
        size = int(value)
    elif match:
        unit = _BYTE_UNITS.get(match.group(2).lower())
        if unit is None:
            raise ValueError(f"has an unknown unit {_show(match.group(2))} "
                             "(use B, KiB, MiB, GiB, TiB, kB, MB, GB or TB)")
        size = math.floor(float(match.group(1)) * unit)
    else:
        raise ValueError(f"must be a number of bytes or a size such as \"512MiB\", got {_show(value)}")
    if not 0 < size <= MAX_MEMORY_BUDGET:
        raise ValueError(f"must be > 0 and at most 1 PiB, got {_show(value)}")
    return size


def _memory_budget(r: _Reader, path: str, value: Any) -> int:
    try:
        return parse_memory_budget(value)
    except ValueError as error:
        raise r.error(path, str(error)) from None


def _default_memory_budget() -> int:
    text = os.environ.get("VKPIPE_MEMORY_BUDGET")
    if text is None or text == "":
        return DEFAULT_MEMORY_BUDGET
    try:
        return parse_memory_budget(text)
    except ValueError as error:
        raise SceneError(str(error), key_path="environment variable VKPIPE_MEMORY_BUDGET") from None


def mesh_bytes(m: int, n: int) -> int:
    """Bytes of the vertex and index buffers of an [m, n] grid: (m+1)(n+1) vertices of
    VERTEX_BYTES, 2mn triangles of three INDEX_BYTES indices. What the memory budget
    counts, for fixed tessellations here and for "auto" in the renderer."""
    return (m + 1) * (n + 1) * VERTEX_BYTES + 6 * m * n * INDEX_BYTES


def _tessellation(r: _Reader, path: str, value: Any, surface: str,
                  budget: int = DEFAULT_MEMORY_BUDGET) -> str | tuple[int, int]:
    expected = 'must be "auto" or two integers [M, N]'
    if type(value) is list and len(value) == 2 and type(value[0]) is int and type(value[1]) is int:
        m, n = value                    # what TOML gives: skip the ABC checks below
    elif isinstance(value, str):
        if value == "auto":
            return value
        raise r.error(path, f"{expected}, got {_show(value)}", hint=_did_you_mean(value, ["auto"]))
    elif not (isinstance(value, (list, tuple)) and len(value) == 2
              and all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in value)):
        raise r.error(path, f"{expected}, got {_show(value)}")
    else:
        m, n = int(value[0]), int(value[1])
    low_m, low_n = MIN_TESSELLATION[surface]
    if m < low_m or n < low_n:
        raise r.error(path, f"must be at least [{low_m}, {low_n}] for a {surface}, "
                      f"got {_show(value)}")
    needed = mesh_bytes(m, n)
    if needed > budget or needed > (_physical_memory() or needed):
        raise r.error(path, f"{_show(value)} needs {format_bytes(needed)} of vertex and index memory, "
                      f"over the {_memory_limit(budget)[1]}",
                      hint='use fewer segments or tessellation = "auto"')
    if (m + 1) * (n + 1) * VERTEX_BYTES > MAX_VERTEX_BYTES:
        raise r.error(path, f"{_show(value)} needs {format_bytes((m + 1) * (n + 1) * VERTEX_BYTES)} "
                      f"of vertex memory, over the {format_bytes(MAX_VERTEX_BYTES)} cap on one "
                      "vertex buffer", hint='use fewer segments or tessellation = "auto"')
    return (m, n)


def _memory_limit(budget: int) -> tuple[int, str]:
    """The bytes the fixed tessellations may take, and where that figure comes from:
    the budget, unless the machine has less memory than that."""
    physical = _physical_memory()
    if physical is not None and physical < budget:
        return physical, f"{format_bytes(physical)} of this machine's memory (less than the memory budget)"
    return budget, f"{format_bytes(budget)} memory cap set by [image] memory_budget or VKPIPE_MEMORY_BUDGET"


@functools.lru_cache(maxsize=1)
def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, OSError, ValueError):
        return None


def fixed_tessellations(objects: Iterable[SceneObject], limit: int,
                        limit_text: str) -> tuple[int, tuple[int, str] | None]:
    """(bytes of the fixed tessellations of ``objects``, None if they fit in ``limit``
    bytes, else (the object index of the largest, the message)). A mesh shared by
    several objects (same surface, parameters and grid) is uploaded once, so it
    counts once. ``limit_text`` says where the limit comes from. (The loader checks
    this with line numbers; the renderer again for a Scene made in code.)"""
    sizes: dict[tuple, tuple[int, SceneObject]] = {}
    total = 0
    for obj in objects:
        shape = obj.shape
        if not shape.gridded:       # a triangle mesh: its own vertices and indices
            key: tuple = (shape,)
        elif obj.tessellation == "auto":
            continue
        else:
            key = (shape, obj.tessellation)
        if key not in sizes:
            sizes[key] = (mesh_bytes(*obj.tessellation) if shape.gridded else shape.nbytes, obj)
            total += sizes[key][0]
    if total <= limit:
        return total, None
    largest = sorted(sizes.values(), key=lambda item: -item[0])[:3]
    listed = ", ".join(f"object[{obj.index}] "
                       f"{_show(list(obj.tessellation)) if obj.shape.gridded else 'mesh'} {format_bytes(size)}"
                       for size, obj in largest)
    return total, (largest[0][1].index, f"the fixed tessellations of the scene need {format_bytes(total)} of "
                   f"vertex and index memory, over the {limit_text}; largest: {listed}")


def _check_memory_budget(r: _Reader, objects: Iterable[SceneObject], budget: int) -> None:
    objects = list(objects)
    for obj in objects:
        shape = obj.shape
        if not shape.gridded and shape.vertex_count * VERTEX_BYTES > MAX_VERTEX_BYTES:
            raise r.error(f"object[{obj.index}].file", f"the mesh's {shape.vertex_count} vertices need "
                          f"{format_bytes(shape.vertex_count * VERTEX_BYTES)} of vertex memory, over the "
                          f"{format_bytes(MAX_VERTEX_BYTES)} cap on one vertex buffer",
                          hint="use a mesh with fewer vertices")
    _, problem = fixed_tessellations(objects, *_memory_limit(budget))
    if problem is not None:
        index, message = problem
        largest = next((obj for obj in objects if obj.index == index), None)
        if largest is not None and not largest.shape.gridded:
            shape = largest.shape
            raise r.error(f"object[{index}].file", f"the mesh of {shape.triangle_count} triangles and "
                          f"{shape.vertex_count} vertices needs {format_bytes(shape.nbytes)}: {message}",
                          hint="use a mesh with fewer triangles, or raise [image] memory_budget")
        raise r.error(f"object[{index}].tessellation", message, hint='use fewer segments or tessellation = "auto"')
