"""The camera and object matrices of a frame, memoized across frames.

Pure numpy (no Vulkan): the frame plan (vkpipe/plan.py) reads them. The
values are derived from immutable scene parts, so an animation that moves
only some things reuses the rest: a camera's matrices are kept by camera and
image size, the stacked object matrices by the objects' transforms.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, Hashable, Sequence, TypeVar

import numpy as np

from . import transforms
from .errors import SceneError

REVERSED_DEPTH_MODES = ("reversed", "reversed_infinite")
Value = TypeVar("Value")


class Memo:
    """A bounded cache of values derived from immutable scene parts (camera and
    object matrices): an animation that moves only some things does not
    recompute the rest every frame. The least recently used entries go first."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.entries: OrderedDict = OrderedDict()

    def get(self, key: Hashable, make: Callable[[], Value]) -> Value:
        value = self.entries.get(key)
        if value is None:
            value = self.entries[key] = make()
            if len(self.entries) > self.size:
                self.entries.popitem(last=False)
        else:
            self.entries.move_to_end(key)
        return value


@dataclass(eq=False)
class CameraMatrices:
    """The matrices of one camera and image size (memoized, never modified)."""
    view: np.ndarray
    projection: np.ndarray
    view_projection: np.ndarray
    window_to_world: np.ndarray
    far: float                   # where objects stop being drawn (inf with an infinite far plane)
    pixels_per_unit: float       # focal length in pixels: a length L at view distance z spans L·this/z


@dataclass(eq=False)
class ObjectBatch:
    """The matrices of every object of a scene, stacked (memoized, never modified).
    Made with elementwise numpy over the stack: 10,000 objects cost what a few
    did one by one, and an object's matrices do not depend on its neighbours."""
    model: np.ndarray            # (N, 4, 4)
    normal: np.ndarray           # (N, 4, 4): the ObjectData normal_matrix
    linear_inverse: np.ndarray   # (N, 3, 3): inverse of the model's linear part
    mirrored: np.ndarray         # (N,) bool: det < 0, the winding flips on screen
    # The transforms of each ObjectData block for the last camera seen (an
    # animation that moves nothing but a surface reuses them every frame).
    _blocks: tuple | None = None
    _largest_scale: np.ndarray | None = None

    @property
    def largest_scale(self) -> np.ndarray:
        """(N,) the largest singular value of each model's linear part: how much a
        length can grow (a bounding sphere's radius, for frustum culling)."""
        if self._largest_scale is None:
            largest = np.linalg.svd(self.model[:, :3, :3], compute_uv=False)[:, 0] if len(self.model) else np.zeros(0)
            largest.flags.writeable = False
            self._largest_scale = largest
        return self._largest_scale

    def blocks(self, camera: CameraMatrices) -> np.ndarray:
        """(N, 48) float32: view-projection · model, model and normal matrix,
        each column-major as GLSL reads a mat4."""
        if self._blocks is not None and self._blocks[0] is camera:
            return self._blocks[1]
        count = len(self.model)
        blocks = np.empty((count, 48), np.float32)
        # GLSL matrices are column-major: the transpose of the row-major numpy matrix.
        blocks[:, 0:16] = matmul4(camera.view_projection, self.model).transpose(0, 2, 1).reshape(count, 16)
        blocks[:, 16:32] = self.model.transpose(0, 2, 1).reshape(count, 16)
        blocks[:, 32:48] = self.normal.transpose(0, 2, 1).reshape(count, 16)
        blocks.flags.writeable = False
        self._blocks = (camera, blocks)
        return blocks


def camera_matrices(scene) -> CameraMatrices:
    """View, projection and their products for ``scene``'s camera and image."""
    image, camera = scene.image, scene.camera
    reversed_z = image.depth_mode in REVERSED_DEPTH_MODES
    infinite_far = image.depth_mode == "reversed_infinite"
    view = transforms.look_at(camera.eye, camera.lookat, camera.vup)
    projection = transforms.perspective(camera.fov, image.width / image.height, camera.near,
                                        camera.far, reversed_z=reversed_z, infinite_far=infinite_far)
    # With an infinite far plane nothing is clipped at `far`: do not cull objects beyond it.
    return frozen(CameraMatrices(view=view, projection=projection, view_projection=projection @ view,
                                 window_to_world=transforms.window_to_world(view, projection, image.width,
                                                                            image.height),
                                 far=math.inf if infinite_far else camera.far,
                                 pixels_per_unit=abs(float(projection[1, 1])) * image.height / 2))


def object_batch(objects: Sequence, normal_transform: str) -> ObjectBatch:
    """M = T · R · S for every object (transforms.model_matrices), its
    normal matrix (the inverse transpose of M's linear part) and winding."""
    count = len(objects)
    scale = np.array([o.scale for o in objects], np.float64).reshape(count, 3)
    axis = np.array([o.rotate.axis for o in objects], np.float64).reshape(count, 3)
    translate = np.array([o.translate for o in objects], np.float64).reshape(count, 3)
    with np.errstate(all="ignore"):
        largest = np.abs(axis).max(axis=1, initial=0.0)
    for what, bad in (("rotate.axis", ~(largest > 0) | ~np.isfinite(largest)),
                      ("scale", ~np.isfinite(scale).all(axis=1) | (scale == 0).any(axis=1)),
                      ("translate", ~np.isfinite(translate).all(axis=1))):
        if bad.any():     # scene.py refuses these; a Scene changed in code is checked here
            obj = objects[int(np.flatnonzero(bad)[0])]
            raise SceneError("must be finite and non-zero", key_path=f"object[{obj.index}].{what}")
    model = transforms.model_matrices(scale, axis, np.array([o.rotate.angle for o in objects], np.float64),
                                      translate)
    linear = model[:, :3, :3]
    inverse = np.linalg.inv(linear)
    normal = np.zeros((count, 4, 4))
    # "model" is the seed's known failure, kept selectable to show it: under
    # non-uniform scaling M itself tilts normals off the surface.
    normal[:, :3, :3] = linear if normal_transform == "model" else inverse.transpose(0, 2, 1)
    normal[:, 3, 3] = 1.0
    det = (linear[:, 0, 0] * (linear[:, 1, 1] * linear[:, 2, 2] - linear[:, 1, 2] * linear[:, 2, 1])
           - linear[:, 0, 1] * (linear[:, 1, 0] * linear[:, 2, 2] - linear[:, 1, 2] * linear[:, 2, 0])
           + linear[:, 0, 2] * (linear[:, 1, 0] * linear[:, 2, 1] - linear[:, 1, 1] * linear[:, 2, 0]))
    return frozen(ObjectBatch(model=model, normal=normal, linear_inverse=inverse, mirrored=det < 0))


def matmul4(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for (…, 4, 4) stacks, as a fixed sum of four products, so every
    matrix of a stack gets the same bits whatever the stack's size."""
    return (a[..., :, 0:1] * b[..., 0:1, :] + a[..., :, 1:2] * b[..., 1:2, :]
            + a[..., :, 2:3] * b[..., 2:3, :] + a[..., :, 3:4] * b[..., 3:4, :])


def frozen(record):
    """The record with its arrays made read-only: memoized values are shared by every frame."""
    for value in vars(record).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return record
