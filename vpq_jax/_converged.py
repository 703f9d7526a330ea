"""Converged visible solid angles: each face's analytic solid angle times the fraction of it
that the eye sees, with rays only where that fraction can lie strictly between 0 and 1.

An item buffer gives a face the solid angles of the pixels whose centre ray hits it. A face
smaller than a pixel gets 0 or 1 pixel, and KL is convex in p, so the per-face sums of a
fixed resolution are biased on fine meshes (+21 % KL on lucy at 512^2, +0.45 % at 2048^2).
Here instead, for a face i seen from the eye e,

    a_i = Omega_i f_i,   f_i = int_i V dOmega / Omega_i,

with Omega_i the face's unoccluded solid angle (Van Oosterom & Strackee, float64), V the
visibility of a point of the face (a ray from the eye reaches it, inside the image's
frustum) and f_i estimated from rays at points of the face:

* The boundary of what the eye sees, on the image plane, is the projection of the mesh's
  contour edges: edges between a face that faces the eye and one that does not, boundary
  edges and non-manifold ones (merged by vertex position), and the image's border. A face
  whose projection meets none of them is wholly visible or wholly hidden: one ray, at its
  centroid, decides which.
* The contour edges are drawn into a `GRID` x `GRID` mask of the image (dilated by one
  cell); a face whose projected bounding box touches it is a candidate. Its fraction is a
  solid-angle weighted mean of V over the centroids of the 4^L sub-triangles of its
  L-fold midpoint subdivision, L = 2 (16 points) for faces up to one cell and one more
  per 4x the area, up to `MAX_LEVEL`.
* The centroids of level L - 1 are a quarter of those of level L (the middle child's
  centroid is its parent's), so each candidate also gets, for free, the estimate of the
  level below: ``step = a_L - a_(L-1)`` per face, from which `errors` estimates the
  measures' errors.

What is left out. Faces are planar, so a face only hides another across a contour edge,
except where meshes interpenetrate (a curve where two surfaces cross is no edge of
either): there the crossing faces are decided by their centroid. A visibility ray that
meets another face closer than `tol.grazing` radii before its point counts as seeing it.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from jaxtyping import Bool, Float, Int

from ._camera import Camera
from ._constants import tol
from ._mesh import Mesh
from ._raycast import MARGIN, TILE_RAYS

import os
PIECE = float(os.environ.get("VPQ_PIECE", 1.0))  # cells: a piece of a face is cut down to this (or a sixteenth of the face)
FACE_PIECES = float(os.environ.get("VPQ_FP", 16.0))
GRID = int(os.environ.get("VPQ_GRID", 1024))
MAX_LEVEL = 12  # subdivision levels at most (a face filling the image reaches ~1/4 cell)
_NEAR = 1e-9  # depth (radii) below which a point counts as behind the eye
_EDGE_INSET = 1e-3  # crossing rays run this fraction of the way in from an edge
_CROSS_ROUNDS = 8  # faces a crossing ray may look past
_PLANE_DIGITS = 6  # a face's plane, in radii, to this many decimals


class Geometry:
    """A mesh's float64 triangles in the bounding-sphere frame and its edges, for
    `converged_angles` (built once per mesh)."""

    def __init__(self, mesh: Mesh):
        self.tri = mesh.local(mesh.triangles)  # (F, 3, 3)
        v0, v1, v2 = self.tri[:, 0], self.tri[:, 1], self.tri[:, 2]
        self.normal = np.cross(v1 - v0, v2 - v0)  # 2 A n
        self.normal[mesh.degenerate] = 0.0
        self.offset = np.einsum("ij,ij->i", self.normal, v0)
        self.centroid = self.tri.mean(axis=1)
        self.live = ~mesh.degenerate
        self._edges(mesh)
        self.crossings = np.zeros((0, 2, 3))  # set from `find_crossings`

    def _edges(self, mesh: Mesh) -> None:
        """Edges by merged vertex position: pairs of faces that share one (``pair``,
        (E, 2)), and the endpoints of every edge that is always a contour (boundary or
        non-manifold: ``fixed``, (B, 2, 3))."""
        used, inverse = np.unique(mesh.faces, return_inverse=True)
        pos = mesh.local(mesh.vertices[used])
        _, merged = np.unique(pos, axis=0, return_inverse=True)
        corner = merged.reshape(-1)[inverse.reshape(-1, 3)]
        self.corner = corner  # (F, 3) merged vertex of each corner
        a = corner[:, [0, 1, 2]].reshape(-1)
        b = corner[:, [1, 2, 0]].reshape(-1)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        face = np.repeat(np.arange(mesh.num_faces), 3)
        keep = lo != hi  # an edge collapsed by merging is no edge
        lo, hi, face = lo[keep], hi[keep], face[keep]
        key = lo.astype(np.int64) * (int(corner.max()) + 1) + hi
        order = np.argsort(key, kind="stable")
        key, lo, hi, face = key[order], lo[order], hi[order], face[order]
        first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        count = np.diff(np.r_[first, len(key)])
        two = first[count == 2]
        self.pair = np.stack([face[two], face[two + 1]], axis=1)
        other = first[count != 2]
        vpos = np.zeros((int(corner.max()) + 1, 3))
        vpos[merged] = pos
        self.pair_ends = np.stack([vpos[lo[two]], vpos[hi[two]]], axis=1)  # (E, 2, 3)
        self.ends = np.concatenate(  # merged vertices of each edge id
            [np.stack([lo[two], hi[two]], axis=1), np.stack([lo[other], hi[other]], axis=1)]
        ).astype(np.int64)
        self.fixed = np.stack([vpos[lo[other]], vpos[hi[other]]], axis=1)  # (B, 2, 3)
        # edge ids: the pairs 0..E-1, then the fixed edges; each face's own edges
        gid = np.empty(len(first), np.int64)
        gid[count == 2] = np.arange(len(two))
        gid[count != 2] = len(two) + np.arange(len(other))
        rec = gid[np.cumsum(np.r_[True, key[1:] != key[:-1]]) - 1]
        by_face = np.argsort(face, kind="stable")
        f_sorted = face[by_face]
        slot = np.arange(len(f_sorted)) - np.searchsorted(f_sorted, f_sorted)
        self.own = np.full((mesh.num_faces, 3), -1, np.int64)
        self.own[f_sorted, slot] = rec[by_face]
        self.outline = np.zeros(0, np.int64)  # pair edges always drawn (`find_overlaps`)


def find_overlaps(geo: Geometry) -> Int[np.ndarray, " k"]:
    """The pair edges (indices) that outline of coplanar pieces of surface that overlap another piece in the
    same plane: where faces lie on one another, the item buffer's tie-breaking decides
    which one a ray sees, so visibility changes along such outlines though they are no
    contour. Planes are keyed by unit normal (up to sign) and offset, rounded to
    `_PLANE_DIGITS` digits; a piece is a set of its plane's faces connected by shared
    edges; two pieces overlap when their bounding boxes do."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = geo.normal / np.maximum(np.linalg.norm(geo.normal, axis=1), 1e-300)[:, None]
    flip = np.where(
        np.abs(n[:, 0]) > 1e-9, np.sign(n[:, 0]), np.where(np.abs(n[:, 1]) > 1e-9, np.sign(n[:, 1]), np.sign(n[:, 2]))
    )
    n = n * flip[:, None]
    key = np.round(np.column_stack([n, np.einsum("ij,ij->i", n, geo.centroid)]), _PLANE_DIGITS)
    key[~geo.live] = np.nan
    _, plane, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    plane = plane.reshape(-1)
    shared = (count[plane] > 1) & geo.live
    if not shared.any():
        return np.zeros(0, np.int64)
    f, g = geo.pair[:, 0], geo.pair[:, 1]
    same = (plane[f] == plane[g]) & shared[f] & shared[g]
    num = len(plane)
    graph = coo_matrix((np.ones(same.sum()), (f[same], g[same])), shape=(num, num))
    _, piece = connected_components(graph, directed=False)
    lo = np.full((piece.max() + 1, 3), np.inf)
    hi = np.full((piece.max() + 1, 3), -np.inf)
    np.minimum.at(lo, piece[shared], geo.tri[shared].min(axis=1))
    np.maximum.at(hi, piece[shared], geo.tri[shared].max(axis=1))
    pieces = np.unique(piece[shared])
    owner = np.zeros(piece.max() + 1, np.int64)
    owner[piece[shared]] = plane[shared]
    hit = np.zeros(piece.max() + 1, bool)
    for p in np.unique(owner[pieces]):
        mine = pieces[owner[pieces] == p]
        if len(mine) < 2:
            continue
        a, b = lo[mine], hi[mine]
        pad = 1e-9
        over = np.all((a[:, None, :] <= b[None, :, :] + pad) & (a[None, :, :] <= b[:, None, :] + pad), axis=2)
        np.fill_diagonal(over, False)
        hit[mine[over.any(axis=1)]] = True
    edge = (piece[f] != piece[g]) & ((shared[f] & hit[piece[f]]) | (shared[g] & hit[piece[g]]))
    return np.flatnonzero(edge)


def find_crossings(geo: Geometry, scene) -> Float[np.ndarray, "k 2 3"]:
    """Segments of the curves where faces cross one another without sharing a vertex
    (interpenetrating parts): the visibility of such faces changes along them, though
    they are no edge. Found with rays along every edge of every face (inset by
    `_EDGE_INSET` of the way to its centroid, so that they run inside it), each looking on
    past up to `_CROSS_ROUNDS` hits: where one meets a face that shares no vertex with its
    own, an edge of one face crosses the other, and
    each crossing pair of faces has two such points (more or fewer only numerically),
    joined here into segments."""
    live = np.flatnonzero(geo.live)
    if not len(live):
        return np.zeros((0, 2, 3))
    tri = geo.tri[live]
    a = tri + _EDGE_INSET * (geo.centroid[live, None, :] - tri)
    b = np.roll(a, -1, axis=1)
    org, d = a.reshape(-1, 3), (b - a).reshape(-1, 3)
    length = np.linalg.norm(d, axis=1)
    unit = d / np.where(length > 0, length, 1.0)[:, None]
    own = np.repeat(live, 3)
    start = np.zeros(len(own))
    todo = np.flatnonzero(length > 0)
    found_pair, found_at = [], []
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
        todo, prim, t = todo[hit], prim[hit], t[hit]
        far = _crossing(geo, own[todo], prim, o[hit] + t[:, None] * unit[todo], length[todo])
        found_pair.append(np.sort(np.stack([own[todo[far]], prim[far]], axis=1), axis=1))
        found_at.append(o[hit][far] + t[far, None] * unit[todo[far]])
        start[todo] += t + 1e-6  # look on past every hit: an edge may cross several faces
        todo = todo[start[todo] < length[todo]]
    if not found_pair:
        return np.zeros((0, 2, 3))
    return _join(np.concatenate(found_pair), np.concatenate(found_at))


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

    @staticmethod
    def of(mesh: Mesh, camera: Camera) -> _View:
        e = mesh.local(camera.eye)
        half = float(np.tan(np.radians(camera.fov) / 2))
        skip = max(0.0, float(np.linalg.norm(e)) - 1.0 - MARGIN)
        return _View(e, camera.right, camera.up, camera.forward, half, skip)

    def project(self, p: Float[np.ndarray, "*n 3"]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image-plane coordinates in cells of the `GRID` (u right, v down, [0, GRID] over
        the image) and the depth along the forward axis."""
        rel = p - self.eye
        depth = rel @ self.forward
        safe = np.where(depth > _NEAR, depth, 1.0)
        s = GRID / (2.0 * self.half)
        u = (rel @ self.right / safe) * s + GRID / 2
        v = GRID / 2 - (rel @ self.up / safe) * s
        return u, v, depth


def unoccluded(geo: Geometry, e: Float[np.ndarray, "3"]) -> Float[np.ndarray, " faces"]:
    """|Omega_i| from the eye ``e`` (Van Oosterom & Strackee, float64)."""
    a, b, c = geo.tri[:, 0] - e, geo.tri[:, 1] - e, geo.tri[:, 2] - e
    la, lb, lc = (np.sqrt(np.einsum("ij,ij->i", x, x)) for x in (a, b, c))
    num = geo.offset - geo.normal @ e  # a . (b x c) = N . (v0 - e)
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", a, c) * lb
        + np.einsum("ij,ij->i", b, c) * la
    )
    return np.where(geo.live, np.abs(2.0 * np.arctan2(num, den)), 0.0)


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


def _contours(geo: Geometry, view: _View) -> _Contours:
    """The segments that bound what the eye sees: contour edges (between a face that faces
    the eye and one that does not), boundary and non-manifold edges, overlap outlines,
    curves where surfaces cross, and the image's border."""
    from . import _converged_numba as kern

    side = geo.normal @ view.eye - geo.offset  # > 0: the eye sees the front
    flips = np.sign(side[geo.pair[:, 0]]) != np.sign(side[geo.pair[:, 1]])
    flips[geo.outline] = True
    ends = np.concatenate([geo.pair_ends[flips], geo.fixed, geo.crossings])
    u0, v0, u1, v1, keep = _clip_near(view, ends[:, 0], ends[:, 1])
    far = view.eye + 4.0 * view.forward  # the border lies nowhere: never behind a face
    p0 = np.concatenate([ends[keep, 0], np.repeat(view.eye[None], 4, axis=0)])
    p1 = np.concatenate([ends[keep, 1], np.repeat(far[None], 4, axis=0)])
    n = GRID + 2.0
    lo, hi = 1.0, GRID + 1.0  # the image's border, in mask cells
    border = np.array([[lo, lo, hi, lo], [hi, lo, hi, hi], [hi, hi, lo, hi], [lo, hi, lo, lo]])
    u0, v0, u1, v1 = (np.concatenate([x + 1.0, border[:, k]]) for k, x in enumerate((u0, v0, u1, v1)))
    start, segs = kern.cell_lists(u0, v0, u1, v1, int(n), int(n))
    return _Contours(u0, v0, u1, v1, start, segs, p0, p1)


def _clip_near(view: _View, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """Project segments pq, cut where they pass behind the eye: (u0, v0, u1, v1) of those
    that do not lie wholly behind it, and which those are."""
    dp, dq = (p - view.eye) @ view.forward, (q - view.eye) @ view.forward
    keep = (dp > _NEAR) | (dq > _NEAR)
    p, q, dp, dq = p[keep], q[keep], dp[keep], dq[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip((2.0 * _NEAR - dp) / (dq - dp), 0.0, 1.0)[:, None]  # depth 2 _NEAR there
    cut = p + s * (q - p)
    p = np.where((dp <= _NEAR)[:, None], cut, p)
    q = np.where((dq <= _NEAR)[:, None], cut, q)
    u0, v0, _ = view.project(p)
    u1, v1, _ = view.project(q)
    return u0, v0, u1, v1, keep


def _grid_coords(view: _View, tri: Float[np.ndarray, "n 3 3"]) -> tuple[np.ndarray, ...]:
    """Corners in cells of the mask (which has one cell of margin round the image) and
    whether the triangle reaches behind the eye or lies wholly outside the image."""
    u, v, depth = view.project(tri)
    behind = (depth <= _NEAR).any(axis=1)
    u, v = u + 1.0, v + 1.0
    outside = ~behind & (
        (u.max(axis=1) < 1) | (v.max(axis=1) < 1) | (u.min(axis=1) > GRID + 1) | (v.min(axis=1) > GRID + 1)
    )
    return u, v, behind, outside


def _flagged(
    view: _View, lines: _Contours, tri: Float[np.ndarray, "n 3 3"], normal: np.ndarray, offset: np.ndarray
) -> tuple[Bool[np.ndarray, " n"], Bool[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """Per triangle (in the plane n . x = offset): whether a contour segment that does not
    lie wholly beyond that plane crosses its projected interior, or it reaches behind the
    eye; whether it lies wholly outside the image; and its projected area in cells."""
    from . import _converged_numba as kern

    u, v, behind, outside = _grid_coords(view, tri)
    out = np.zeros(len(tri), np.uint8)
    u, v = np.ascontiguousarray(u), np.ascontiguousarray(v)
    side = np.sign(normal @ view.eye - offset)
    kern.crossed(
        u, v, lines.start, lines.segs, lines.u0, lines.v0, lines.u1, lines.v1,
        lines.p0, lines.p1, np.ascontiguousarray(normal), offset, side, GRID + 2, out,
    )
    area = 0.5 * np.abs((u[:, 1] - u[:, 0]) * (v[:, 2] - v[:, 0]) - (v[:, 1] - v[:, 0]) * (u[:, 2] - u[:, 0]))
    return (out > 0) | behind, outside, np.where(behind, np.inf, area)


def _visible(
    scene, view: _View, points: Float[np.ndarray, "n 3"], faces: Int[np.ndarray, " n"], threads: int
) -> Bool[np.ndarray, " n"]:
    """Whether the eye sees each point (on face ``faces[k]``) within the image's frustum:
    the ray from the eye meets its own face first (or nothing: it grazed an edge)."""
    vis = np.zeros(len(faces), bool)
    starts = range(0, len(faces), TILE_RAYS)

    def run(a: int) -> None:
        b = min(len(faces), a + TILE_RAYS)
        d = points[a:b] - view.eye
        dist = np.sqrt(np.einsum("nd,nd->n", d, d))
        unit = d / dist[:, None]
        org = view.eye + view.skip * unit
        res = scene.run(org.astype(np.float32), unit.astype(np.float32), output=1)
        prim, far = res["primID"], res["tfar"] + view.skip
        # another face at the point's own depth (lying on it) takes the ray, as in the
        # item buffer: only a hit of the face itself, or none, or beyond it, sees it
        seen = (prim == faces[a:b]) | (prim < 0) | (far > dist + tol.grazing)
        fw = d @ view.forward
        lim = view.half * fw
        inside = (fw > _NEAR) & (np.abs(d @ view.right) <= lim) & (np.abs(d @ view.up) <= lim)
        vis[a:b] = seen & inside

    if threads <= 1 or len(starts) <= 1:
        for a in starts:
            run(a)
    else:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(run, starts))
    return vis


def _solid_angles(tri: Float[np.ndarray, "n 3 3"], e: Float[np.ndarray, "3"]) -> np.ndarray:
    """|Omega| of triangles from ``e`` (Van Oosterom & Strackee, float64)."""
    a, b, c = tri[:, 0] - e, tri[:, 1] - e, tri[:, 2] - e
    la, lb, lc = (np.sqrt(np.einsum("ij,ij->i", x, x)) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", a, c) * lb
        + np.einsum("ij,ij->i", b, c) * la
    )
    return np.abs(2.0 * np.arctan2(num, den))


def _split(tri: Float[np.ndarray, "n 3 3"]) -> Float[np.ndarray, "n 4 3 3"]:
    """The midpoint subdivision: three corner children and the middle one (index 3, whose
    centroid is its parent's)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac, bc = (a + b) / 2, (a + c) / 2, (b + c) / 2
    kids = ((a, ab, ac), (ab, b, bc), (ac, bc, c), (bc, ac, ab))
    return np.stack([np.stack(k, axis=1) for k in kids], axis=1)


def converged_angles(
    scene, geo: Geometry, mesh: Mesh, camera: Camera, threads: int
) -> Converged:
    """Visible solid angles of every face from ``camera`` (module docstring). ``scene``:
    the committed Embree scene of ``mesh`` in the bounding-sphere frame."""
    view = _View.of(mesh, camera)
    omega = unoccluded(geo, view.eye)
    lines = _contours(geo, view)
    flag, outside, area = _flagged(view, lines, geo.tri, geo.normal, geo.offset)
    live = geo.live & ~outside & (omega > 0)
    plain = np.flatnonzero(live & ~flag)
    fine = np.zeros(mesh.num_faces)
    fine[plain] = omega[plain] * _visible(scene, view, geo.centroid[plain], plain, threads)
    coarse = fine.copy()
    rays = len(plain)
    cand = np.flatnonzero(live & flag)
    face, tri, level = cand, geo.tri[cand], 0
    while len(face):
        kids = _split(tri).reshape(-1, 3, 3)
        kf = np.repeat(face, 4)
        seen = _visible(scene, view, kids.mean(axis=1), kf, threads)
        rays += len(kf)
        om = _solid_angles(kids, view.eye)
        level += 1
        split, _, cells = _flagged(view, lines, kids, geo.normal[kf], geo.offset[kf])
        # a piece is cut again down to a sixteenth of its face or `PIECE` cells
        split &= (cells > np.minimum(PIECE, area[kf] / FACE_PIECES)) & (level < MAX_LEVEL)
        leaf = ~split
        np.add.at(fine, kf[leaf], om[leaf] * seen[leaf])
        # the estimate one level coarser: a group none of whose children is cut further
        # counts as its parent, seen as its middle child's centroid (the parent's)
        last = ~split.reshape(-1, 4).any(axis=1)
        keep = leaf & ~np.repeat(last, 4)
        np.add.at(coarse, kf[keep], om[keep] * seen[keep])
        parent = om.reshape(-1, 4).sum(axis=1) * seen.reshape(-1, 4)[:, 3]
        np.add.at(coarse, face[last], parent[last])
        face, tri = kf[split], kids[split]
    return Converged(fine, fine - coarse, len(cand), rays)
