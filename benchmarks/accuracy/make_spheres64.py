"""Writes benchmarks/accuracy/spheres64_depths.toml: 64 unit spheres at several distances.

8 rows of 8 unit spheres; row r lies at view depth 14·1.3^r (14 to 88 units)
and is placed on screen at its own height (nearest row at the bottom), so
the projected radii run from ~105 px down to ~17 px at 1920x1080: each row
needs its own tessellation. Every sphere is tessellation = "auto";
`vkpipe bench` overrides it per sweep point.

    .venv/bin/python benchmarks/accuracy/make_spheres64.py
"""
import math
from pathlib import Path

WIDTH, HEIGHT, FOV = 1920, 1080, 40.0
EYE_Z = 10.0

HEADER = f"""# 64 unit spheres at several distances (written by make_spheres64.py): 8 rows of 8,
# row r at view depth 14 * 1.3^r (14 to 88), nearest row at the bottom of the frame;
# projected radii ~105 px down to ~17 px at {WIDTH}x{HEIGHT}. The accuracy benchmark's
# third scene (docs/accuracy.md). Fixed 256 x 128 per sphere is 4,194,304 triangles.
[image]
width = {WIDTH}
height = {HEIGHT}
background = [0.05, 0.05, 0.08]
tolerance = 0.5

[camera]
eye = [0.0, 0.0, {EYE_Z}]
lookat = [0.0, 0.0, 0.0]
fov = {FOV}
near = 1.0
far = 120.0

[[light]]
position = [30.0, 40.0, 30.0]

[material.w]
kd = [0.8, 0.3, 0.2]
ks = [0.5, 0.5, 0.5]
ka = [0.2, 0.2, 0.2]
shininess = 50.0
"""


def main() -> None:
    t = math.tan(math.radians(FOV / 2))
    aspect = WIDTH / HEIGHT
    parts = [HEADER]
    for row in range(8):
        depth = 14.0 * 1.3 ** row
        y_ndc = -0.78 + row * (1.5 / 7)
        for col in range(8):
            x_ndc = (col - 3.5) / 4 * 0.88
            x, y = x_ndc * aspect * t * depth, y_ndc * t * depth
            parts.append(f'\n[[object]]\nsurface = "sphere"\nradius = 1.0\ntessellation = "auto"\n'
                         f'material = "w"\ntranslate = [{x:.3f}, {y:.3f}, {EYE_Z - depth:.3f}]\n')
    out = Path(__file__).with_name("spheres64_depths.toml")
    out.write_text("".join(parts))
    print(out)


if __name__ == "__main__":
    main()
