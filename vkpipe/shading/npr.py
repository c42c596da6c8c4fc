"""NPR (toon) shading: two tones of kd from the first light, black silhouettes."""
from .base import ShadingModel

MODEL = ShadingModel(
    name="npr",
    vertex_shader="surface.vert",
    fragment_shader="npr.frag",
    textured=True,
    material_fields=("kd", "texture", "checker", "interpolation", "opacity"),
    reference="npr",
    order=2,
    chart_colour="#7570b3",
    deferred_fragment="deferred_npr.frag",
)
