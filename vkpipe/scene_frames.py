"""An animated scene at another frame: its bindings evaluated again, nothing else.

While a scene loads, every value that holds an expression of ``frame`` / ``t``
is recorded as a ``Binding`` (its key path, the value parser that validated it,
the value as written). At a frame, ``_scene_at`` runs only those parsers, so a
value out of its limits at that frame is the same one-line SceneError, with key
path and line, as when the file loads; the checks that tie values together (the
camera's, the memory budget) run again where their values changed. Only the
dataclasses a binding sets are rebuilt: every other object, light and material
is the same Python object at every frame, which the renderer's caches rely on.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from .scene_budget import _check_memory_budget
from .scene_tables import _check_camera
from .scene_text import _Locator, _Reader
from .scene_types import Binding, Light, Material, Scene, SceneBindings, SceneObject


def _scene_bindings(r: _Reader, camera_table: Any, default_light: bool, base_dir: str | None,
                    text: str | None) -> SceneBindings:
    """The bindings ``r`` recorded while the scene loaded, grouped by what they set."""
    by_kind: dict[str, dict[Any, tuple[Binding, ...]]] = {"material": {}, "light": {}, "object": {}}
    for (kind, key), bindings in r.bindings.items():
        by_kind.setdefault(kind, {})[key] = tuple(bindings)
    camera = by_kind.get("camera", {}).get(None, ())
    return SceneBindings(
        image=by_kind.get("image", {}).get(None, ()), camera=camera,
        camera_table=dict(camera_table) if camera and isinstance(camera_table, Mapping) else {},
        materials=by_kind["material"], lights=by_kind["light"], objects=by_kind["object"],
        default_light=default_light, base_dir=base_dir, text=text or "", compiled=r.compiled)


def _evaluate(r: _Reader, bindings: tuple[Binding, ...]) -> dict[str, Any]:
    return {b.key: b.parse(r, b.path, b.raw) for b in bindings}


def _scene_at(scene: Scene, frame: int) -> Scene:
    animation = scene.animation
    bound = animation.bindings if animation is not None else None
    if bound is None or not (bound.image or bound.camera or bound.materials or bound.lights or bound.objects):
        return scene
    r = _Reader(scene.source, _Locator(bound.text), bound.base_dir, compiled=bound.compiled)
    r.variables = {"frame": float(frame), "t": frame / animation.fps}
    # In the order the loader reads the tables, so the first error is the same.
    image = dataclasses.replace(scene.image, **_evaluate(r, bound.image)) if bound.image else scene.image
    camera = scene.camera
    if bound.camera:
        camera = dataclasses.replace(camera, **_evaluate(r, bound.camera))
        _check_camera(r, camera, bound.camera_table)
    materials = scene.materials
    if bound.materials:
        materials = dict(materials)
        for name, bindings in bound.materials.items():
            materials[name] = dataclasses.replace(materials[name], **_evaluate(r, bindings))
    lights = scene.lights
    if bound.lights:
        lights = list(lights)
        for index, bindings in bound.lights.items():
            lights[index] = dataclasses.replace(lights[index], **_evaluate(r, bindings))
        lights = tuple(lights)
    elif bound.default_light and camera is not scene.camera:
        lights = (Light(position=camera.eye, direction=None),)
    objects = scene.objects
    if bound.objects:
        objects = list(objects)
        grid_changed = False
        for index, bindings in bound.objects.items():
            before = objects[index]
            objects[index] = after = _object_at(r, before, bindings, materials)
            grid_changed = grid_changed or (after.tessellation != "auto" and after.params is not before.params)
        objects = tuple(objects)
        if grid_changed:    # a shared fixed mesh counts once: new parameters may unshare it
            _check_memory_budget(r, objects, image.memory_budget)
    return dataclasses.replace(scene, image=image, camera=camera, materials=materials, lights=lights,
                               objects=objects)


def _object_at(r: _Reader, obj: SceneObject, bindings: tuple[Binding, ...],
               materials: Mapping[str, Material]) -> SceneObject:
    changes: dict[str, Any] = {}
    params: dict[str, float] | None = None
    material: dict[str, Any] = {}
    for b in bindings:
        if b.part == "named":
            changes["material"] = materials[b.raw]
            continue
        value = b.parse(r, b.path, b.raw)
        if b.part == "params":
            if params is None:
                params = changes["params"] = dict(obj.params)
            params[b.key] = value
        elif b.part == "material":
            material[b.key] = value
        else:
            changes[b.key] = value
    if material:
        changes["material"] = dataclasses.replace(obj.material, **material)
    if params is not None:
        try:
            changes["_shape"] = obj.shape.with_params(params)    # see SceneObject.shape
        except ValueError as error:     # valid at the first frame, not at this one
            where = getattr(error, "key_path", None)     # a ParameterError says what
            raise r.error(f"object[{obj.index}].{where}" if where else f"object[{obj.index}]", str(error),
                          getattr(error, "hint", None)) from None
    # What dataclasses.replace does, less the frozen __init__'s per-field object.__setattr__
    # (as the loader builds objects): an animation may move every object of a large scene.
    moved = object.__new__(SceneObject)
    moved.__dict__.update(obj.__dict__, **changes)
    return moved
