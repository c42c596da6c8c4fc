"""Gouraud shading: the Blinn-Phong sum per vertex, interpolated (texture sampled per pixel)."""
from .base import ShadingModel

MODEL = ShadingModel(
    name="gouraud",
    vertex_shader="gouraud.vert",
    fragment_shader="gouraud.frag",
    textured=True,
    material_fields=("kd", "ks", "ka", "shininess", "texture", "checker", "interpolation", "opacity"),
    # An interpolated colour has no meaning on the continuous surface: its truth is Phong's,
    # so its error against the reference is the method's own.
    reference="phong",
    order=1,
    chart_colour="#d95f02",
)
