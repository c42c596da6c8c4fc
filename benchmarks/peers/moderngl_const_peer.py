"""Peer: the strongest moderngl program for the same image — moderngl 5.x, EGL on
Mesa's GL llvmpipe, written as a skilled user would write it for one scene.

Against moderngl_peer.py (which reads the material, light and eye from uniforms
and keeps a 32-bit float depth texture):

* the material, the light and the eye are **literal constants** in the GLSL,
  with the products ka·La, kd·Le and ks·Le folded on the host: the compiler
  sees constants and nothing is loaded per pixel but the varyings;
* **one-sided lighting** where the scene culls back faces (W1, W2): no
  gl_FrontFacing test. W3 draws with culling off, and a back face seen there
  must be lit with the flipped normal to be the same picture as vkpipe's
  (two-sided, as the scene says), so W3 keeps the flip. ``PEER_ONE_SIDED=1``
  in the environment drops it on W3 too (a measurement of what the flip costs; the picture
  is then only the same where no back face is visible);
* **24-bit depth** (``d24``, GL_DEPTH_COMPONENT24: moderngl's own depth
  renderbuffer) and an RGBA8 colour renderbuffer: no texture sampling is
  needed of either;
* ``fbo.read()`` per frame, as the other peer: ``fbo.read_into`` a numpy
  array allocated once measured slower on W3 (24–32 ms against 12–18 ms a
  frame, interleaved processes), and texture attachments instead of
  renderbuffers tie with them (within noise, W1 and W3).

The geometry (geometry.py), camera, matrices (recomputed and uploaded every
frame, as vkpipe does), clear, draw and readback are the other peer's.
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import common  # noqa: E402
import geometry  # noqa: E402

VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
uniform mat4 model;
uniform mat3 normal_matrix;
in vec3 in_position;
in vec3 in_normal;
out vec3 world_position;
out vec3 world_normal;
void main() {
    world_position = (model * vec4(in_position, 1.0)).xyz;
    world_normal = normal_matrix * in_normal;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

FRAGMENT_TEMPLATE = """
#version 330
in vec3 world_position;
in vec3 world_normal;
out vec4 out_color;
void main() {{
    vec3 N = normalize(world_normal);{flip}
    vec3 V = normalize({eye} - world_position);
    vec3 L = normalize({light} - world_position);
    vec3 H = normalize(L + V);
    vec3 c = {ambient} + {diffuse} * max(dot(N, L), 0.0)
           + {specular} * pow(max(dot(N, H), 0.0), {shininess});
    out_color = vec4(clamp(c, 0.0, 1.0), 1.0);
}}
"""

FLIP = "\n    if (!gl_FrontFacing) N = -N;             // two-sided: W3 draws both sides"


def _vec3(values) -> str:
    return "vec3(" + ", ".join(repr(float(x)) for x in values) + ")"


def fragment_shader(workload: common.Workload, two_sided: bool) -> str:
    """The fragment shader with this workload's material, light and eye as literals."""
    def product(a, b):
        return [x * y for x, y in zip(a, b)]
    return FRAGMENT_TEMPLATE.format(
        flip=FLIP if two_sided else "", eye=_vec3(workload.eye), light=_vec3(workload.light),
        ambient=_vec3(product(common.KA, common.LA)), diffuse=_vec3(product(common.KD, common.LE)),
        specular=_vec3(product(common.KS, common.LE)), shininess=repr(float(common.SHININESS)))


def two_sided(workload: common.Workload) -> bool:
    """Back faces can be seen only where the workload does not cull them."""
    return not workload.cull and os.environ.get("PEER_ONE_SIDED") != "1"


class ModernGLConstPeer:
    def __init__(self, workload: common.Workload) -> None:
        import moderngl
        self.moderngl = moderngl
        self.workload = workload
        try:
            ctx = moderngl.create_standalone_context(backend="egl", require=330)
        except Exception as error:   # no EGL, no device
            common.fail(f"unavailable: EGL context failed: {type(error).__name__}: {error}")
        self.ctx = ctx
        renderer = ctx.info.get("GL_RENDERER", "")
        if "llvmpipe" not in renderer:
            common.fail(f"unavailable: EGL gave {renderer!r}, not llvmpipe")
        w, h = workload.width, workload.height
        self.color = ctx.renderbuffer((w, h), 4, dtype="f1")
        self.depth = ctx.depth_renderbuffer((w, h))          # GL_DEPTH_COMPONENT24
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        self.two_sided = two_sided(workload)
        self.prog = ctx.program(vertex_shader=VERTEX_SHADER,
                                fragment_shader=fragment_shader(workload, self.two_sided))
        if workload.surface == "sphere":
            vertices, indices = geometry.sphere(workload.m, workload.n)
            self.flag = None
            self.vbo = ctx.buffer(vertices.tobytes())
        else:
            self.flag = geometry.Flag(workload.m, workload.n)
            vertices, indices = self.flag.tessellate(0.0), self.flag.indices
            self.vbo = ctx.buffer(reserve=vertices.nbytes, dynamic=True)
        self.ibo = ctx.buffer(indices.tobytes())
        self.vao = ctx.vertex_array(self.prog, [(self.vbo, "3f 3f", "in_position", "in_normal")],
                                    index_buffer=self.ibo, index_element_size=4)
        self.view, self.projection, self.models = common.matrices(workload, zero_to_one=False)
        p = self.prog
        self.u_mvp, self.u_model, self.u_normal = p["mvp"], p["model"], p["normal_matrix"]
        self.flags = moderngl.DEPTH_TEST | (moderngl.CULL_FACE if workload.cull else 0)
        self.shape = (h, w, 4)

    def frame(self, number):
        ctx = self.ctx
        if self.flag is not None:
            self.vbo.write(self.flag.tessellate(common.phase_of(number or 0)))
        self.fbo.use()
        ctx.enable_only(self.flags)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        ctx.cull_face = "back"
        self.fbo.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        vp = self.projection @ self.view
        for model in self.models:
            # GLSL is column-major: upload transposes of the row-major numpy matrices.
            self.u_mvp.write((vp @ model).T.astype("f4").tobytes())
            self.u_model.write(model.T.astype("f4").tobytes())
            self.u_normal.write(np.linalg.inv(model[:3, :3]).astype("f4").tobytes())  # (M⁻¹)ᵀ, transposed
            self.vao.render(self.moderngl.TRIANGLES)
        data = self.fbo.read(components=4, alignment=1)
        # GL's rows start at the bottom: flip (a view, no copy).
        return np.frombuffer(data, np.uint8).reshape(self.shape)[::-1]

    def info(self):
        import moderngl
        return {"device": self.ctx.info.get("GL_RENDERER"), "api": self.ctx.info.get("GL_VERSION"),
                "package": f"moderngl {moderngl.__version__}", "depth": "d24 (depth renderbuffer)",
                "lighting": "two-sided" if self.two_sided else "one-sided",
                "constants": "material, light and eye as GLSL literals"}

    def close(self):
        self.ctx.release()


if __name__ == "__main__":
    try:
        import moderngl  # noqa: F401
    except ImportError as error:
        common.fail(f"unavailable: {error} (pip install -e '.[bench]')")
    common.run("moderngl-const", ModernGLConstPeer)
