"""The exact pass along a camera path: every measure per frame, and the cumulative
fraction of the surface area seen."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from jaxtyping import Float

from .._exact._render import shade
from .._exact._sweep import view_measures
from .._exact._view import exact_views
from .._geometry._mesh import Mesh


def exact_frames(
    mesh: Mesh,
    eyes: Float[np.ndarray, "T 3"],
    up: Float[np.ndarray, "T 3"] | None = None,
    *,
    resolution: int | str = "auto",
    errors: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Exact measures at every frame of a path, converged under ``resolution="auto"`` (else
    those of an item buffer of that side).

    Returns a dict of (T,) arrays: "kl", "entropy", "entropy_background", "heuristic",
    "visible_faces", with ``errors`` their "<measure>_error" estimates (`view_measures`),
    and "coverage": the fraction of the total area of the non-degenerate faces seen in
    frames 0..t (a face is seen where its exact solid angle is positive: any part of it
    visible when converged, at least one pixel in an item buffer)."""
    eyes = np.asarray(eyes, np.float64)
    ups = [None] * len(eyes) if up is None else list(np.asarray(up, np.float64))
    area = np.where(mesh.degenerate, 0.0, mesh.face_areas)
    seen = np.zeros(mesh.num_faces, bool)
    rows: list[dict[str, float]] = []
    for i, e in enumerate(eyes):
        view = next(exact_views(mesh, e[None], resolution=resolution, up=ups[i]))
        rows.append(view_measures(mesh, view, errors=errors))
        seen |= view.solid_angles > 0
        rows[-1]["coverage"] = float(area[seen].sum() / area.sum())
        if progress is not None:
            progress(i + 1, len(eyes))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def render_frames(
    mesh: Mesh,
    eyes: Float[np.ndarray, "T 3"],
    up: Float[np.ndarray, "T 3"],
    size: int = 256,
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """Shaded renders (T, size, size, 3) uint8 of every frame, each with its up vector."""
    out = np.empty((len(eyes), size, size, 3), np.uint8)
    for i, (e, u) in enumerate(zip(np.asarray(eyes), np.asarray(up), strict=True)):
        view = next(exact_views(mesh, e[None], resolution=size, up=u))
        out[i] = np.round(255 * shade(mesh, view)).astype(np.uint8)
        if progress is not None:
            progress(i + 1, len(eyes))
    return out


def render_poses(
    mesh: Mesh, poses: list, size: int = 256, progress: Callable[[int, int], None] | None = None
) -> np.ndarray:
    """Shaded renders (T, size, size, 3) uint8 of free-space poses (`vq.Pose`)."""
    out = np.empty((len(poses), size, size, 3), np.uint8)
    for i, pose in enumerate(poses):
        view = next(exact_views(mesh, [pose], resolution=size))
        out[i] = np.round(255 * shade(mesh, view)).astype(np.uint8)
        if progress is not None:
            progress(i + 1, len(poses))
    return out


def seen_fraction(mesh: Mesh, pixel_counts: Float[np.ndarray, "views faces"]) -> float:
    """Fraction of the (non-degenerate) surface area seen by any of the views."""
    area = np.where(mesh.degenerate, 0.0, mesh.face_areas)
    seen = (np.asarray(pixel_counts) > 0).any(axis=0)
    return float(area[seen].sum() / area.sum())
