"""The built-in town (``demo_mesh("town")``): streets between blocks of buildings, with
trees, cars and lamp posts, for cameras inside a scene; and a recorded-looking walkthrough
of it.

Units are metres, +y up, the ground's top at y = 0. Streets of `STREET` metres run along x
and z between 3 x 3 blocks of `BLOCK` metres; each block holds a few buildings (boxes,
some with a tower on top) whose heights come from a fixed seed, so the town is the same in
every process. Every part is a closed surface made with `trimesh.creation`; the buildings,
posts and trunks stand `_SINK` into the ground slab, so no two faces coincide (they
interpenetrate along the foot of each wall, which the exact pass follows).

`walkthrough` is a loop along the streets around the central block at eye height, with
the jitter of a hand-held recording (`JITTER` street widths in position, `TURN` degrees
in direction, seeded), as a (T, 6) array of eyes and viewing directions.
"""

from __future__ import annotations

import numpy as np
import trimesh
from jaxtyping import Float

STREET = 8.0  # width of a street, m
BLOCK = 24.0  # side of a block, m
BLOCKS = 3  # blocks a side
EYE_HEIGHT = 1.7  # of the walkthrough, m
JITTER = 0.3  # of the walkthrough: standard deviation, street widths (per horizontal axis)
TURN = 20.0  # of the walkthrough: standard deviation of the direction, degrees
_SINK = 0.2  # parts stand this far into the ground slab, m
_SLAB = 1.0  # thickness of the ground slab, m
_SEED = 7


def town(blocks: int = BLOCKS, crown: int = 2) -> trimesh.Trimesh:
    """The town: a ground slab, ``blocks`` x ``blocks`` blocks of buildings, and street
    furniture (`BLOCKS` = 3 by default: ~5k faces; 1 gives a small scene for tests). The
    trees' crowns are icospheres of ``crown`` subdivisions (20 4^crown faces each: 5 gives
    a town of ~250k faces, for benchmarks at scale)."""
    rng = np.random.default_rng(_SEED)
    parts = [_ground(blocks)]
    for i in range(blocks):
        for k in range(blocks):
            parts += _block(_block_origin(i, blocks), _block_origin(k, blocks), rng)
    parts += _furniture(rng, blocks, crown)
    mesh = trimesh.util.concatenate(parts)
    mesh.metadata["name"] = "demo:town"
    return mesh


def extent(blocks: int = BLOCKS) -> float:
    """Side of the built area: blocks and the streets between and around them, m."""
    return blocks * BLOCK + (blocks + 1) * STREET


def _block_origin(i: int, blocks: int = BLOCKS) -> float:
    """The low x (or z) of block ``i``, with the town centred on the origin."""
    return -0.5 * extent(blocks) + STREET + i * (BLOCK + STREET)


def street_centre(i: int, blocks: int = BLOCKS) -> float:
    """The centre line's x (or z) of street ``i`` (0 .. blocks)."""
    return -0.5 * extent(blocks) + 0.5 * STREET + i * (BLOCK + STREET)


def _box(lo: np.ndarray, hi: np.ndarray, turn: float = 0.0) -> trimesh.Trimesh:
    """A box from corner ``lo`` to corner ``hi``, turned by ``turn`` radians about +y."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    tf = trimesh.transformations
    place = tf.translation_matrix(0.5 * (lo + hi)) @ tf.rotation_matrix(turn, [0, 1, 0])
    return trimesh.creation.box(extents=hi - lo, transform=place)


def _upright(mesh: trimesh.Trimesh, at: np.ndarray) -> trimesh.Trimesh:
    """A z-axis primitive of `trimesh.creation` turned to +y and moved to ``at``."""
    tf = trimesh.transformations
    mesh.apply_transform(tf.translation_matrix(at) @ tf.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return mesh


def _ground(blocks: int) -> trimesh.Trimesh:
    half = 0.5 * extent(blocks) + 2.0
    return _box(np.array([-half, -_SLAB, -half]), np.array([half, 0.0, half]))


def _block(x0: float, z0: float, rng: np.random.Generator) -> list[trimesh.Trimesh]:
    """Four buildings on a 2 x 2 plan with a courtyard gap, some with a tower on top."""
    parts = []
    half = 0.5 * BLOCK
    gap = 2.0
    for a in range(2):
        for b in range(2):
            lo = np.array([x0 + a * half + (gap if a else 0.0), -_SINK, z0 + b * half])
            lo[2] += gap if b else 0.0
            size = half - gap
            height = float(rng.uniform(6.0, 22.0))
            hi = np.array([lo[0] + size, height, lo[2] + size])
            parts.append(_box(lo, hi))
            if rng.uniform() < 0.4:  # a tower set back on the roof
                inset = 0.25 * size
                top = np.array([hi[0] - inset, height + rng.uniform(3.0, 8.0), hi[2] - inset])
                parts.append(_box(np.array([lo[0] + inset, height - 0.5, lo[2] + inset]), top))
    return parts


def _furniture(rng: np.random.Generator, blocks: int, crown: int) -> list[trimesh.Trimesh]:
    """Trees, lamp posts and parked cars along the streets."""
    parts = []
    for s in range(blocks + 1):
        line = street_centre(s, blocks)
        for j in range(blocks):
            mid = _block_origin(j, blocks) + 0.5 * BLOCK
            side = 0.5 * STREET - 0.8
            # along x-streets (z = line) and z-streets (x = line), one of each per block
            parts.append(_tree(np.array([mid - 6.0, 0.0, line + side]), crown))
            parts.append(_post(np.array([line - side, 0.0, mid + 5.0])))
            turn = float(rng.uniform(-0.1, 0.1))
            car = np.array([mid + 4.0, 0.0, line - side + 0.2])
            parts.append(_box(car - [2.0, _SINK, 0.9], car + [2.0, 1.4, 0.9], turn))
    return parts


def _tree(at: np.ndarray, crown: int) -> trimesh.Trimesh:
    trunk = _upright(
        trimesh.creation.cylinder(radius=0.2, height=3.0, sections=12), at + [0, 1.3, 0]
    )
    top = trimesh.creation.icosphere(subdivisions=crown, radius=1.6)
    top.apply_translation(at + [0.0, 4.0, 0.0])
    return trimesh.util.concatenate([trunk, top])


def _post(at: np.ndarray) -> trimesh.Trimesh:
    pole = _upright(
        trimesh.creation.cylinder(radius=0.08, height=4.4, sections=8), at + [0, 2.0, 0]
    )
    lamp = _box(at + [-0.3, 4.1, -0.3], at + [0.3, 4.4, 0.3])
    return trimesh.util.concatenate([pole, lamp])


def walkthrough(
    frames: int = 80, seed: int = 0, blocks: int = BLOCKS
) -> Float[np.ndarray, "frames 6"]:
    """A recorded-looking loop around the central block (of a town of ``blocks`` blocks a
    side) along the streets' centre lines at eye height: rows of eye (3) and viewing
    direction (3, unit), looking ahead, with `JITTER` street widths of positional and
    `TURN` degrees of directional noise (``seed``). Some jittered frames come close to a
    wall or enter a parked car; smoothing repairs them."""
    c = blocks // 2
    lo, hi = street_centre(c, blocks), street_centre(c + 1, blocks)
    corners = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]])
    t = np.arange(frames) / frames * 4.0
    k = np.floor(t).astype(int)
    xz = corners[k] + (t - k)[:, None] * (np.roll(corners, -1, axis=0)[k] - corners[k])
    ahead = np.roll(corners, -1, axis=0)[k] - corners[k]
    ahead = ahead / np.linalg.norm(ahead, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    xz = xz + JITTER * STREET * rng.standard_normal(xz.shape)
    yaw = np.arctan2(ahead[:, 1], ahead[:, 0]) + np.radians(TURN) * rng.standard_normal(frames)
    pitch = np.radians(TURN) * 0.5 * rng.standard_normal(frames)
    eyes = np.column_stack([xz[:, 0], np.full(frames, EYE_HEIGHT), xz[:, 1]])
    dirs = np.column_stack(
        [np.cos(pitch) * np.cos(yaw), np.sin(pitch), np.cos(pitch) * np.sin(yaw)]
    )
    return np.hstack([eyes, dirs])
