"""The tables of a scene file ([image], [camera], [[light]], [material.NAME],
[[object]], [animation]) -> the dataclasses of ``vkpipe.scene_types``.

Part of the scene loader (``vkpipe.scene``); names with a leading underscore
are shared only among the ``vkpipe.scene_*`` modules.
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from . import shading, shapes, transparency
from .errors import SceneError
from .scene_budget import _default_memory_budget, _memory_budget, _tessellation
from .scene_text import _check_keys, _did_you_mean, _got, _Reader, _show
from .scene_types import (
    CULL_MODES, DEFAULT_MEMORY_BUDGET, DEPTH_FORMATS, DEPTH_MODES, IMAGE_PATHS, INTERPOLATIONS, MAX_FPS, MAX_FRAME,
    MAX_MATERIALS, MIN_FOV, MIN_FPS, MIN_NEAR, NORMAL_TRANSFORMS, SINGLE_SAMPLE_TRANSPARENCY, Binding, Camera,
    ImageSettings, Light, Material, Rotation, SceneObject, Vec3,
)
from .scene_values import (
    Parser, _at_least, _bits, _boolean, _checker, _choices, _colour, _cross, _direction, _display_colour,
    _image_size, _integer, _non_negative, _non_zero_vector, _normalize, _parameter, _peel_layers, _positive, _real,
    _samples, _scale, _texture, _unit_interval, _vector,
)
from .shading import MODELS
from .shapes import SHAPES, Surface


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


@functools.lru_cache(maxsize=4)
def _transparency_at(revision: int) -> Parser:
    return _choices(transparency.names())


def _transparency(r: _Reader, path: str, value: Any) -> str:
    """One of the transparency modes registered now (vkpipe.transparency.MODES)."""
    return _transparency_at(transparency.revision())(r, path, value)


_IMAGE_PARSERS: dict[str, Parser] = {
    "width": _image_size, "height": _image_size, "background": _display_colour,
    "samples": _samples, "tolerance": _positive, "depth": _choices(DEPTH_FORMATS),
    "depth_mode": _choices(DEPTH_MODES), "alpha": _boolean, "srgb": _boolean,
    "transparency": _transparency, "peel_layers": _peel_layers,
    "normal_transform": _choices(NORMAL_TRANSFORMS), "memory_budget": _memory_budget, "bits": _bits,
    "path": _choices(IMAGE_PATHS),
}
_CAMERA_PARSERS: dict[str, Parser] = {
    "eye": _vector, "lookat": _vector, "vup": _non_zero_vector,
    "fov": _real, "near": _at_least(MIN_NEAR), "far": _positive,
}
_LIGHT_PARSERS: dict[str, Parser] = {
    "position": _vector, "direction": _direction, "Le": _colour, "La": _colour,
}


@functools.lru_cache(maxsize=4)
def _material_parsers_at(revision: int) -> dict[str, Parser]:
    return {
        "kd": _colour, "ks": _colour, "ka": _colour, "shininess": _non_negative,
        "shading": _choices(tuple(MODELS)), "texture": _texture, "checker": _checker,
        "interpolation": _choices(INTERPOLATIONS), "opacity": _unit_interval,
    }


def _material_parsers() -> dict[str, Parser]:
    """The parser of each material key; "shading" is one of the models registered now."""
    return _material_parsers_at(shading.revision())
_OBJECT_KEYS = ("surface", "tessellation", "material", "cull", "scale", "rotate", "translate")


def _table(r: _Reader, path: str, value: Any) -> Mapping[str, Any]:
    if type(value) is dict:
        return value
    if not isinstance(value, Mapping):
        raise r.error(path, f"must be a table, got {_show(value)}")
    return value


def _parse_table(r: _Reader, path: str, value: Any, parsers: Mapping[str, Parser],
                 hint_for: Callable[[str], str | None] | None = None,
                 owner: tuple[str, Any] | None = None, part: str = "") -> dict[str, Any]:
    """Check the keys, then parse each value in file order so the first error reported
    is the first one in the file. A value holding an expression is bound to ``owner``
    (unless None: a table inside a value, re-parsed with it)."""
    table = _table(r, path, value)
    _check_keys(r, path, table, parsers, hint_for)
    if owner is None:
        return {key: parsers[key](r, f"{path}.{key}", raw) for key, raw in table.items()}
    values = {}
    for key, raw in table.items():
        key_path, parse, before = f"{path}.{key}", parsers[key], r.expressions
        values[key] = parse(r, key_path, raw)
        if r.expressions != before:
            r.bind(owner, Binding(key_path, key, parse, raw, part))
    return values


def _image(r: _Reader, value: Any) -> ImageSettings:
    values = _parse_table(r, "image", value, _IMAGE_PARSERS, owner=("image", None))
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
    camera = Camera(**_parse_table(r, "camera", value, _CAMERA_PARSERS, owner=("camera", None)))
    _check_camera(r, camera, value)
    return camera


def _check_camera(r: _Reader, camera: Camera, table: Mapping[str, Any]) -> None:
    """What a camera's values must be together; ``table`` is [camera] as written."""
    raw = dict(table)   # to quote near/far as written (20, not 20.0)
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
        materials[name] = _material(r, path, body, name, owner=("material", name))
    return materials


_DEFAULT_MATERIAL = Material()


def _material(r: _Reader, path: str, value: Any, name: str,
              owner: tuple[str, Any] | None = None, part: str = "") -> Material:
    values = _parse_table(r, path, value, _material_parsers(), owner=owner, part=part)
    if not values and not name:
        return _DEFAULT_MATERIAL
    return Material(name=name, **values)


def _light(r: _Reader, index: int, value: Any) -> Light:
    path = f"light[{index}]"
    values = _parse_table(r, path, value, _LIGHT_PARSERS, owner=("light", index))
    position, direction = values.pop("position", None), values.pop("direction", None)
    if (position is None) == (direction is None):
        message = ("has both position and direction" if position is not None
                   else "needs a position (point light) or a direction (directional light)")
        raise r.error(path, message, hint="set exactly one of them")
    return Light(position=position, direction=direction, **values)


def _rotation(r: _Reader, path: str, value: Any) -> Rotation:
    if not isinstance(value, Mapping):
        raise r.error(path, f"must be a table, got {_show(value)}",
                      hint="rotate = { axis = [0, 1, 0], angle = 30 }")
    return Rotation(**_parse_table(r, path, value, _ROTATION_PARSERS))


_ROTATION_PARSERS: dict[str, Parser] = {"axis": _non_zero_vector, "angle": _real}


class _ShapeTables(NamedTuple):
    """What the loader reads of the shape registry, per surface name."""
    classes: Mapping[str, type[Surface]]
    defaults: dict[str, dict[str, float]]
    # The parser of every key an object may have (the three that need more than the
    # value are placeholders, handled in _object).
    parsers: dict[str, dict[str, Parser | None]]
    cull: dict[str, str]            # "back" for a closed surface, else "none"
    choices: Parser                 # the surface key: one of the names, in listing order


@functools.lru_cache(maxsize=4)
def _shape_tables_at(revision: int) -> _ShapeTables:
    classes = dict(SHAPES)
    common: dict[str, Parser | None] = {
        "surface": None, "tessellation": None, "material": None, "cull": _choices(CULL_MODES),
        "scale": _scale, "rotate": _rotation, "translate": _vector}
    return _ShapeTables(
        classes=classes,
        defaults={name: {key: spec.default for key, spec in cls.parameters.items()} for name, cls in classes.items()},
        parsers={name: {**common, **{key: _parameter(spec) for key, spec in cls.parameters.items()},
                        **dict.fromkeys(cls.object_keys)}
                 for name, cls in classes.items()},
        cull={name: "back" if cls.closed else "none" for name, cls in classes.items()},
        choices=_choices(tuple(classes)))


def _shape_tables() -> _ShapeTables:
    """The tables of the shapes registered now: built once per change of the registry,
    as a scene may have 100,000 objects."""
    return _shape_tables_at(shapes.revision())


_OBJECT_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SceneObject)
                    if f.default is not dataclasses.MISSING}


def _object(r: _Reader, index: int, value: Any, materials: Mapping[str, Material],
            budget: int = DEFAULT_MEMORY_BUDGET, tables: _ShapeTables | None = None) -> SceneObject:
    path = f"object[{index}]"
    table = _table(r, path, value)
    if tables is None:
        tables = _shape_tables()
    given = table.get("surface")
    if isinstance(given, Surface):
        # A shape made in code (vkpipe.Mesh, vkpipe.Formula, SHAPES["torus"](R=2)): it is
        # already validated and holds its parameters; the table gives the rest.
        surface = _given_surface(r, path, given, tables)
        for key in table:
            if key in tables.defaults[surface] or key in type(given).object_keys:
                raise r.error(f"{path}.{key}", f"is the shape's own: surface is a {type(given).__name__} "
                              "made in code, which holds it", hint="set it where the shape is made")
        defaults: dict[str, float] = {}
        parsers = {key: parse for key, parse in tables.parsers[surface].items()
                   if key not in tables.defaults[surface] and key not in type(given).object_keys}
    else:
        given = None
        surface = _surface(r, path, table, tables)
        defaults = tables.defaults[surface]
        parsers = tables.parsers[surface]

    def parameter_hint(key: str) -> str | None:
        # A parameter of another surface (radius on a torus) deserves a pointed answer.
        owners = [s for s, ps in tables.defaults.items() if key in ps]
        if owners:
            takes = ", ".join([*defaults, *tables.classes[surface].object_keys]) or "no parameters"
            return f"'{key}' is a parameter of {', '.join(owners)}; {surface} takes {takes}"
        owners = [s for s, c in tables.classes.items() if key in c.object_keys]
        if owners:
            return f"'{key}' is a key of surface = \"{owners[0]}\""
        return None

    _check_keys(r, path, table, parsers, parameter_hint)
    params = dict(defaults)
    values: dict[str, Any] = {"tessellation": "auto", "material": _DEFAULT_MATERIAL, "cull": tables.cull[surface]}
    cls = tables.classes[surface]
    extras: dict[str, Any] = {}
    for key, raw in table.items():
        parse = parsers[key]
        if key in cls.object_keys:
            extras[key] = raw
        elif parse is not None:
            seen = r.expressions
            (params if key in defaults else values)[key] = parse(r, f"{path}.{key}", raw)
            if r.expressions != seen:
                # A value holding an expression: bound, in file order (an inline material's
                # bindings are recorded as it is parsed, at its key's place).
                r.bind(("object", index), Binding(f"{path}.{key}", key, parse, raw,
                                                  "params" if key in defaults else ""))
        elif key == "tessellation":
            if not cls.gridded:
                raise r.error(f"{path}.{key}", f"does not apply to surface = \"{surface}\" (it brings its "
                              "own triangles)", hint="remove the key")
            values[key] = _tessellation(r, f"{path}.{key}", raw, surface, budget)
        elif key == "material":
            values[key] = _object_material(r, f"{path}.{key}", raw, materials, index)
    # What SceneObject(...) does, less its per-field object.__setattr__ (a frozen
    # dataclass's __init__): a third of the time of an object, 100,000 times over.
    if given is not None:
        shape, params = given.given(r, f"{path}.surface", ("object", index))
        if values["tessellation"] != "auto":
            _check_grid(r, path, shape, values["tessellation"])
        if "cull" not in table:
            values["cull"] = "back" if shape.closed else "none"
    elif cls.object_keys:
        # Defined by more than numbers (a formula's expressions, a mesh's file): its own
        # reader makes it, and says what the cull default is.
        shape, params = cls.from_object(r, path, extras, params, ("object", index))
        if values["tessellation"] != "auto":
            _check_grid(r, path, shape, values["tessellation"])
        if "cull" not in table:
            values["cull"] = "back" if shape.closed else "none"
    else:
        shape = _shape(r, cls, params)
    obj = object.__new__(SceneObject)
    obj.__dict__.update(_OBJECT_DEFAULTS, surface=surface, params=params, index=index, **values, _shape=shape)
    return obj


def _check_grid(r: _Reader, path: str, shape: Surface, grid: tuple[int, int]) -> None:
    try:
        shape.check_grid(*grid)
    except SceneError as error:     # a value not finite at a vertex of this grid
        raise r.error(f"{path}.{error.key_path}" if error.key_path else path, error.message,
                      error.hint) from None


def _given_surface(r: _Reader, path: str, shape: Surface, tables: _ShapeTables) -> str:
    if tables.classes.get(shape.name) is not type(shape):
        raise r.error(f"{path}.surface", f"is a {type(shape).__name__}, not a registered shape",
                      hint="register its class with vkpipe.shapes.register")
    return shape.name


def _shape(r: _Reader, cls: type[Surface], params: dict[str, float]) -> Surface:
    """The instance of ``cls`` with ``params``, made once per scene for the objects that
    share it (and so also one key for the renderer's caches)."""
    values = tuple(params.values())
    if 0.0 in values:   # -0.0 == 0.0, but an instance keeps the sign the file gave
        values += tuple(map(math.copysign, _ONES, values))
    made = r.shapes.get(cls)
    if made is None:
        made = r.shapes[cls] = {}
    shape = made.get(values)
    if shape is None:
        shape = made[values] = cls.from_params(params)
    return shape


_ONES = itertools.repeat(1.0)


def _surface(r: _Reader, path: str, table: Mapping[str, Any], tables: _ShapeTables) -> str:
    if "surface" not in table:
        raise r.error(f"{path}.surface", "is required",
                      hint="one of " + ", ".join(tables.classes))
    return tables.choices(r, f"{path}.surface", table["surface"])


def _object_material(r: _Reader, path: str, value: Any,
                     materials: Mapping[str, Material], index: int = 0) -> Material:
    if isinstance(value, Mapping):
        return _material(r, path, value, name="", owner=("object", index), part="material")
    if not isinstance(value, str):
        raise r.error(path, "must be a material name or an inline table { kd = [...], ... }, "
                      f"got {_show(value)}")
    if value in materials:
        if r.bindings and ("material", value) in r.bindings:
            r.bind(("object", index), Binding(path, "material", None, value, "named"))
        return materials[value]
    if materials:
        hint = _did_you_mean(value, materials) or "defined: " + ", ".join(list(materials)[:20])
    else:
        hint = f"define it with [material.{value}]"
    raise r.error(path, f"refers to unknown material {_show(value)}", hint=hint)
