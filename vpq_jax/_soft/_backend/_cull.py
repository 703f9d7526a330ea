"""Culling for the host's forward kernel (`_numba_point.views`): an order of the point-form
faces in which chunks of `CHUNK` faces face alike, each chunk's normal cone, and the eyes
grouped into blocks of neighbours. numpy, and the counting sorts of `_geometry._sorting`.

On a closed mesh a face whose front the eye does not see has a = 0 (its back is inside),
and so does every face of a chunk whose faces all turn their backs to the eye. In the
order of a mesh file consecutive faces rarely face alike (lucy: 0.4% of its 64-face
chunks could be ruled out per eye), so `SoftModel.build` stores the point-form faces in
`face_order` (`_solid_angle.split_faces`: by the Morton cell of the unit normal, then of
the centroid), and the kernel tests each chunk's cone (`cones`,
`_numba_shared.chunk_flags`) once per eye and sums only the runs of chunks it cannot rule
out. On lucy at 2562 views that leaves 61% of the chunks (63% of the faces once gaps of
up to 3 chunks are bridged; a test that knew each face's side would leave 57% of the
chunks); the kernel then took 0.157 s, 0.228 s with cones that cull nothing, and the
per-eye kernel it replaced 0.242 s (1 thread, medians of 7 alternating calls).
Open meshes are not culled: both sides of their faces can be seen.

The sweep's eyes go to the kernel in blocks of up to `BLOCK` neighbours (`view_blocks`:
by a Morton code of their direction), and each block sums one tile of faces after the
other for all its eyes, so that a tile's face rows and the sample views' mask rows its
eyes share are read from memory once per block. On this 2-core machine that measured the
same as one eye at a time (the kernel is bound by arithmetic, not memory: the 3.2 MB of
lucy's face rows stay in the L3 cache); the blocks are the units the threads share out.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from ..._geometry._sorting import stable_order

# Point-form faces per culling chunk. The kernel takes it as an argument (`PointFaces`
# keeps the size its cones were built for): numba's on-disk cache does not notice a change
# of a constant imported from another module, and would run with the old one.
CHUNK = 64
BLOCK = 8  # eyes per block of the forward kernel
# Morton bits per coordinate of the face order: the unit normal's cell first, then the
# centroid's (3 x 5 + 3 x 10 bits); the view blocks' eye directions (3 x 10)
NORMAL_BITS, POSITION_BITS = 5, 10
# Cones are widened by these margins, so that float32 rounding in the kernel's test or in
# a face's N.(e - c) cannot cull a face the eye sees (normalised frame: radius 1)
ANGLE_MARGIN = 1e-3  # radians
OFFSET_MARGIN = 1e-4
# A cone that culls nothing (cos alpha = -2: beta > alpha never holds), in the order of the
# rows `cones` returns: axis x, y, z, centre x, y, z, cos and sin of the half-angle, offset
NEVER = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -2.0, 0.0, 0.0)


def morton(x: Float[np.ndarray, "n d"], bits: int) -> Int[np.ndarray, " n"]:
    """Morton (Z-order) code of points ``x`` in [-1, 1]^d (centroids in the normalised
    frame, unit vectors) on a grid of 2^bits cells per coordinate: bit b of coordinate j
    goes to bit d b + j."""
    top = (1 << bits) - 1
    q = np.clip(np.floor((x + 1.0) * 0.5 * top + 0.5), 0, top).astype(np.int64)
    d = q.shape[1]
    spread = _spread(bits, d)  # bit b of a cell index at bit d b
    code = np.zeros(len(q), np.int64)
    for j in range(d):
        code |= spread[q[:, j]] << j
    return code


def _spread(bits: int, d: int) -> Int[np.ndarray, " cells"]:
    """Per cell index v < 2^bits, its bits b moved to bits d b (a table: one gather per
    coordinate instead of one pass per bit: 1.09 s -> 0.24 s for 5 M points at 3 x 10
    bits)."""
    v = np.arange(1 << bits, dtype=np.int64)
    out = np.zeros_like(v)
    for b in range(bits):
        out |= ((v >> b) & 1) << (d * b)
    return out


def unit_normals(n: Float[np.ndarray, "faces 3"]) -> Float[np.ndarray, "faces 3"]:
    """N / |N| (0 for degenerate faces, N = 0)."""
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def face_order(n: Float[np.ndarray, "faces 3"], c: Float[np.ndarray, "faces 3"]) -> np.ndarray:
    """An order of faces (normals ``n``, centroids ``c``, normalised frame) in which
    consecutive faces face alike and lie close: by the Morton cell of the unit normal
    (`NORMAL_BITS`), then by that of the centroid. Normals first, because an eye a few
    radii away sees the back of a face mostly by its normal (lucy: 61% of the 64-face
    chunks left to sum per eye, against 67% for one Morton code of centroid and normal
    together)."""
    # np.lexsort((position, normal)), least significant key first, each by its own width
    order = stable_order(morton(c, POSITION_BITS), 1 << (3 * POSITION_BITS))
    normal = morton(unit_normals(n[order]), NORMAL_BITS)
    return order[stable_order(normal, 1 << (3 * NORMAL_BITS))]


def cones(
    n: Float[np.ndarray, "faces 3"], c: Float[np.ndarray, "faces 3"], chunk: int = CHUNK
) -> tuple[np.ndarray, ...]:
    """Per chunk of ``chunk`` consecutive faces, the 9 float32 rows `chunk_flags` reads:
    the unit axis a of its normals' cone, the mean p of its centroids c_i, the cosine and
    sine of the cone's half-angle and the largest offset N_i . (p - c_i) of its faces (unit
    normals; widened by the margins). Degenerate faces (N = 0, so a = 0) are left out; a
    chunk of only those, or whose normals cancel, culls nothing."""
    f = len(n)
    chunks = -(-f // chunk)
    pad = chunks * chunk - f
    u = np.concatenate([unit_normals(n), np.zeros((pad, 3))]).reshape(chunks, chunk, 3)
    pts = np.concatenate([c, np.repeat(c[-1:], pad, axis=0)]).reshape(chunks, chunk, 3)
    real = np.linalg.norm(u, axis=2) > 0
    total = u.sum(axis=1)
    norm = np.linalg.norm(total, axis=1, keepdims=True)
    axis = np.divide(total, norm, out=np.zeros_like(total), where=norm > 1e-12)
    cos_to_axis = np.where(real, np.einsum("cfi,ci->cf", u, axis), 1.0)
    alpha = np.arccos(np.clip(cos_to_axis.min(axis=1), -1.0, 1.0)) + ANGLE_MARGIN
    p = np.where(real[..., None], pts, 0.0).sum(axis=1) / np.maximum(real.sum(axis=1), 1)[:, None]
    offset = np.einsum("cfi,cfi->cf", u, p[:, None] - pts)  # 0 for degenerate faces
    offset = np.where(real, offset, -np.inf).max(axis=1) + OFFSET_MARGIN
    none = (norm[:, 0] <= 1e-12) | (alpha >= np.pi)
    rows = np.stack([*axis.T, *p.T, np.cos(alpha), np.sin(alpha), offset])  # kernel order
    rows[:, none] = np.asarray(NEVER)[:, None]
    return tuple(np.ascontiguousarray(rows, np.float32))


def never_cones(faces: int, chunk: int = CHUNK) -> tuple[np.ndarray, ...]:
    """Cones for ``faces`` faces in chunks of ``chunk`` that cull none (open meshes)."""
    chunks = -(-faces // chunk)
    return tuple(np.full(chunks, x, np.float32) for x in NEVER)


def view_blocks(
    eyes: Float[np.ndarray, "views 3"], threads: int
) -> tuple[Int[np.ndarray, " views"], Int[np.ndarray, " blocks_plus_1"]]:
    """(order, starts): the eyes ``order[starts[b]:starts[b + 1]]`` form block ``b``, up to
    `BLOCK` eyes whose directions are neighbours (consecutive in the Morton order of the
    unit direction), and at least ``threads`` blocks when there are that many eyes. A few
    eyes keep their order (the Morton code's numpy calls cost ~30 us)."""
    n = len(eyes)
    if n <= BLOCK:
        order = np.arange(n)
    else:
        u = eyes / np.maximum(np.linalg.norm(eyes, axis=1, keepdims=True), 1e-30)
        order = stable_order(morton(u, POSITION_BITS), 1 << (3 * POSITION_BITS))
    size = int(np.clip(-(-n // max(threads, 1)), 1, BLOCK))
    starts = np.append(np.arange(0, n, size), n).astype(np.int64)
    return order, starts
