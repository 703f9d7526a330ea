"""Shaded pictures of exact views, from the item buffer alone (pure numpy).

Two-sided Lambert under a headlight (each pixel lit along its own ray) plus a little
ambient, a light warm object colour on a white background, and dark one-pixel outlines
where neighbouring pixels see different faces across a silhouette, a crease or a depth jump.
"""

from __future__ import annotations

import os

import numpy as np
from jaxtyping import Float

from .._geometry._camera import pixel_directions
from .._geometry._mesh import Mesh
from ._view import ExactView

OBJECT_RGB = np.array([0.96, 0.82, 0.62])
OUTLINE_RGB = np.array([0.16, 0.12, 0.10])
BACKGROUND_RGB = np.array([1.0, 1.0, 1.0])
AMBIENT = 0.22
CREASE_COS = np.cos(np.radians(40.0))  # normals turning by more than this draw a line
DEPTH_JUMP = 0.04  # depth step between neighbours, in bounding radii, that draws a line


def shade(mesh: Mesh, view: ExactView) -> Float[np.ndarray, "rows cols 3"]:
    """An RGB picture in [0, 1] of ``view`` (from `exact_view` on ``mesh``)."""
    ids = view.item_buffer
    hit = ids >= 0
    face = np.where(hit, ids, 0)
    rays = pixel_directions(view.camera)
    normals = mesh.face_normals[face]  # zero for degenerate faces: ambient only
    cos = np.abs(np.einsum("ijk,ijk->ij", normals, rays))
    light = AMBIENT + (1.0 - AMBIENT) * cos
    # depth along each ray from the face's plane; only where the plane is not edge-on
    to_face = mesh.vertices[mesh.faces[face, 0]] - view.camera.eye
    denom = np.einsum("ijk,ijk->ij", normals, rays)
    safe = np.abs(denom) > 1e-6
    far = 1e6  # finite stand-in for "no depth" (background, edge-on faces)
    depth = np.where(
        safe, np.einsum("ijk,ijk->ij", normals, to_face) / np.where(safe, denom, 1.0), far
    )
    depth = np.where(hit, depth / mesh.radius, far)

    rgb = np.where(hit[..., None], light[..., None] * OBJECT_RGB, BACKGROUND_RGB)
    rgb[_outlines(ids, normals, depth)] = OUTLINE_RGB
    return np.clip(rgb, 0.0, 1.0)


def _outlines(ids: np.ndarray, normals: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Pixels on a one-pixel line wherever a pixel and its right or lower neighbour see
    different faces and: one is background (the line goes on the object), the normals turn
    by more than 40 degrees, or the depth jumps (the line goes on the nearer pixel)."""
    mask = np.zeros(ids.shape, dtype=bool)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        sa, sb = tuple(a), tuple(b)
        differ = ids[sa] != ids[sb]
        bg_a, bg_b = ids[sa] < 0, ids[sb] < 0
        both = differ & ~bg_a & ~bg_b
        dot = np.einsum("ijk,ijk->ij", normals[sa], normals[sb])
        crease = both & (np.abs(dot) < CREASE_COS)
        da, db = depth[sa], depth[sb]
        jump = both & (np.abs(da - db) > DEPTH_JUMP * np.minimum(da, db).clip(1.0, None))
        a_near = da <= db
        mask[sa] |= (differ & bg_b & ~bg_a) | ((crease | jump) & a_near)
        mask[sb] |= (differ & bg_a & ~bg_b) | ((crease | jump) & ~a_near)
    return mask


def save_image(path: str | os.PathLike[str], rgb: Float[np.ndarray, "rows cols 3"]) -> None:
    """Write an RGB array in [0, 1] as an image (format from the extension; PNG usually)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.imsave(os.fspath(path), np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0))
