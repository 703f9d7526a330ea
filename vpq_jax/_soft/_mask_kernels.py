"""numba kernels of the mask builder (`_masks`): which surface points need an occlusion ray
from a sample eye, the rays themselves, the faces' visible fractions from the points' bits,
and the filling of the entries a side could not be measured from.

Per-point visibility is kept as bits, ``bits[view, point >> 3] >> (point & 7) & 1``: 1 if
the point sees that sample eye. A face's side is decided at the face (the sign of
n . (E - c), as `_occlusion.MaskBuilder` does); a point shared by faces (a vertex) has one
ray whatever side each face turns to the eye. Faces are in the model's internal order.
All kernels release the GIL (``nogil``): the builder runs them on several threads.
"""

import numba as nb
import numpy as np

JIT = dict(cache=True, nogil=True, error_model="numpy")


@nb.njit(**JIT)
def plan_rays(
    eye, near_eyes, near_rows, bits, starts, cols, nx, ny, nz, nc, pn, closed, margin, need,
    row, sides,
):  # fmt: skip
    """Which points must cast their ray to ``eye``, and the bits of the others.

    A point is needed if a face it samples (face f's points are
    ``cols[starts[f]:starts[f + 1]]``) turns to ``eye`` a side that can be seen: not the
    back of a closed mesh (nothing is visible through that). A needed point takes the bit
    its neighbouring sample eyes ``near_eyes`` (at most 3: rows ``near_rows`` of
    ``bits``, already decided) agree on, if they all see the same side of the point's
    surface as ``eye`` and ``eye`` is not within ``margin`` of its silhouette
    (|n . (E - p)| > margin: visibility at grazing is ragged, and it is what
    `grazing_fill` fills the other side with); otherwise (or without neighbours) it casts.
    The surface at a point is its plane ``pn`` (rows n_x, n_y, n_z, n . p): its face's
    for a surface point, the area-weighted mean of its faces' for a corner (NaN where
    that cancels: such a point always casts).

    Writes ``row`` (the bits of ``eye``: inferred ones), ``need`` (per point: 1 where it
    must cast, else 0; zero on entry) and ``sides`` (each face's n . (E - c), for
    `face_levels`). Returns the points that needed an answer.
    """
    row[:] = 0
    m = len(near_rows)
    e0, e1, e2 = eye[0], eye[1], eye[2]
    for f in range(len(nc)):
        s = nx[f] * e0 + ny[f] * e1 + nz[f] * e2 - nc[f]
        sides[f] = s
        if closed and s <= 0:
            continue
        for q in range(starts[f], starts[f + 1]):
            need[cols[q]] = 1
    # the neighbours as scalars (a missing one repeats the first: the same answer)
    a = near_eyes[0] if m > 0 else eye
    b = near_eyes[1] if m > 1 else a
    c = near_eyes[2] if m > 2 else a
    ra = near_rows[0] if m > 0 else 0
    rb = near_rows[1] if m > 1 else ra
    rc = near_rows[2] if m > 2 else ra
    pairs = 0
    for p in range(len(need)):
        if need[p] == 0:
            continue
        pairs += 1
        if m == 0:
            continue
        x, y, z, o = pn[0, p], pn[1, p], pn[2, p], pn[3, p]
        s = x * e0 + y * e1 + z * e2 - o
        sa = x * a[0] + y * a[1] + z * a[2] - o
        sb = x * b[0] + y * b[1] + z * b[2] - o
        sc = x * c[0] + y * c[1] + z * c[2] - o
        front = s > 0
        if not (
            abs(s) > margin
            and (sa > 0) == front and (sb > 0) == front and (sc > 0) == front
            and sa != 0 and sb != 0 and sc != 0
        ):  # fmt: skip
            continue
        byte, bit = p >> 3, np.uint8(1 << (p & 7))
        va = bits[ra, byte] & bit
        if (bits[rb, byte] & bit) == va and (bits[rc, byte] & bit) == va:
            row[byte] |= va
            need[p] = 0
    return pairs


@nb.njit(**JIT)
def emit_rays(eye, points, need, cursor, offset, idx, org, dirs, dists):
    """The rays of the points marked in ``need`` from ``cursor`` on (clearing the marks),
    until the buffers are full: their indices, float32 origins ``offset`` towards
    ``eye``, directions and lengths. Returns (rays written, where to go on from)."""
    e0, e1, e2 = eye[0], eye[1], eye[2]
    n, room = 0, len(idx)
    for p in range(cursor, len(need)):
        if need[p] == 0:
            continue
        need[p] = 0
        d0, d1, d2 = e0 - points[p, 0], e1 - points[p, 1], e2 - points[p, 2]
        dist = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        d0, d1, d2 = d0 / dist, d1 / dist, d2 / dist
        idx[n] = p
        org[n, 0] = points[p, 0] + offset * d0
        org[n, 1] = points[p, 1] + offset * d1
        org[n, 2] = points[p, 2] + offset * d2
        dirs[n, 0], dirs[n, 1], dirs[n, 2] = d0, d1, d2
        dists[n] = dist - offset
        n += 1
        if n == room:
            return n, p + 1
    return n, len(need)


@nb.njit(**JIT)
def record_rays(hits, idx, n, row):
    """Set the bits of the cast points ``idx[:n]`` that no geometry occludes (hit < 0)."""
    for r in range(n):
        if hits[r] < 0:
            p = idx[r]
            row[p >> 3] |= np.uint8(1 << (p & 7))


@nb.njit(**JIT)
def face_levels(row, starts, cols, sides, levels, front, back):
    """The visible fraction of every face from one eye, as uint8 levels, from the bits
    ``row`` of its points (``cols[starts[f]:starts[f + 1]]``): into the front row where
    the eye sees the face's front (``sides``, n . (E - c) from `plan_rays`, > 0), else
    into the back row (if any: open meshes) where it sees the back (< 0). Faces are in
    the model's internal order. Entries of the side not seen are left for `fill_rows`."""
    has_back = back.shape[0] > 0
    for f in range(len(sides)):
        s = sides[f]
        if not (s > 0 or (s < 0 and has_back)):
            continue
        a, b = starts[f], starts[f + 1]
        if b == a:
            v = np.uint8(0)
        elif b == a + 1:
            p = cols[a]
            v = np.uint8(levels * ((row[p >> 3] >> (p & 7)) & 1))
        else:
            seen = 0
            for q in range(a, b):
                p = cols[q]
                seen += (row[p >> 3] >> (p & 7)) & 1
            v = np.uint8(np.rint(seen * levels / (b - a)))
        if s > 0:
            front[f] = v
        else:
            back[f] = v


@nb.njit(**JIT)
def grazing_fill(eyes, nx, ny, nz, nc, sign, reach, masks, lo, hi, out):
    """For faces ``lo:hi`` (internal order): the value an unmeasured entry of the side
    ``sign`` (+1 front, -1 back) gets (the rule of `_occlusion`'s docstring): the mean
    measured level over the sample eyes near its silhouette (0 < sign n . (E - c) <
    ``reach``), else over all measuring eyes, else 0; into ``out[f]``. Row by row (the
    masks' memory order), contiguous and branch-free, so that it vectorises."""
    n = hi - lo
    n_near, n_all = np.zeros(n, np.int32), np.zeros(n, np.int32)
    near_sum, all_sum = np.zeros(n, np.int32), np.zeros(n, np.int32)
    for j in range(len(eyes)):
        ex, ey, ez = sign * eyes[j, 0], sign * eyes[j, 1], sign * eyes[j, 2]
        row = masks[j]
        for i in range(n):
            f = lo + i
            s = nx[f] * ex + ny[f] * ey + nz[f] * ez - sign * nc[f]
            v = np.int32(row[f])
            measured = np.int32(s > 0)
            near = measured & np.int32(s < reach)
            n_all[i] += measured
            all_sum[i] += v * measured
            n_near[i] += near
            near_sum[i] += v * near
    for i in range(n):
        if n_near[i] > 0:
            out[lo + i] = np.uint8(np.rint(near_sum[i] / n_near[i]))
        elif n_all[i] > 0:
            out[lo + i] = np.uint8(np.rint(all_sum[i] / n_all[i]))
        else:
            out[lo + i] = np.uint8(0)


@nb.njit(**JIT)
def fill_rows(eyes, nx, ny, nz, nc, sign, fill, masks, j0, j1):
    """Write ``fill[f]`` into the entries of sample eyes ``j0:j1`` that do not measure the
    side ``sign`` of face f (sign n . (E - c) <= 0; internal order)."""
    for j in range(j0, j1):
        ex, ey, ez = sign * eyes[j, 0], sign * eyes[j, 1], sign * eyes[j, 2]
        row = masks[j]
        for f in range(len(nc)):
            s = nx[f] * ex + ny[f] * ey + nz[f] * ez - sign * nc[f]
            row[f] = fill[f] if s <= 0 else row[f]


@nb.njit(**JIT)
def cover_corners(corner, faces, first, incident):
    """Vertices such that every face of ``faces`` (rows of ``corner``: its three merged
    vertices) has a corner among them. Greedily, in the order of ``faces``: an uncovered
    face takes its corner that covers the most faces not yet covered (vertex v's faces
    are ``incident[first[v]:first[v + 1]]``, rows of ``corner`` too). On a regular
    triangulation (six faces a vertex) about a third of the vertices."""
    nv = len(first) - 1
    left = np.empty(nv, np.int64)  # uncovered faces at each vertex
    for v in range(nv):
        left[v] = first[v + 1] - first[v]
    covered = np.zeros(len(corner), np.bool_)
    chosen = np.zeros(nv, np.bool_)
    for f in faces:
        if covered[f]:
            continue
        v = corner[f, 0]
        for j in range(1, 3):
            w = corner[f, j]
            if left[w] > left[v]:
                v = w
        chosen[v] = True
        for q in range(first[v], first[v + 1]):
            g = incident[q]
            if covered[g]:
                continue
            covered[g] = True
            for j in range(3):
                left[corner[g, j]] -= 1
    return chosen


@nb.njit(**JIT)
def corner_normals(at, normals, areas, faces, cover, out):
    """Into ``out[i]``: the unit sum of area x normal of the faces ``faces`` (rows of
    ``at``: their three merged vertices; ``normals``, ``areas`` by face) at the vertex
    ``cover[i]``, NaN where they cancel. Summed as np.bincount sums them, corner 0 of
    every face in order, then corner 1, then corner 2 (the same bits as that numpy
    form: tests/test_masks.py)."""
    acc = np.zeros((int(at.max()) + 1 if len(at) else 0, 3))
    for k in range(3):
        for i in range(len(faces)):
            f, v = faces[i], at[i, k]
            for c in range(3):
                acc[v, c] += normals[f, c] * areas[f]
    for i in range(len(cover)):
        x, y, z = acc[cover[i], 0], acc[cover[i], 1], acc[cover[i], 2]
        norm = np.sqrt(x * x + y * y + z * z)
        if norm > 0:
            out[i, 0], out[i, 1], out[i, 2] = x / norm, y / norm, z / norm
        else:
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan


@nb.njit(**JIT)
def farthest_order(dirs):
    """Greedy farthest-point order of the unit vectors ``dirs`` from ``dirs[0]``: each
    next one is the farthest (least cosine) from those before it (first of ties)."""
    m = len(dirs)
    order = np.empty(m, np.int64)
    near = np.empty(m)  # cosine to the nearest chosen direction
    for i in range(m):
        near[i] = dirs[i, 0] * dirs[0, 0] + dirs[i, 1] * dirs[0, 1] + dirs[i, 2] * dirs[0, 2]
    order[0] = 0
    for k in range(1, m):
        j = 0
        for i in range(1, m):
            if near[i] < near[j]:
                j = i
        order[k] = j
        x, y, z = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        for i in range(m):
            c = dirs[i, 0] * x + dirs[i, 1] * y + dirs[i, 2] * z
            if c > near[i]:
                near[i] = c
    return order
