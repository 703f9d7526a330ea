"""Viewpoints: unit directions on the sphere and eyes on the viewpoint sphere."""

from __future__ import annotations

import numpy as np
import trimesh
from jaxtyping import Float

from .._compat import renamed
from .._constants import tol
from .._errors import CameraError
from .._memory import require_sphere_points
from ._mesh import Mesh

DEFAULT_DISTANCE_FACTOR = 3.0
_TOO_FAR = (
    "solid angles, ~ (radius / distance)^2, would underflow float32, and the view is a "
    "parallel projection long before"
)
ICOSPHERE_COUNTS = {12: 0, 42: 1, 162: 2, 642: 3, 2562: 4, 10242: 5}


def sphere_points(n: int, kind: str = "fibonacci") -> Float[np.ndarray, "n 3"]:
    """``n`` unit directions spread over the sphere.

    Args:
        n: number of directions (for ``kind="icosphere"`` one of 12, 42, 162, 642, 2562, 10242).
        kind: ``"fibonacci"`` (golden-angle spiral, any n >= 1) or ``"icosphere"`` (vertices
            of a subdivided icosahedron, trimesh's order).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    require_sphere_points(n)
    if kind == "fibonacci":
        i = np.arange(n, dtype=np.float64) + 0.5
        z = 1.0 - 2.0 * i / n
        phi = i * np.pi * (3.0 - np.sqrt(5.0))
        rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
        return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    if kind == "icosphere":
        if int(n) not in ICOSPHERE_COUNTS:
            raise ValueError(
                f"icosphere has no {n}-point version; use one of {sorted(ICOSPHERE_COUNTS)}"
            )
        v = trimesh.creation.icosphere(subdivisions=ICOSPHERE_COUNTS[int(n)]).vertices
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    raise ValueError(f"unknown sphere point kind {kind!r}: use 'fibonacci' or 'icosphere'")


@renamed(distance_factor="distance")
def viewpoints(
    mesh: Mesh,
    directions: Float[np.ndarray, "n 3"],
    distance: float = DEFAULT_DISTANCE_FACTOR,
) -> Float[np.ndarray, "n 3"]:
    """Eyes ``center + distance * radius * direction`` (directions are normalised;
    ``distance`` in bounding radii, once ``distance_factor``)."""
    # the messages keep the old name: the CLI's --distance-factor and scripts match them
    if not np.isfinite(distance) or distance <= 1.0 + tol.eye_margin:
        raise CameraError(
            f"distance_factor must be > 1 (eyes outside the bounding sphere), got {distance}"
        )
    if distance > tol.max_eye_distance:
        raise CameraError(
            f"distance_factor must be at most {tol.max_eye_distance:g} (bounding radii), got "
            f"{distance:g}: {_TOO_FAR}"
        )
    d = np.asarray(directions, dtype=np.float64)
    if d.shape == (3,):
        d = d[None]
    if d.ndim != 2 or d.shape[1] != 3:
        raise CameraError(f"directions must have shape (n, 3) or (3,), got {d.shape}")
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.all(np.isfinite(d)) or not np.all(norm > 0):
        raise CameraError("directions must be finite and non-zero")
    return mesh.center + distance * mesh.radius * d / norm


def check_eye(mesh: Mesh, eye: Float[np.ndarray, "3"], name: str = "eye") -> np.ndarray:
    """Return ``eye`` as float64 (3,); raise `CameraError` if it is not a point outside the
    bounding sphere."""
    e = np.asarray(eye, dtype=np.float64)
    if e.shape != (3,):
        raise CameraError(f"{name} must have shape (3,), got {e.shape}")
    if not np.all(np.isfinite(e)):
        raise CameraError(f"{name} must be finite, got {e.tolist()}")
    with np.errstate(over="ignore"):
        dist = float(np.linalg.norm(mesh.local(e)))  # in bounding radii
    if dist <= 1.0 + tol.eye_margin:
        raise CameraError(
            f"{name} {e.tolist()} is inside the bounding sphere (distance "
            f"{dist * mesh.radius:.4g} from the centre, radius {mesh.radius:.4g}): cameras "
            "must be outside the object"
        )
    if dist > tol.max_eye_distance:
        far = f"{dist:.3g}" if np.isfinite(dist) else "more than 1e308"
        raise CameraError(
            f"{name} {e.tolist()} is {far} bounding radii from the centre, farther than the "
            f"{tol.max_eye_distance:g} supported: {_TOO_FAR}"
        )
    return e
