"""Peer: wgpu-py (wgpu-native) forced onto the Vulkan backend, i.e. Mesa's lavapipe.

Same geometry (geometry.py), camera, Blinn-Phong per-pixel shader as vkpipe;
an RGBA8 colour texture and a depth32float texture; each frame records a
render pass, copies the colour texture into a MAP_READ buffer, submits, maps
the buffer and copies it into a numpy array.
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("WGPU_BACKEND_TYPE", "Vulkan")   # never the GL backend

import numpy as np  # noqa: E402

import common  # noqa: E402
import geometry  # noqa: E402

SHADER = """
struct Frame {
    eye: vec4f, light: vec4f, kd: vec4f, ks: vec4f, ka: vec4f, La: vec4f, Le: vec4f,
    params: vec4f,              // x = shininess
};
struct Object { mvp: mat4x4f, model: mat4x4f, normal: mat4x4f };
@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var<uniform> object: Object;

struct VOut {
    @builtin(position) position: vec4f,
    @location(0) world_position: vec3f,
    @location(1) world_normal: vec3f,
};

@vertex
fn vs_main(@location(0) position: vec3f, @location(1) normal: vec3f) -> VOut {
    var out: VOut;
    out.world_position = (object.model * vec4f(position, 1.0)).xyz;
    let nm = mat3x3f(object.normal[0].xyz, object.normal[1].xyz, object.normal[2].xyz);
    out.world_normal = nm * normal;
    out.position = object.mvp * vec4f(position, 1.0);
    return out;
}

@fragment
fn fs_main(in: VOut, @builtin(front_facing) front: bool) -> @location(0) vec4f {
    var N = normalize(in.world_normal);
    if (!front) { N = -N; }                  // two-sided, as vkpipe (matters for W3)
    let V = normalize(frame.eye.xyz - in.world_position);
    let L = normalize(frame.light.xyz - in.world_position);
    let H = normalize(L + V);
    let c = frame.ka.rgb * frame.La.rgb
        + (frame.kd.rgb * max(dot(N, L), 0.0)
           + frame.ks.rgb * pow(max(dot(N, H), 0.0), frame.params.x)) * frame.Le.rgb;
    return vec4f(clamp(c, vec3f(0.0), vec3f(1.0)), 1.0);
}
"""

OBJECT_BYTES = 192


class WgpuPeer:
    def __init__(self, workload: common.Workload) -> None:
        import wgpu
        self.wgpu = wgpu
        self.workload = workload
        try:
            adapter = wgpu.gpu.request_adapter_sync(power_preference="high-performance")
        except Exception as error:
            common.fail(f"unavailable: no wgpu adapter: {type(error).__name__}: {error}")
        info = adapter.info
        if info.get("backend_type") != "Vulkan" or "llvmpipe" not in info.get("device", ""):
            common.fail(f"unavailable: wgpu adapter is {adapter.summary!r}, not lavapipe via Vulkan")
        self.adapter_info = dict(info)
        self.device = device = adapter.request_device_sync()
        self.queue = device.queue
        w, h = workload.width, workload.height
        usage = wgpu.TextureUsage
        self.color = device.create_texture(size=(w, h, 1), format="rgba8unorm",
                                           usage=usage.RENDER_ATTACHMENT | usage.COPY_SRC)
        self.depth = device.create_texture(size=(w, h, 1), format="depth32float",
                                           usage=usage.RENDER_ATTACHMENT)
        self.color_view, self.depth_view = self.color.create_view(), self.depth.create_view()
        self.bytes_per_row = -(-w * 4 // 256) * 256
        self.readback = device.create_buffer(size=self.bytes_per_row * h,
                                             usage=wgpu.BufferUsage.MAP_READ | wgpu.BufferUsage.COPY_DST)
        buf = wgpu.BufferUsage
        if workload.surface == "sphere":
            vertices, indices = geometry.sphere(workload.m, workload.n)
            self.flag = None
        else:
            self.flag = geometry.Flag(workload.m, workload.n)
            vertices, indices = self.flag.tessellate(0.0), self.flag.indices
        self.vbo = device.create_buffer_with_data(data=vertices, usage=buf.VERTEX | buf.COPY_DST)
        self.ibo = device.create_buffer_with_data(data=indices, usage=buf.INDEX)
        self.index_count = int(indices.size)

        alignment = int(device.limits.get("min-uniform-buffer-offset-alignment", 256))
        self.stride = -(-OBJECT_BYTES // alignment) * alignment
        count = len(workload.translations)
        self.frame_ubo = device.create_buffer(size=128, usage=buf.UNIFORM | buf.COPY_DST)
        self.object_ubo = device.create_buffer(size=self.stride * count, usage=buf.UNIFORM | buf.COPY_DST)
        frame = np.zeros((8, 4), np.float32)
        frame[0, :3], frame[1, :3] = workload.eye, workload.light
        frame[2, :3], frame[3, :3], frame[4, :3] = common.KD, common.KS, common.KA
        frame[5, :3], frame[6, :3], frame[7, 0] = common.LA, common.LE, common.SHININESS
        self.queue.write_buffer(self.frame_ubo, 0, frame)
        self.object_data = np.zeros((count, self.stride // 4), np.float32)

        stage = wgpu.ShaderStage
        layout = device.create_bind_group_layout(entries=[
            {"binding": 0, "visibility": stage.FRAGMENT, "buffer": {"type": "uniform"}},
            {"binding": 1, "visibility": stage.VERTEX,
             "buffer": {"type": "uniform", "has_dynamic_offset": True}},
        ])
        self.bind_group = device.create_bind_group(layout=layout, entries=[
            {"binding": 0, "resource": {"buffer": self.frame_ubo, "offset": 0, "size": 128}},
            {"binding": 1, "resource": {"buffer": self.object_ubo, "offset": 0, "size": OBJECT_BYTES}},
        ])
        module = device.create_shader_module(code=SHADER)
        self.pipeline = device.create_render_pipeline(
            layout=device.create_pipeline_layout(bind_group_layouts=[layout]),
            vertex={"module": module, "entry_point": "vs_main", "buffers": [{
                "array_stride": geometry.VERTEX_BYTES, "step_mode": "vertex",
                "attributes": [{"format": "float32x3", "offset": 0, "shader_location": 0},
                               {"format": "float32x3", "offset": 12, "shader_location": 1}]}]},
            primitive={"topology": "triangle-list", "front_face": "ccw",
                       "cull_mode": "back" if workload.cull else "none"},
            depth_stencil={"format": "depth32float", "depth_write_enabled": True, "depth_compare": "less"},
            multisample={"count": 1},
            fragment={"module": module, "entry_point": "fs_main", "targets": [{"format": "rgba8unorm"}]},
        )
        self.view, self.projection, self.models = common.matrices(workload, zero_to_one=True)
        self.shape = (h, w, 4)

    def _write_objects(self) -> None:
        vp = self.projection @ self.view
        data = self.object_data
        for k, model in enumerate(self.models):
            # WGSL matrices are column-major: store transposes of the row-major numpy matrices.
            data[k, 0:16] = (vp @ model).T.reshape(-1)
            data[k, 16:32] = model.T.reshape(-1)
            normal = np.eye(4)
            normal[:3, :3] = np.linalg.inv(model[:3, :3]).T
            data[k, 32:48] = normal.T.reshape(-1)
        self.queue.write_buffer(self.object_ubo, 0, data)

    def frame(self, number):
        wgpu, device = self.wgpu, self.device
        if self.flag is not None:
            self.queue.write_buffer(self.vbo, 0, self.flag.tessellate(common.phase_of(number or 0)))
        self._write_objects()
        encoder = device.create_command_encoder()
        rp = encoder.begin_render_pass(
            color_attachments=[{"view": self.color_view, "clear_value": (0.0, 0.0, 0.0, 1.0),
                                "load_op": "clear", "store_op": "store"}],
            depth_stencil_attachment={"view": self.depth_view, "depth_clear_value": 1.0,
                                      "depth_load_op": "clear", "depth_store_op": "discard"})
        rp.set_pipeline(self.pipeline)
        rp.set_vertex_buffer(0, self.vbo)
        rp.set_index_buffer(self.ibo, "uint32")
        for k in range(len(self.models)):
            rp.set_bind_group(0, self.bind_group, [k * self.stride])
            rp.draw_indexed(self.index_count)
        rp.end()
        w, h = self.workload.width, self.workload.height
        encoder.copy_texture_to_buffer(
            {"texture": self.color, "mip_level": 0, "origin": (0, 0, 0)},
            {"buffer": self.readback, "offset": 0, "bytes_per_row": self.bytes_per_row, "rows_per_image": h},
            (w, h, 1))
        self.queue.submit([encoder.finish()])
        self.readback.map_sync(wgpu.MapMode.READ)
        data = self.readback.read_mapped()          # a copy, owned by Python
        self.readback.unmap()
        image = np.frombuffer(data, np.uint8).reshape(h, self.bytes_per_row // 4, 4)
        return image if self.bytes_per_row == w * 4 else image[:, :w]

    def info(self):
        import wgpu
        return {"device": self.adapter_info.get("device"), "api": "Vulkan via wgpu-native",
                "driver": self.adapter_info.get("description"),
                "package": f"wgpu {wgpu.__version__} (wgpu-native {wgpu.backends.wgpu_native.__version__})"}

    def close(self):
        self.readback.destroy()
        self.device.destroy()


if __name__ == "__main__":
    try:
        import wgpu  # noqa: F401
        import wgpu.backends.wgpu_native  # noqa: F401
    except Exception as error:
        common.fail(f"unavailable: cannot import wgpu: {error} (pip install -e '.[bench]')")
    common.run("wgpu", WgpuPeer)
