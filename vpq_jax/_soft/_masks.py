"""The soft model's occlusion masks, built coarse to fine and streamed into their final
arrays.

The sample views are ordered coarse to fine (greedy farthest-point order: every prefix is
spread over the sphere) and processed in levels, prefixes doubling in size from about a
hundred (`levels`). From the views of the first level every point casts its ray.
In a later level a point casts only where its neighbouring, already decided sample views
disagree: if the `NEIGHBOURS` nearest of them all see the same side of its face as this
view and agree on whether the point sees them, the point takes that answer without a
ray (``rays="adaptive"``; ``rays="all"`` casts every ray). Eyes that graze a face (within
the band the grazing fill reads) always cast. Visibility changes where an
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

from . import _mask_kernels as kern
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
    """Greedy farthest-point order of unit vectors ``dirs``, from ``dirs[0]``."""
    m = len(dirs)
    order = np.empty(m, np.int64)
    order[0] = 0
    near = dirs @ dirs[0]  # cosine to the nearest chosen direction
    for i in range(1, m):
        j = int(np.argmin(near))
        order[i] = j
        np.maximum(near, dirs @ dirs[j], out=near)
    return order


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
    starts: Int[np.ndarray, " faces_plus_1"]
    nx: Float[np.ndarray, " faces"]  # the face normals' components
    ny: Float[np.ndarray, " faces"]
    nz: Float[np.ndarray, " faces"]
    nc: Float[np.ndarray, " faces"]
    pos: Int[np.ndarray, " faces"]
    closed: bool
    bits: UInt8[np.ndarray, "views bytes"]
    front: UInt8[np.ndarray, "views faces"]
    back: UInt8[np.ndarray, "views faces_or_0"]
    local: threading.local = dataclasses.field(default_factory=threading.local)

    def view(
        self, j: int, eye: np.ndarray, near_eyes: np.ndarray, near_rows: np.ndarray, margin: float
    ) -> tuple[int, int]:
        """Decide row ``j`` of the bits and the masks; returns (rays cast, pairs)."""
        out = (self.bits[j], *self._buffers())
        n, pairs = kern.plan_rays(
            eye, near_eyes, near_rows, self.bits, self.points, self.starts,
            self.nx, self.ny, self.nz, self.nc, self.closed, margin, OFFSET, out,
        )  # fmt: skip
        if n:
            hits = self.scene.run(out[2][:n], out[3][:n], dists=out[4][:n], query="OCCLUDED")
            kern.record_rays(np.asarray(hits), out[1], n, self.bits[j])
        kern.face_levels(
            self.bits[j], self.starts, out[5], self.pos, LEVELS, self.front[j], self.back[j]
        )
        return n, pairs

    def _buffers(self) -> tuple[np.ndarray, ...]:
        """This thread's buffers: the rays (cast indices, origins, directions, lengths) and
        the faces' n . (E - c)."""
        held = getattr(self.local, "buffers", None)
        if held is None:
            p = len(self.points)
            held = self.local.buffers = (
                np.empty(p, np.int64),
                np.empty((p, 3), np.float32),
                np.empty((p, 3), np.float32),
                np.empty(p, np.float32),
                np.empty(len(self.nc), np.float64),
            )
        return held


class MaskBuild:
    """Masks of the sample eyes ``eyes`` (normalised frame), decided level by level
    (`levels`) in the coarse-to-fine order, which is the order of the rows: the first n
    rows are the masks of a model of n sample views. Use as a context manager (it holds
    the casting threads)."""

    def __init__(self, mesh, eyes, order, closed, count, seed, threads=2, rays="adaptive"):
        if rays not in RAYS:
            raise ValueError(f"rays must be one of {RAYS}, got {rays!r}")
        from .._exact._view import renderer

        dirs = eyes / np.linalg.norm(eyes, axis=1, keepdims=True)
        self.seq = coarse_to_fine(dirs)  # row r holds the sample eye eyes[seq[r]]
        self.eyes = np.ascontiguousarray(eyes[self.seq], np.float64)
        self.dirs = dirs[self.seq]
        self.builder = _builder(mesh, self.eyes, order, closed, count, seed, renderer(mesh).scene)
        self.rays, self.threads, self.stats = rays, max(1, int(threads)), MaskStats()
        self.pool = ThreadPoolExecutor(self.threads)

    def __enter__(self) -> MaskBuild:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown()

    def cast(self, lo: int, hi: int, reach: float) -> None:
        """Decide rows ``lo:hi`` (one level: rows before ``lo`` are decided); eyes within
        ``reach`` of a face's silhouette always cast."""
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
            return self.builder.view(j, eyes[j], eyes[rows], rows, reach)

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


def _builder(mesh, eyes, order, closed, count, seed, scene) -> _Builder:
    pts, owner = sample_points(mesh, count, seed)
    normals = np.ascontiguousarray(mesh.face_normals, np.float64)
    centroids = mesh.local(mesh.centroids)
    faces, views = mesh.num_faces, len(eyes)
    pos = np.empty(faces, np.int64)
    pos[order] = np.arange(faces)
    return _Builder(
        scene=scene,
        points=np.ascontiguousarray(pts, np.float64),
        starts=np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=faces))]),
        nx=np.ascontiguousarray(normals[:, 0]),
        ny=np.ascontiguousarray(normals[:, 1]),
        nz=np.ascontiguousarray(normals[:, 2]),
        nc=np.einsum("ij,ij->i", normals, centroids),
        pos=pos,
        closed=closed,
        bits=np.zeros((views, (len(owner) + 7) // 8), np.uint8),
        front=aligned_zeros((views, faces)),
        back=aligned_zeros((views, 0 if closed else faces)),
    )


def _fill(b: _Builder, eyes, front, back, reach: float, pool, threads: int) -> None:
    """Fill the unmeasured entries of the masks ``front`` and ``back`` (rows of ``eyes``)
    in place: faces, then views, in chunks over the threads."""
    parts = 4 * max(1, threads)
    for sign, masks in ((1.0, front), (-1.0, back)):
        if masks.shape[1] == 0:
            continue
        fill = np.empty(len(b.nc), np.uint8)
        tables = (eyes, b.nx, b.ny, b.nz, b.nc, b.pos, sign)
        jobs = [(*tables, reach, masks, lo, hi, fill) for lo, hi in _chunks(len(b.nc), parts)]
        list(pool.map(lambda a: kern.grazing_fill(*a), jobs))
        jobs = [(*tables, fill, masks, lo, hi) for lo, hi in _chunks(len(eyes), parts)]
        list(pool.map(lambda a: kern.fill_rows(*a), jobs))


def _chunks(n: int, parts: int) -> list[tuple[int, int]]:
    step = max(1, -(-n // parts))
    return [(lo, min(n, lo + step)) for lo in range(0, n, step)]
