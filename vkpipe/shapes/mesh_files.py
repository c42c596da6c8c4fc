"""Mesh files (OBJ, PLY, STL, glTF/GLB) read with trimesh, cached by their content.

``load(path, normals, make)`` reads the file once per content: the cache key is
the sha256 of its bytes (for a .gltf, with the buffer files it names) and
the normals rule, so the same bytes at another path give the same mesh and
changed bytes a new one. trimesh is imported here only when a file is read
(``pip install 'vkpipe[mesh]'``); a plain render of built-in shapes never
imports it.

What is taken from a file, as it is (trimesh's ``process=False``: no vertex is
merged or dropped, so UV seams stay):

- the vertices and triangles; a glTF/GLB scene with several meshes is one
  mesh: every mesh instance of its node graph, with the node's transform
  applied, in trimesh's order of the graph;
- the vertex normals, for ``normals = "file"``, where the file has them (else
  they are computed, as for "smooth"); an STL file's normals are per facet, so
  "file" gives it flat ones;
- the texture coordinates, where the file has them, so that an image texture
  shows as the file's authors meant it (as three.js, pyrender or Blender show
  it): OBJ's and PLY's (s, t) count t from the image's bottom row, and vkpipe's
  (u, v) count v from its top row, so (u, v) = (s, 1 − t); glTF's TEXCOORD_0
  already counts from the top and is used as stored (trimesh turns it into the
  bottom-up convention of the others, which this turns back).

This module knows nothing of the mesh class: ``make`` builds the shape from the
arrays (vkpipe.shapes.mesh.MeshShape).
"""
from __future__ import annotations

import difflib
import hashlib
import io
import json
import os
import stat
import threading
import urllib.parse
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import SceneError

__all__ = ["FORMATS", "NORMALS", "clear_cache", "load", "normals_rule"]

NORMALS = ("file", "smooth", "flat")
# File name ending -> trimesh's file type.
FORMATS = {".obj": "obj", ".ply": "ply", ".stl": "stl", ".gltf": "gltf", ".glb": "glb"}
_FORMAT_LIST = "OBJ, PLY, STL, glTF or GLB"
_INSTALL = "pip install 'vkpipe[mesh]'"

# The meshes read so far, by (content digest, normals rule), least recently used first;
# at most this many, and at most this many bytes of arrays (one large mesh stays).
CACHE_ENTRIES = 16
CACHE_BYTES = 1 << 30
_cache: "OrderedDict[tuple[str, str], Any]" = OrderedDict()
_cache_lock = threading.Lock()


def clear_cache() -> None:
    """Forget every mesh read so far."""
    with _cache_lock:
        _cache.clear()


def normals_rule(value: Any) -> str | SceneError:
    """``value`` if it is one of NORMALS, else the SceneError (no key path) saying so."""
    if isinstance(value, str) and value in NORMALS:
        return value
    shown = f'"{value}"' if isinstance(value, str) else repr(value)
    hint = None
    if isinstance(value, str) and len(value) <= 100:
        match = [o for o in NORMALS if o.lower() == value.lower()] or difflib.get_close_matches(value, NORMALS, n=1)
        hint = f"did you mean '{match[0]}'?" if match else None
    return SceneError(f'must be one of "file", "smooth", "flat", got {shown}', key_path="normals", hint=hint)


def _short(path: str, limit: int = 200) -> str:
    """The full path as a message shows it (as a texture's is): its ends when it is long."""
    return path if len(path) <= limit else path[:limit // 2] + "..." + path[-(limit // 2):]


def _file_error(message: str, hint: str | None = None) -> SceneError:
    return SceneError(message, key_path="file", hint=hint)


def _read(path: str, base_dir: str | None) -> tuple[str, bytes, str]:
    """(full path, bytes, trimesh file type) of a mesh file; SceneError at "file"."""
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise _file_error(f"must be a mesh file path ({_FORMAT_LIST}), got {path!r}")
    path = os.fspath(path)
    base = base_dir if base_dir is not None else os.getcwd()
    try:
        full = os.path.abspath(os.path.join(base, os.path.expanduser(path)))
        info = os.stat(full)
    except FileNotFoundError:
        raise _file_error(f"file not found: {_short(full)}",
                          hint="relative paths are resolved from the scene file's folder") from None
    except (OSError, ValueError) as e:      # a name too long, a loop of links, a NUL character
        raise _file_error(f"cannot be read: {path} ({getattr(e, 'strerror', None) or e})") from None
    if stat.S_ISDIR(info.st_mode):
        raise _file_error(f"is a directory, not a mesh file: {_short(full)}")
    if not stat.S_ISREG(info.st_mode):
        raise _file_error(f"is not a regular file: {_short(full)}")     # a FIFO would wait forever
    kind = FORMATS.get(os.path.splitext(full)[1].lower())
    if kind is None:
        raise _file_error(f"{_short(full)} is not a mesh file vkpipe reads "
                          f"(by its name's ending: {', '.join(FORMATS)})")
    try:
        with open(full, "rb") as f:
            data = f.read()
    except OSError as e:
        raise _file_error(f"cannot be read: {_short(full)} ({e.strerror})") from None
    if not data.strip():
        raise _file_error(f"{_short(full)} is empty (no vertices, no triangles)")
    return full, data, kind


def _gltf_buffers(full: str, data: bytes) -> list[bytes]:
    """The bytes of the buffer files a .gltf names, for its content key (its images do
    not change the mesh); a missing one is left to trimesh to report."""
    try:
        document = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return []
    buffers = document.get("buffers") if isinstance(document, dict) else None
    found = []
    for item in buffers if isinstance(buffers, list) else []:
        uri = item.get("uri") if isinstance(item, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:"):    # (a data: URI is in the .gltf)
            try:
                with open(os.path.join(os.path.dirname(full), urllib.parse.unquote(uri)), "rb") as f:
                    found.append(f.read())
            except (OSError, ValueError):
                found.append(b"missing " + uri.encode("utf-8", "replace"))
    return found


def load(path: str, normals: str, make: Callable[..., Any], base_dir: str | None = None) -> Any:
    """The mesh of the file at ``path`` (relative to ``base_dir``, else the working
    directory) with the ``normals`` rule, made by ``make(positions, indices, normals=,
    uvs=, digest=)``; cached by content. SceneError with key path "file" or "normals"."""
    rule = normals_rule(normals)
    if isinstance(rule, SceneError):
        raise rule
    full, data, kind = _read(path, base_dir)
    h = hashlib.sha256(b"vkpipe mesh file\0" + rule.encode() + b"\0")
    h.update(data)
    if kind == "gltf":
        for extra in _gltf_buffers(full, data):
            h.update(hashlib.sha256(extra).digest())
    digest = h.hexdigest()
    key = (digest, rule)
    with _cache_lock:
        shape = _cache.get(key)
        if shape is not None:
            _cache.move_to_end(key)
            return shape
    positions, indices, file_normals, uvs = _arrays(full, data, kind)
    given: Any = rule
    if rule == "file":
        # An STL file's normals are its facets': each triangle gets its own (flat).
        given = file_normals if file_normals is not None else "flat" if kind == "stl" else "smooth"
    try:
        shape = make(positions, indices, normals=given, uvs=uvs, digest=digest)
    except SceneError as error:
        raise _file_error(f"{_short(full)} {error.message}", hint=error.hint) from None
    with _cache_lock:
        _cache[key] = shape
        total = sum(s.nbytes for s in _cache.values())
        while len(_cache) > 1 and (len(_cache) > CACHE_ENTRIES or total > CACHE_BYTES):
            total -= _cache.popitem(last=False)[1].nbytes
    return shape


def _trimesh():
    try:
        import trimesh
    except ImportError:
        raise _file_error("needs trimesh to read mesh files, which is not installed",
                          hint=_INSTALL) from None
    return trimesh


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return (text[:200] + "...") if len(text) > 200 else (text or type(e).__name__)


def _obj_zero_index(data: bytes) -> int | None:
    """The line of the first OBJ face with a vertex index 0 (a token "0" or "0/..."), or None;
    over the bytes as one array (a regular expression takes seconds on a large file)."""
    text = np.frombuffer(data, dtype=np.uint8)
    zero = np.flatnonzero(text == ord("0"))
    zero = zero[(zero > 0) & (zero < len(text) - 1)]
    before, after = text[zero - 1], text[zero + 1]
    zero = zero[((before == ord(" ")) | (before == ord("\t")))
                & np.isin(after, np.frombuffer(b" \t/\r\n", dtype=np.uint8))]
    if data.endswith(b"0") and len(data) > 1 and data[-2:-1] in (b" ", b"\t"):
        zero = np.append(zero, len(text) - 1)
    if not len(zero):
        return None
    newlines = np.flatnonzero(text == ord("\n"))
    line = np.searchsorted(newlines, zero)              # 0-based line of each candidate
    start = np.concatenate([[0], newlines + 1])[line]
    face = (text[start] == ord("f")) & np.isin(text[np.minimum(start + 1, len(text) - 1)], (32, 9))
    hits = line[face]
    return int(hits[0]) + 1 if len(hits) else None


def _arrays(full: str, data: bytes, kind: str
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(positions (V, 3), indices (T, 3), file normals (V, 3) or None, uvs (V, 2) in vkpipe's
    convention or None) of a file's bytes; SceneError at "file" if trimesh cannot read it."""
    trimesh = _trimesh()
    if kind == "stl" and not data.lstrip()[:5].lower() == b"solid":
        # Binary STL: an 80-byte header, a triangle count, 50 bytes a triangle.
        count = int.from_bytes(data[80:84], "little") if len(data) >= 84 else None
        if count is None or len(data) < 84 + 50 * count:
            said = "no triangle count" if count is None else f"{count} triangles ({84 + 50 * count} bytes)"
            raise _file_error(f"{_short(full)} is a truncated binary STL: {len(data)} bytes, its header "
                              f"says {said}")
    if kind == "obj":
        line = _obj_zero_index(data)
        if line is not None:        # trimesh would read a 0 as some other vertex, silently
            raise _file_error(f"{_short(full)} has a face with vertex index 0 (line {line}); OBJ counts "
                              "vertices from 1")
    resolver = trimesh.resolvers.FilePathResolver(os.path.dirname(full))
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=kind, process=False, resolver=resolver)
    except IndexError as e:
        if not (kind == "obj" and "out of bounds" in str(e)):
            raise _file_error(f"cannot be read as {kind.upper()}: {_short(full)} ({_one_line(e)})") from None
        # The OBJ reader indexes its vertices by the faces' numbers.
        raise _file_error(f"{_short(full)} has a triangle whose vertex index is out of range "
                          f"({_one_line(e)})") from None
    except ImportError:             # trimesh's fallback for text it could not decode
        raise _file_error(f"cannot be read as {kind.upper()}: {_short(full)} is not a valid "
                          f"{kind.upper()} file") from None
    except Exception as e:          # trimesh raises what its parsers raise: any of them
        raise _file_error(f"cannot be read as {kind.upper()}: {_short(full)} ({_one_line(e)})") from None
    parts = _instances(trimesh, loaded)
    if not parts:
        raise _file_error(f"{_short(full)} has no triangles (an empty mesh)")
    try:
        return _concatenate(parts)
    except (ValueError, TypeError, IndexError) as e:
        raise _file_error(f"cannot be read as {kind.upper()}: {_short(full)} ({_one_line(e)})") from None


def _instances(trimesh, loaded) -> list[tuple[Any, np.ndarray | None]]:
    """(Trimesh, 4 × 4 transform or None) of every mesh in what trimesh loaded."""
    if isinstance(loaded, trimesh.Trimesh):
        return [(loaded, None)] if len(loaded.faces) else []
    if isinstance(loaded, trimesh.Scene):
        parts = []
        for node in loaded.graph.nodes_geometry:
            transform, name = loaded.graph[node]
            geometry = loaded.geometry.get(name)
            if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
                parts.append((geometry, np.asarray(transform, dtype=np.float64)))
        return parts
    return []       # a point cloud, a path: no triangles


def _file_normals(mesh) -> np.ndarray | None:
    # trimesh computes vertex normals lazily when asked; the ones a file gave are in the
    # cache from the start (and asking would compute them otherwise).
    # (The cache's own dict: asking the cache itself hashes the arrays first.)
    normals = getattr(mesh._cache, "cache", {}).get("vertex_normals")
    if normals is None:
        return None
    normals = np.asarray(normals, dtype=np.float64)
    return normals if normals.shape == (len(mesh.vertices), 3) else None


def _file_uvs(mesh) -> np.ndarray | None:
    uv = getattr(mesh.visual, "uv", None) if getattr(mesh.visual, "kind", None) == "texture" else None
    if uv is None:
        return None
    uv = np.array(uv, dtype=np.float64)
    if uv.shape != (len(mesh.vertices), 2):
        return None
    # trimesh counts t from the image's bottom row (OpenGL's convention, as OBJ and PLY
    # store it); vkpipe's v counts from its top row (the image file's first row).
    uv[:, 1] = 1.0 - uv[:, 1]
    return uv


def _concatenate(parts: list[tuple[Any, np.ndarray | None]]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    positions, indices, normals, uvs = [], [], [], []
    offset = 0
    for mesh, transform in parts:
        p = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        n = _file_normals(mesh)
        if transform is not None and not np.array_equal(transform, np.eye(4)):
            linear = transform[:3, :3]
            p = p @ linear.T + transform[:3, 3]
            if n is not None:
                n = n @ np.linalg.inv(linear)      # by the inverse transpose
            if np.linalg.det(linear) < 0:           # a mirror: keep fronts counter-clockwise
                f = f[:, ::-1]
        positions.append(p)
        indices.append(f + offset)
        normals.append(n)
        uvs.append(_file_uvs(mesh))
        offset += len(p)
    any_normals = any(n is not None for n in normals)
    any_uvs = any(uv is not None for uv in uvs)
    # A mesh without normals among ones with: zeros, which the mesh computes (smooth).
    normal = np.concatenate([np.zeros((len(p), 3)) if n is None else n
                             for p, n in zip(positions, normals)]) if any_normals else None
    uv = np.concatenate([np.zeros((len(p), 2)) if u is None else u
                         for p, u in zip(positions, uvs)]) if any_uvs else None
    if len(parts) == 1:
        return positions[0], indices[0], normal, uv
    return np.concatenate(positions), np.concatenate(indices), normal, uv
