"""Scene files: TOML text -> validated, typed, frozen dataclasses.

Everything a user can get wrong in a scene file is caught here and reported
as one ``SceneError`` that names the file, the line, the key path and, where
it helps, a did-you-mean hint. The renderer can therefore trust every value
it receives: numbers are finite and within the limits of docs/scene-format.md
("Limits"), sizes positive, names known, paths absolute, the fixed
tessellations within the memory budget. Loading is linear in the file and
bounded: a scene file is at most MAX_SCENE_BYTES, every expression's work is
capped (vkpipe.expressions).

This module is the loader's public face. The work is split over
``scene_types`` (the dataclasses and limits), ``scene_text`` (the file, TOML
errors, key paths to lines, values in messages), ``scene_values`` (one parser
per kind of value), ``scene_budget`` (the memory budget), ``scene_tables``
(one parser per table) and ``scene_frames`` (an animation at another frame);
every public name of those is re-exported here.

The format is documented for users in docs/scene-format.md.
"""
from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import Any

from .errors import SceneError
from .gpu_layout import INDEX_BYTES, VERTEX_BYTES
from .limits import MAX_FLAG_K, MAX_MAGNITUDE, MAX_SIZE, MIN_SIZE
from .scene_budget import (
    MAX_MEMORY_BUDGET, _check_memory_budget, _tessellation, fixed_tessellations, mesh_bytes, parse_memory_budget,
)
from .scene_frames import _scene_at, _scene_bindings
from .scene_tables import (
    _IMAGE_PARSERS, _TOP_LEVEL_KEYS, _animation_table, _array_of_tables, _camera, _check_transparency_samples,
    _image, _light, _material_parsers, _materials, _object, _shape_tables,
)
from .scene_text import (
    MAX_KEY_PARTS, _check_keys, _Locator, _parse_toml, _read_scene_file, _Reader, _show, format_bytes,
)
from .scene_types import (
    CLOSED_SURFACES, CULL_MODES, DEFAULT_MEMORY_BUDGET, DEPTH_FORMATS, DEPTH_MODES, INTERPOLATIONS,
    MAX_CHECKER, MAX_FPS, MAX_FRAME, MAX_IMAGE_SIZE, MAX_LIGHTS, MAX_MATERIALS, MAX_OBJECTS, MAX_PEEL_LAYERS,
    MAX_SCENE_BYTES, MAX_VERTEX_BYTES, MIN_FOV, MIN_FPS, MIN_NEAR, MIN_TESSELLATION, NORMAL_TRANSFORMS, SHADINGS,
    SINGLE_SAMPLE_TRANSPARENCY, SURFACE_PARAMETERS, TRANSPARENCY_MODES, Animation, Camera,
    ImageSettings, Light, Material, Rotation, Scene, SceneObject, Vec3,
)
from .scene_values import _image_size, _samples

__all__ = [
    "Animation", "Camera", "ImageSettings", "Light", "Material", "Rotation", "Scene", "SceneObject", "Vec3",
    "as_scene", "load_scene", "parse_scene", "scene_from_dict", "scene_at", "parse_frame_range", "with_frames",
    "with_overrides", "mesh_bytes", "fixed_tessellations", "format_bytes", "parse_memory_budget",
    "CLOSED_SURFACES", "CULL_MODES", "DEFAULT_MEMORY_BUDGET", "DEPTH_FORMATS", "DEPTH_MODES", "INDEX_BYTES",
    "INTERPOLATIONS", "MAX_CHECKER", "MAX_FLAG_K", "MAX_FPS", "MAX_FRAME", "MAX_IMAGE_SIZE", "MAX_KEY_PARTS",
    "MAX_LIGHTS", "MAX_MAGNITUDE", "MAX_MATERIALS", "MAX_MEMORY_BUDGET", "MAX_OBJECTS", "MAX_PEEL_LAYERS",
    "MAX_SCENE_BYTES", "MAX_SIZE", "MAX_VERTEX_BYTES", "MIN_FOV", "MIN_FPS", "MIN_NEAR", "MIN_SIZE",
    "MIN_TESSELLATION", "NORMAL_TRANSFORMS", "SHADINGS", "SINGLE_SAMPLE_TRANSPARENCY", "SURFACE_PARAMETERS",
    "TRANSPARENCY_MODES", "VERTEX_BYTES",
]


def load_scene(path: str | os.PathLike, overrides: Sequence[str] = ()) -> Scene:
    """Read and validate a scene file; every problem is a SceneError. ``overrides``:
    ``"key.path=value"`` texts (the CLI's ``-D``, vkpipe/overrides.py), set as if the file
    said them."""
    name = os.fsdecode(path)
    raw = _read_scene_file(name)
    try:
        text = raw.decode("utf-8-sig")   # tolerate the BOM some Windows editors write
    except UnicodeDecodeError as e:
        raise SceneError(f"is not UTF-8 text (bad byte at offset {e.start})", file=name) from None
    return parse_scene(text, source=name, base_dir=os.path.dirname(os.path.abspath(name)), overrides=overrides)


def as_scene(value: "Scene | str | os.PathLike[str]") -> Scene:
    """``value`` if it is a Scene; the scene file it names, loaded, if it is a path."""
    if isinstance(value, Scene):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_scene(value)
    raise TypeError(f"expected a Scene or a scene file's path (str or os.PathLike), got {type(value).__name__}")


def parse_scene(text: str, source: str | None = None, base_dir: str | None = None,
                overrides: Sequence[str] = ()) -> Scene:
    """Parse scene TOML text. Texture paths resolve against base_dir (default: cwd).
    ``overrides`` as for load_scene."""
    text = text.removeprefix("\ufeff")
    data = _parse_toml(text, source)
    if not overrides:
        return scene_from_dict(data, source=source, base_dir=base_dir, text=text)
    from .overrides import apply_overrides, blame, parse_override

    parsed = [parse_override(o) for o in overrides]
    data = apply_overrides(data, parsed)
    try:
        return scene_from_dict(data, source=source, base_dir=base_dir, text=text)
    except SceneError as error:
        raise blame(error, parsed) from None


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
    lights = tuple(_light(r, i, t)
                   for i, t in enumerate(_array_of_tables(r, "light", data.get("light", []), MAX_LIGHTS)))
    shape_tables = _shape_tables()
    objects = tuple(_object(r, i, t, materials, image.memory_budget, shape_tables)
                    for i, t in enumerate(_array_of_tables(r, "object", data.get("object", []), MAX_OBJECTS)))
    _check_memory_budget(r, objects, image.memory_budget)
    default_light = not lights
    if default_light:
        lights = (Light(position=camera.eye, direction=None),)
    animation = None
    if r.animated or "animation" in data:
        bindings = _scene_bindings(r, data.get("camera", {}), default_light, base_dir, text)
        animation = Animation(start=start, stop=stop, fps=fps, bindings=bindings)
    return Scene(image=image, camera=camera, lights=lights, objects=objects,
                 materials=materials, source=source, animation=animation)


def scene_at(scene: Scene, frame: int) -> Scene:
    """The scene with its expressions evaluated at ``frame`` (itself if not animated).

    Only the values written as expressions are evaluated and validated again, and
    only the objects, lights, materials and camera they set are new: the rest are
    the scene's own. Overrides applied to the scene (the CLI's --width ...) hold.
    """
    return _scene_at(scene, frame)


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
    a = scene.animation or Animation()
    return dataclasses.replace(scene, animation=dataclasses.replace(a, start=start, stop=stop))


def with_overrides(scene: Scene, *, width: int | None = None, height: int | None = None,
                   samples: int | None = None, tolerance: float | None = None, alpha: bool | None = None,
                   transparency: str | None = None, shading: str | None = None,
                   tessellation: str | tuple[int, int] | Sequence[Any] | None = None) -> Scene:
    """The scene with some values replaced (the CLI's --width, --height, --samples; a
    tool's variants), each validated by the loader's own parser of the scene key it
    replaces, so a bad one is the loader's one-line SceneError:

    - ``width``, ``height``, ``samples``: as the ``[image]`` keys, named --width ...;
    - ``tolerance``, ``alpha``, ``transparency``: as the ``[image]`` keys (a mode that
      composites single-sample images refuses samples > 1, at image.transparency);
    - ``shading``: every object's material.shading (a name of vkpipe.shading.MODELS);
    - ``tessellation``: every object's, "auto" or [M, N]; or a sequence with one per
      object (None keeps that object's). Each fixed one is at least its shape's
      minimum grid, and the fixed tessellations stay within the memory budget.

    Only what changes is new: the other objects and materials are the scene's own."""
    r = _Reader(None, _Locator(""), None)
    image: dict[str, Any] = {}
    if width is not None:
        image["width"] = _image_size(r, "--width", width)
    if height is not None:
        image["height"] = _image_size(r, "--height", height)
    if samples is not None:
        image["samples"] = _samples(r, "--samples", samples)
    for key, value in (("tolerance", tolerance), ("alpha", alpha), ("transparency", transparency)):
        if value is not None:
            image[key] = _IMAGE_PARSERS[key](r, f"image.{key}", value)
    if samples is not None or transparency is not None:
        _check_transparency_samples(r, "image.transparency" if transparency is not None else "--samples",
                                    image.get("transparency", scene.image.transparency),
                                    image.get("samples", scene.image.samples))
    changes: dict[str, Any] = {}
    if image:
        changes["image"] = dataclasses.replace(scene.image, **image)
    if shading is not None:
        path = "object[0].material.shading" if scene.objects else "material.shading"
        changes.update(_with_shading(scene, _material_parsers()["shading"](r, path, shading)))
    if tessellation is not None:
        objects = _with_tessellations(r, changes.get("objects", scene.objects), tessellation,
                                      scene.image.memory_budget)
        changes["objects"] = objects
    return dataclasses.replace(scene, **changes) if changes else scene


def _with_shading(scene: Scene, shading: str) -> dict[str, Any]:
    """The objects and named materials of ``scene`` with every material's shading
    replaced; a material shared before is shared after."""
    shaded: dict[int, Material] = {}

    def swap(material: Material) -> Material:
        if material.shading == shading:
            return material
        new = shaded.get(id(material))
        if new is None:
            new = shaded[id(material)] = dataclasses.replace(material, shading=shading)
        return new

    objects = tuple(_changed(obj, material=swap(obj.material)) for obj in scene.objects)
    return {"objects": objects, "materials": {name: swap(m) for name, m in scene.materials.items()}}


def _with_tessellations(r: _Reader, objects: tuple[SceneObject, ...], tessellation: Any,
                        budget: int) -> tuple[SceneObject, ...]:
    """``objects`` with their tessellations replaced (see with_overrides), each parsed
    as the loader parses the object's key, then the scene's budget checked again."""
    per_object = isinstance(tessellation, (list, tuple)) and all(
        t is None or isinstance(t, (str, list, tuple)) for t in tessellation)
    if not per_object:
        tessellation = [tessellation] * len(objects)
    elif len(tessellation) != len(objects):
        raise r.error("tessellation", f"must give one tessellation per object ({len(objects)}), "
                      f"got {len(tessellation)}")
    changed = []
    for i, (obj, value) in enumerate(zip(objects, tessellation)):
        path = f"object[{i}].tessellation"
        if value is None or (not obj.shape.gridded and not per_object):
            changed.append(obj)         # (a mesh brings its own triangles: a scene-wide value skips it)
            continue
        if not obj.shape.gridded:
            raise r.error(path, f'does not apply to surface = "{obj.surface}" (it brings its own triangles)')
        grid = _tessellation(r, path, value, obj.surface, budget)
        if grid != "auto":
            try:
                obj.shape.check_grid(*grid)
            except SceneError as error:     # a formula not finite at a vertex of this grid
                raise r.error(f"object[{i}].{error.key_path}" if error.key_path else path, error.message,
                              error.hint) from None
        changed.append(_changed(obj, tessellation=grid))
    _check_memory_budget(r, tuple(changed), budget)
    return tuple(changed)


def _changed(obj: SceneObject, **changes: Any) -> SceneObject:
    """``obj`` with ``changes`` (itself if none changes a value), keeping the shape
    instance it holds (see SceneObject.shape), as the loader builds objects."""
    if all(obj.__dict__.get(key) == value for key, value in changes.items()):
        return obj
    new = object.__new__(SceneObject)
    new.__dict__.update(obj.__dict__, **changes)
    return new
