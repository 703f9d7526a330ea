"""Culling for the host's forward kernel (`_numba_point.views`): an order of the point-form
faces in which chunks of `_layout.CHUNK` faces are coherent, each chunk's normal cone, and
the eyes grouped into blocks of neighbours. numpy only.

On a closed mesh a face whose front the eye does not see has a = 0 (its back is inside),
and so does every face of a chunk whose faces all turn their backs to the eye. The faces
of a mesh file are rarely in an order where consecutive faces face alike (lucy: a 32-face
chunk of its own order was wholly back-facing for ~5% of the eyes), so the host model
sorts its point-form faces by a Morton code of centroid and unit normal together
(`face_order`), and the kernel tests each chunk's cone and ball (`cones`,
`_numba_shared.chunk_flags`) once per eye and sums only the chunks it cannot rule out.
On lucy at 2562 views that leaves ~61% of the chunks (a test that knew each face's sign
and mask would leave ~54%). Open meshes keep their order and are not culled: both sides
of a face can be seen.

The sweep's eyes go to the kernel in blocks of up to `BLOCK` neighbours (`view_blocks`:
sorted by a Morton code of their direction), which sum one tile of faces after the other:
the tile's face rows and the sample views' mask rows they share are read from memory once
per block, not once per eye.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from ._layout import CHUNK

BLOCK = 8  # eyes per block of the forward kernel
MORTON_BITS = 10  # per coordinate: 6 x 10 bits fit an int64
# Cones are widened by these margins, so that float32 rounding in the kernel's test or in
# a face's N.(e - c) cannot cull a face the eye sees (normalised frame: radius 1)
ANGLE_MARGIN = 1e-3  # radians
RADIUS_MARGIN = 1e-4
# A cone that culls nothing (cos alpha = -2: beta > alpha never holds), in the order of the
# rows `cones` returns: axis x, y, z, centre x, y, z, cos and sin of the half-angle, radius
NEVER = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -2.0, 0.0, 0.0)


def morton(q: Int[np.ndarray, "n d"]) -> Int[np.ndarray, " n"]:
    """Morton (Z-order) code of integer coordinates in [0, 2^MORTON_BITS): bit b of
    coordinate j goes to bit d b + j."""
    d = q.shape[1]
    code = np.zeros(len(q), np.int64)
    for b in range(MORTON_BITS):
        for j in range(d):
            code |= ((q[:, j] >> b) & 1) << (d * b + j)
    return code


def _quantised(x: np.ndarray) -> np.ndarray:
    """Coordinates in [-1, 1] (centroids in the normalised frame, unit normals) as integers
    in [0, 2^MORTON_BITS)."""
    top = (1 << MORTON_BITS) - 1
    return np.clip(np.floor((x + 1.0) * 0.5 * top + 0.5), 0, top).astype(np.int64)


def unit_normals(n: Float[np.ndarray, "faces 3"]) -> Float[np.ndarray, "faces 3"]:
    """N / |N| (0 for degenerate faces, N = 0)."""
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def face_order(n: Float[np.ndarray, "faces 3"], c: Float[np.ndarray, "faces 3"]) -> np.ndarray:
    """An order of faces (normals ``n``, centroids ``c``, normalised frame) in which
    consecutive faces lie close and face alike: by the Morton code of (c, N / |N|)."""
    key = morton(_quantised(np.concatenate([c, unit_normals(n)], axis=1)))
    return np.argsort(key, kind="stable")


def cones(
    n: Float[np.ndarray, "faces 3"], c: Float[np.ndarray, "faces 3"]
) -> tuple[np.ndarray, ...]:
    """Per chunk of `CHUNK` consecutive faces, the 9 float32 rows `chunk_flags` reads:
    the unit axis of its normals' cone, the centre of the ball around its centroids, the
    cosine and sine of the cone's half-angle and the ball's radius (widened by the
    margins). Degenerate faces (N = 0, so a = 0) are left out; a chunk of only those
    culls nothing."""
    f = len(n)
    chunks = -(-f // CHUNK)
    pad = chunks * CHUNK - f
    u = np.concatenate([unit_normals(n), np.zeros((pad, 3))]).reshape(chunks, CHUNK, 3)
    p = np.concatenate([c, np.repeat(c[-1:], pad, axis=0)]).reshape(chunks, CHUNK, 3)
    real = np.linalg.norm(u, axis=2) > 0
    total = u.sum(axis=1)
    norm = np.linalg.norm(total, axis=1, keepdims=True)
    axis = np.divide(total, norm, out=np.zeros_like(total), where=norm > 1e-12)
    cos_to_axis = np.where(real, np.einsum("cfi,ci->cf", u, axis), 1.0)
    alpha = np.arccos(np.clip(cos_to_axis.min(axis=1), -1.0, 1.0)) + ANGLE_MARGIN
    centre = p.mean(axis=1)
    rho = np.linalg.norm(p - centre[:, None], axis=2).max(axis=1)
    rho = rho * (1.0 + RADIUS_MARGIN) + RADIUS_MARGIN
    # no axis (no real faces, or normals that cancel): a cone that culls nothing
    none = (norm[:, 0] <= 1e-12) | (alpha >= np.pi)
    rows = np.stack([*axis.T, *centre.T, np.cos(alpha), np.sin(alpha), rho])  # kernel order
    rows[:, none] = np.asarray(NEVER)[:, None]
    return tuple(np.ascontiguousarray(rows, np.float32))


def never_cones(faces: int) -> tuple[np.ndarray, ...]:
    """Cones for ``faces`` faces that cull no chunk (open meshes)."""
    chunks = -(-faces // CHUNK)
    return tuple(np.full(chunks, x, np.float32) for x in NEVER)


def view_blocks(
    eyes: Float[np.ndarray, "views 3"], threads: int
) -> tuple[Int[np.ndarray, " views"], Int[np.ndarray, " blocks_plus_1"]]:
    """(order, starts): the eyes ``order[starts[b]:starts[b + 1]]`` form block ``b``, up to
    `BLOCK` eyes whose directions are neighbours (consecutive in the Morton order of the
    unit direction), and at least ``threads`` blocks when there are that many eyes."""
    n = len(eyes)
    u = eyes / np.maximum(np.linalg.norm(eyes, axis=1, keepdims=True), 1e-30)
    order = np.argsort(morton(_quantised(u)), kind="stable")
    size = int(np.clip(-(-n // max(threads, 1)), 1, BLOCK))
    starts = np.append(np.arange(0, n, size), n).astype(np.int64)
    return order, starts
