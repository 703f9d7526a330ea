"""Pinhole camera looking at a target: basis, field of view, pixel rays, pixel solid angles.

Image convention: square, ``resolution`` pixels a side, row 0 at the top. The pixel
(row i, column j) has its centre at ``x = j + 1/2 - R/2``, ``y = R/2 - (i + 1/2)`` from the
principal point, in pixels; the focal length in pixels is ``f = (R/2) / tan(fov/2)`` with
``fov`` the full vertical (= horizontal) angle.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from .._errors import CameraError
from ._mesh import Mesh
from ._pose import Pose, check_fov
from ._viewpoints import check_eye

_WORLD_UPS = (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]))


@dataclasses.dataclass(frozen=True)
class Camera:
    """A square pinhole camera. ``right, up, forward`` are orthonormal with
    ``right x up = -forward`` (OpenGL's convention: (right, up, -forward) is right-handed)."""

    eye: Float[np.ndarray, "3"]
    target: Float[np.ndarray, "3"]
    fov: float  # full vertical angle, degrees
    resolution: int
    right: Float[np.ndarray, "3"]
    up: Float[np.ndarray, "3"]
    forward: Float[np.ndarray, "3"]

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.resolution / np.tan(np.radians(self.fov) / 2)


def fitted_fov(mesh: Mesh, eye: np.ndarray, target: np.ndarray) -> float:
    """Smallest full fov (degrees) whose image holds the whole bounding sphere.

    For ``target = center`` this is ``2 asin(radius / |eye - center|)``.
    """
    to_c = mesh.center - eye
    dist = np.linalg.norm(to_c)
    fwd = target - eye
    # atan2(|a x b|, a.b) is exact for parallel vectors, where arccos of the ratio is not
    off = np.arctan2(np.linalg.norm(np.cross(to_c, fwd)), np.dot(to_c, fwd))
    half = off + np.arcsin(min(1.0, mesh.radius / dist))
    if half >= np.radians(89.5):
        raise CameraError(
            "the bounding sphere cannot be fitted in the image from this eye and target "
            f"(needs a fov of {np.degrees(2 * half):.1f} degrees); give fov explicitly"
        )
    return float(np.degrees(2 * half))


def make_camera(
    mesh: Mesh,
    eye: Float[np.ndarray, "3"],
    *,
    resolution: int = 512,
    fov: float | None = None,
    target: Float[np.ndarray, "3"] | None = None,
    up: Float[np.ndarray, "3"] | None = None,
) -> Camera:
    """Validate the camera arguments and build the camera.

    ``target`` defaults to the bounding sphere's centre; ``fov=None`` fits the bounding
    sphere exactly; ``up`` defaults to +y (or +z when looking along y).
    """
    e = check_eye(mesh, eye)
    t = mesh.center.copy() if target is None else np.asarray(target, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise CameraError(f"target must be a finite point of shape (3,), got {t.tolist()}")
    check_side(resolution)
    fwd = t - e
    if np.linalg.norm(fwd) <= 0:
        raise CameraError("target coincides with the eye")
    fwd = fwd / np.linalg.norm(fwd)
    fov = check_fov(fitted_fov(mesh, e, t) if fov is None else fov)
    right, cam_up = _basis(fwd, up)
    return Camera(e, t, fov, check_side(resolution), right, cam_up, fwd)


def check_side(resolution: object) -> int:
    """An image's side in pixels, an integer in [1, 16384]; `CameraError` otherwise."""
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)):
        raise CameraError(f"resolution must be an integer, got {resolution!r}")
    if not 1 <= resolution <= 16384:
        raise CameraError(f"resolution must be between 1 and 16384 pixels, got {resolution}")
    return int(resolution)


def pose_camera(pose: Pose, resolution: int = 512) -> Camera:
    """The square camera of a free-space `Pose` (its eye, direction, fov and up hint),
    ``resolution`` pixels a side; its target is one unit ahead of the eye."""
    right, cam_up = _basis(pose.direction, pose.up)
    target = pose.eye + pose.direction
    return Camera(pose.eye, target, pose.fov, check_side(resolution), right, cam_up, pose.direction)


def frustum_solid_angle(fov, xp=np):
    """Solid angle of a square image's frustum of full angle ``fov`` (degrees) each way:
    4 asin(sin^2(fov / 2)) (a rectangular pyramid of half-angles a, b: 4 asin(sin a sin b));
    ``xp=jnp`` for a traced fov (the free-space soft model)."""
    s = xp.sin(xp.radians(fov) / 2)
    out = 4.0 * xp.arcsin(s * s)
    return float(out) if xp is np else out


def _basis(fwd: np.ndarray, up: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    candidates = _WORLD_UPS if up is None else (np.asarray(up, dtype=np.float64),)
    for u in candidates:
        if u.shape != (3,) or not np.all(np.isfinite(u)) or not np.any(u):
            raise CameraError(
                f"up must be a finite non-zero vector of shape (3,), got {u.tolist()}"
            )
        right = np.cross(fwd, u)
        n = np.linalg.norm(right)
        if n > 1e-6 * max(np.linalg.norm(u), 1e-300):
            right = right / n
            return right, np.cross(right, fwd)
    raise CameraError("up is parallel to the viewing direction")


def pixel_offsets(resolution: int) -> Float[np.ndarray, " resolution"]:
    """Pixel-centre offsets from the principal point along one axis (pixels)."""
    return np.arange(resolution, dtype=np.float64) + 0.5 - resolution / 2


def pixel_solid_angle(f: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Solid angle of the 1x1 pixels centred at offsets (x, y) (pixels) from the principal
    point, focal length f: ``f / (x^2 + y^2 + f^2)^(3/2)``."""
    r2 = x * x + y * y + f * f
    return f / (r2 * np.sqrt(r2))


def pixel_solid_angles(camera: Camera) -> Float[np.ndarray, "rows cols"]:
    """Solid angle of each pixel (`pixel_solid_angle`)."""
    x = pixel_offsets(camera.resolution)
    return pixel_solid_angle(camera.focal, x[None, :], x[:, None])


def pixel_directions(camera: Camera) -> Float[np.ndarray, "rows cols 3"]:
    """Unit ray directions through the pixel centres (world frame)."""
    f = camera.focal
    x = pixel_offsets(camera.resolution)
    d = (
        x[None, :, None] * camera.right
        - x[:, None, None] * camera.up  # row 0 at the top: y = -x_row
        + f * camera.forward
    )
    return d / np.linalg.norm(d, axis=-1, keepdims=True)
