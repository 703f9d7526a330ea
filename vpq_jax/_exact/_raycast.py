"""Item buffers by Embree ray casting: tiled, in the bounding-sphere frame, with the hits
that graze an edge re-decided in float64.

Frame. Everything is computed in the frame of the bounding sphere (centred, unit radius;
float64 on the host) and handed to Embree (float32) at the last step.

Rays. Pixel (row i, column j) of a camera with basis (right r, up u, forward w) and focal
length f has the direction d = X r + Y u + w, X = x_j / f, Y = y_i / f (`_camera`'s pixel
offsets, y up); d . w = 1, so a ray's parameter is its depth along w. Each ray starts on
the plane perpendicular to w that touches the bounding sphere on the eye's side, at depth
z0 = (c - e) . w - 1 - margin from the eye (from the eye itself if that is < 0):
o = b + z0 (X r + Y u) with b = e + z0 w = t + ((c - t) . w - 1 - margin) w (c, t: the
centre and the target; for t = c, b = -(1 + margin) w exactly). No term is large where a
ray meets the sphere, so an eye 1e12 radii away loses nothing to float32, and hit depths
stay O(1). Only the pixels whose ray passes within the sphere are cast: in each row an
interval of columns, from |o x d|^2 <= (1 + margin)^2 |d|^2 (o x d is linear in X).

Tiles. Rows are cast in tiles of at most `TILE_RAYS` rays, at least one per thread, on a few
threads (Embree releases the GIL): the item buffer, int32 per pixel, is the only full-size
array.

Grazing hits. Embree intersects in float32, so a ray that passes within ~1e-6 radii of an
edge may be given to the wrong face: at 8192^2 a closed box from (3, 2, 1) showed 9 pixels
of its back faces, all on rays that miss the box, or clip it, by 3e-8 to 9e-7 radii along
its silhouette. So a hit that lies, by Embree's barycentric coordinates, within
`tol.grazing` |d| of an edge of its triangle is checked in float64: if it is that close
in float64 too, the nearest float64 hit among the faces that share a vertex with that
triangle (vertices merged by position) takes the pixel, and if none of them is hit the ray
goes on from just past that point. Such hits are a few per edge crossed by a pixel row.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from jaxtyping import Float, Int

from .._constants import tol
from .._geometry._camera import Camera, pixel_offsets, pixel_solid_angle
from .._geometry._mesh import Mesh
from .._geometry._sorting import stable_order, unique_int_rows, unique_ints, unique_rows

TILE_RAYS = 1 << 18  # rays per tile: a few MB of temporaries per thread
MARGIN = 1e-3  # of the start plane and of the cast cone, in radii
_INSIDE = -1e-12  # a float64 hit this far outside a triangle (radii) still counts: no leaks
_ROUNDS = 3  # grazing re-decisions per ray at most (a ray that grazes edge after edge)


def default_threads() -> int:
    """Threads that cast: the CPUs this process may use, at most 4."""
    try:
        return max(1, min(4, len(os.sched_getaffinity(0))))
    except AttributeError:  # not on Linux
        return max(1, min(4, os.cpu_count() or 1))


@dataclasses.dataclass(frozen=True)
class Rays:
    """The rays of one camera's pixels in the bounding-sphere frame (see the module
    docstring): pixel (i, j) starts at ``base + z0 (X_j r + Y_i u)`` along
    ``X_j r + Y_i u + w``."""

    base: Float[np.ndarray, "3"]
    z0: float
    right: Float[np.ndarray, "3"]
    up: Float[np.ndarray, "3"]
    forward: Float[np.ndarray, "3"]
    x: Float[np.ndarray, " resolution"]  # X_j = x_j / f of the columns
    y: Float[np.ndarray, " resolution"]  # Y_i = y_i / f of the rows (row 0 at the top)
    focal: float  # f, pixels

    @staticmethod
    def of(mesh: Mesh, camera: Camera) -> Rays:
        w, r, u = camera.forward, camera.right, camera.up
        e, t = mesh.local(camera.eye), mesh.local(camera.target)
        depth = float((t - e) @ w - t @ w)  # (c - e) . w, with e = t - |t - e| w
        z0 = depth - 1.0 - MARGIN
        if z0 > 0:
            base = t - (t @ w + 1.0 + MARGIN) * w
        else:
            z0, base = 0.0, e
        off = pixel_offsets(camera.resolution) / camera.focal
        return Rays(base, z0, r, u, w, off, -off, camera.focal)

    def at(
        self, rows: Int[np.ndarray, " n"], cols: Int[np.ndarray, " n"]
    ) -> tuple[Float[np.ndarray, "n 3"], Float[np.ndarray, "n 3"]]:
        """Float64 origins and directions of the pixels (rows, cols)."""
        lateral = self.x[cols, None] * self.right + self.y[rows, None] * self.up
        return self.base + self.z0 * lateral, lateral + self.forward

    def block(
        self, r0: int, r1: int, c0: int, c1: int, out: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Float32 origins and directions of the pixels of rows [r0, r1) x columns [c0, c1),
        row-major, each (n, 3), written into ``out`` (two float32 buffers of at least n x 3).
        Each is a row term plus a column term; both are O(1) where rays meet the sphere,
        so adding them in float32 loses nothing there."""
        x, y = self.x[c0:c1, None], self.y[r0:r1, None]
        terms = (
            (self.base + self.z0 * y * self.up, self.z0 * x * self.right),  # origins
            (y * self.up + self.forward, x * self.right),  # directions
        )
        shape = (r1 - r0, c1 - c0, 3)
        res = []
        for (row, col), buf in zip(terms, out, strict=True):
            dst = buf[: shape[0] * shape[1]].reshape(shape)
            row, col = row.astype(np.float32), col.astype(np.float32)
            for k in range(3):  # one component at a time: contiguous inner loops
                np.add(row[:, None, k], col[None, :, k], out=dst[:, :, k])
            res.append(dst.reshape(-1, 3))
        return res[0], res[1]

    def spans(
        self, corners: Float[np.ndarray, "8 3"] | None = None
    ) -> tuple[Int[np.ndarray, " rows"], Int[np.ndarray, " rows"]]:
        """Columns [lo, hi) of each row whose rays pass within the bounding sphere (with
        `MARGIN`) and, given the ``corners`` of a box around the mesh, within the box's
        projection; one column of margin either side."""
        lo, hi = self._sphere_spans()
        if corners is not None:
            box = self._box_spans(corners)
            if box is not None:
                lo, hi = np.maximum(lo, box[0]), np.minimum(hi, box[1])
        return lo, np.maximum(hi, lo)

    def _columns(self, x_lo: np.ndarray, x_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Column spans [lo, hi) holding X in [x_lo, x_hi], one column of margin each side."""
        n = len(self.x)
        lo = np.floor(x_lo * self.focal + n / 2 - 0.5) - 1
        hi = np.ceil(x_hi * self.focal + n / 2 - 0.5) + 2
        ok = np.isfinite(lo) & np.isfinite(hi)
        lo = np.clip(np.where(ok, lo, 0), 0, n).astype(np.int64)
        return lo, np.where(ok, np.clip(hi, 0, n), lo).astype(np.int64)

    def _box_spans(self, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Spans of the convex hull of the corners' projections: per row, the extremes of
        its crossings with the segments between every two corners. None when a corner is
        not in front of the eye (then the projection is not that hull)."""
        rel = corners - self.base  # p - e = rel + z0 w: no cancellation for a far eye
        depth = rel @ self.forward + self.z0
        if not np.all(depth > 1e-6):
            return None
        px, py = rel @ self.right / depth, rel @ self.up / depth
        a, b = np.triu_indices(len(corners), 1)
        ya, yb = py[a][:, None], py[b][:, None]
        y = self.y[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (y - ya) / (yb - ya)
        x = px[a][:, None] + s * (px[b] - px[a])[:, None]
        crosses = (s >= 0) & (s <= 1)
        x_lo = np.where(crosses, x, np.inf).min(axis=0)
        x_hi = np.where(crosses, x, -np.inf).max(axis=0)
        return self._columns(x_lo, np.maximum(x_hi, x_lo))

    def _sphere_spans(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.x)
        b, z0, r, u, w = self.base, self.z0, self.right, self.up, self.forward
        rho2 = (1.0 + MARGIN) ** 2
        y = self.y
        # o x d = P + X Q for a row (Y fixed); |d|^2 = X^2 + Y^2 + 1
        p = np.cross(b, y[:, None] * u + w) + z0 * y[:, None] * np.cross(u, w)
        q = np.cross(b, r) + z0 * np.cross(r, w)
        a = q @ q - rho2
        bb = 2.0 * (p @ q)
        c = np.einsum("ij,ij->i", p, p) - rho2 * (y * y + 1.0)
        lo = np.zeros(n, np.int64)
        hi = np.full(n, n, np.int64)
        if a <= 1e-12:  # the cone opens sideways (a wide or off-centre view): whole rows
            return lo, hi
        disc = bb * bb - 4.0 * a * c
        root = np.where(disc >= 0, np.sqrt(np.abs(disc)), np.nan)  # NaN: the row misses
        return self._columns((-bb - root) / (2.0 * a), (-bb + root) / (2.0 * a))


class _Pool:
    """One long-lived pool of worker threads for `run_all` (starting threads for every
    call cost ~4 ms a view), grown on demand, dropped in a forked child (its threads do
    not exist there)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._pool: ThreadPoolExecutor | None = None
        self._size = 0
        self._mine = threading.local()  # set in the pool's own threads
        os.register_at_fork(after_in_child=self._forget)

    def _forget(self) -> None:
        self._lock = threading.Lock()
        self._pool, self._size = None, 0

    def _mark(self) -> None:
        self._mine.worker = True

    def inside(self) -> bool:
        """Whether this thread is one of the pool's (work there runs inline: a worker
        waiting on the pool could wait for itself)."""
        return getattr(self._mine, "worker", False)

    def get(self, threads: int) -> ThreadPoolExecutor:
        with self._lock:
            if self._pool is None or self._size < threads:
                old = self._pool
                self._pool = ThreadPoolExecutor(
                    threads, thread_name_prefix="vpq-cast", initializer=self._mark
                )
                self._size = threads
                if old is not None:
                    old.shutdown(wait=False)
            return self._pool


_POOL = _Pool()


def run_all(work: Callable[..., None], starts, threads: int, *rest) -> None:
    """``work(start, *others)`` for each start (and the matching items of ``rest``), on
    up to ``threads`` threads of one long-lived pool (Embree and the numba kernels
    release the GIL); in this thread when there is one thread or one start, or when this
    thread is one of the pool's."""
    items = list(zip(starts, *rest, strict=True))
    if threads <= 1 or len(items) <= 1 or _POOL.inside():
        for item in items:
            work(*item)
    else:  # n tasks that take the items in turn: no more than n run at once
        n = min(threads, len(items))
        queue = iter(items)
        lock = threading.Lock()

        def drain() -> None:
            while True:
                with lock:
                    item = next(queue, None)
                if item is None:
                    return
                work(*item)

        for f in [_POOL.get(n).submit(drain) for _ in range(n)]:
            f.result()


def altitudes(
    corner: Int[np.ndarray, "faces 3"], vpos: Float[np.ndarray, "v 3"]
) -> Float[np.ndarray, "faces 3"]:
    """Each triangle's (``vpos[corner]``) altitude from each corner (0 for degenerate
    ones): a point's barycentric coordinate k times altitude k is its distance from the
    edge opposite k (`_raycast_numba.altitudes`: no (faces, 3, 3) temporaries)."""
    from ._raycast_numba import altitudes as kernel

    out = np.empty((len(corner), 3))
    kernel(np.ascontiguousarray(vpos, np.float64), np.ascontiguousarray(corner), out)
    return out


def merge_vertices(mesh: Mesh) -> tuple[Int[np.ndarray, "faces 3"], Float[np.ndarray, "v 3"]]:
    """Vertices merged by position (bounding-sphere frame): each face's merged corners and
    the merged vertices' positions."""
    used, inverse = unique_ints(mesh.faces, len(mesh.vertices))
    pos = mesh.local(mesh.vertices[used])
    unique, merged = unique_rows(pos)
    return merged.reshape(-1)[inverse.reshape(-1, 3)], unique


def planes(tri: Float[np.ndarray, "faces 3 3"]) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle's plane N . x = offset, N = (v1 - v0) x (v2 - v0) (twice its area
    times its unit normal, by its winding)."""
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return normal, np.einsum("ij,ij->i", normal, tri[:, 0])


def first_copies(corner: Int[np.ndarray, "faces 3"]) -> Int[np.ndarray, " faces"]:
    """Per face, the smallest index of the faces with the same three (merged) corners, in
    any order and winding (a face modelled twice, once for each side): itself if it has
    no copy."""
    n = len(corner)
    key = np.sort(corner, axis=1)
    group = unique_int_rows(key, int(key.max(initial=0)) + 1)
    first = np.full(group.max(initial=-1) + 1, n)
    np.minimum.at(first, group, np.arange(n))
    return first[group]


def facing_copy(rep: Int[np.ndarray, " faces"], side: Float[np.ndarray, " faces"]):
    """Per face, the copy of it that the eye sees: the first of its copies (`first_copies`)
    turned towards the eye (``side`` = N . e - offset > 0), else its first copy. Rays meet
    coinciding copies as rounding decides; this rule gives each face's pixels and visible
    solid angle to one copy, whatever the resolution."""
    n = len(rep)
    facing = np.where(side > 0, np.arange(n), n)
    best = np.full(n, n)
    np.minimum.at(best, rep, facing)
    return np.where(best[rep] < n, best[rep], rep)


def to_facing(
    ids: Int[np.ndarray, "r r"],
    sums: Float[np.ndarray, " faces"],
    counts: Int[np.ndarray, " faces"],
    choice: Int[np.ndarray, " faces"],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An item buffer and its per-face sums with every pixel given to the copy of its face
    that the eye sees (``choice``: `facing_copy`)."""
    n = len(choice)
    moved = np.where(ids >= 0, choice[np.maximum(ids, 0)], -1).astype(ids.dtype)
    return (
        moved,
        np.bincount(choice, sums, minlength=n),
        np.bincount(choice, counts, minlength=n).astype(counts.dtype),
    )


class Faces:
    """Float64 triangles of a mesh in the bounding-sphere frame, for re-deciding grazing
    hits: corners, altitudes, and the faces around each vertex (merged by position)."""

    def __init__(self, merged: tuple[np.ndarray, np.ndarray], tri: Float[np.ndarray, "f 3 3"]):
        """``merged``: the mesh's `merge_vertices`; ``tri``: its triangles by those
        vertices (``vpos[corner]``, the renderer's, shared with the converged pass)."""
        self.corner = merged[0]  # (F, 3) merged vertex of each corner
        self.tri = tri  # (F, 3, 3)
        self.altitude = altitudes(*merged)
        flat = self.corner.reshape(-1)
        order = stable_order(flat, int(flat.max(initial=0)) + 1)
        self._ring = order // 3  # faces grouped by merged vertex
        self._start = np.searchsorted(flat[order], np.arange(flat.max() + 2))

    def ring_sizes(self, faces: Int[np.ndarray, " n"]) -> Int[np.ndarray, " n"]:
        v = self.corner[faces]
        return (self._start[v + 1] - self._start[v]).sum(axis=1)

    def around(self, faces: Int[np.ndarray, " n"]) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (k, g) with g a face that shares a vertex with faces[k] (itself included)."""
        v = self.corner[faces].reshape(-1)
        counts = self._start[v + 1] - self._start[v]
        k = np.repeat(np.repeat(np.arange(len(faces)), 3), counts)
        first = np.repeat(self._start[v] - np.cumsum(counts) + counts, counts)
        return k, self._ring[first + np.arange(len(k))]

    def intersect(
        self, o: Float[np.ndarray, "n 3"], d: Float[np.ndarray, "n 3"], faces: Int[np.ndarray, " n"]
    ) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
        """Float64 depth t along d where each ray crosses its face's plane, and the signed
        distance (radii) of that point from the face's nearest edge: < 0 outside the face.
        (Moeller-Trumbore; a ray parallel to the plane gets t = inf, distance -inf.)"""
        tri = self.tri[faces]
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        p = np.cross(d, e2)
        s = o - tri[:, 0]
        q = np.cross(s, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.einsum("ij,ij->i", e1, p)
            b1 = np.einsum("ij,ij->i", s, p) * inv
            b2 = np.einsum("ij,ij->i", d, q) * inv
            t = np.einsum("ij,ij->i", e2, q) * inv
            bary = np.stack([1.0 - b1 - b2, b1, b2], axis=1)
            margin = (bary * self.altitude[faces]).min(axis=1)
        ok = np.isfinite(t) & np.isfinite(margin)
        return np.where(ok, t, np.inf), np.where(ok, margin, -np.inf)


def cast(
    scene,
    faces: Callable[[], Faces],
    rays: Rays,
    altitude: Float[np.ndarray, "faces 3"],
    threads: int,
    corners: Float[np.ndarray, "8 3"] | None = None,
) -> tuple[Int[np.ndarray, "r r"], Float[np.ndarray, " faces"], Int[np.ndarray, " faces"]]:
    """The item buffer of ``rays`` (face index per pixel, -1 for background) and, per face,
    the sum of its pixels' solid angles and their count. ``scene``: a committed Embree
    scene of the mesh in the bounding-sphere frame; ``faces()``: its `Faces`, asked for
    only when there are hits to re-decide; ``altitude``: `altitudes` of its triangles
    (float32 will do: they only screen); ``corners``: of a box around the mesh (only pixels
    inside its projection are cast)."""
    n = len(rays.x)
    ids = np.full((n, n), -1, np.int32)
    sums = _Sums(len(altitude))
    at = _cast_tiles(scene, rays, altitude, ids, sums, threads, corners)
    if len(at):
        rows, cols = np.divmod(at, n)
        old = ids[rows, cols]
        new = _redecide(scene, faces(), rays, rows, cols, old)
        moved = new != old
        rows, cols, old, new = rows[moved], cols[moved], old[moved], new[moved]
        ids[rows, cols] = new
        omega = pixel_solid_angle(rays.focal, rays.x[cols] * rays.focal, rays.y[rows] * rays.focal)
        sums.add(old, -omega, -1)
        sums.add(new, omega, 1)
        sums.sa[sums.counts == 0] = 0.0  # no rounding residue where every pixel moved away
    return ids, sums.sa, sums.counts


class _Sums:
    """Per-face sums of pixel solid angles and counts, added to from several threads."""

    def __init__(self, num_faces: int):
        self.sa = np.zeros(num_faces)
        self.counts = np.zeros(num_faces, np.int64)
        self._lock = threading.Lock()

    def add_block(self, blk: np.ndarray, omega: np.ndarray) -> None:
        f = len(self.sa)
        k = blk.reshape(-1) + 1  # background (-1) into bin 0
        sa = np.bincount(k, weights=omega.reshape(-1), minlength=f + 1)[1:]
        counts = np.bincount(k, minlength=f + 1)[1:]
        with self._lock:
            self.sa += sa
            self.counts += counts

    def add(self, faces: np.ndarray, omega: np.ndarray, count: int) -> None:
        seen = faces >= 0
        np.add.at(self.sa, faces[seen], omega[seen])
        np.add.at(self.counts, faces[seen], count)


def _cast_tiles(
    scene,
    rays: Rays,
    altitude: np.ndarray,
    ids: np.ndarray,
    sums: _Sums,
    threads: int,
    corners: np.ndarray | None,
) -> Int[np.ndarray, " n"]:
    """Cast every pixel that may see the mesh into ``ids``, a block of rows at a time, and
    sum each block; return the (flat) pixels whose hit lies, by Embree's own barycentric
    coordinates, within `tol.grazing` |d| of an edge of its triangle."""
    n = len(rays.x)
    lo, hi = rays.spans(corners)
    # at most TILE_RAYS rays a tile, and at least one tile per thread (512^2 is one tile
    # of TILE_RAYS: cast whole, it left every core but one idle)
    step = max(1, min(TILE_RAYS // n, -(-n // max(threads, 1))))
    near: list[np.ndarray] = []
    least = altitude.min(axis=1)
    local = threading.local()  # per thread: buffers for one block's origins and directions

    def tile(r0: int) -> None:
        r1 = min(n, r0 + step)
        c0, c1 = int(lo[r0:r1].min()), int(hi[r0:r1].max())
        if c1 <= c0:
            return
        if not hasattr(local, "out"):
            local.out = tuple(np.empty((step * n, 3), np.float32) for _ in range(2))
        o, d = rays.block(r0, r1, c0, c1, local.out)
        res = scene.run(o, d, output=1)
        blk = res["primID"].reshape(r1 - r0, c1 - c0)
        ids[r0:r1, c0:c1] = blk
        f = rays.focal
        sums.add_block(blk, pixel_solid_angle(f, rays.x[None, c0:c1] * f, rays.y[r0:r1, None] * f))
        # grazing if some barycentric times its altitude is below the limit: screen with
        # the smallest altitude of the face (>= the margin's bound), then exactly
        prim, u, v = res["primID"], res["u"], res["v"]
        w = np.minimum(np.minimum(u, v), 1 - u - v)
        d2 = 1.0 + float(np.max(rays.x[c0:c1] ** 2)) + float(np.max(rays.y[r0:r1] ** 2))
        limit = np.float32(tol.grazing * np.sqrt(d2))  # >= tol.grazing |d| in the block
        k = np.flatnonzero((prim >= 0) & (w * least[prim] < limit))
        alt = altitude[prim[k]]
        uk, vk = u[k], v[k]
        margin = np.minimum(np.minimum((1 - uk - vk) * alt[:, 0], uk * alt[:, 1]), vk * alt[:, 2])
        k = k[margin < limit]
        near.append((r0 + k // (c1 - c0)) * n + c0 + k % (c1 - c0))  # list.append: atomic

    run_all(tile, range(0, n, step), threads)
    return np.concatenate(near) if near else np.zeros(0, np.int64)


def _redecide(
    scene, geo: Faces, rays: Rays, rows: np.ndarray, cols: np.ndarray, hit: np.ndarray
) -> Int[np.ndarray, " n"]:
    """The faces the pixels (rows, cols), which Embree gave to ``hit``, show in float64:
    the module docstring's grazing rule, at most `_ROUNDS` times along a ray."""
    o, d = rays.at(rows, cols)
    face = hit.astype(np.int64)
    start = np.zeros(len(face))  # depth beyond which each ray is still looked at
    todo = np.arange(len(face))
    for _ in range(_ROUNDS):
        t, margin = geo.intersect(o[todo], d[todo], face[todo])
        near = margin < tol.grazing * np.linalg.norm(d[todo], axis=1)
        todo, t = todo[near], t[near]
        if not len(todo):
            break
        face[todo] = _nearest(geo, o[todo], d[todo], face[todo], start[todo])
        lost = face[todo] < 0
        todo, t = todo[lost], t[lost]
        if not len(todo):
            break
        # no face around is hit in float64: go on from just past the grazed point
        start[todo] = np.maximum(t, start[todo]) + 2.0 * tol.grazing
        org = o[todo] + start[todo, None] * d[todo]
        face[todo] = scene.run(org.astype(np.float32), d[todo].astype(np.float32))
        todo = todo[face[todo] >= 0]  # a new hit is checked again
    return face.astype(np.int32)


def _nearest(
    geo: Faces, o: np.ndarray, d: np.ndarray, face: np.ndarray, start: np.ndarray
) -> Int[np.ndarray, " n"]:
    """Per ray, the nearest face hit in float64 beyond depth ``start`` among those that
    share a vertex with ``face``; -1 where there is none. Rays are taken in chunks of at
    most ~`TILE_RAYS` (ray, face) pairs, whatever the vertices' valences."""
    out = np.full(len(face), -1, np.int64)
    sizes = np.cumsum(geo.ring_sizes(face))
    bounds = np.searchsorted(sizes, np.arange(TILE_RAYS, int(sizes[-1]) + 1, TILE_RAYS))
    edges = np.unique(np.concatenate([[0], bounds, [len(face)]]))
    for a, b in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
        k, g = geo.around(face[a:b])
        t, margin = geo.intersect(o[a:b][k], d[a:b][k], g)
        t = np.where((margin >= _INSIDE) & (t > start[a:b][k]), t, np.inf)
        best = np.full(b - a, np.inf)
        np.minimum.at(best, k, t)
        win = np.isfinite(t) & (t == best[k])
        out[a + k[win]] = g[win]
    return out
