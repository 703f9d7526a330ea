"""The soft model's occlusion masks, built coarse to fine and streamed into their final
arrays.

The sample views are ordered coarse to fine (greedy farthest-point order: every prefix is
spread over the sphere) and processed in levels, prefixes doubling in size from about a
hundred (`levels`). From the views of the first level every point casts its ray.
In a later level a point casts only where its neighbouring, already decided sample views
disagree: if the `NEIGHBOURS` nearest of them all see the same side of its face as this
view and agree on whether the point sees them, the point takes that answer without a
ray (``rays="adaptive"``; ``rays="all"`` casts every ray). Eyes that graze a face (within
half the band the grazing fill reads, `CAST_BAND`) always cast. Visibility changes where an
occluder's silhouette crosses the point's sky; a level's neighbours are spread at most its
spacing apart, so only occluders narrower than that spacing on the point's sky can be
missed (measured: `bench/soft_accuracy.py`, and the fraction of wrong entries against
casting every ray: tests/test_masks.py).

Memory. Nothing of size (views x faces) is held but the masks themselves (uint8, in the
model's internal face order): the points' bits (1 bit per point and view), a few rays per
thread and per-face rows. The unmeasured entries are filled in place (the rule of
`_occlusion`'s docstring, `_mask_kernels.grazing_fill`, recomputing n . (E - c) rather
than storing it).
"""

from __future__ import annotations

import dataclasses
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from jaxtyping import Float, Int, UInt8

from .._geometry._mesh import Mesh
from .._geometry._sorting import stable_order
from .._memory import RAY_CHUNK
from . import _mask_kernels as kern
from ._backend._cull import POSITION_BITS, morton
from ._occlusion import LEVELS, OFFSET, sample_points

NEIGHBOURS = 3  # decided sample views a point's answer is inferred from (at most 3)
# The first level, cast in full, has at most 2 * COARSE_MIN sample views (`levels`). At 32
# (a first level of 41 views for a model of 642) the chair's KL regret was 2.33 % of range
# against 0.14 % (2562 views) and 0.86 % (642) at 80, which costs lucy 4 % more rays. Above
# `COARSE_RAYS` / 80 points (the meshes of millions of faces, one point per face) it falls
# to COARSE_RAYS / points, at least `COARSE_FLOOR`: 150 views of a 5.24 M-face
# icosphere were 262 M rays, two thirds of its build's.
COARSE_MIN = 80
COARSE_RAYS = 8_000_000
COARSE_FLOOR = 20


# A point always casts from an eye within this fraction of the band its level's grazing
# fill reads (`cast`). Over the eight meshes of bench/soft_accuracy.py, the search model's
# rho and regret against the converged exact values were those of the whole band (1) to
# the third decimal at 0.5, with 16-26 % fewer rays (lucy 4.24 -> 3.56 M, the bunny 3.66
# -> 2.93 M, the testscene 4.44 -> 3.27 M); at 0 too on the chair, the knot and the
# testscene, the most sensitive ones. Half keeps a guard band at the silhouette, where
# visibility is ragged (an earlier build, with the final model's band at every level,
# had the chair's KL regret at 2.3 %).
CAST_BAND = 0.5


def coarse_min(points: int) -> int:
    """`COARSE_MIN` for a build of ``points`` surface points."""
    return int(np.clip(COARSE_RAYS // max(int(points), 1), COARSE_FLOOR, COARSE_MIN))


RAYS = ("adaptive", "all")


@dataclasses.dataclass
class MaskStats:
    """What a build cast: rays, and the (point, view) pairs that needed an answer."""

    rays: int = 0
    pairs: int = 0


def coarse_to_fine(dirs: Float[np.ndarray, "m 3"]) -> Int[np.ndarray, " m"]:
    """Greedy farthest-point order of unit vectors ``dirs``, from ``dirs[0]``
    (`_mask_kernels.farthest_order`)."""
    return kern.farthest_order(np.ascontiguousarray(dirs, np.float64))


def levels(m: int, base: int | None = None, first: int = COARSE_MIN) -> list[tuple[int, int]]:
    """[lo, hi) ranges of the coarse-to-fine order processed together: prefixes that
    double up to ``base`` (default ``m``) from at most 2 * ``first``, then on up to
    ``m``. A model can stop at any prefix (`SoftModel.build(min_samples=base)`)."""
    base = m if base is None else min(int(base), m)
    down = [base]
    while down[-1] > 2 * first:
        down.append(-(-down[-1] // 2))
    his = down[::-1]
    while his[-1] < m:
        his.append(min(m, 2 * his[-1]))
    return list(zip([0, *his[:-1]], his, strict=True))


@dataclasses.dataclass
class _Builder:
    """The arrays one build shares between its threads (normalised frame)."""

    scene: object
    points: Float[np.ndarray, "points 3"]
    planes: Float[np.ndarray, "4 points"]  # the surface at each point: n, n . p
    starts: Int[np.ndarray, " faces_plus_1"]  # face f's points: cols[starts[f]:starts[f+1]]
    cols: Int[np.ndarray, " entries"]
    nx: Float[np.ndarray, " faces"]  # the face normals' components (internal order)
    ny: Float[np.ndarray, " faces"]
    nz: Float[np.ndarray, " faces"]
    nc: Float[np.ndarray, " faces"]  # n . c
    closed: bool
    bits: UInt8[np.ndarray, "views bytes"]
    front: UInt8[np.ndarray, "views faces"]
    back: UInt8[np.ndarray, "views faces_or_0"]
    local: threading.local = dataclasses.field(default_factory=threading.local)

    def view(
        self, j: int, eye: np.ndarray, near_eyes: np.ndarray, near_rows: np.ndarray, margin: float
    ) -> tuple[int, int]:
        """Decide row ``j`` of the bits and the masks; returns (rays cast, pairs)."""
        need, idx, org, dirs, dists, sides = self._buffers()
        row = self.bits[j]
        pairs = kern.plan_rays(
            eye, near_eyes, near_rows, self.bits, self.starts, self.cols,
            self.nx, self.ny, self.nz, self.nc, self.planes, self.closed, margin, need, row,
            sides,
        )  # fmt: skip
        rays, cursor = 0, 0
        while cursor < len(need):  # in chunks of `RAY_CHUNK` rays: bounded buffers
            n, cursor = kern.emit_rays(
                eye, self.points, need, cursor, OFFSET, idx, org, dirs, dists
            )
            if n:
                hits = self.scene.run(org[:n], dirs[:n], dists=dists[:n], query="OCCLUDED")
                kern.record_rays(np.asarray(hits), idx, n, row)
                rays += n
        kern.face_levels(row, self.starts, self.cols, sides, LEVELS, self.front[j], self.back[j])
        return rays, pairs

    def _buffers(self) -> tuple[np.ndarray, ...]:
        """This thread's buffers: the points' marks, a chunk of rays (point indices,
        origins, directions, lengths) and the faces' n . (E - c)."""
        held = getattr(self.local, "buffers", None)
        if held is None:
            p = len(self.points)
            r = min(p, RAY_CHUNK)
            held = self.local.buffers = (
                np.zeros(p, np.uint8),
                np.empty(r, np.int64),
                np.empty((r, 3), np.float32),
                np.empty((r, 3), np.float32),
                np.empty(r, np.float32),
                np.empty(len(self.nc), np.float64),
            )
        return held


class MaskBuild:
    """Masks of the sample eyes ``eyes`` (normalised frame), decided level by level
    (`levels`) in the coarse-to-fine order, which is the order of the rows: the first n
    rows are the masks of a model of n sample views. Use as a context manager (it holds
    the casting threads)."""

    def __init__(
        self, mesh, eyes, order, closed, count, seed, threads=2, rays="adaptive", corners=False
    ):
        if rays not in RAYS:
            raise ValueError(f"rays must be one of {RAYS}, got {rays!r}")
        from .._exact._view import renderer

        dirs = eyes / np.linalg.norm(eyes, axis=1, keepdims=True)
        self.seq = coarse_to_fine(dirs)  # row r holds the sample eye eyes[seq[r]]
        self.eyes = np.ascontiguousarray(eyes[self.seq], np.float64)
        self.dirs = dirs[self.seq]
        scene = renderer(mesh).scene
        self.builder = _builder(mesh, self.eyes, order, closed, count, seed, corners, scene)
        self.rays, self.threads, self.stats = rays, max(1, int(threads)), MaskStats()
        self.pool = ThreadPoolExecutor(self.threads)

    def __enter__(self) -> MaskBuild:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown()

    def cast(self, lo: int, hi: int, reach: float) -> None:
        """Decide rows ``lo:hi`` (one level: rows before ``lo`` are decided); eyes within
        `CAST_BAND` ``reach`` of a point's silhouette always cast (``reach``: the band the
        level's grazing fill reads)."""
        margin = CAST_BAND * reach
        known = lo if self.rays == "adaptive" else 0
        k = min(NEIGHBOURS, known)
        dirs, eyes = self.dirs, self.eyes
        near = np.empty((hi - lo, k), np.int64)
        for a in range(lo, hi, 64):  # in chunks: the similarities are (views, known)
            b = min(hi, a + 64)
            sims = dirs[a:b] @ dirs[:known].T
            near[a - lo : b - lo] = np.argsort(-sims, axis=1, kind="stable")[:, :k]

        def one(j: int) -> tuple[int, int]:
            rows = near[j - lo]
            return self.builder.view(j, eyes[j], eyes[rows], rows, margin)

        for n, pairs in self.pool.map(one, range(lo, hi)):
            self.stats.rays += n
            self.stats.pairs += pairs

    def masks(self, n: int, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """The front and back masks of the first ``n`` rows (views of the build's arrays),
        their unmeasured entries filled from those rows alone."""
        b = self.builder
        front, back = b.front[:n], b.back[:n]
        _fill(b, self.eyes[:n], front, back, reach, self.pool, self.threads)
        return front, back


ALIGN = 64  # bytes: XLA on CPU takes such a numpy buffer without copying it


def aligned_zeros(shape: tuple[int, int]) -> UInt8[np.ndarray, "rows cols"]:
    """A zeroed uint8 array whose data starts on an `ALIGN`-byte boundary, so that
    `jax.device_put` on the CPU uses its buffer rather than a copy (the masks are the
    model's largest arrays: one copy would double the build's peak). Zeroed by the
    allocator (calloc): rows never written take no memory."""
    n = int(np.prod(shape))
    raw = np.zeros(n + ALIGN, np.uint8)
    lo = (-raw.ctypes.data) % ALIGN
    return raw[lo : lo + n].reshape(shape)


def mask_points(
    mesh: Mesh, count: int, seed: int = 0, corners: bool = True
) -> tuple[
    Float[np.ndarray, "points 3"],
    Float[np.ndarray, "4 points"],
    Int[np.ndarray, " faces_plus_1"],
    Int[np.ndarray, " n"],
]:
    """The points whose rays decide the masks (normalised frame), the surface's plane at
    each (rows n_x, n_y, n_z, n . p; `_mask_kernels.plan_rays`) and, per face, which of
    them it averages (CSR: face f's are ``cols[starts[f]:starts[f + 1]]``, mesh order).

    ``count`` area-weighted points set the density: a face whose share of them is at
    least one gets its own surface points (`sample_points`); a smaller face is sampled
    (with ``corners``; else it gets one surface point too, as `sample_points` gives)
    at those of its corners (vertices merged by position) that belong to a cover of the
    small faces (`_mask_kernels.cover_corners`: each such face has one corner or more in
    it, shared with its neighbours). On a fine mesh that is about a sixth of the faces'
    count in points. If the cover had more vertices than the small faces (a soup of
    separate triangles), they get one surface point each instead. Degenerate faces get
    none."""
    valid = ~mesh.degenerate
    small = valid & (mesh.area_fractions * count < 1.0) & corners
    cover = np.zeros(0, np.int64)
    if small.any():
        from .._exact._view import renderer

        # the renderer's merge, found once per mesh (the exact pass uses it too)
        corner, verts = renderer(mesh).merged()
        faces = np.flatnonzero(small)
        faces = faces[np.argsort(morton(mesh.local(mesh.centroids[faces]), POSITION_BITS))]
        ends = corner[faces].reshape(-1)  # vertex -> its small faces, as CSR
        by_vertex = stable_order(ends, len(verts))
        first = np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=len(verts)))])
        chosen = kern.cover_corners(corner, faces, first, faces[by_vertex // 3])
        cover = np.flatnonzero(chosen)
        if len(cover) > len(faces):
            small[:], cover = False, cover[:0]
    own = valid & ~small
    if small.any():
        pts, owner = sample_points(mesh, _own_count(mesh, count, own), seed, faces=own)
    else:
        pts, owner = sample_points(mesh, count, seed)
    lens = np.bincount(owner, minlength=mesh.num_faces)
    if len(cover):
        at_small = corner[small]
        picked = chosen[at_small]  # (small faces, 3): which corners are in the cover
        lens[small] = picked.sum(axis=1)
    starts = np.concatenate([[0], np.cumsum(lens)])
    cols = np.empty(starts[-1], np.int64)
    at_own = np.repeat(own, lens)
    cols[at_own] = np.arange(len(pts))
    normals = mesh.face_normals[owner]
    if len(cover):
        slot = np.empty(len(chosen), np.int64)  # each cover vertex's place in ``cover``
        slot[cover] = np.arange(len(cover))
        cols[~at_own] = len(pts) + slot[at_small[picked]]
        pts = np.concatenate([pts, verts[cover]])
        normals = np.concatenate([normals, _corner_normals(mesh, at_small, small, cover)])
    planes = np.concatenate([normals, np.einsum("ij,ij->i", normals, pts)[:, None]], axis=1)
    # in Morton order: consecutive rays start close and meet the same geometry (lucy's
    # build: 10 % faster than in the mesh's vertex order)
    seq = stable_order(morton(pts, POSITION_BITS), 1 << (3 * POSITION_BITS))
    rank = np.empty_like(seq)
    rank[seq] = np.arange(len(seq))
    return (
        np.ascontiguousarray(pts[seq], np.float64),
        np.ascontiguousarray(planes[seq].T, np.float64),
        starts,
        rank[cols],
    )


def _corner_normals(mesh: Mesh, at_small, small, cover) -> Float[np.ndarray, "cover 3"]:
    """The unit area-weighted mean normal of the small faces at each vertex of ``cover``
    (NaN where they cancel); ``at_small``: the small faces' merged corners
    (`_mask_kernels.corner_normals`)."""
    faces = np.flatnonzero(small)
    out = np.empty((len(cover), 3))
    kern.corner_normals(at_small, mesh.face_normals, mesh.face_areas, faces, cover, out)
    return out


def _own_count(mesh: Mesh, count: int, own: np.ndarray) -> int:
    """The share of ``count`` area-weighted points that falls on the faces ``own``."""
    return int(np.rint(count * mesh.area_fractions[own].sum()))


def _builder(mesh, eyes, order, closed, count, seed, corners, scene) -> _Builder:
    pts, planes, starts, cols = mask_points(mesh, count, seed, corners)
    lens = np.diff(starts)[order]  # the CSR in the model's internal face order
    inner = np.concatenate([[0], np.cumsum(lens)])
    take = np.repeat(starts[order] - inner[:-1], lens) + np.arange(inner[-1])
    normals = np.ascontiguousarray(mesh.face_normals[order], np.float64)
    centroids = mesh.local(mesh.centroids[order])
    views = len(eyes)
    return _Builder(
        scene=scene,
        points=pts,
        planes=planes,
        starts=inner,
        cols=np.ascontiguousarray(cols[take], np.int32 if len(pts) < 2**31 else np.int64),
        nx=np.ascontiguousarray(normals[:, 0]),
        ny=np.ascontiguousarray(normals[:, 1]),
        nz=np.ascontiguousarray(normals[:, 2]),
        nc=np.einsum("ij,ij->i", normals, centroids),
        closed=closed,
        bits=np.zeros((views, (len(pts) + 7) // 8), np.uint8),
        front=aligned_zeros((views, len(order))),
        back=aligned_zeros((views, 0 if closed else len(order))),
    )


def _fill(b: _Builder, eyes, front, back, reach: float, pool, threads: int) -> None:
    """Fill the unmeasured entries of the masks ``front`` and ``back`` (rows of ``eyes``)
    in place: faces, then views, in chunks over the threads."""
    parts = 4 * max(1, threads)
    for sign, masks in ((1.0, front), (-1.0, back)):
        if masks.shape[1] == 0:
            continue
        fill = np.empty(len(b.nc), np.uint8)
        tables = (eyes, b.nx, b.ny, b.nz, b.nc, sign)
        jobs = [(*tables, reach, masks, lo, hi, fill) for lo, hi in _chunks(len(b.nc), parts)]
        list(pool.map(lambda a: kern.grazing_fill(*a), jobs))
        jobs = [(*tables, fill, masks, lo, hi) for lo, hi in _chunks(len(eyes), parts)]
        list(pool.map(lambda a: kern.fill_rows(*a), jobs))


def _chunks(n: int, parts: int) -> list[tuple[int, int]]:
    step = max(1, -(-n // parts))
    return [(lo, min(n, lo + step)) for lo in range(0, n, step)]
