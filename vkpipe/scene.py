"""Scene files: TOML text -> validated, typed, frozen dataclasses.

Everything a user can get wrong in a scene file is caught here and reported
as one ``SceneError`` that names the file, the line, the key path and, where
it helps, a did-you-mean hint. The renderer can therefore trust every value
it receives: numbers are finite and within the limits of docs/scene-format.md
("Limits"), sizes positive, names known, paths absolute, the fixed
tessellations within the memory budget. Loading is linear in the file and
bounded: a scene file is at most MAX_SCENE_BYTES, every expression's work is
capped (vkpipe.expressions).

The format is documented for users in docs/scene-format.md.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import numbers
import os
import re
import stat
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from .errors import SceneError
from .expressions import ExpressionError, evaluate

try:
    # A dependency: the parser the standard library's tomllib was copied from, compiled
    # (3-4x faster on a scene of 10,000 objects, and quicker to import). Newer releases
    # also read TOML 1.1 (e.g. newlines and a trailing comma in inline tables).
    import tomli as tomllib
except ImportError:
    import tomllib

Vec3 = tuple[float, float, float]

MAX_VERTEX_BYTES = 1 << 30   # cap on one object's vertex buffer
VERTEX_BYTES = 32            # position(3) + normal(3) + uv(2), float32
INDEX_BYTES = 4              # uint32 triangle indices
DEFAULT_MEMORY_BUDGET = 1 << 30   # [image] memory_budget: vertex + index bytes of a whole scene
MAX_IMAGE_SIZE = 16384       # lavapipe's maxImageDimension2D

# Limits checked when a scene loads (docs/scene-format.md, "Limits"), so that a
# scene that loads also renders: each is reported with its line, not later.
MAX_SCENE_BYTES = 16 << 20   # a scene file; larger is refused before it is read
MAX_LIGHTS = 16              # the light array of shaders_glsl/common.glsl (tests/test_spirv.py)
MAX_OBJECTS = 100_000
MAX_MATERIALS = 100_000
MAX_FRAME = 1_000_000        # frame numbers: 0 <= start < stop <= MAX_FRAME
# Every number is at most this in magnitude: the renderer works in float32, where
# squared lengths of larger values (vertex positions under scale) overflow.
MAX_MAGNITUDE = 1e9
# Surface sizes and |scale| components: within [MIN_SIZE, MAX_SIZE], so that the
# products of derivatives behind a normal stay normal float32 numbers.
MIN_SIZE, MAX_SIZE = 1e-6, 1e6
MIN_NEAR = 1e-6              # camera.near; far is bounded by MAX_MAGNITUDE
# camera.fov: the projection's 1/tan(fov/2) must stay a finite float32 (a tiny fov is
# valid: the auto rule then picks the finest grid the memory budget allows).
MIN_FOV = 1e-30              # degrees
MAX_FLAG_K = 1000.0          # the auto rule samples 32 points per wave of a flag
MAX_CHECKER = 65536          # checker squares along u or v
# [animation] fps: a GIF stores a frame's duration in centiseconds in 16 bits.
MIN_FPS, MAX_FPS = 0.01, 1000.0

SURFACE_PARAMETERS: dict[str, dict[str, float]] = {
    "sphere": {"radius": 1.0},
    "torus": {"R": 1.0, "r": 0.3},
    "flag": {"W": 2.0, "H": 1.2, "D": 0.1, "K": 10.0, "phase": 0.0},
    "plane": {"width": 2.0, "height": 2.0},
    "cylinder": {"radius": 1.0, "height": 2.0},
    "mobius": {"radius": 1.0, "width": 0.4},
    "cone": {"radius": 1.0, "height": 2.0},
}
CLOSED_SURFACES = frozenset({"sphere", "torus"})
# Smallest fixed tessellation [M, N]: 3 segments around every periodic direction
# (fewer encloses nothing), as in surfaces.Surface.min_segments.
MIN_TESSELLATION: dict[str, tuple[int, int]] = {
    "sphere": (3, 2), "torus": (3, 3), "flag": (1, 1),
    "plane": (1, 1), "cylinder": (3, 1), "mobius": (3, 1), "cone": (3, 1),
}
# Lengths must be > 0; the flag's amplitude, frequency and phase may be anything finite.
_SIZE_PARAMETERS = frozenset({"radius", "R", "r", "W", "H", "width", "height"})

SHADINGS = ("phong", "gouraud", "npr", "flat")
DEPTH_FORMATS = ("d16", "d24", "d32f")
DEPTH_MODES = ("standard", "reversed", "reversed_infinite")
CULL_MODES = ("back", "front", "none")
INTERPOLATIONS = ("perspective", "affine")
# How translucent objects are composited (see docs/scene-format.md, "Transparency").
TRANSPARENCY_MODES = ("sorted", "unsorted", "oit", "peel")
# Modes that composite in extra single-sample passes, so refuse MSAA.
SINGLE_SAMPLE_TRANSPARENCY = ("oit", "peel")
MAX_PEEL_LAYERS = 64
NORMAL_TRANSFORMS = ("inverse_transpose", "model")


@dataclass(frozen=True)
class ImageSettings:
    """``[image]``: the output picture and how it is drawn."""
    width: int = 640
    height: int = 480
    background: Vec3 = (0.0, 0.0, 0.0)
    samples: int = 1            # 1 or 4
    tolerance: float = 0.5      # pixels, > 0
    depth: str = "d32f"         # "d16" | "d24" | "d32f"
    depth_mode: str = "standard"  # "standard" | "reversed" | "reversed_infinite"
    alpha: bool = False
    srgb: bool = False
    transparency: str = "sorted"  # "sorted" | "unsorted" | "oit" | "peel"
    peel_layers: int = 8          # depth-peeling layers, 1 … MAX_PEEL_LAYERS
    normal_transform: str = "inverse_transpose"  # "inverse_transpose" | "model" (the known failure)
    # Bytes of vertex and index data the whole scene may use (DEFAULT_MEMORY_BUDGET unless
    # `memory_budget` or VKPIPE_MEMORY_BUDGET says otherwise); see mesh_bytes().
    memory_budget: int = DEFAULT_MEMORY_BUDGET


@dataclass(frozen=True)
class Camera:
    """``[camera]``: a pinhole camera (lookAt, vertical field of view in degrees, clip planes)."""
    eye: Vec3 = (0.0, 0.0, 5.0)
    lookat: Vec3 = (0.0, 0.0, 0.0)
    vup: Vec3 = (0.0, 1.0, 0.0)
    fov: float = 40.0
    near: float = 1.0
    far: float = 20.0


@dataclass(frozen=True)
class Light:
    """One ``[[light]]``: a point light or a directional one, with emitted and ambient radiance."""
    position: Vec3 | None       # exactly one of position / direction is set
    direction: Vec3 | None      # toward the light, unit length
    Le: Vec3 = (1.0, 1.0, 1.0)
    La: Vec3 = (0.1, 0.1, 0.1)


@dataclass(frozen=True)
class Material:
    """A material: Blinn-Phong coefficients, shading method, texture, opacity."""
    kd: Vec3 = (0.8, 0.3, 0.2)
    ks: Vec3 = (0.5, 0.5, 0.5)
    ka: Vec3 = (0.2, 0.2, 0.2)
    shininess: float = 50.0
    shading: str = "phong"
    texture: str | None = None  # None, "checker", or an absolute path to a readable file
    checker: tuple[int, int] = (8, 4)
    interpolation: str = "perspective"
    opacity: float = 1.0
    name: str = ""              # the [material.NAME] table name; "" for inline/default


@dataclass(frozen=True)
class Rotation:
    """A rotation by ``angle`` degrees about ``axis`` (right-handed)."""
    axis: Vec3 = (0.0, 1.0, 0.0)  # non-zero; transforms normalizes it
    angle: float = 0.0            # degrees


@dataclass(frozen=True)
class SceneObject:
    """One ``[[object]]``: a parametric surface, its tessellation, material and T·R·S transform."""
    surface: str
    params: dict[str, float]      # every parameter of the surface, defaults filled in
    tessellation: str | tuple[int, int]  # "auto" or (M, N)
    material: Material
    cull: str                     # resolved: "back" | "front" | "none"
    scale: Vec3 = (1.0, 1.0, 1.0)
    rotate: Rotation = Rotation()
    translate: Vec3 = (0.0, 0.0, 0.0)
    index: int = 0                # position in the [[object]] array


@dataclass(frozen=True)
class Scene:
    """A validated scene: what ``load_scene`` returns and ``Renderer.render`` draws."""
    image: ImageSettings
    camera: Camera
    lights: tuple[Light, ...]     # never empty once loaded: the default light is filled in
    objects: tuple[SceneObject, ...]
    materials: dict[str, Material] = field(default_factory=dict)
    source: str | None = None
    animation: "Animation | None" = None   # set when any value is an expression of frame / t


@dataclass(frozen=True)
class Animation:
    """``[animation]``: the frame range and rate, and what is needed to re-evaluate
    the scene's expressions at another frame (see ``scene_at``)."""
    start: int = 0                # first frame (inclusive)
    stop: int = 1                 # last frame + 1
    fps: float = 30.0             # t = frame / fps
    data: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    base_dir: str | None = None
    text: str | None = field(default=None, repr=False, compare=False)

    @property
    def frames(self) -> range:
        return range(self.start, self.stop)


# --------------------------------------------------------------------------
# Public entry points

def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a scene file; every problem is a SceneError."""
    name = os.fsdecode(path)
    raw = _read_scene_file(name)
    try:
        text = raw.decode("utf-8-sig")   # tolerate the BOM some Windows editors write
    except UnicodeDecodeError as e:
        raise SceneError(f"is not UTF-8 text (bad byte at offset {e.start})", file=name) from None
    return parse_scene(text, source=name, base_dir=os.path.dirname(os.path.abspath(name)))


def _read_scene_file(name: str) -> bytes:
    """The bytes of a scene file, refusing what is not a regular file of at most
    MAX_SCENE_BYTES before reading it: a FIFO would block open() and read(),
    /dev/zero never ends."""
    try:
        info = os.stat(name)
        _check_regular(info, name)
        # O_NONBLOCK: if a FIFO replaced the file since the stat, open() must not wait for a writer.
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
        try:
            _check_regular(os.fstat(fd), name)
            chunks, size = [], 0
            while chunk := os.read(fd, min(1 << 20, MAX_SCENE_BYTES + 1 - size)):
                chunks.append(chunk)
                size += len(chunk)
                if size > MAX_SCENE_BYTES:
                    raise SceneError(_too_large(size), file=name)
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise SceneError("scene file not found", file=name) from None
    except IsADirectoryError:
        raise SceneError("is a directory, not a scene file", file=name) from None
    except OSError as e:
        raise SceneError(f"cannot read scene file ({e.strerror or e})", file=name) from None
    except ValueError as e:     # a path with a NUL character, from Python code
        raise SceneError(f"is not a usable path ({e})", file=repr(name)) from None
    return b"".join(chunks)


def _check_regular(info: os.stat_result, name: str) -> None:
    if stat.S_ISDIR(info.st_mode):
        raise SceneError("is a directory, not a scene file", file=name)
    if not stat.S_ISREG(info.st_mode):
        raise SceneError(f"is not a regular file (a {_file_kind(info.st_mode)}); "
                         "a scene must be a file", file=name)
    if info.st_size > MAX_SCENE_BYTES:
        raise SceneError(_too_large(info.st_size), file=name)


def _too_large(size: int) -> str:
    return (f"is too large for a scene file ({format_bytes(size)}; "
            f"at most {format_bytes(MAX_SCENE_BYTES)})")


def _file_kind(mode: int) -> str:
    kinds = ((stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
             (stat.S_ISSOCK, "socket"))
    return next((kind for test, kind in kinds if test(mode)), "special file")


def parse_scene(text: str, source: str | None = None, base_dir: str | None = None) -> Scene:
    """Parse scene TOML text. Texture paths resolve against base_dir (default: cwd)."""
    text = text.removeprefix("\ufeff")
    if (line := _long_key_line(text)) is not None:
        # tomllib keeps every prefix of a dotted key: time and memory grow with the square
        # of the parts (30,000 parts: 40 s), so a 2 MB file could exhaust the machine.
        raise SceneError(f"invalid TOML: a dotted key of more than {MAX_KEY_PARTS} parts",
                         file=source, line=line)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _toml_error(e, text, source) from None
    except RecursionError:
        # The parser nests arrays and inline tables recursively (and tomli limits dotted keys).
        raise SceneError("invalid TOML: nested too deeply (arrays, inline tables or dotted keys)",
                         file=source, line=_deep_nesting_line(text)) from None
    except ValueError:
        # tomllib lets int() refuse a literal of more than sys.get_int_max_str_digits() digits.
        raise SceneError(f"invalid TOML: an integer of more than {sys.get_int_max_str_digits()} digits",
                         file=source, line=_long_number_line(text)) from None
    return scene_from_dict(data, source=source, base_dir=base_dir, text=text)


MAX_KEY_PARTS = 100
# MAX_KEY_PARTS + 1 key parts joined by dots. The lookbehind lets a match start only at
# the start of a word, and the possessive quantifiers never backtrack: linear in the text.
_LONG_LINE_RE = re.compile(rf"^[^\n]{{{2 * MAX_KEY_PARTS},}}", re.MULTILINE)
_LONG_KEY_RE = re.compile(r"""(?<![\w"'-])(?:(?:[A-Za-z0-9_-]++|"(?:[^"\\\n]|\\.)*+"|'[^'\n]*+')[ \t]*+\.[ \t]*+)"""
                          rf"{{{MAX_KEY_PARTS}}}")


def _long_key_line(text: str) -> int | None:
    # A key never spans lines, so only a line of 2 * MAX_KEY_PARTS characters and as
    # many dots can hold a long one: few lines of a scene are looked at twice.
    for line in _LONG_LINE_RE.finditer(text):
        if line.group().count(".") >= MAX_KEY_PARTS and _LONG_KEY_RE.search(line.group()):
            return text.count("\n", 0, line.start()) + 1
    return None


def _deep_nesting_line(text: str, limit: int = 100) -> int | None:
    depth = 0
    for number, line in enumerate(text.split("\n"), 1):
        code = _STRING_RE.sub("", line).split("#", 1)[0]
        if code.count(".") >= limit:
            return number
        for char in code:
            depth += (char in "[{") - (char in "]}")
            if depth >= limit:
                return number
    return None


def _long_number_line(text: str) -> int | None:
    match = re.search(r"[0-9A-Fa-f_]{1000}", text)
    return text.count("\n", 0, match.start()) + 1 if match else None


def scene_from_dict(data: Mapping[str, Any], source: str | None = None,
                    base_dir: str | None = None, text: str | None = None, *, frame: int | None = None) -> Scene:
    """Validate a scene given as nested dicts/lists (as tomllib returns it).

    ``text`` is the TOML source, used only to find line numbers for errors.
    Numbers may be expressions of ``frame`` and ``t`` (strings such as
    ``"0.1 * frame"``); they are evaluated at ``frame`` (default: the first
    frame of ``[animation]``, else 0).
    """
    if not isinstance(data, Mapping):
        raise SceneError(f"a scene must be a table, got {_show(data)}", file=source)
    r = _Reader(source, _Locator(text or ""), base_dir)
    _check_keys(r, "", data, _TOP_LEVEL_KEYS)
    start, stop, fps = _animation_table(r, data.get("animation", {}))
    frame = start if frame is None else frame
    r.variables = {"frame": float(frame), "t": frame / fps}
    image = _image(r, data.get("image", {}))
    camera = _camera(r, data.get("camera", {}))
    materials = _materials(r, data.get("material", {}))
    lights = tuple(_light(r, f"light[{i}]", t)
                   for i, t in enumerate(_array_of_tables(r, "light", data.get("light", []), MAX_LIGHTS)))
    objects = tuple(_object(r, i, t, materials, image.memory_budget)
                    for i, t in enumerate(_array_of_tables(r, "object", data.get("object", []), MAX_OBJECTS)))
    _check_memory_budget(r, objects, image.memory_budget)
    if not lights:
        lights = (Light(position=camera.eye, direction=None),)
    animation = None
    if r.animated or "animation" in data:
        animation = Animation(start=start, stop=stop, fps=fps, data=data, base_dir=base_dir, text=text)
    return Scene(image=image, camera=camera, lights=lights, objects=objects,
                 materials=materials, source=source, animation=animation)


def scene_at(scene: Scene, frame: int) -> Scene:
    """The scene with its expressions evaluated at ``frame`` (itself if not animated)."""
    if scene.animation is None:
        return scene
    a = scene.animation
    frame_scene = scene_from_dict(a.data, source=scene.source, base_dir=a.base_dir, text=a.text, frame=frame)
    # Overrides applied to the first frame (the CLI's --width ...) hold for every frame.
    return dataclasses.replace(frame_scene, image=scene.image)


def parse_frame_range(text: str, *, key_path: str = "--frames") -> tuple[int, int]:
    """``"0:120"`` -> (0, 120); ``"7"`` -> (7, 8)."""
    r = _Reader(None, _Locator(""), None)
    parts = text.split(":")
    try:
        numbers_ = [int(p) for p in parts]
    except ValueError:
        raise r.error(key_path, f"must be START:STOP or FRAME (integers), got {_show(text)}") from None
    if len(numbers_) == 1:
        numbers_.append(numbers_[0] + 1)
    if len(numbers_) != 2 or numbers_[0] < 0 or numbers_[1] <= numbers_[0]:
        raise r.error(key_path, f"must be START:STOP with 0 <= START < STOP, got {_show(text)}")
    if numbers_[1] > MAX_FRAME:
        raise r.error(key_path, f"must have STOP <= {MAX_FRAME}, got {_show(text)}")
    return numbers_[0], numbers_[1]


def with_frames(scene: Scene, start: int, stop: int) -> Scene:
    """Replace the scene's frame range (the CLI's --frames)."""
    a = scene.animation or Animation(data={}, base_dir=None)
    return dataclasses.replace(scene, animation=dataclasses.replace(a, start=start, stop=stop))


def with_overrides(scene: Scene, *, width: int | None = None, height: int | None = None,
                   samples: int | None = None) -> Scene:
    """Apply command-line overrides, validated like the scene keys they replace."""
    r = _Reader(None, _Locator(""), None)
    changes: dict[str, int] = {}
    if width is not None:
        changes["width"] = _image_size(r, "--width", width)
    if height is not None:
        changes["height"] = _image_size(r, "--height", height)
    if samples is not None:
        changes["samples"] = _samples(r, "--samples", samples)
        _check_transparency_samples(r, "--samples", scene.image.transparency, changes["samples"])
    if not changes:
        return scene
    return dataclasses.replace(scene, image=dataclasses.replace(scene.image, **changes))


# --------------------------------------------------------------------------
# Errors with file, line and key path

class _Reader:
    """What every parser needs to report an error or resolve a path."""

    def __init__(self, source: str | None, locator: _Locator, base_dir: str | None) -> None:
        self.source = source
        self.locator = locator
        self.base_dir = base_dir
        self.variables: dict[str, float] = {"frame": 0.0, "t": 0.0}
        self.animated = False       # an expression of frame / t was seen

    def expression(self, path: str, text: str) -> float:
        try:
            value = evaluate(text, self.variables)
        except ExpressionError as error:
            raise self.error(path, f"must be a number or an expression of frame and t, got {_show(text)}",
                             hint=str(error)) from None
        self.animated = True
        return value

    def error(self, path: str, message: str, hint: str | None = None) -> SceneError:
        return SceneError(message, file=self.source, line=self.locator.line(path),
                          key_path=path or None, hint=hint)


def _toml_error(e: tomllib.TOMLDecodeError, text: str, source: str | None) -> SceneError:
    message = str(e)
    line = None
    where = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    if where:
        line = int(where.group(1))
        message = f"{message[:where.start()]} (column {where.group(2)})"
    elif message.endswith("(at end of document)"):
        # tomllib only says "end of document"; the last line is where the user must look.
        line = max(1, text.count("\n") + (not text.endswith("\n")))
        message = message.removesuffix(" (at end of document)") + " (at end of file)"
    return SceneError(f"invalid TOML: {message}", file=source, line=line)


_KEY_PART = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_DOTTED_KEY = rf"{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*"
_HEADER_RE = re.compile(rf"^\s*(\[\[?)\s*({_DOTTED_KEY})\s*\]\]?\s*(?:#.*)?$")
_KEY_LINE_RE = re.compile(rf"^\s*({_DOTTED_KEY})\s*=(.*)$")
_KEY_PART_RE = re.compile(_KEY_PART)
_STRING_RE = re.compile(r'"(?:[^"\\]|\\.)*"|\'[^\']*\'')


class _Locator:
    """Maps key paths (``object[2].radius``) to the line that defines them.

    tomllib keeps no positions, so this scans the raw text: table headers set
    the current path (counting ``[[object]]`` occurrences for the index) and
    ``key = value`` lines add keys under it. It need not be a full TOML parser:
    the text has already parsed, and a miss only costs the line number.
    The scan runs on the first lookup, i.e. only for an error message: an
    animation re-validates its scene every frame.
    """

    def __init__(self, text: str) -> None:
        self._text = text
        self._lines: dict[str, int] | None = None

    def _scan(self) -> dict[str, int]:
        lines: dict[str, int] = {}
        text = self._text
        counts: dict[str, int] = {}   # array-of-tables path -> occurrences so far
        prefix = ""
        depth = 0                     # open brackets of a value spanning lines
        open_string: str | None = None
        # TOML ends lines at \n only; splitlines() would also split at U+2028 inside a string.
        for number, line in enumerate(text.split("\n"), 1):
            if open_string:
                if open_string in line:
                    open_string = None
                continue
            if depth > 0:
                depth += _bracket_balance(line)
                continue
            if header := _HEADER_RE.match(line):
                prefix = _table_path(_key_parts(header.group(2)), header.group(1) == "[[", counts)
                lines.setdefault(prefix, number)
            elif key := _KEY_LINE_RE.match(line):
                path = prefix
                for part in _key_parts(key.group(1)):
                    path = _join(path, part)
                    lines.setdefault(path, number)
                value = key.group(2)
                open_string = next((q for q in ('"""', "'''") if value.count(q) % 2), None)
                if not open_string:
                    depth = _bracket_balance(value)
        return lines

    def line(self, path: str) -> int | None:
        """Line of the key, else of the nearest enclosing table/key found."""
        if self._lines is None:
            self._lines = self._scan()
        while path:
            if path in self._lines:
                return self._lines[path]
            path = _parent(path)
        return None


def _key_parts(dotted: str) -> list[str]:
    return [_unquote(p) if p[0] in "\"'" else p for p in _KEY_PART_RE.findall(dotted)]


def _unquote(part: str) -> str:
    if part[0] == "'" or "\\" not in part:
        return part[1:-1]
    try:    # a basic string's escapes ("a\\nb"), as TOML reads them
        return tomllib.loads(f"k = {part}")["k"]
    except (tomllib.TOMLDecodeError, ValueError):
        return part[1:-1]


def _table_path(parts: list[str], is_array: bool, counts: dict[str, int]) -> str:
    path = ""
    for i, part in enumerate(parts):
        path = _join(path, part)
        if is_array and i == len(parts) - 1:
            counts[path] = counts.get(path, 0) + 1
        if path in counts:   # inside an array of tables: address its latest element
            path = f"{path}[{counts[path] - 1}]"
    return path


def _bracket_balance(text: str) -> int:
    code = _STRING_RE.sub("", text).split("#", 1)[0]
    return code.count("[") + code.count("{") - code.count("]") - code.count("}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _parent(path: str) -> str:
    if path.endswith("]"):
        return path[:path.rindex("[")]
    return path.rpartition(".")[0]


def _show(value: Any, limit: int = 60) -> str:
    """A value as the user wrote it in TOML, shortened to keep messages on one line."""
    parts: list[str] = []
    _show_into(value, parts, limit + 1, 0)
    text = "".join(parts)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _show_into(value: Any, parts: list[str], budget: int, depth: int) -> int:
    """Append the TOML text of ``value`` to ``parts``, stopping once ``budget``
    characters are written, and returns what is left of it: a huge or deeply
    nested value costs no more than its first characters."""
    if budget <= 0:
        return budget
    if isinstance(value, (list, tuple, Mapping)):
        if depth >= 8:
            parts.append("...")
            return budget - 3
        is_table = isinstance(value, Mapping)
        parts.append("{ " if is_table else "[")
        budget -= len(parts[-1])
        for i, item in enumerate(value.items() if is_table else value):
            if budget <= 0:
                return budget
            if i:
                parts.append(", ")
                budget -= 2
            if is_table:
                key = f"{item[0]} = "
                parts.append(key)
                budget = _show_into(item[1], parts, budget - len(key), depth + 1)
            else:
                budget = _show_into(item, parts, budget, depth + 1)
        parts.append(" }" if is_table else "]")
        return budget - len(parts[-1])
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value[:budget], ensure_ascii=False) if len(value) > budget else \
            json.dumps(value, ensure_ascii=False)
    elif isinstance(value, numbers.Integral):
        text = _show_int(int(value))
    elif isinstance(value, numbers.Real):
        text = _show_float(float(value))
    else:
        text = str(value)[:budget]
    parts.append(text)
    return budget - len(text)


def _show_int(number: int) -> str:
    # str() of an int of more than sys.get_int_max_str_digits() digits raises.
    if number.bit_length() <= 128:
        return str(number)
    if number.bit_length() < 1024:
        return f"{float(number):.6g}"
    return f"{'-' if number < 0 else ''}(an integer of {number.bit_length()} bits)"


def _show_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _got(value: Any, x: float) -> str:
    """``got ...`` for a number that was written as it is or as an expression."""
    return f"{_show(value)} = {x:g}" if isinstance(value, str) else _show(value)


def _did_you_mean(word: str, options: Iterable[str]) -> str | None:
    if not isinstance(word, str) or len(word) > 100:   # difflib's cost grows with the word
        return None
    options = list(options)
    # difflib scores "LE" against "Le" at only 0.5, so a wrong case is checked first.
    match = [o for o in options if o.lower() == word.lower()] \
        or difflib.get_close_matches(word, options, n=1)
    return f"did you mean '{match[0]}'?" if match else None


def _check_keys(r: _Reader, path: str, table: Mapping[str, Any], valid: Iterable[str],
                hint_for: Callable[[str], str | None] | None = None) -> None:
    for key in table:
        if key not in valid:
            valid = list(valid)
            hint = (hint_for(key) if hint_for else None) or _did_you_mean(key, valid) \
                or "known keys: " + ", ".join(valid)
            raise r.error(_join(path, str(key)), "is not a known key", hint=hint)


# --------------------------------------------------------------------------
# Value parsers: (reader, key path, raw value) -> typed value, or SceneError

def _is_real(value: Any) -> bool:
    kind = type(value)
    if kind is float or kind is int:        # what TOML gives: skip the ABC check
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _finite(value: Any) -> float | None:
    try:
        x = float(value)
    except OverflowError:   # an int beyond float's range
        return None
    return x if math.isfinite(x) else None


def _real(r: _Reader, path: str, value: Any) -> float:
    if type(value) is float and -MAX_MAGNITUDE <= value <= MAX_MAGNITUDE:
        return value
    if isinstance(value, str):
        x = r.expression(path, value)
    elif not _is_real(value):
        raise r.error(path, f"must be a number, got {_show(value)}")
    else:
        x = _finite(value)
        if x is None:
            raise r.error(path, f"must be a finite number, got {_show(value)}")
    if not -MAX_MAGNITUDE <= x <= MAX_MAGNITUDE:
        raise r.error(path, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {_got(value, x)}")
    return x


def _positive(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if x <= 0:
        raise r.error(path, f"must be > 0, got {_got(value, x)}")
    return x


def _at_least(low: float, unit: str = "") -> Parser:
    def parse(r: _Reader, path: str, value: Any) -> float:
        x = _positive(r, path, value)
        if x < low:
            raise r.error(path, f"must be at least {low:g}{unit}, got {_got(value, x)}")
        return x
    return parse


def _size(r: _Reader, path: str, value: Any) -> float:
    x = _positive(r, path, value)
    if not MIN_SIZE <= x <= MAX_SIZE:
        raise r.error(path, f"must be in [{MIN_SIZE:g}, {MAX_SIZE:g}], got {_got(value, x)}")
    return x


def _wave_number(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if abs(x) > MAX_FLAG_K:
        raise r.error(path, f"must be at most {MAX_FLAG_K:g} in magnitude, got {_got(value, x)}")
    return x


def _flag_amplitude(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if abs(x) > MAX_SIZE:
        raise r.error(path, f"must be at most {MAX_SIZE:g} in magnitude, got {_got(value, x)}")
    return x


def _non_negative(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if x < 0:
        raise r.error(path, f"must be >= 0, got {_got(value, x)}")
    return x


def _unit_interval(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if not 0.0 <= x <= 1.0:
        raise r.error(path, f"must be in [0, 1], got {_got(value, x)}")
    return x


def _integer(r: _Reader, path: str, value: Any) -> int:
    # 2.0 is refused too: a count written as a float is more likely a mistake than a wish.
    if type(value) is int:
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise r.error(path, f"must be an integer, got {_show(value)}")
    return int(value)


def _boolean(r: _Reader, path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise r.error(path, f"must be true or false, got {_show(value)}")
    return value


def _choices(options: tuple[str, ...]) -> Callable[[_Reader, str, Any], str]:
    listed = ", ".join(f'"{o}"' for o in options)
    allowed = frozenset(options)

    def parse(r: _Reader, path: str, value: Any) -> str:
        if isinstance(value, str) and value in allowed:
            return value
        hint = _did_you_mean(value, options) if isinstance(value, str) else None
        raise r.error(path, f"must be one of {listed}, got {_show(value)}", hint=hint)
    return parse


def _vector(r: _Reader, path: str, value: Any) -> Vec3:
    if not (isinstance(value, (list, tuple)) and len(value) == 3):
        raise r.error(path, f"must be a 3-vector of numbers [x, y, z], got {_show(value)}")
    x, y, z = value
    if (type(x) is float and type(y) is float and type(z) is float
            and -MAX_MAGNITUDE <= x <= MAX_MAGNITUDE and -MAX_MAGNITUDE <= y <= MAX_MAGNITUDE
            and -MAX_MAGNITUDE <= z <= MAX_MAGNITUDE):
        return (x, y, z)
    components = [r.expression(path, v) if isinstance(v, str) else v for v in value]
    if not all(map(_is_real, components)):
        raise r.error(path, f"must be a 3-vector of numbers [x, y, z], got {_show(value)}")
    finite = [_finite(v) for v in components]
    if None in finite:
        raise r.error(path, f"components must be finite numbers, got {_show(value)}")
    if max(map(abs, finite)) > MAX_MAGNITUDE:
        shown = _show(value) if not any(isinstance(v, str) for v in value) \
            else f"{_show(value)} = {_show(finite)}"
        raise r.error(path, f"components must be at most {MAX_MAGNITUDE:g} in magnitude, got {shown}")
    return (finite[0], finite[1], finite[2])


def _non_zero_vector(r: _Reader, path: str, value: Any) -> Vec3:
    v = _vector(r, path, value)
    if v == (0.0, 0.0, 0.0):
        raise r.error(path, f"must be non-zero, got {_show(value)}")
    return v


def _direction(r: _Reader, path: str, value: Any) -> Vec3:
    v = _non_zero_vector(r, path, value)
    return _normalize(v)


def _colour(r: _Reader, path: str, value: Any) -> Vec3:
    # Reflectances and radiances are only bounded below: Le = [3, 3, 3] is a bright light.
    c = _vector(r, path, value)
    if min(c) < 0.0:
        raise r.error(path, f"components must be >= 0, got {_show(value)}")
    return c


def _display_colour(r: _Reader, path: str, value: Any) -> Vec3:
    c = _vector(r, path, value)
    if min(c) < 0.0 or max(c) > 1.0:
        raise r.error(path, f"components must be in [0, 1], got {_show(value)}")
    return c


def _image_size(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if not 1 <= n <= MAX_IMAGE_SIZE:
        raise r.error(path, f"must be in [1, {MAX_IMAGE_SIZE}], got {_show(n)}")
    return n


def _samples(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if n not in (1, 4):
        raise r.error(path, f"must be 1 or 4, got {_show(n)}")
    return n


def _peel_layers(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if not 1 <= n <= MAX_PEEL_LAYERS:
        raise r.error(path, f"must be in [1, {MAX_PEEL_LAYERS}], got {_show(n)}")
    return n


def _checker(r: _Reader, path: str, value: Any) -> tuple[int, int]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise r.error(path, f"must be two integers [squares along u, along v], got {_show(value)}")
    nu, nv = (_integer(r, path, v) for v in value)
    if nu < 1 or nv < 1:
        raise r.error(path, f"counts must be >= 1, got {_show(value)}")
    if max(nu, nv) > MAX_CHECKER:
        raise r.error(path, f"counts must be at most {MAX_CHECKER}, got {_show(value)}")
    return (nu, nv)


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


def _texture(r: _Reader, path: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise r.error(path, f'must be "checker" or an image file path, got {_show(value)}')
    if value == "checker":
        return value
    base = r.base_dir if r.base_dir is not None else os.getcwd()
    hint = "relative paths are resolved from the scene file's folder"
    try:
        full = os.path.abspath(os.path.join(base, os.path.expanduser(value)))
        info = os.stat(full)
    except FileNotFoundError:
        raise r.error(path, f"file not found: {_short_path(full)}", hint=hint) from None
    except (OSError, ValueError) as e:    # a name too long, a loop of links, a NUL character
        raise r.error(path, f"cannot be read: {_short_path(value)} ({getattr(e, 'strerror', None) or e})") from None
    if stat.S_ISDIR(info.st_mode):
        raise r.error(path, f"is a directory, not an image file: {_short_path(full)}")
    if not stat.S_ISREG(info.st_mode):
        # open() of a FIFO waits for a writer; a device never ends.
        raise r.error(path, f"is not a regular file (a {_file_kind(info.st_mode)}): {_short_path(full)}")
    try:
        with open(full, "rb"):
            pass
    except OSError as e:
        raise r.error(path, f"cannot be read: {_short_path(full)} ({e.strerror})") from None
    return full


def _short_path(path: str, limit: int = 200) -> str:
    return path if len(path) <= limit else path[:limit // 2] + "..." + path[-(limit // 2):]


def _normalize(v: Vec3) -> Vec3:
    n = math.hypot(*v)
    return (v[0] / n, v[1] / n, v[2] / n)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


# --------------------------------------------------------------------------
# Tables

Parser = Callable[[_Reader, str, Any], Any]

_TOP_LEVEL_KEYS = ("image", "camera", "light", "material", "object", "animation")


def _animation_table(r: _Reader, value: Any) -> tuple[int, int, float]:
    """``[animation] frames = [start, stop], fps = 30`` -> (start, stop, fps)."""
    if not isinstance(value, Mapping):
        raise r.error("animation", f"must be a table, got {_show(value)}")
    _check_keys(r, "animation", value, ("frames", "fps"))
    start, stop = 0, 1
    if "frames" in value:
        frames = value["frames"]
        if not (isinstance(frames, list) and len(frames) == 2):
            raise r.error("animation.frames", f"must be [start, stop], got {_show(frames)}")
        start = _integer(r, "animation.frames[0]", frames[0])
        stop = _integer(r, "animation.frames[1]", frames[1])
        if start < 0 or stop <= start:
            raise r.error("animation.frames", f"must have 0 <= start < stop, got {_show(frames)}")
        if stop > MAX_FRAME:
            raise r.error("animation.frames", f"must have stop <= {MAX_FRAME}, got {_show(frames)}")
    fps = 30.0
    if "fps" in value:
        if isinstance(value["fps"], str):
            raise r.error("animation.fps", f"must be a number, got {_show(value['fps'])}")
        fps = _real(r, "animation.fps", value["fps"])
        if not MIN_FPS <= fps <= MAX_FPS:
            raise r.error("animation.fps", f"must be in [{MIN_FPS:g}, {MAX_FPS:g}], got {_show(value['fps'])}")
    return start, stop, fps


_IMAGE_PARSERS: dict[str, Parser] = {
    "width": _image_size, "height": _image_size, "background": _display_colour,
    "samples": _samples, "tolerance": _positive, "depth": _choices(DEPTH_FORMATS),
    "depth_mode": _choices(DEPTH_MODES), "alpha": _boolean, "srgb": _boolean,
    "transparency": _choices(TRANSPARENCY_MODES), "peel_layers": _peel_layers,
    "normal_transform": _choices(NORMAL_TRANSFORMS), "memory_budget": _memory_budget,
}
_CAMERA_PARSERS: dict[str, Parser] = {
    "eye": _vector, "lookat": _vector, "vup": _non_zero_vector,
    "fov": _real, "near": _at_least(MIN_NEAR), "far": _positive,
}
_LIGHT_PARSERS: dict[str, Parser] = {
    "position": _vector, "direction": _direction, "Le": _colour, "La": _colour,
}
_MATERIAL_PARSERS: dict[str, Parser] = {
    "kd": _colour, "ks": _colour, "ka": _colour, "shininess": _non_negative,
    "shading": _choices(SHADINGS), "texture": _texture, "checker": _checker,
    "interpolation": _choices(INTERPOLATIONS), "opacity": _unit_interval,
}
_OBJECT_KEYS = ("surface", "tessellation", "material", "cull", "scale", "rotate", "translate")


def _table(r: _Reader, path: str, value: Any) -> Mapping[str, Any]:
    if type(value) is dict:
        return value
    if not isinstance(value, Mapping):
        raise r.error(path, f"must be a table, got {_show(value)}")
    return value


def _parse_table(r: _Reader, path: str, value: Any, parsers: Mapping[str, Parser],
                 hint_for: Callable[[str], str | None] | None = None) -> dict[str, Any]:
    """Check the keys, then parse each value in file order so the first error reported
    is the first one in the file."""
    table = _table(r, path, value)
    _check_keys(r, path, table, parsers, hint_for)
    return {key: parsers[key](r, f"{path}.{key}", raw) for key, raw in table.items()}


def _image(r: _Reader, value: Any) -> ImageSettings:
    values = _parse_table(r, "image", value, _IMAGE_PARSERS)
    if "memory_budget" not in values:
        values["memory_budget"] = _default_memory_budget()
    image = ImageSettings(**values)
    _check_transparency_samples(r, "image.transparency", image.transparency, image.samples)
    return image


def _check_transparency_samples(r: _Reader, path: str, transparency: str, samples: int) -> None:
    # OIT and depth peeling composite single-sample images in extra passes;
    # multisampled versions of them are not implemented (documented).
    if transparency in SINGLE_SAMPLE_TRANSPARENCY and samples != 1:
        raise r.error(path, f'transparency = "{transparency}" is not supported with samples = {samples}',
                      hint='use samples = 1, or transparency = "sorted" with MSAA')


def _array_of_tables(r: _Reader, name: str, value: Any, limit: int) -> list[Mapping[str, Any]]:
    if isinstance(value, Mapping):
        raise r.error(name, "must be an array of tables", hint=f"write [[{name}]], not [{name}]")
    if not isinstance(value, (list, tuple)):
        raise r.error(name, f"must be an array of tables [[{name}]], got {_show(value)}")
    if len(value) > limit:
        raise r.error(f"{name}[{limit}]", f"is one {name} too many: at most {limit} are supported, "
                      f"the scene has {len(value)}")
    for i, t in enumerate(value):
        if not isinstance(t, Mapping):
            raise r.error(f"{name}[{i}]", f"must be a table, got {_show(t)}")
    return value


def _camera(r: _Reader, value: Any) -> Camera:
    camera = Camera(**_parse_table(r, "camera", value, _CAMERA_PARSERS))
    raw = dict(value)   # to quote near/far as written (20, not 20.0)
    if not 0.0 < camera.fov < 180.0:
        raise r.error("camera.fov", f"must be in (0, 180) degrees, got {_got(raw['fov'], camera.fov)}")
    if camera.fov < MIN_FOV:
        raise r.error("camera.fov", f"must be at least {MIN_FOV:g} degrees, got {_got(raw['fov'], camera.fov)}")
    if camera.near >= camera.far:
        raise r.error("camera.near", "must be < camera.far, "
                      f"got near={_show(raw.get('near', camera.near))} "
                      f"far={_show(raw.get('far', camera.far))}")
    view = tuple(e - a for e, a in zip(camera.eye, camera.lookat))
    if view == (0.0, 0.0, 0.0):
        raise r.error("camera.lookat",
                      f"must differ from camera.eye, both are {_show(camera.lookat)}")
    if math.hypot(*_cross(_normalize(camera.vup), _normalize(view))) < 1e-6:
        raise r.error("camera.vup", "must not be parallel to the view direction "
                      f"eye - lookat = {_show(view)}, got {_show(camera.vup)}",
                      hint=f"try vup = {_show(_up_across(view))}")
    return camera


def _up_across(view: Vec3) -> list[int]:
    """The axis most perpendicular to the view, preferring y, then z, then x."""
    w = _normalize(view)
    axes = ([0, 1, 0], [0, 0, 1], [1, 0, 0])
    return min(axes, key=lambda a: abs(sum(x * y for x, y in zip(a, w))))


def _materials(r: _Reader, value: Any) -> dict[str, Material]:
    table = _table(r, "material", value)
    if len(table) > MAX_MATERIALS:
        name = list(table)[MAX_MATERIALS]
        raise r.error(f"material.{name}", f"is one material too many: at most {MAX_MATERIALS} are supported, "
                      f"the scene has {len(table)}")
    materials = {}
    for name, body in table.items():
        path = f"material.{name}"
        if not isinstance(body, Mapping):
            raise r.error(path, f"must be a table, got {_show(body)}",
                          hint="define named materials as [material.NAME]")
        materials[name] = _material(r, path, body, name)
    return materials


_DEFAULT_MATERIAL = Material()


def _material(r: _Reader, path: str, value: Any, name: str) -> Material:
    values = _parse_table(r, path, value, _MATERIAL_PARSERS)
    if not values and not name:
        return _DEFAULT_MATERIAL
    return Material(name=name, **values)


def _light(r: _Reader, path: str, value: Any) -> Light:
    values = _parse_table(r, path, value, _LIGHT_PARSERS)
    position, direction = values.pop("position", None), values.pop("direction", None)
    if (position is None) == (direction is None):
        message = ("has both position and direction" if position is not None
                   else "needs a position (point light) or a direction (directional light)")
        raise r.error(path, message, hint="set exactly one of them")
    return Light(position=position, direction=direction, **values)


def _scale(r: _Reader, path: str, value: Any) -> Vec3:
    if _is_real(value):
        s = _real(r, path, value)
        vector = (s, s, s)
    elif isinstance(value, (list, tuple)):
        vector = _vector(r, path, value)
    else:
        raise r.error(path, f"must be a number or a 3-vector [x, y, z], got {_show(value)}")
    if 0.0 in vector:   # a zero scale flattens the object and leaves no inverse for normals
        raise r.error(path, f"must be non-zero, got {_show(value)}")
    if not all(MIN_SIZE <= abs(s) <= MAX_SIZE for s in vector):
        raise r.error(path, f"components must be in [{MIN_SIZE:g}, {MAX_SIZE:g}] in magnitude, "
                      f"got {_show(value)}")
    return vector


def _rotation(r: _Reader, path: str, value: Any) -> Rotation:
    if not isinstance(value, Mapping):
        raise r.error(path, f"must be a table, got {_show(value)}",
                      hint="rotate = { axis = [0, 1, 0], angle = 30 }")
    return Rotation(**_parse_table(r, path, value, _ROTATION_PARSERS))


_ROTATION_PARSERS: dict[str, Parser] = {"axis": _non_zero_vector, "angle": _real}


def _parameter_parser(surface: str, name: str) -> Parser:
    if name in _SIZE_PARAMETERS:
        return _size
    if (surface, name) == ("flag", "K"):
        return _wave_number
    if (surface, name) == ("flag", "D"):
        return _flag_amplitude
    return _real


# Per surface: the parser of every key an object may have (the three that need
# more than the value are placeholders, handled in _object). Built once: a scene
# may have 100,000 objects.
_OBJECT_PARSERS: dict[str, dict[str, Parser | None]] = {
    surface: {"surface": None, "tessellation": None, "material": None, "cull": _choices(CULL_MODES),
              "scale": _scale, "rotate": _rotation, "translate": _vector,
              **{name: _parameter_parser(surface, name) for name in defaults}}
    for surface, defaults in SURFACE_PARAMETERS.items()
}
_SURFACE_CHOICES = _choices(tuple(SURFACE_PARAMETERS))
_OBJECT_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SceneObject)
                    if f.default is not dataclasses.MISSING}
_DEFAULT_CULL = {surface: "back" if surface in CLOSED_SURFACES else "none" for surface in SURFACE_PARAMETERS}


def _object(r: _Reader, index: int, value: Any, materials: Mapping[str, Material],
            budget: int = DEFAULT_MEMORY_BUDGET) -> SceneObject:
    path = f"object[{index}]"
    table = _table(r, path, value)
    surface = _surface(r, path, table)
    defaults = SURFACE_PARAMETERS[surface]
    parsers = _OBJECT_PARSERS[surface]

    def parameter_hint(key: str) -> str | None:
        # A parameter of another surface (radius on a torus) deserves a pointed answer.
        owners = [s for s, ps in SURFACE_PARAMETERS.items() if key in ps]
        if owners:
            return (f"'{key}' is a parameter of {', '.join(owners)}; "
                    f"{surface} takes {', '.join(defaults)}")
        return None

    _check_keys(r, path, table, parsers, parameter_hint)
    params = dict(defaults)
    values: dict[str, Any] = {"tessellation": "auto", "material": _DEFAULT_MATERIAL, "cull": _DEFAULT_CULL[surface]}
    for key, raw in table.items():
        parse = parsers[key]
        if parse is not None:
            (params if key in defaults else values)[key] = parse(r, f"{path}.{key}", raw)
        elif key == "tessellation":
            values[key] = _tessellation(r, f"{path}.{key}", raw, surface, budget)
        elif key == "material":
            values[key] = _object_material(r, f"{path}.{key}", raw, materials)
    # What SceneObject(...) does, less its per-field object.__setattr__ (a frozen
    # dataclass's __init__): a third of the time of an object, 100,000 times over.
    obj = object.__new__(SceneObject)
    obj.__dict__.update(_OBJECT_DEFAULTS, surface=surface, params=params, index=index, **values)
    return obj


def _surface(r: _Reader, path: str, table: Mapping[str, Any]) -> str:
    if "surface" not in table:
        raise r.error(f"{path}.surface", "is required",
                      hint="one of " + ", ".join(SURFACE_PARAMETERS))
    return _SURFACE_CHOICES(r, f"{path}.surface", table["surface"])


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
        if obj.tessellation == "auto":
            continue
        key = (obj.surface, tuple(obj.params.values()), obj.tessellation)
        if key not in sizes:
            sizes[key] = (mesh_bytes(*obj.tessellation), obj)
            total += sizes[key][0]
    if total <= limit:
        return total, None
    largest = sorted(sizes.values(), key=lambda item: -item[0])[:3]
    listed = ", ".join(f"object[{obj.index}] {_show(list(obj.tessellation))} {format_bytes(size)}"
                       for size, obj in largest)
    return total, (largest[0][1].index, f"the fixed tessellations of the scene need {format_bytes(total)} of "
                   f"vertex and index memory, over the {limit_text}; largest: {listed}")


def _check_memory_budget(r: _Reader, objects: Iterable[SceneObject], budget: int) -> None:
    _, problem = fixed_tessellations(objects, *_memory_limit(budget))
    if problem is not None:
        index, message = problem
        raise r.error(f"object[{index}].tessellation", message, hint='use fewer segments or tessellation = "auto"')


def format_bytes(n: int) -> str:
    """``n`` bytes for a message: 1.5 GiB, 64 MiB, 12 bytes."""
    for unit, size in (("PiB", 1 << 50), ("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}" if n < size * 1024 else f"{n / size:.3e} {unit}"
    return f"{n} bytes"


def _object_material(r: _Reader, path: str, value: Any,
                     materials: Mapping[str, Material]) -> Material:
    if isinstance(value, Mapping):
        return _material(r, path, value, name="")
    if not isinstance(value, str):
        raise r.error(path, "must be a material name or an inline table { kd = [...], ... }, "
                      f"got {_show(value)}")
    if value in materials:
        return materials[value]
    if materials:
        hint = _did_you_mean(value, materials) or "defined: " + ", ".join(list(materials)[:20])
    else:
        hint = f"define it with [material.{value}]"
    raise r.error(path, f"refers to unknown material {_show(value)}", hint=hint)
