"""The renderer's uploaded textures: image files (cached by path, size and mtime)
and the white texture bound where a material has none.

Reading an image file is bad input when it fails: a SceneError on the
material's ``texture`` key, as the scene loader would give.
"""
from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import SceneError
from .vk import Device
from .vk.pipeline import DescriptorLayout
from .vk.texture import Texture

TEXTURE_CACHE_SIZE = 32


@dataclass(eq=False)
class TextureEntry:
    """An uploaded texture and the descriptor set that samples it."""
    texture: Texture
    descriptor_set: object


def material_path(obj) -> str:
    return f"material.{obj.material.name}" if obj.material.name else f"object[{obj.index}].material"


class TextureCache:
    """``descriptor_set(scene, obj)`` for an object's image texture; ``white`` for
    objects without one. ``wait_idle`` is called before a texture is destroyed."""

    def __init__(self, device: Device, layout: DescriptorLayout, wait_idle: Callable[[], None]) -> None:
        self.device = device
        self.layout = layout
        self.wait_idle = wait_idle
        self.entries: OrderedDict[tuple, TextureEntry] = OrderedDict()
        self.uploads = 0      # image files uploaded so far (the cache's misses)
        # Bound for objects without an image texture, so set 1 is always valid.
        self.white = self.entry(np.full((1, 1, 4), 255, np.uint8))

    def image_texture(self, scene, obj) -> TextureEntry:
        """The uploaded texture for an image file, cached by path, size and mtime."""
        from .imageio import ImageFileError, read_image

        path = obj.material.texture
        where = f"{material_path(obj)}.texture"
        try:
            info = os.stat(path)
        except OSError as error:
            raise SceneError(f"cannot be read: {path} ({error.strerror})", file=scene.source,
                             key_path=where) from None
        key = (path, info.st_size, info.st_mtime_ns)
        entry = self.entries.get(key)
        if entry is not None:
            self.entries.move_to_end(key)
            return entry
        # The device's limit is checked from the file's header, before decoding:
        # an image the device cannot hold is bad input (exit 2), not a driver failure.
        try:
            pixels = read_image(path, max_dimension=int(self.device.limits.maxImageDimension2D))
        except ImageFileError as error:
            raise SceneError(f"cannot be read as an image: {path}", file=scene.source, key_path=where,
                             hint=error.reason) from None
        if pixels.shape[2] == 3:
            pixels = np.concatenate([pixels, np.full(pixels.shape[:2] + (1,), 255, np.uint8)], axis=2)
        entry = self.entries[key] = self.entry(pixels)
        self.uploads += 1
        while len(self.entries) > TEXTURE_CACHE_SIZE:
            self.close_entry(self.entries.popitem(last=False)[1])
        return entry

    def entry(self, pixels: np.ndarray) -> TextureEntry:
        texture = Texture(self.device, pixels)
        try:
            descriptor_set = self.layout.texture_set(texture.image.view, texture.sampler)
        except BaseException:
            # Not yet in the cache, so nothing else would ever close it.
            texture.close()
            raise
        return TextureEntry(texture, descriptor_set)

    def close_entry(self, entry: TextureEntry) -> None:
        self.wait_idle()
        self.layout.free_texture_set(entry.descriptor_set)
        entry.texture.close()

    def close_files(self) -> None:
        """Destroy the image files' textures (the white one stays until close())."""
        for entry in self.entries.values():
            self.close_entry(entry)
        self.entries.clear()

    def close(self) -> None:
        self.close_entry(self.white)
