"""Peer: moderngl 5.x, standalone EGL context on Mesa's GL llvmpipe.

Same geometry (geometry.py), camera, Blinn-Phong per-pixel shader as vkpipe;
RGBA8 colour texture + 32-bit float depth texture in a framebuffer; each
frame clears, draws and reads the colour image back into a numpy array.
"""
from __future__ import annotations

import ctypes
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

FRAGMENT_SHADER = """
#version 330
uniform vec3 eye;
uniform vec3 light_position;
uniform vec3 kd;
uniform vec3 ks;
uniform vec3 ka;
uniform vec3 La;
uniform vec3 Le;
uniform float shininess;
in vec3 world_position;
in vec3 world_normal;
out vec4 out_color;
void main() {
    vec3 N = normalize(world_normal);
    if (!gl_FrontFacing) N = -N;             // two-sided, as vkpipe (matters for W3)
    vec3 V = normalize(eye - world_position);
    vec3 L = normalize(light_position - world_position);
    vec3 H = normalize(L + V);
    vec3 c = ka * La + (kd * max(dot(N, L), 0.0) + ks * pow(max(dot(N, H), 0.0), shininess)) * Le;
    out_color = vec4(clamp(c, 0.0, 1.0), 1.0);
}
"""

GL_TEXTURE_2D = 0x0DE1
GL_DEPTH_COMPONENT = 0x1902
GL_DEPTH_COMPONENT32F = 0x8CAC
GL_FLOAT = 0x1406
GL_TEXTURE_INTERNAL_FORMAT = 0x1003


def _depth32f(ctx, size):
    """moderngl's depth_texture is DEPTH_COMPONENT24; respecify it as 32F through libOpenGL."""
    tex = ctx.depth_texture(size)
    try:
        gl = ctypes.CDLL("libOpenGL.so.0")
        gl.glBindTexture(GL_TEXTURE_2D, tex.glo)
        gl.glTexImage2D(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT32F, size[0], size[1], 0,
                        GL_DEPTH_COMPONENT, GL_FLOAT, None)
        fmt = ctypes.c_int(0)
        gl.glGetTexLevelParameteriv(GL_TEXTURE_2D, 0, GL_TEXTURE_INTERNAL_FORMAT, ctypes.byref(fmt))
        gl.glBindTexture(GL_TEXTURE_2D, 0)
        return tex, "d32f" if fmt.value == GL_DEPTH_COMPONENT32F else f"0x{fmt.value:x}"
    except OSError:
        return tex, "d24 (libOpenGL.so.0 not found)"


class ModernGLPeer:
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
        self.color = ctx.texture((w, h), 4, dtype="f1")
        self.depth, self.depth_format = _depth32f(ctx, (w, h))
        self.fbo = ctx.framebuffer(color_attachments=[self.color], depth_attachment=self.depth)
        self.prog = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=FRAGMENT_SHADER)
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
        p["eye"].value = workload.eye
        p["light_position"].value = workload.light
        p["kd"].value, p["ks"].value, p["ka"].value = common.KD, common.KS, common.KA
        p["La"].value, p["Le"].value = common.LA, common.LE
        p["shininess"].value = common.SHININESS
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
                "package": f"moderngl {moderngl.__version__}", "depth": self.depth_format}

    def close(self):
        self.ctx.release()


if __name__ == "__main__":
    try:
        import moderngl  # noqa: F401
    except ImportError as error:
        common.fail(f"unavailable: {error} (pip install -e '.[bench]')")
    common.run("moderngl", ModernGLPeer)
