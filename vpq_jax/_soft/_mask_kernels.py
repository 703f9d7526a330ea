"""numba kernels of the mask builder (`_masks`): which surface points need an occlusion ray
from a sample eye, the rays themselves, the faces' visible fractions from the points' bits,
and the filling of the entries a side could not be measured from.

Per-point visibility is kept as bits, ``bits[view, point >> 3] >> (point & 7) & 1``: 1 if
the point sees that sample eye. A face's side is decided at the face (the sign of
n . (E - c), as `_occlusion.MaskBuilder` does), so every point of a face is on the same
side. All kernels release the GIL (``nogil``): the builder runs them on several threads.
"""

import numba as nb
import numpy as np

JIT = dict(cache=True, nogil=True, error_model="numpy")


@nb.njit(**JIT)
def plan_rays(
    eye, near_eyes, near_rows, bits, points, starts, nx, ny, nz, nc, closed, margin, offset, out
):
    """The points whose visibility from ``eye`` must be cast, and the bits of the others.

    A point whose face's side towards ``eye`` is the back of a closed mesh is not visible
    (bit 0, no ray). Another point takes the bit its neighbouring sample eyes
    ``near_eyes`` (at most 3: rows ``near_rows`` of ``bits``, already decided) agree on,
    if they all see the same side of its face as ``eye`` and ``eye`` is not within
    ``margin`` of the face's silhouette (|n . (E - c)| > margin: visibility at grazing is
    ragged, and it is what `grazing_fill` fills the other side with); otherwise (or
    without neighbours) it is cast. ``starts``: CSR offsets of each face's points.
    ``out`` = (row of bits to fill, cast indices, ray origins, directions, lengths; float32
    rays start ``offset`` towards the eye; n . (E - c) of every face, for `face_levels`).
    Returns (rays, points that needed an answer).
    """
    row, idx, org, dirs, dists, sides = out
    row[:] = 0
    m = len(near_rows)
    # the neighbours as scalars (a missing one repeats the first: the same answer)
    e0, e1, e2 = eye[0], eye[1], eye[2]
    a = near_eyes[0] if m > 0 else eye
    b = near_eyes[1] if m > 1 else a
    c = near_eyes[2] if m > 2 else a
    ra = near_rows[0] if m > 0 else 0
    rb = near_rows[1] if m > 1 else ra
    rc = near_rows[2] if m > 2 else ra
    n, pairs = 0, 0
    for f in range(len(nc)):
        s = nx[f] * e0 + ny[f] * e1 + nz[f] * e2 - nc[f]
        sides[f] = s
        if closed and s <= 0:
            continue
        sa = nx[f] * a[0] + ny[f] * a[1] + nz[f] * a[2] - nc[f]
        sb = nx[f] * b[0] + ny[f] * b[1] + nz[f] * b[2] - nc[f]
        sc = nx[f] * c[0] + ny[f] * c[1] + nz[f] * c[2] - nc[f]
        front = s > 0
        infer = (
            m > 0
            and abs(s) > margin
            and (sa > 0) == front and (sb > 0) == front and (sc > 0) == front
            and sa != 0 and sb != 0 and sc != 0
        )  # fmt: skip
        for p in range(starts[f], starts[f + 1]):
            pairs += 1
            byte, bit = p >> 3, np.uint8(1 << (p & 7))
            if infer:
                va = bits[ra, byte] & bit
                if (bits[rb, byte] & bit) == va and (bits[rc, byte] & bit) == va:
                    row[byte] |= va
                    continue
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
    return n, pairs


@nb.njit(**JIT)
def record_rays(hits, idx, n, row):
    """Set the bits of the cast points ``idx[:n]`` that no geometry occludes (hit < 0)."""
    for r in range(n):
        if hits[r] < 0:
            p = idx[r]
            row[p >> 3] |= np.uint8(1 << (p & 7))


@nb.njit(**JIT)
def face_levels(row, starts, sides, pos, levels, front, back):
    """The visible fraction of every face from one eye, as uint8 levels, from the bits
    ``row`` of its points (``starts``: CSR offsets of each face's points): into the front
    row where the eye sees the face's front (``sides``, n . (E - c) from `plan_rays`, > 0),
    else into the back row (if any: open meshes) where it sees the back (< 0), at the
    face's internal column ``pos``. Entries of the side not seen are left for
    `fill_rows`."""
    has_back = back.shape[0] > 0
    for f in range(len(pos)):
        a, b = starts[f], starts[f + 1]
        if b == a:
            v = np.uint8(0)
        elif b == a + 1:
            v = np.uint8(levels * ((row[a >> 3] >> (a & 7)) & 1))
        else:
            seen = 0
            for p in range(a, b):
                seen += (row[p >> 3] >> (p & 7)) & 1
            v = np.uint8(np.rint(seen * levels / (b - a)))
        if sides[f] > 0:
            front[pos[f]] = v
        elif sides[f] < 0 and has_back:
            back[pos[f]] = v


@nb.njit(**JIT)
def grazing_fill(eyes, nx, ny, nz, nc, pos, sign, reach, masks, lo, hi, out):
    """For faces ``lo:hi``: the value an unmeasured entry of the side ``sign`` (+1 front,
    -1 back) gets (the rule of `_occlusion`'s docstring): the mean measured level over the
    sample eyes near its silhouette (0 < sign n . (E - c) < ``reach``), else over all
    measuring eyes, else 0; into ``out[f]``. Row by row (the masks' memory order) and
    branch-free (3.4x faster than with branches on lucy)."""
    n = hi - lo
    n_near, n_all = np.zeros(n, np.int64), np.zeros(n, np.int64)
    near_sum, all_sum = np.zeros(n, np.int64), np.zeros(n, np.int64)
    for j in range(len(eyes)):
        ex, ey, ez = sign * eyes[j, 0], sign * eyes[j, 1], sign * eyes[j, 2]
        row = masks[j]
        for i in range(n):
            f = lo + i
            s = nx[f] * ex + ny[f] * ey + nz[f] * ez - sign * nc[f]
            v = np.int64(row[pos[f]])
            measured = s > 0
            near = measured and s < reach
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
def fill_rows(eyes, nx, ny, nz, nc, pos, sign, fill, masks, j0, j1):
    """Write ``fill[f]`` into the entries of sample eyes ``j0:j1`` that do not measure the
    side ``sign`` of face f (sign n . (E - c) <= 0)."""
    for j in range(j0, j1):
        ex, ey, ez = sign * eyes[j, 0], sign * eyes[j, 1], sign * eyes[j, 2]
        row = masks[j]
        for f in range(len(nc)):
            s = nx[f] * ex + ny[f] * ey + nz[f] * ez - sign * nc[f]
            c = pos[f]
            row[c] = fill[f] if s <= 0 else row[c]
