"""Flat shading: the Blinn-Phong sum per pixel from the triangle's own normal."""
from .base import ShadingModel

MODEL = ShadingModel(
    name="flat",
    vertex_shader="surface.vert",
    fragment_shader="flat.frag",
    textured=True,
    material_fields=("kd", "ks", "ka", "shininess", "texture", "checker", "interpolation", "opacity"),
    # A face normal has no meaning on the continuous surface: its truth is Phong's.
    reference="phong",
    order=3,
    chart_colour="#1b9e77",
)
