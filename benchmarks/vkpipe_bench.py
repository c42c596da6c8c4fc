"""vkpipe's side of the benchmark: the same subprocess protocol as the peers
(benchmarks/peers/common.py), through vkpipe's public API only.

W1 and W2 load their scene file once and render it every frame. W3's scene
file is animated (``phase = "0.1 * frame"``): every frame evaluates it with
``vkpipe.scene.scene_at(scene, frame)`` — which re-validates the scene, as
``vkpipe render --frames`` does — and renders the result; that evaluation is
part of the frame and is also reported on its own (``extra.scene_build_ms``).

``--path forward|deferred|auto`` loads the scene with ``image.path`` set to it
(as ``vkpipe render -D image.path=...`` does); without it the scene file's own
setting (the default) holds. benchmarks/run.py runs each path as its own entry.
"""
from __future__ import annotations

import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "peers"))

import common  # noqa: E402

SCENES = os.path.join(HERE, "scenes")
PATH: str | None = None          # --path: image.path for the scene, None = the file's
STAT_KEYS = ("tessellate_ms", "upload_ms", "gpu_ms", "readback_ms", "total_ms")


class VkpipeBench:
    def __init__(self, workload: common.Workload) -> None:
        import vkpipe
        from vkpipe.scene import scene_at
        self.scene_at = scene_at
        self.workload = workload
        overrides = [f"image.path={PATH}"] if PATH else []
        try:
            self.scene = vkpipe.load_scene(os.path.join(SCENES, workload.scene_file), overrides)
        except vkpipe.SceneError as error:     # e.g. a vkpipe without that key
            common.fail(f"unavailable: {error}")
        if workload.animated and self.scene.animation is None:
            common.fail(f"unavailable: {workload.scene_file} is not animated")
        self.renderer = vkpipe.Renderer()
        self.build_ms: list[float] = []

    def _scene(self, number):
        if number is None:
            return self.scene
        t0 = time.perf_counter()
        scene = self.scene_at(self.scene, number)
        self.build_ms.append((time.perf_counter() - t0) * 1e3)
        return scene

    def frame(self, number, stats=None):
        return self.renderer.render(self._scene(number), stats=stats)

    def info(self):
        import vkpipe
        from importlib.metadata import version
        return {"device": self.renderer.device_name, "api": "Vulkan (python `vulkan` cffi)",
                "package": f"vkpipe {getattr(vkpipe, '__version__', version('vkpipe'))}",
                "depth": self.scene.image.depth,
                "path": getattr(self.scene.image, "path", None)}

    def extra(self):
        """vkpipe's own per-frame stats over a few extra frames (not the timed ones)."""
        samples = {key: [] for key in STAT_KEYS}
        for k in range(5):
            stats: dict = {}
            number = common.warmup_frame(1000 + k) if self.workload.animated else None
            self.frame(number, stats)
            for key in STAT_KEYS:
                if stats.get(key) is not None:
                    samples[key].append(stats[key])
        out = {f"stats_{key}": round(statistics.median(v), 3) for key, v in samples.items() if v}
        if self.build_ms:
            out["scene_build_ms"] = round(statistics.median(self.build_ms), 3)
        out["mesh_cache_entries"] = len(self.renderer.mesh_cache.meshes)
        paths = _object_paths(stats)
        if paths:
            out["object_paths"] = paths
        return out

    def close(self):
        self.renderer.close()


def _object_paths(stats: dict) -> str:
    """How many objects of the last frame each path shaded ("deferred 64"), if the stats say."""
    counts: dict[str, int] = {}
    for obj in stats.get("objects", ()):
        path = obj.get("path") if isinstance(obj, dict) else None
        if path:
            counts[path] = counts.get(path, 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


if __name__ == "__main__":
    try:
        import vkpipe  # noqa: F401
    except ImportError as error:
        common.fail(f"unavailable: cannot import vkpipe: {error}")
    if "--path" in sys.argv:                 # ours, not the harness's
        at = sys.argv.index("--path")
        if at + 1 >= len(sys.argv):
            common.fail("--path needs forward, deferred or auto")
        PATH = sys.argv[at + 1]
        del sys.argv[at:at + 2]
    common.run("vkpipe" if PATH is None else f"vkpipe-{PATH}", VkpipeBench)
