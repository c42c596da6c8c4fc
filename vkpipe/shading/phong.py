"""Phong shading: the Blinn-Phong sum per pixel from the interpolated normal."""
from .base import ShadingModel

MODEL = ShadingModel(
    name="phong",
    vertex_shader="surface.vert",
    fragment_shader="phong.frag",
    textured=True,
    material_fields=("kd", "ks", "ka", "shininess", "texture", "checker", "interpolation", "opacity"),
    reference="phong",
    order=0,
    chart_colour="#3b5bdb",
    deferred_fragment="deferred_phong.frag",
)
