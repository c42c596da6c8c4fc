"""4x4 transformation matrices: model (T·R·S), normal matrix, lookAt, perspective.

Conventions
-----------
* All matrices are float64 numpy arrays of shape (4, 4) for the column-vector
  convention ``p' = M @ p`` (homogeneous ``p = [x, y, z, 1]``), stored row-major
  the way numpy prints them. GLSL's ``mat4`` is column-major, so a matrix is
  uploaded to a uniform/push-constant block as ``M.T.astype(np.float32)``
  (its bytes then read column by column), or left as is with
  ``layout(row_major)`` in the shader.
* World and view space are right-handed; the camera looks down ``-z`` of view
  space with ``+y`` up and ``+x`` right.
* Clip space is Vulkan's: after the division by ``w``, x_ndc in [-1, 1] with +x
  to the right, y_ndc in [-1, 1] with -1 at the TOP row of the image
  (framebuffer y points down), z_ndc in [0, 1].
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "translation", "scaling", "rotation", "model_matrix", "normal_matrix",
    "look_at", "perspective", "ndc_to_pixel",
]


def _vec3(x: ArrayLike, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ValueError(f"{what} must be a 3-vector, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a


def _unit(a: np.ndarray) -> tuple[np.ndarray, float]:
    """(a / |a|, |a|), exact for tiny and huge vectors alike: np.linalg.norm squares
    the components, so |[1e-300, 0, 0]| would underflow to 0 and |[1e300, ...]|
    overflow to inf. Scaling by the largest component first keeps the sum of
    squares in [1, 3]. ((0, 0, 0), 0.0) for the zero vector."""
    largest = float(np.max(np.abs(a)))
    if largest == 0.0:
        return np.zeros_like(a), 0.0
    scaled = a / largest
    length = math.sqrt(float(scaled @ scaled))
    return scaled / length, largest * length


def translation(t: ArrayLike) -> np.ndarray:
    """Translation by the 3-vector ``t``."""
    m = np.eye(4)
    m[:3, 3] = _vec3(t, "translation")
    return m


def scaling(s: ArrayLike) -> np.ndarray:
    """Scaling by the 3-vector ``s`` (a scalar scales uniformly)."""
    return np.diag([*_vec3(s, "scale"), 1.0])


def rotation(axis: ArrayLike, angle_degrees: float) -> np.ndarray:
    """Rotation by ``angle_degrees`` about ``axis`` (normalized here), right-handed.

    Rodrigues: r' = r cos φ + d (d·r)(1 − cos φ) + (d × r) sin φ, i.e.
    R = cos φ I + (1 − cos φ) d dᵀ + sin φ [d]×. A positive angle turns
    counter-clockwise when looking down the axis toward the origin.
    """
    d, length = _unit(_vec3(axis, "rotation axis"))
    if length == 0.0:
        raise ValueError("rotation axis must not be the zero vector")
    phi = math.radians(float(angle_degrees))
    c, s = math.cos(phi), math.sin(phi)
    cross = np.array([[0.0, -d[2], d[1]],
                      [d[2], 0.0, -d[0]],
                      [-d[1], d[0], 0.0]])
    m = np.eye(4)
    m[:3, :3] = c * np.eye(3) + (1.0 - c) * np.outer(d, d) + s * cross
    return m


def model_matrix(scale: ArrayLike, axis: ArrayLike, angle_degrees: float,
                 translate: ArrayLike) -> np.ndarray:
    """M = T · R · S: a point is scaled, then rotated, then translated."""
    return model_matrices(_vec3(scale, "scale")[None], _vec3(axis, "rotation axis")[None],
                          np.array([float(angle_degrees)]), _vec3(translate, "translation")[None])[0]


def model_matrices(scale: np.ndarray, axis: np.ndarray, angle_degrees: np.ndarray,
                   translate: np.ndarray) -> np.ndarray:
    """M = T · R · S for a stack of N transforms: (N, 3) scales, axes and
    translations and (N,) angles give (N, 4, 4). Elementwise over the stack (R
    by Rodrigues, as :func:`rotation`), so a matrix has the same bits alone or
    among 100,000, and costs what a few did one by one. Axes must be non-zero
    and everything finite (ValueError)."""
    scale, axis, translate = (np.asarray(a, np.float64).reshape(-1, 3) for a in (scale, axis, translate))
    count = len(axis)
    # math's radians, cos and sin (the platform libm), as rotation() uses: numpy's
    # vectorized ones may differ in the last bit.
    radians = [math.radians(a) for a in np.asarray(angle_degrees, np.float64).reshape(count).tolist()]
    # Scaled by its largest component first, so a tiny or huge axis neither underflows nor overflows.
    largest = np.abs(axis).max(axis=1, initial=0.0)
    if not (np.isfinite(scale).all() and np.isfinite(translate).all() and all(map(math.isfinite, radians))
            and np.isfinite(largest).all() and (largest > 0).all()):
        raise ValueError("model matrices need finite values and non-zero rotation axes")
    scaled = axis / largest[:, None]
    d = scaled / np.sqrt(scaled[:, 0] * scaled[:, 0] + scaled[:, 1] * scaled[:, 1]
                         + scaled[:, 2] * scaled[:, 2])[:, None]
    cos = np.array([math.cos(phi) for phi in radians], np.float64).reshape(count, 1, 1)
    sin = np.array([math.sin(phi) for phi in radians], np.float64).reshape(count, 1, 1)
    cross = np.zeros((count, 3, 3))
    cross[:, 0, 1], cross[:, 0, 2] = -d[:, 2], d[:, 1]
    cross[:, 1, 0], cross[:, 1, 2] = d[:, 2], -d[:, 0]
    cross[:, 2, 0], cross[:, 2, 1] = -d[:, 1], d[:, 0]
    rotation_part = cos * np.eye(3) + (1.0 - cos) * (d[:, :, None] * d[:, None, :]) + sin * cross
    model = np.zeros((count, 4, 4))
    model[:, :3, :3] = rotation_part * scale[:, None, :]     # R · S: column j scaled by s_j
    model[:, :3, 3], model[:, 3, 3] = translate, 1.0
    return model


def normal_matrix(model: np.ndarray) -> np.ndarray:
    """3x3 inverse transpose of the model's linear part (normals stay perpendicular).

    The result is not normalized: renormalize the transformed normal.
    """
    linear = np.asarray(model, dtype=np.float64)[:3, :3]
    return np.linalg.inv(linear).T


def look_at(eye: ArrayLike, lookat: ArrayLike, vup: ArrayLike) -> np.ndarray:
    """View matrix: rows u, v, w of the camera frame, then translation −R·eye.

    w = normalize(eye − lookat), u = normalize(vup × w), v = w × u; the camera
    looks down −w, v is up in the image and u is right.
    """
    eye_ = _vec3(eye, "eye")
    with np.errstate(over="ignore", invalid="ignore"):
        w, wn = _unit(eye_ - _vec3(lookat, "lookat"))
    if not 0.0 < wn < math.inf:
        raise ValueError("eye and lookat must differ (by a finite distance)")
    up, _ = _unit(_vec3(vup, "vup"))
    # vup is made unit first, so this is a relative test: a tiny but valid vup is accepted.
    u, un = _unit(np.cross(up, w))
    if un <= 1e-12:
        raise ValueError("vup must be non-zero and not parallel to the view direction")
    v = np.cross(w, u)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = u, v, w
    m[:3, 3] = -m[:3, :3] @ eye_
    return m


def perspective(fov_degrees: float, aspect: float, near: float, far: float | None = None, *,
                reversed_z: bool = False, infinite_far: bool = False) -> np.ndarray:
    """Perspective projection to Vulkan clip space (see the module docstring).

    Derivation (view space right-handed, camera looking down −z, f = 1/tan(fov/2)):

    * w_clip = −z, so the division by w is the perspective divide and points
      in front of the camera (z < 0) have w > 0.
    * x_clip = (f/aspect)·x, so x_ndc = ±1 at the edges of the horizontal
      field of view, +x to the right.
    * y_clip = −f·y: Vulkan's framebuffer y points down, so a point above the
      axis (y > 0) must get y_ndc < 0 (the top rows). The flip is in the
      matrix, so the image is upright without a negative viewport height.
      Hence a triangle that is counter-clockwise as
      the camera sees it (y up) is counter-clockwise in the displayed image;
      Vulkan's signed-area rule (whose minus sign accounts for framebuffer y
      pointing down) makes it front-facing under
      ``VK_FRONT_FACE_COUNTER_CLOCKWISE``.
    * z_clip = A·z + B, so z_ndc = (A·z + B)/(−z). Standard depth wants
      z_ndc(−n) = 0 and z_ndc(−far) = 1, i.e. −A·n + B = 0 and
      −A·far + B = far, so A = −far/(far − n), B = −n·far/(far − n).
      Reversed-Z wants z_ndc(−n) = 1 and z_ndc(−far) = 0, i.e. −A·n + B = n
      and −A·far + B = 0, so A = n/(far − n), B = n·far/(far − n).
    * ``infinite_far``: the limit far → ∞ (``far`` is then ignored and may be
      None): standard A = −1, B = −n, so z_ndc = 1 − n/d at view distance d;
      reversed A = 0, B = n, so z_ndc = n/d. Nothing is clipped at any
      distance, and reversed with float depth keeps a relative precision of
      about 2⁻²³ at every d (the float's exponent follows n/d).
    """
    fov = float(fov_degrees)
    if not 0.0 < fov < 180.0:
        raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
    if not aspect > 0.0:
        raise ValueError(f"aspect must be > 0, got {aspect}")
    n = float(near)
    if infinite_far:
        if not 0.0 < n < math.inf:
            raise ValueError(f"need 0 < near (finite), got near={n}")
    else:
        fa = float("nan") if far is None else float(far)
        if not 0.0 < n < fa or not math.isfinite(fa):
            raise ValueError(f"need 0 < near < far (finite), got near={n}, far={fa}")
    f = 1.0 / math.tan(math.radians(fov) / 2.0)
    if infinite_far:
        a, b = (0.0, n) if reversed_z else (-1.0, -n)
    elif reversed_z:
        a, b = n / (fa - n), n * fa / (fa - n)
    else:
        a, b = -fa / (fa - n), -n * fa / (fa - n)
    return np.array([[f / aspect, 0.0, 0.0, 0.0],
                     [0.0, -f, 0.0, 0.0],
                     [0.0, 0.0, a, b],
                     [0.0, 0.0, -1.0, 0.0]])


def ndc_to_pixel(ndc_xy: ArrayLike, width: int, height: int) -> np.ndarray:
    """Vulkan viewport transform (viewport at 0,0 of full size): NDC -> pixels.

    x_pix = width·(x_ndc + 1)/2, y_pix = height·(y_ndc + 1)/2; x right, y down,
    so y_ndc = −1 is the top edge and the centre of pixel (i, j) is at
    (i + 0.5, j + 0.5).
    """
    p = np.asarray(ndc_xy, dtype=np.float64)
    if p.shape[-1] != 2:
        raise ValueError(f"ndc_xy must have a last axis of length 2, got shape {p.shape}")
    size = np.array([float(width), float(height)])
    return (p + 1.0) * 0.5 * size


def window_to_world(view: np.ndarray, projection: np.ndarray, width: int, height: int) -> np.ndarray:
    """The matrix taking (x, y, depth, 1), with x, y in pixels of a width × height
    viewport at the origin and depth in [0, 1], to the homogeneous world point
    that ``projection @ view`` maps there (divide by the last coordinate).

    Vulkan's viewport transform is x_window = (x_ndc + 1)·width/2, likewise y,
    and depth = z_ndc, so this is inverse(projection @ view) @ S with S taking
    window coordinates back to NDC."""
    to_ndc = np.array([[2.0 / width, 0.0, 0.0, -1.0],
                       [0.0, 2.0 / height, 0.0, -1.0],
                       [0.0, 0.0, 1.0, 0.0],
                       [0.0, 0.0, 0.0, 1.0]])
    return np.linalg.inv(projection @ view) @ to_ndc
