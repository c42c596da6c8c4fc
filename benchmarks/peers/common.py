"""The workloads W1–W3 (benchmarks/scenes/) and the subprocess harness
shared by every benchmark entry (the peers and benchmarks/vkpipe_bench.py).

A bench subprocess is run as

    python ENTRY.py --workload w1|w2|w3 [--frames N] [--warmup K] [--save PNG]
    python ENTRY.py --cold PNG          # cold start: render W1 once, write PNG, exit

and prints one JSON object on stdout (timed runs) or nothing (cold runs). Any
failure exits non-zero with the reason as the last line on stderr; the driver
reports that peer as unavailable.

A "frame" is what the workload spec calls one: (W3: re-tessellate the flag
for phase = 0.1·frame and upload it,) clear, draw, and read the colour image
back into a numpy array in host memory. The harness times each frame with
perf_counter around the peer's ``frame()`` call, which returns that array.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from dataclasses import dataclass

# Lighting and material, common to every workload.
KD = (0.8, 0.3, 0.2)
KS = (0.5, 0.5, 0.5)
KA = (0.2, 0.2, 0.2)
LA = (0.1, 0.1, 0.1)
LE = (1.0, 1.0, 1.0)
SHININESS = 50.0
FOV = 40.0
UP = (0.0, 1.0, 0.0)
W3_FRAMES = 120
W3_PHASE_STEP = 0.1


@dataclass(frozen=True)
class Workload:
    key: str
    name: str
    width: int
    height: int
    eye: tuple
    target: tuple
    near: float
    far: float
    light: tuple
    cull: bool
    surface: str                      # "sphere" | "flag"
    m: int
    n: int
    translations: tuple = ((0.0, 0.0, 0.0),)
    animated: bool = False
    scene_file: str = ""              # the vkpipe scene under benchmarks/scenes/
    default_frames: int = 50
    default_warmup: int = 5


WORKLOADS = {
    "w1": Workload("w1", "sphere", 1024, 1024, (0.0, 0.0, 4.0), (0.0, 0.0, 0.0), 1.0, 20.0,
                   (5.0, 5.0, 5.0), True, "sphere", 64, 32, scene_file="w1_sphere.toml",
                   default_frames=60, default_warmup=10),
    "w2": Workload("w2", "heavy", 1920, 1080, (0.0, 0.0, 30.0), (0.0, 0.0, 0.0), 1.0, 100.0,
                   (15.0, 15.0, 35.0), True, "sphere", 256, 128,
                   translations=tuple(((i - 3.5) * 2.5, (j - 3.5) * 2.5, 0.0)
                                      for j in range(8) for i in range(8)),
                   scene_file="w2_heavy.toml", default_frames=20, default_warmup=2),
    "w3": Workload("w3", "animation", 640, 480, (1.0, 0.6, 3.0), (1.0, 0.6, 0.0), 1.0, 20.0,
                   (5.0, 5.0, 5.0), False, "flag", 200, 100, animated=True,
                   scene_file="w3_flag.toml", default_frames=W3_FRAMES, default_warmup=10),
}


WARMUP_FRAME0 = 1000


def phase_of(frame: int) -> float:
    """The flag's phase at an animation frame."""
    return W3_PHASE_STEP * frame


def warmup_frame(k: int) -> int:
    # Far from the timed frames 0..119, so a renderer that caches meshes by
    # parameters gets no hit on the timed frames from the warm-up.
    return WARMUP_FRAME0 + k


def matrices(workload: Workload, zero_to_one: bool):
    """(view, projection, [model per object]) as float64 row-major numpy matrices."""
    from geometry import look_at, perspective, translation
    view = look_at(workload.eye, workload.target, UP)
    projection = perspective(FOV, workload.width / workload.height, workload.near, workload.far,
                             zero_to_one=zero_to_one)
    return view, projection, [translation(t) for t in workload.translations]


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # KiB on Linux


def save_png(path: str, image) -> None:
    from PIL import Image
    Image.fromarray(image[:, :, :3]).save(path)


def fail(message: str) -> None:
    print(message.replace("\n", " "), file=sys.stderr)
    sys.exit(3)


def _write_profile(profiler, path: str, frames: int) -> None:
    """Top functions by own time and by cumulative time, in ms per frame."""
    import io
    import pstats
    stats = pstats.Stats(profiler)
    rows = []
    for (filename, line, name), (_, calls, own, cumulative, _) in stats.stats.items():
        where = f"{os.path.basename(filename)}:{line}({name})" if line else name
        rows.append((own, cumulative, calls, where))
    out = io.StringIO()
    for title, key in (("own time", 0), ("cumulative time", 1)):
        out.write(f"# top 30 by {title}, per frame over {frames} frames\n")
        out.write(f"{'own ms':>9} {'cum ms':>9} {'calls':>8}  function\n")
        for own, cumulative, calls, where in sorted(rows, key=lambda r: -r[key])[:30]:
            out.write(f"{own / frames * 1e3:9.3f} {cumulative / frames * 1e3:9.3f} "
                      f"{calls / frames:8.1f}  {where}\n")
        out.write("\n")
    with open(path, "w") as f:
        f.write(out.getvalue())


def run(peer: str, make):
    """The entry point of one bench subprocess. ``make(workload)`` returns an object with
    ``frame(n)`` -> image (H, W, ≥3) uint8 upright (``n`` is the animation frame number, None
    for a still workload; the flag's phase is ``phase_of(n)``), ``info()`` -> dict, ``close()``."""
    parser = argparse.ArgumentParser(description=f"{peer} benchmark subprocess")
    parser.add_argument("--workload", choices=sorted(WORKLOADS), default="w1")
    parser.add_argument("--frames", type=int)
    parser.add_argument("--warmup", type=int)
    parser.add_argument("--save", metavar="PNG", help="write the first timed frame here")
    parser.add_argument("--cold", metavar="PNG", help="cold start: render W1 once, write PNG")
    parser.add_argument("--profile", metavar="TXT",
                        help="run the timed frames under cProfile and write the top functions here "
                             "(the frame times printed are then not comparable)")
    args = parser.parse_args()

    if args.cold:
        renderer = make(WORKLOADS["w1"])
        save_png(args.cold, renderer.frame(None))
        return

    workload = WORKLOADS[args.workload]
    frames = args.frames if args.frames is not None else workload.default_frames
    warmup = args.warmup if args.warmup is not None else workload.default_warmup
    t0 = time.perf_counter()
    renderer = make(workload)
    init_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    renderer.frame(warmup_frame(0) if workload.animated else None)
    first_ms = (time.perf_counter() - t0) * 1e3
    for k in range(1, warmup):
        renderer.frame(warmup_frame(k) if workload.animated else None)
    times = []
    first = None
    clock = time.perf_counter
    profiler = None
    if args.profile:
        import cProfile
        profiler = cProfile.Profile()
        profiler.enable()
    usage0 = resource.getrusage(resource.RUSAGE_SELF)
    for i in range(frames):
        number = i if workload.animated else None
        t0 = clock()
        image = renderer.frame(number)
        times.append((clock() - t0) * 1e3)
        if i == 0:
            first = image
    usage1 = resource.getrusage(resource.RUSAGE_SELF)
    # CPU time of every thread of the process (the drivers' rasterizer threads included):
    # the work a frame costs, much less disturbed by other load on the machine than wall time.
    cpu_ms = ((usage1.ru_utime - usage0.ru_utime) + (usage1.ru_stime - usage0.ru_stime)) * 1e3 / frames
    if profiler is not None:
        profiler.disable()
        _write_profile(profiler, args.profile, frames)
    if args.save and first is not None:
        save_png(args.save, first)
    info = renderer.info()
    extra = renderer.extra() if hasattr(renderer, "extra") else {}
    renderer.close()
    json.dump({
        "peer": peer, "workload": workload.key, "frames": frames, "warmup": warmup,
        "frame_ms": [round(t, 4) for t in times], "cpu_ms_per_frame": round(cpu_ms, 3),
        "init_ms": round(init_ms, 2), "first_frame_ms": round(first_ms, 2),
        "rss_mib": round(peak_rss_mib(), 1),
        "image_shape": list(first.shape) if first is not None else None,
        "pid": os.getpid(), "info": info, "extra": extra,
    }, sys.stdout)
    sys.stdout.write("\n")
