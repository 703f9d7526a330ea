"""Converged visible solid angles: each face's analytic solid angle times the fraction of it
that the eye sees, with rays only where that fraction can lie strictly between 0 and 1.

An item buffer gives a face the solid angles of the pixels whose centre ray hits it. A face
smaller than a pixel gets 0 or 1 pixel, and KL is convex in p, so the per-face sums of a
fixed resolution are biased on fine meshes (+21 % KL on lucy at 512^2, +0.45 % at 2048^2).
Here instead, for a face i seen from the eye e,

    a_i = Omega_i f_i,   f_i = int_i V dOmega / Omega_i,

with Omega_i the face's unoccluded solid angle (Van Oosterom & Strackee, float64) and V
the visibility of a point of the face (the ray from the eye meets it first, inside the
image's frustum):

* Where visibility changes on the image plane, something's outline passes: a contour edge
  (between a face turned to the eye and one turned away), a boundary or non-manifold edge
  (vertices merged by position), a curve where surfaces interpenetrate
  (`find_crossings`), or the image's border. A face whose projected interior no such
  segment crosses (segments wholly beyond the face's plane cannot hide it) is wholly
  visible or wholly hidden: the item buffer decides it if a pixel shows it or a pixel
  centre lies inside it, else one ray at its centroid; and so is a group of such faces
  joined by edges that are no contour (`_decide_whole`).
* A face that a segment crosses is cut by midpoint subdivision, each piece again where a
  segment crosses it, down to pieces whose edges are at most `PIECE` cells of a `GRID`^2
  image (a sliver is cut as long as it is long); each leaf is seen at its centroid, by a
  ray (or, if no segment crosses it, at a pixel centre of the item buffer inside it), and
  weighs its own analytic solid angle.
* The faces of a closed surface (each edge shared by two of its faces in opposite
  directions) that turn their outer side away from an eye outside every solid are hidden,
  with no ray: a ray reaching one leaves the solid there, so it entered it before.
* Faces that coincide with others in their plane (`find_ties`) are seen as rounding
  decides, in the item buffer as in any ray: those with `TIED_PIXELS` pixels or more take
  the item buffer's values, smaller ones are cut into 4^`TIED_LEVELS` pieces at least.

Each face's ``step`` is its change at its last level of subdivision (the value of the
level above: a group of four leaves counts as their parent, seen as the middle child is,
at the parent's centroid or a pixel centre inside the middle child), the basis of
`vpq_jax._exact._sweep`'s error estimates. A visibility ray sees its point when the first face
it meets is the point's own, or none (it grazed an edge), or one more than `tol.grazing`
radii beyond the point; another face at the point's own depth takes the ray, as in the
item buffer (whose pixel sees a point of a face when it shows that face, or nothing).
What is left out: a contour cutting only a corner of a piece smaller than `PIECE` is not
followed further, and the error estimate misses the sum of the finest pieces' errors
along a contour that runs parallel to the subdivision (tests/test_converged.py, a strict
xfail).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Bool, Float, Int, Int8

from .._constants import tol
from .._geometry._camera import Camera
from .._geometry._mesh import Mesh
from .._geometry._sorting import stable_order_rows, unique_int_rows, unique_rows
from ._raycast import MARGIN, TILE_RAYS, facing_copy, planes, run_all

GRID = 1024  # cells a side of the image plane's grid
BUCKET = 4  # segments are listed by squares of BUCKET x BUCKET cells
PIECE = 4.0  # cells: pieces are cut down to edges this long (2 pixels of a 512^2 image)
TIED_PIXELS = 64  # a coinciding face with this many pixels takes the item buffer's value
TIED_LEVELS = 2  # a smaller one is cut into 4^2 pieces at least
MAX_LEVEL = 12  # subdivision levels at most (a face filling the image reaches ~1/2 cell)
_NEAR = 1e-9  # depth (radii) below which a point counts as behind the eye
_EDGE_INSET = 1e-3  # crossing rays run this fraction of the way in from an edge
_CROSS_ROUNDS = 8  # faces a crossing ray may look past
_PLANE_DIGITS = 6  # a face's plane, in radii, to this many decimals
_SMALL_PLANE = 64  # faces of a plane tested pair by pair (larger planes: by boxes first)
_CROSS_CHUNK = 2**15  # faces whose edges' crossing rays are cast together


class Geometry:
    """A mesh's float64 triangles in the bounding-sphere frame and its edges, for
    `converged_angles` (built once per mesh)."""

    def __init__(
        self,
        mesh: Mesh,
        merged: tuple[np.ndarray, np.ndarray],
        tri: Float[np.ndarray, "f 3 3"],
        rep: Int[np.ndarray, " f"],
    ):
        """``merged``: the mesh's `_raycast.merge_vertices`; ``tri``: its triangles by those
        vertices (the renderer's, shared with `_raycast.Faces`); ``rep``: its
        `_raycast.first_copies` (the renderer's too)."""
        self.tri = tri  # (F, 3, 3)
        self.rep = rep
        self.normal, _ = planes(self.tri)  # 2 A n
        self.normal[mesh.degenerate] = 0.0
        self.offset = np.einsum("ij,ij->i", self.normal, self.tri[:, 0])
        self.centroid = self.tri.mean(axis=1)
        self.live = ~mesh.degenerate
        self._edges(mesh, merged)
        self.crossings = np.zeros((0, 2, 3))  # set from `find_crossings`
        self.tied = np.zeros(mesh.num_faces, bool)  # set from `find_ties`

    def _edges(self, mesh: Mesh, merged: tuple[np.ndarray, np.ndarray]) -> None:
        """Edges by merged vertex position: pairs of faces that share one (``pair``,
        (E, 2)), and the endpoints of every edge that is always a contour (boundary or
        non-manifold: ``fixed``, (B, 2, 3))."""
        corner, vpos = merged
        self.corner = corner  # (F, 3) merged vertex of each corner
        self.own = self.rep == np.arange(mesh.num_faces)  # the first of its copies
        a = corner[:, [0, 1, 2]].reshape(-1)
        b = corner[:, [1, 2, 0]].reshape(-1)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        face = np.repeat(np.arange(mesh.num_faces), 3)
        up = a < b  # the edge's direction in its face
        # an edge collapsed by merging is no edge; the surface is that of the faces'
        # first copies (a face modelled twice, for both sides, is one face here)
        keep = (lo != hi) & self.own[face]
        lo, hi, face, up = lo[keep], hi[keep], face[keep], up[keep]
        size = int(corner.max()) + 1
        key = lo.astype(np.int64) * size + hi
        order = stable_order_rows(np.stack([lo, hi], axis=1), size)  # that of key
        key, lo, hi, face, up = key[order], lo[order], hi[order], face[order], up[order]
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        count = np.diff(np.r_[first, len(key)])
        two = first[count == 2]
        self.pair = np.stack([face[two], face[two + 1]], axis=1)
        other = first[count != 2]
        self.vpos = vpos
        self.pair_ends = np.stack([lo[two], hi[two]], axis=1).astype(np.int32)  # into vpos
        self.fixed = np.stack([vpos[lo[other]], vpos[hi[other]]], axis=1)  # (B, 2, 3)
        # a boundary edge's one face (-1 for a non-manifold edge)
        self.fixed_face = np.where(count[count != 2] == 1, face[other], -1)
        grp = np.cumsum(np.r_[True, key[1:] != key[:-1]]) - 1  # each record's edge
        self.oriented = up[two] != up[two + 1]  # per pair: the two wind it oppositely
        self.sealed = self._sealed(mesh, two, up, face, grp, count)

    def _sealed(self, mesh: Mesh, two, up, face, grp, count) -> Int8[np.ndarray, " faces"]:
        """Per face: +1 (-1) if it belongs to a closed surface (every edge of the
        component shared by exactly two of its faces, in opposite directions) whose
        normals point out of (into) what it encloses, else 0. From an eye outside every
        solid, as every eye outside the bounding sphere is, a face of a closed surface that
        turns its outer side away is hidden: a ray reaching it leaves the solid there, so
        it entered it before, through the surface."""
        from ._converged_numba import components

        n = mesh.num_faces
        good = np.zeros(len(count), bool)
        good[count == 2] = self.oriented
        per_face = np.bincount(face, weights=good[grp], minlength=n)  # np.add.at, faster
        f, g = self.pair[:, 0], self.pair[:, 1]
        comp = components(f, g, n)  # the partition matters, not its numbering
        k = comp.max() + 1
        closed = np.bincount(comp, weights=per_face != 3, minlength=k) == 0
        v0, v1, v2 = self.tri[:, 0], self.tri[:, 1], self.tri[:, 2]
        volume = np.bincount(comp, weights=np.einsum("ij,ij->i", v0, np.cross(v1, v2)), minlength=k)
        sign = np.where(closed, np.sign(volume), 0.0)
        self.component = comp
        return sign[comp].astype(np.int8)

    def sealed_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The closed surfaces, for winding numbers: (faces, start, lo, hi), the sealed
        faces ordered by surface (``faces[start[j]:start[j + 1]]`` is surface j) and each
        surface's bounding box (bounding-sphere frame). Outside its box a closed surface's
        winding number is 0, so a point needs only the surfaces whose boxes hold it.
        Computed once."""
        if getattr(self, "parts", None) is None:
            faces = np.flatnonzero(self.sealed != 0)
            order = faces[np.argsort(self.component[faces], kind="stable")]
            comp = self.component[order]
            cut = np.flatnonzero(np.r_[True, comp[1:] != comp[:-1]]) if len(order) else order
            start = np.r_[cut, len(order)].astype(np.int64)
            pts = self.tri[order]
            lo, hi = np.zeros((len(cut), 3)), np.zeros((len(cut), 3))
            if len(cut):  # no closed surface: no part
                lo = np.minimum.reduceat(pts.min(axis=1), cut, axis=0)
                hi = np.maximum.reduceat(pts.max(axis=1), cut, axis=0)
            self.parts = (order.astype(np.int64), start, lo, hi)
        return self.parts


def build_geometry(
    mesh: Mesh, scene, merged: tuple[np.ndarray, np.ndarray], tri: np.ndarray, rep, threads: int
) -> Geometry:
    """The `Geometry` of ``mesh`` (its vertices ``merged`` by `_raycast.merge_vertices`,
    its triangles ``tri`` by them, its faces' first copies ``rep``) with its crossing
    curves and coinciding faces, found with ``scene`` (the committed Embree scene of
    ``mesh`` in the bounding-sphere frame) on ``threads`` threads."""
    geo = Geometry(mesh, merged, tri, rep)
    geo.crossings = find_crossings(geo, scene, threads)
    geo.tied = find_ties(geo)
    return geo


def find_ties(geo: Geometry) -> Bool[np.ndarray, " faces"]:
    """Faces whose interior overlaps that of another face in the same plane (a wall
    modelled from both sides, parts stacked on one another). Where faces coincide, which
    one a ray meets is decided by rounding, in the item buffer and in any other ray cast,
    so their visible fractions have no limit but the item buffer's own: `converged_angles`
    takes their values from it. Planes are keyed by unit normal (up to sign) and offset,
    rounded to `_PLANE_DIGITS` decimals (radii); within a plane, two triangles overlap
    when an edge of one properly crosses an edge of the other or a corner or the centroid
    of one lies strictly inside the other (duplicates included)."""
    n = geo.normal / np.maximum(np.linalg.norm(geo.normal, axis=1), 1e-300)[:, None]
    big = np.argmax(np.abs(n), axis=1)
    n = n * np.sign(n[np.arange(len(n)), big])[:, None]
    live = np.flatnonzero(geo.live & geo.own)  # copies of a face are that face
    plane = _plane_groups(np.column_stack([n, np.einsum("ij,ij->i", n, geo.centroid)])[live])
    count = np.bincount(plane)
    tied = np.zeros(len(geo.tri), bool)
    multi = np.flatnonzero(count[plane] > 1)
    if not len(multi):
        return tied
    order = multi[np.argsort(plane[multi], kind="stable")]
    starts = np.flatnonzero(np.r_[True, np.diff(plane[order]) != 0])
    sizes = np.diff(np.r_[starts, len(order)])
    small = sizes <= _SMALL_PLANE
    a, b = _pairs_within(starts[small], sizes[small])  # all pairs of the small planes at once
    for s0, m in zip(starts[~small].tolist(), sizes[~small].tolist(), strict=True):
        sub = np.arange(s0, s0 + m)  # a large plane (a CAD part's flat side): by boxes
        for i, j in _box_pairs(_flat(geo, live[order[sub]], big[live[order[s0]]])):
            a, b = np.r_[a, sub[i]], np.r_[b, sub[j]]
    fa, fb = live[order[a]], live[order[b]]
    axis = big[fa]
    hit = _overlap_2d(_flat(geo, fa, axis), _flat(geo, fb, axis))
    tied[fa[hit]] = True
    tied[fb[hit]] = True
    return tied


def _plane_groups(key: Float[np.ndarray, "n 4"]) -> Int[np.ndarray, " n"]:
    """Each row's index among the distinct rows of ``np.round(key, _PLANE_DIGITS)``: by
    the integers np.round divides by 10^digits (rint(x 10^digits); equal and ordered
    alike), counted in linear time (`unique_int_rows`; unit normals and offsets of at
    most 1 radius in magnitude; 5 M random rows: 7.6 s -> 2.9 s)."""
    scale = 10.0**_PLANE_DIGITS
    q = np.rint(key * scale)
    lim = scale + 2  # past |x| <= 1 by rounding
    if len(q) and np.abs(q).max() > lim:  # not so here: the general way
        return unique_rows(q)[1]
    return unique_int_rows((q + lim).astype(np.int64), int(2 * lim) + 1)


def _pairs_within(starts: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (a < b) of positions within each run [start, start + size)."""
    per = sizes * (sizes - 1) // 2
    g = np.repeat(np.arange(len(sizes)), per)
    k = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)  # pair index in its run
    m = sizes[g]
    # the k-th pair (i, j), i < j, of m items, rows of the upper triangle in order
    i = (m - 2 - np.floor(np.sqrt(-8.0 * k + 4.0 * m * (m - 1) - 7) / 2.0 - 0.5)).astype(np.int64)
    j = k + i + 1 - m * (m - 1) // 2 + (m - i) * ((m - i) - 1) // 2
    return starts[g] + i, starts[g] + j


def _flat(geo: Geometry, faces: np.ndarray, axis) -> Float[np.ndarray, "n 3 2"]:
    """Triangles projected onto their plane's dominant coordinate plane (``axis`` dropped,
    one per face or one for all)."""
    tri = geo.tri[faces]
    keep = np.array([[1, 2], [0, 2], [0, 1]])[np.broadcast_to(axis, len(faces))]
    return np.take_along_axis(tri, keep[:, None, :], axis=2)


def _box_pairs(flat: Float[np.ndarray, "m 3 2"], chunk: int = 512):
    """Index pairs (a < b) of triangles whose bounding boxes overlap, in chunks."""
    lo, hi = flat.min(axis=1), flat.max(axis=1)
    m = len(flat)
    for s in range(0, m, chunk):
        a = np.arange(s, min(m, s + chunk))
        over = np.all((lo[a, None] < hi[None]) & (lo[None] < hi[a, None]), axis=2)
        i, j = np.nonzero(over)
        i = a[i]
        keep = i < j
        yield i[keep], j[keep]


def _overlap_2d(
    p: Float[np.ndarray, "n 3 2"], q: Float[np.ndarray, "n 3 2"]
) -> Bool[np.ndarray, " n"]:
    """Whether triangles p[k] and q[k] (2-D) share interior points."""

    def cross(o, a, b):
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
            b[..., 0] - o[..., 0]
        )

    scale = np.maximum(np.abs(p).max(axis=(1, 2)), np.abs(q).max(axis=(1, 2))) + 1e-300
    tol = 1e-9 * scale**2
    out = np.zeros(len(p), bool)
    for i in range(3):
        a0, a1 = p[:, i], p[:, (i + 1) % 3]
        for j in range(3):
            b0, b1 = q[:, j], q[:, (j + 1) % 3]
            d1, d2 = cross(a0, a1, b0), cross(a0, a1, b1)
            d3, d4 = cross(b0, b1, a0), cross(b0, b1, a1)
            out |= (d1 * d2 < -(tol**2)) & (d3 * d4 < -(tol**2))
    for t, u in ((p, q), (q, p)):
        s = np.sign(cross(t[:, 0], t[:, 1], t[:, 2]))
        for x in (*(u[:, k] for k in range(3)), u.mean(axis=1)):  # corners, centroid
            inside = np.ones(len(p), bool)
            for i in range(3):
                inside &= s * cross(t[:, i], t[:, (i + 1) % 3], x) > tol
            out |= inside
    return out


def find_crossings(geo: Geometry, scene, threads: int = 1) -> Float[np.ndarray, "k 2 3"]:
    """Segments of the curves where faces cross one another without sharing a vertex
    (interpenetrating parts): the visibility of such faces changes along them, though
    they are no edge. Found with rays along every edge of every face (inset by
    `_EDGE_INSET` of the way to its centroid, so that they run inside it), each looking on
    past up to `_CROSS_ROUNDS` hits: where one meets a face that shares no vertex with its
    own, an edge of one face crosses the other, and
    each crossing pair of faces has two such points (more or fewer only numerically),
    joined here into segments. The faces go `_CROSS_CHUNK` at a time, on ``threads``
    threads (the rays' tables are ~230 B per edge while they are cast)."""
    live = np.flatnonzero(geo.live & geo.own)
    if not len(live):
        return np.zeros((0, 2, 3))
    starts = range(0, len(live), _CROSS_CHUNK)
    found: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def run(a: int) -> None:
        found[a] = _edge_crossings(geo, scene, live[a : a + _CROSS_CHUNK])

    run_all(run, starts, threads)
    pair = [found[a][0] for a in starts]
    at = [found[a][1] for a in starts]
    return _join(np.concatenate(pair), np.concatenate(at))


def _edge_crossings(
    geo: Geometry, scene, faces: Int[np.ndarray, " n"]
) -> tuple[Int[np.ndarray, "k 2"], Float[np.ndarray, "k 3"]]:
    """The crossings `find_crossings` finds on the edges of ``faces``: the pairs of faces
    (sorted) and the points."""
    tri = geo.tri[faces]
    a = tri + _EDGE_INSET * (geo.centroid[faces, None, :] - tri)
    b = np.roll(a, -1, axis=1)
    org, d = a.reshape(-1, 3), (b - a).reshape(-1, 3)
    length = np.linalg.norm(d, axis=1)
    unit = d / np.where(length > 0, length, 1.0)[:, None]
    own = np.repeat(faces, 3)
    start = np.zeros(len(own))
    todo = np.flatnonzero(length > 0)
    found_pair, found_at = [np.zeros((0, 2), np.int64)], [np.zeros((0, 3))]
    for _ in range(_CROSS_ROUNDS):
        if not len(todo):
            break
        o = org[todo] + start[todo, None] * unit[todo]
        res = scene.run(
            o.astype(np.float32),
            unit[todo].astype(np.float32),
            dists=(length[todo] - start[todo]).astype(np.float32),
            output=1,
        )
        prim, t = res["primID"].astype(np.int64), res["tfar"].astype(np.float64)
        hit = prim >= 0
        todo, prim, t = todo[hit], geo.rep[prim[hit]], t[hit]
        far = _crossing(geo, own[todo], prim, o[hit] + t[:, None] * unit[todo], length[todo])
        found_pair.append(np.sort(np.stack([own[todo[far]], prim[far]], axis=1), axis=1))
        found_at.append(o[hit][far] + t[far, None] * unit[todo[far]])
        start[todo] += t + 1e-6  # look on past every hit: an edge may cross several faces
        todo = todo[start[todo] < length[todo]]
    return np.concatenate(found_pair), np.concatenate(found_at)


def _crossing(
    geo: Geometry, own: np.ndarray, hit: np.ndarray, at: np.ndarray, length: np.ndarray
) -> Bool[np.ndarray, " n"]:
    """Whether a crossing ray of face ``own`` that met face ``hit`` at ``at`` found a true
    crossing: not a face sharing an edge with its own (the ray runs beside it), and not a
    face that shares a vertex, met within 1 % of the edge's length of that vertex (the
    ray starts and ends beside the faces round its corners); a face that shares one
    vertex and is met farther from it folds through the face."""
    same = geo.corner[own][:, :, None] == geo.corner[hit][:, None, :]  # (n, 3 own, 3 hit)
    shared = same.any(axis=2)  # own corners that the hit face has
    count = shared.sum(axis=1)
    corner = np.argmax(shared, axis=1)
    vertex = geo.tri[own, corner]
    away = np.linalg.norm(at - vertex, axis=1) > 0.01 * length
    return (count == 0) | ((count == 1) & away)


def _join(pair: Int[np.ndarray, "n 2"], at: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "k 2 3"]:
    """Segments through the points of each face pair, in order along their spread."""
    if not len(pair):
        return np.zeros((0, 2, 3))
    key = pair[:, 0] * (int(pair.max()) + 1) + pair[:, 1]
    order = np.lexsort((at[:, 0], key))
    key, at = key[order], at[order]
    same = key[1:] == key[:-1]
    segs = np.stack([at[:-1][same], at[1:][same]], axis=1)
    lone = np.r_[True, ~same] & np.r_[~same, True]  # a pair with one point: a dot
    return np.concatenate([segs, np.stack([at[lone], at[lone]], axis=1)])


@dataclasses.dataclass(frozen=True)
class Converged:
    """Per-face visible solid angles and the change from the level below (0 for faces
    decided by one ray), with counts of what was done."""

    solid_angles: Float[np.ndarray, " faces"]
    step: Float[np.ndarray, " faces"]
    candidates: int
    rays: int


@dataclasses.dataclass(frozen=True)
class _View:
    """A camera in the bounding-sphere frame: eye, basis, half-extent of the image plane
    at unit depth (tan of half the fov), and where rays start."""

    eye: Float[np.ndarray, "3"]
    right: Float[np.ndarray, "3"]
    up: Float[np.ndarray, "3"]
    forward: Float[np.ndarray, "3"]
    half: float
    skip: float  # rays start this far from the eye along their direction (radii)
    fits: bool  # the image holds the whole bounding sphere (no point leaves the frustum)
    target: Float[np.ndarray, "3"]  # the point looked at, and its depth: e = t - depth w,
    depth: float  # so that p - e = (p - t) + depth w loses nothing for a far eye

    @staticmethod
    def of(mesh: Mesh, camera: Camera) -> _View:
        e = mesh.local(camera.eye)
        t = mesh.local(camera.target)
        half = float(np.tan(np.radians(camera.fov) / 2))
        dist = float(np.linalg.norm(e))
        skip = max(0.0, dist - 1.0 - MARGIN)
        # the sphere lies within the cone of half-angle fov / 2 about the forward axis
        off = float(np.arctan2(np.linalg.norm(np.cross(-e, camera.forward)), -e @ camera.forward))
        # (an eye inside the sphere, a pose's, never holds it)
        fits = dist > 1.0 and off + float(np.arcsin(1.0 / dist)) <= np.radians(camera.fov) / 2 * (
            1 - 1e-9
        )
        depth = float(np.linalg.norm(t - e))
        w = camera.forward
        return _View(e, camera.right, camera.up, w, half, skip, fits, t, depth)


@dataclasses.dataclass(frozen=True)
class _Contours:
    """The contour segments of a view in mask cells (`GRID` + 2 a side: one cell of margin
    round the image) and, per cell, the segments through it (`_converged_numba.cell_lists`)."""

    u0: np.ndarray
    v0: np.ndarray
    u1: np.ndarray
    v1: np.ndarray
    start: np.ndarray
    segs: np.ndarray
    p0: np.ndarray  # (m, 3) the segments' ends in the bounding-sphere frame
    p1: np.ndarray
    table: np.ndarray  # `_converged_numba.bucket_table` of the buckets
    box: np.ndarray  # (entries, 4) u and v ranges of each entry's segment, in bucket order
    length: np.ndarray  # (m,) each segment's length in cells
    # per pair of `Geometry.pair`: no contour (two faces turned the same way, wound alike)
    smooth: np.ndarray


def _contours(geo: Geometry, view: _View, side: Float[np.ndarray, " faces"]) -> _Contours:
    """The segments that bound what the eye sees: contour edges (between a face that faces
    the eye and one that does not: ``side`` = N . e - offset > 0), boundary and
    non-manifold edges, curves where surfaces cross, and the image's border."""
    from . import _converged_numba as kern

    flips = kern.flipped(geo.pair[:, 0], geo.pair[:, 1], side)
    ends = np.concatenate([geo.vpos[geo.pair_ends[flips]], geo.fixed, geo.crossings])
    cut, keep = kern.project_segments(
        np.ascontiguousarray(ends[:, 0]), np.ascontiguousarray(ends[:, 1]), view.target,
        view.depth, view.right, view.up, view.forward, GRID / (2.0 * view.half), GRID, _NEAR,
    )  # fmt: skip
    far = view.eye + 4.0 * view.forward  # the border lies nowhere: never behind a face
    p0 = np.concatenate([ends[keep, 0], np.repeat(view.eye[None], 4, axis=0)])
    p1 = np.concatenate([ends[keep, 1], np.repeat(far[None], 4, axis=0)])
    n = GRID + 2.0
    lo, hi = 1.0, GRID + 1.0  # the image's border, in mask cells
    border = np.array([[lo, lo, hi, lo], [hi, lo, hi, hi], [hi, hi, lo, hi], [lo, hi, lo, lo]])
    u0, v0, u1, v1 = np.concatenate([cut, border.T], axis=1)
    cells = -(-int(n) // BUCKET)
    start, segs = kern.cell_lists(u0 / BUCKET, v0 / BUCKET, u1 / BUCKET, v1 / BUCKET, cells, cells)
    table = kern.bucket_table(start, cells)
    box = np.stack(
        [np.minimum(u0, u1), np.maximum(u0, u1), np.minimum(v0, v1), np.maximum(v0, v1)], axis=1
    )[segs]
    length = np.sqrt((u1 - u0) ** 2 + (v1 - v0) ** 2)
    smooth = geo.oriented.copy()
    smooth[flips] = False
    return _Contours(u0, v0, u1, v1, start, segs, p0, p1, table, box, length, smooth)


def _classify(
    view: _View,
    lines: _Contours,
    tri: Float[np.ndarray, "t 3 3"],
    which: Int[np.ndarray, " n"],
    owner: Int[np.ndarray, " n"],
    geo: Geometry,
    shown: Bool[np.ndarray, " faces"] | None = None,
    image: int = 0,
    threads: int = 1,
    min_size: float = -1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle ``tri[which[k]]``, a piece of face ``owner[k]``: whether a contour
    segment that does not lie wholly beyond the face's plane crosses its projected
    interior, or it reaches behind the eye; whether it lies wholly outside the image; its
    longest projected edge in cells; and, for an ``image`` of that many pixels a side,
    the flat index of a pixel centre that it holds, or -1 (asked only of triangles that
    no segment crosses and whose face is not ``shown``) (`_converged_numba.classify`, on
    ``threads`` threads: it holds no GIL). Triangles no longer than ``min_size`` cells are
    tested neither for crossings nor for pixel centres."""
    from . import _converged_numba as kern

    n = len(which)
    flag, outside = np.zeros(n, np.uint8), np.zeros(n, np.uint8)
    centre = np.zeros(n, np.int64)
    size = np.zeros(n)
    shown = np.zeros(0, bool) if shown is None else shown
    fixed = (
        view.target, view.depth, view.right, view.up, view.forward,
        GRID / (2.0 * view.half), _NEAR, GRID, BUCKET,
        lines.start, lines.segs, lines.table, lines.box, lines.length,
        lines.u0, lines.v0, lines.u1, lines.v1,
        lines.p0, lines.p1, geo.normal, geo.offset, shown, image / GRID, min_size,
    )  # fmt: skip

    def run(a: int, b: int) -> None:
        kern.classify(
            tri, which[a:b], owner[a:b], *fixed, flag[a:b], outside[a:b], size[a:b], centre[a:b]
        )

    bounds = np.linspace(0, n, max(1, min(threads, n // 4096)) + 1).astype(int)
    run_all(run, bounds[:-1], len(bounds) - 1, bounds[1:])
    return flag > 0, outside > 0, size, centre - 1


def _visible(
    scene,
    view: _View,
    tri: Float[np.ndarray, "t 3 3"],
    which: Int[np.ndarray, " n"],
    faces: Int[np.ndarray, " n"],
    threads: int,
    rep: Int[np.ndarray, " faces"],
) -> Bool[np.ndarray, " n"]:
    """Whether the eye sees the centroid of each triangle ``tri[which[k]]`` (on face
    ``faces[k]``, a first copy) within the image's frustum: the ray from the eye meets its
    own face first, or a copy of it (``rep``: `Geometry.rep`), or nothing (it grazed an
    edge)."""
    from . import _converged_numba as kern

    vis = np.zeros(len(faces), bool)
    step = min(TILE_RAYS, max(4096, -(-len(faces) // max(threads, 1))))
    starts = range(0, len(faces), step)

    def run(a: int) -> None:
        b = min(len(faces), a + step)
        org, d = np.empty((b - a, 3), np.float32), np.empty((b - a, 3), np.float32)
        length, inside = np.empty(b - a), np.empty(b - a, bool)
        kern.rays_to(
            tri, which[a:b], view.target, view.depth, view.right, view.up, view.forward,
            view.skip, view.half, view.fits, _NEAR, org, d, length, inside,
        )  # fmt: skip
        res = scene.run(org, d, output=1)
        prim, far = res["primID"], res["tfar"]
        # another face at the point's own depth (lying on it) takes the ray, as in the
        # item buffer: only a hit of the face itself, or none, or beyond it, sees it
        own = (prim >= 0) & (rep[np.maximum(prim, 0)] == faces[a:b])  # any of its copies
        seen = own | (prim < 0) | (far > length + tol.grazing)
        vis[a:b] = seen & inside

    run_all(run, starts, threads)
    return vis


def _solid_angles(tri: Float[np.ndarray, "n 3 3"], e: Float[np.ndarray, "3"]) -> np.ndarray:
    """|Omega| of triangles from ``e`` (Van Oosterom & Strackee, float64)."""
    from . import _converged_numba as kern

    out = np.empty(len(tri))
    kern.solid_angles(np.ascontiguousarray(tri), e, out)
    return out


def _split(tri: Float[np.ndarray, "n 3 3"]) -> Float[np.ndarray, "n 4 3 3"]:
    """The midpoint subdivision: three corner children and the middle one (index 3, whose
    centroid is its parent's)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, bc = (a + b) / 2, (a + c) / 2, (b + c) / 2
    kids = ((a, ab, ac), (ab, b, bc), (ac, bc, c), (bc, ac, ab))
    return np.stack([np.stack(k, axis=1) for k in kids], axis=1)


def _tied_values(
    sums: Float[np.ndarray, " n"], counts: Int[np.ndarray, " n"]
) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """Values of faces that coincide with others (`find_ties`): the item buffer's pixel
    sums, and as their step the error of a region of n pixels whose border of ~4 sqrt(n)
    pixels each err by half a pixel at random, ~2 n^(1/4) pixels."""
    n = np.maximum(counts, 1)
    return sums, 2.0 * n**0.25 * sums / n


def converged_angles(
    scene,
    geo: Geometry,
    mesh: Mesh,
    camera: Camera,
    threads: int,
    image: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> Converged:
    """Visible solid angles of every face from ``camera`` (module docstring). ``scene``:
    the committed Embree scene of ``mesh`` in the bounding-sphere frame; ``image``: the
    per-face pixel sums and counts of ``camera``'s item buffer and the buffer itself, if
    cast. They decide, without a ray, each face that no contour crosses and that shows a
    pixel or holds a pixel centre, and each piece of a crossed face that holds a pixel
    centre, and they are the values of faces that coincide with others."""
    view = _View.of(mesh, camera)
    side = geo.normal @ view.eye - geo.offset  # > 0: the eye sees the front
    # faces of closed surfaces turned away: hidden, whatever crosses them; copies of a
    # face are computed as their first copy, which then shares its value with them
    away = geo.sealed * side < 0
    look = geo.live & ~away & geo.own
    if image is not None and not geo.own.all():  # the pixels of a face's copies are its own
        image = (*(np.bincount(geo.rep, x, minlength=mesh.num_faces) for x in image[:2]),
                 image[2])  # fmt: skip
    fine = np.zeros(mesh.num_faces)
    coarse = np.zeros(mesh.num_faces)
    # faces that coincide with others: the item buffer's own values where it resolves
    # them (`TIED_PIXELS`), else cut into pieces like faces that contours cross
    tied = (
        geo.tied & (image[1] >= TIED_PIXELS)
        if image is not None
        else np.zeros(mesh.num_faces, bool)
    )
    if tied.any():
        t = np.flatnonzero(tied)
        fine[t], step = _tied_values(image[0][t], image[1][t])
        coarse[t] = fine[t] - step
    live = np.flatnonzero(look & ~tied)
    lines = _contours(geo, view, side)
    pixels = 0 if image is None else camera.resolution
    cand, rays = _whole_faces(scene, view, geo, lines, live, image, pixels, threads, fine)
    coarse[live] = fine[live]  # faces seen wholly or not at all: one value at every level
    pieces = (cand, geo.tri[cand]) if view.fits else _in_frustum(view, geo.tri[cand], cand)
    rays += _subdivide(
        scene, view, geo, lines, pieces, threads, fine, coarse,
        None if image is None else image[2],
    )  # fmt: skip
    if not geo.own.all():
        _share_copies(geo, side, fine, coarse)
    return Converged(fine, fine - coarse, len(cand), rays)


def _share_copies(
    geo: Geometry,
    side: Float[np.ndarray, " faces"],
    fine: Float[np.ndarray, " faces"],
    coarse: Float[np.ndarray, " faces"],
) -> None:
    """Give the value of each face that has copies (computed for its first copy: the
    copies are one surface) to the copy the eye sees (`_raycast.facing_copy`, the item
    buffer's rule too)."""
    choice = facing_copy(geo.rep, side)
    copies = np.flatnonzero(choice != geo.rep)
    first = geo.rep[copies]
    fine[copies], coarse[copies] = fine[first], coarse[first]
    fine[first], coarse[first] = 0.0, 0.0


def _whole_faces(
    scene,
    view: _View,
    geo: Geometry,
    lines: _Contours,
    faces: Int[np.ndarray, " n"],
    image: tuple[np.ndarray, ...] | None,
    pixels: int,
    threads: int,
    out: Float[np.ndarray, " faces"],
) -> tuple[Int[np.ndarray, " c"], int]:
    """Decide the ``faces`` that no contour segment crosses, seen wholly or not at all
    (``out[f]`` = its analytic solid angle or 0), by `_decide_whole`. Returns the faces
    that segments cross and the rays cast."""
    shown = None if image is None else image[1] > 0
    flag, outside, _, centre = _classify(
        view, lines, geo.tri, faces, faces, geo, shown, pixels, threads
    )
    flag |= geo.tied[faces]
    plain = ~outside & ~flag
    whole = faces[plain]
    seen, rays = _decide_whole(scene, view, geo, lines, whole, centre[plain], shown, threads)
    out[whole[seen]] = _solid_angles(geo.tri[whole[seen]], view.eye)
    return faces[~outside & flag], rays


def _decide_whole(
    scene,
    view: _View,
    geo: Geometry,
    lines: _Contours,
    whole: Int[np.ndarray, " n"],
    centre: Int[np.ndarray, " n"],
    shown: Bool[np.ndarray, " faces"] | None,
    threads: int,
) -> tuple[Bool[np.ndarray, " n"], int]:
    """Whether the eye sees each of the faces ``whole`` that no contour crosses
    (``centre``: a pixel centre each holds, or -1), and the rays cast. Each one is seen
    wholly or not at all, and so is each group of such faces joined by edges that are no
    contour (``lines.smooth``): visibility changes only across a contour. A group takes
    the word of the item buffer, where a pixel shows one of its faces (seen) or a pixel
    centre inside one shows another face (hidden), else of one ray at a member's
    centroid; a group where the item buffer says both (rounding at a contour it does not
    resolve) is decided face by face."""
    from . import _converged_numba as kern

    n = len(geo.tri)
    word = np.zeros(n, np.int8)  # what the item buffer says of each face
    if shown is not None:
        word[whole[centre >= 0]] = -1
        word[whole[shown[whole]]] = 1
    known = np.zeros(n, bool)
    known[whole] = True
    a, b = geo.pair[:, 0], geo.pair[:, 1]
    join = lines.smooth & known[a] & known[b]
    group = kern.groups(a[join], b[join], n)
    says_seen = np.bincount(group, weights=word > 0, minlength=n) > 0
    says_hidden = np.bincount(group, weights=word < 0, minlength=n) > 0
    g = group[whole]
    split = says_seen[g] & says_hidden[g]
    state = np.where(says_seen[g], 1, np.where(says_hidden[g], -1, 0)).astype(np.int8)
    state[split] = word[whole[split]]
    alone = np.flatnonzero(split & (state == 0))  # a ray each
    free = np.flatnonzero(~split & (state == 0))  # a ray a group
    _, first = np.unique(g[free], return_index=True)
    asked = np.concatenate([alone, free[first]])
    ray = _visible(scene, view, geo.tri, whole[asked], whole[asked], threads, geo.rep)
    state[asked] = np.where(ray, 1, -1)
    by_group = np.zeros(n, np.int8)
    by_group[g[free[first]]] = state[free[first]]
    state[free] = by_group[g[free]]
    return state > 0, len(asked)


def _in_frustum(
    view: _View, tri: Float[np.ndarray, "n 3 3"], face: Int[np.ndarray, " n"]
) -> tuple[Int[np.ndarray, " m"], Float[np.ndarray, "m 3 3"]]:
    """The parts of triangles ``tri`` (of faces ``face``) inside the image's frustum, as
    triangles and their faces (`_converged_numba.clip_to_frustum`). For a view that does
    not hold the whole bounding sphere (a pose inside a scene): a piece cut by the image's
    border would count wholly or not at all by its centroid, and one that reaches behind
    the eye cannot be projected; clipped, every piece lies in the frame, in front of the
    eye, and weighs only its part of the frame."""
    from . import _converged_numba as kern

    h, w = view.half, view.forward
    planes = np.stack([h * w - view.right, h * w + view.right, h * w - view.up, h * w + view.up])
    out = np.empty((5 * len(tri), 3, 3))
    owner = np.empty(5 * len(tri), np.int64)
    n = kern.clip_to_frustum(np.ascontiguousarray(tri), view.eye, planes, out, owner)
    return face[owner[:n]], out[:n]


def _subdivide(
    scene,
    view: _View,
    geo: Geometry,
    lines: _Contours,
    pieces: tuple[Int[np.ndarray, " c"], Float[np.ndarray, "c 3 3"]],
    threads: int,
    fine: Float[np.ndarray, " faces"],
    coarse: Float[np.ndarray, " faces"],
    ids: Int[np.ndarray, "r r"] | None = None,
) -> int:
    """Add to ``fine`` the visible solid angles of the crossed faces' ``pieces`` (faces and
    triangles: the faces themselves, or their parts in the frustum, `_in_frustum`), cut by
    midpoint subdivision wherever a segment crosses a piece longer than
    `PIECE` cells, and to ``coarse`` the same one level coarser (module docstring);
    returns the rays cast. Each leaf is seen at one point: its centroid, by a ray, or if
    no segment crosses it a pixel centre of the item buffer ``ids`` that it holds (the
    pixel shows its face or nothing)."""
    (face, tri), level, rays = pieces, 0, 0
    pixels = 0 if ids is None else len(ids)
    flat = None if ids is None else ids.reshape(-1)
    while len(face):
        kids = _split(tri).reshape(-1, 3, 3)
        kf = np.repeat(face, 4)
        level += 1
        split, _, size, centre = _classify(
            view, lines, kids, np.arange(len(kf)), kf, geo,
            np.zeros(len(geo.tri), bool), pixels, threads, min_size=PIECE,
        )  # fmt: skip
        split |= geo.tied[kf] & (level < TIED_LEVELS)
        # a piece is cut again while its longest edge exceeds `PIECE` cells: a sliver is
        # cut as long as it is long, however small its area
        split &= (size > PIECE) & (level < MAX_LEVEL)
        leaf = ~split
        seen = np.zeros(len(kf), bool)
        # a leaf longer than `PIECE` no segment crosses: seen wholly or not at all, so a
        # pixel centre in it will do; a smaller one is seen at its centroid (along a
        # contour, the centroids' errors cancel where other points' would add up); and
        # of coinciding faces the item buffer's pixels speak only for the one it chose
        held = leaf & (centre >= 0) & (size > PIECE) & ~geo.tied[kf]
        if flat is not None:
            shows = flat[centre[held]]
            seen[held] = (geo.rep[np.maximum(shows, 0)] == kf[held]) | (shows < 0)
        ask = np.flatnonzero(leaf & ~held)
        seen[ask] = _visible(scene, view, kids, ask, kf[ask], threads, geo.rep)
        rays += len(ask)
        om = _solid_angles(kids, view.eye)
        np.add.at(fine, kf[leaf], om[leaf] * seen[leaf])
        # the estimate one level coarser: a group none of whose children is cut further
        # counts as its parent, seen as its middle child is (at the parent's centroid, or
        # at a pixel centre that the middle child holds)
        last = ~split.reshape(-1, 4).any(axis=1)
        keep = leaf & ~np.repeat(last, 4)
        np.add.at(coarse, kf[keep], om[keep] * seen[keep])
        parent = om.reshape(-1, 4).sum(axis=1) * seen.reshape(-1, 4)[:, 3]
        np.add.at(coarse, face[last], parent[last])
        face, tri = kf[split], kids[split]
    return rays
