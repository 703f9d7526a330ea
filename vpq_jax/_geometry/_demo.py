"""Built-in demo objects, made with `trimesh.creation` only (no files, no boolean operations).

``"mug"``: a hollow cup with wall thickness, open at the top, and a handle on the +x side:
the view matters (from above you see into it, from the side the handle shows or hides).
``"blocks"``: a few boxes and cylinders on a ground slab, so objects occlude each other.
``"town"``: streets between blocks of buildings, for cameras inside a scene (`_town`).
All stand on the xz plane with +y up, the cameras' default up, so side views are upright.
All are deterministic and free of degenerate faces.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ._town import town

DEMO_KINDS = ("mug", "blocks", "town")

# mug proportions (outer radius 1)
_RADIUS = 1.0
_HEIGHT = 2.2
_WALL = 0.1
_BOTTOM = 0.14
_HANDLE_ARC = 0.62  # radius of the handle's centre line (a half circle)
_HANDLE_TUBE = 0.11  # radius of the handle's cross-section
_HANDLE_DEPTH = 0.05  # how far the handle's end caps sit inside the wall (< _WALL)
# built z-up (trimesh.creation.revolve's axis), then turned so that z becomes y
_Z_TO_Y = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])


def demo_mesh(kind: str = "mug") -> trimesh.Trimesh:
    """A built-in demo mesh: ``"mug"`` (~2k faces), ``"blocks"`` (~0.5k faces) or
    ``"town"`` (`_town.town`).

    Raises:
        ValueError: ``kind`` is not one of `DEMO_KINDS`.
    """
    if kind == "mug":
        return _mug()
    if kind == "blocks":
        return _blocks()
    if kind == "town":
        return town()
    valid = ", ".join(repr(k) for k in DEMO_KINDS)
    raise ValueError(f"unknown demo mesh {kind!r}: valid kinds are {valid}")


def _cup_profile() -> np.ndarray:
    """Closed (radius, z) profile, counter-clockwise so the revolved normals face outwards:
    outer bottom (with a small bevel), outer wall, rounded rim, inner wall, inner bottom."""
    r, h, t, b = _RADIUS, _HEIGHT, _WALL, _BOTTOM
    bevel = 0.06
    rim = [  # half circle over the rim, from the outer wall to the inner wall
        (r - t / 2 + t / 2 * np.cos(a), h - t / 2 + t / 2 * np.sin(a))
        for a in np.linspace(0.0, np.pi, 7)
    ]
    pts = [
        (0.0, 0.0),
        (r - bevel, 0.0),
        (r, bevel),
        (r, h - t / 2),
        *rim,
        (r - t, b + 0.05),
        (r - t - 0.05, b),
        (0.0, b),
    ]
    return np.array(pts, dtype=np.float64)


def _mug() -> trimesh.Trimesh:
    cup = trimesh.creation.revolve(_cup_profile(), sections=64)
    # The handle: a tube revolved over half a turn about z (a half torus, capped), turned
    # into the xz plane so that it runs from below to above along +x. Its ends leave the
    # centre line's circle perpendicular to the diameter, i.e. horizontally, so the caps are
    # vertical discs; they sit _HANDLE_DEPTH inside the outer wall, within its thickness.
    circle = np.linspace(0.0, 2 * np.pi, 13)[:-1]
    ring = np.stack([_HANDLE_ARC + _HANDLE_TUBE * np.cos(circle), _HANDLE_TUBE * np.sin(circle)], 1)
    closed = np.vstack([ring, ring[:1]])  # counter-clockwise: normals outwards
    # revolve(cap=True) needs shapely; the two end discs are simple fans, built by hand.
    half_torus = trimesh.util.concatenate(
        [
            trimesh.creation.revolve(closed, angle=np.pi, sections=24),
            _disc_fan(ring, side=1.0),
            _disc_fan(ring, side=-1.0),
        ]
    )
    to_xz = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    upright = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    place = trimesh.transformations.translation_matrix(
        [_RADIUS - _HANDLE_DEPTH, 0.0, 0.5 * _HEIGHT + 0.05]
    )
    half_torus.apply_transform(place @ upright @ to_xz)
    mug = trimesh.util.concatenate([cup, half_torus])
    mug.apply_transform(_Z_TO_Y)
    mug.metadata["name"] = "demo:mug"
    return mug


def _disc_fan(ring: np.ndarray, side: float) -> trimesh.Trimesh:
    """Fan over a (radius, z) ring placed in the y = 0 plane at x = side * radius, facing -y
    (both ends of a half turn about z from +x to -x face -y)."""
    pts = np.column_stack([side * ring[:, 0], np.zeros(len(ring)), ring[:, 1]])
    verts = np.vstack([pts.mean(axis=0), pts])
    n = len(ring)
    faces = np.column_stack([np.zeros(n, int), 1 + np.arange(n), 1 + (np.arange(n) + 1) % n])
    disc = trimesh.Trimesh(verts, faces, process=False)
    if disc.face_normals[0, 1] > 0:
        disc.invert()
    return disc


def _blocks() -> trimesh.Trimesh:
    tf = trimesh.transformations
    parts = [
        trimesh.creation.box(
            extents=[4.0, 3.0, 0.2], transform=tf.translation_matrix([0, 0, -0.1])
        ),
        trimesh.creation.box(
            extents=[1.0, 1.0, 1.6], transform=tf.translation_matrix([-1.0, 0.4, 0.8])
        ),
        trimesh.creation.box(
            extents=[1.4, 0.6, 0.6],
            transform=tf.translation_matrix([0.6, -0.7, 0.3]) @ tf.rotation_matrix(0.4, [0, 0, 1]),
        ),
        trimesh.creation.cylinder(
            radius=0.45, height=1.1, sections=32, transform=tf.translation_matrix([0.9, 0.6, 0.55])
        ),
        trimesh.creation.cylinder(
            radius=0.25, height=2.0, sections=24, transform=tf.translation_matrix([-0.2, -0.3, 1.0])
        ),
        trimesh.creation.box(
            extents=[0.5, 0.5, 0.5],
            transform=tf.translation_matrix([-1.0, 0.4, 1.85]) @ tf.rotation_matrix(0.6, [0, 0, 1]),
        ),
    ]
    scene = trimesh.util.concatenate(parts)
    scene.apply_transform(_Z_TO_Y)
    scene.metadata["name"] = "demo:blocks"
    return scene
