"""vkpipe.reference: the exact ray-cast reference renderer (numpy), the truth for accuracy.

    from vkpipe.reference import render_reference
    image = render_reference(scene)            # float (H, W, 3 or 4) in [0, 1]

Independent of the rasterizer: nothing here imports vkpipe.surfaces,
vkpipe.transforms, vkpipe.tessellation or vkpipe.renderer.
"""
from .geometry import Hits, Transform, bounding_sphere, intersect_surface  # noqa: F401
from .raycast import (  # noqa: F401
    RayCamera, RayLight, RayMaterial, RayObject, SceneCast, camera_rays, cast_scene, compare,
    raycast_scene,
)
from .render import (  # noqa: F401
    TILE, ReferenceImage, reference_bands, render_reference, scene_to_rays, to_uint8, trace_scene,
    write_reference_png,
)
