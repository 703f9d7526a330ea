"""The numba code of `vpq_jax._geometry._mesh` and of the mesh tests built on it:
- `face_frames`: each face's edge cross product, its length and its corners' mean, in one
  pass over the faces (no (faces, 3, 3) temporaries);
- `edge_cross`: that cross product of one triangle, which the other per-face kernels
  (`_exact._raycast_numba`, `_soft._solid_angle_numba`) inline;
- `farthest`: the bounding sphere's farthest-point pass;
- `edges_pair_up`: the edge test of a closed surface (`_soft._occlusion.is_closed`).

Module-level functions, so that numba caches the compiled code on disk."""

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, inline="always")
def edge_cross(a, b, c):
    """(b - a) x (c - a) of the points ``a``, ``b``, ``c`` (3-vectors), in the operations
    and order of np.cross."""
    u0, u1, u2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    w0, w1, w2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    return u1 * w2 - u2 * w1, u2 * w0 - u0 * w2, u0 * w1 - u1 * w0


@nb.njit(cache=True, nogil=True, error_model="numpy")
def face_frames(local, faces, cross, norm, mean):
    """For face f with corners t_k = ``local[faces[f, k]]``: ``cross[f]`` = (t1 - t0) x
    (t2 - t0), ``norm[f]`` = its length and ``mean[f]`` = (t0 + t1 + t2) / 3. In float64,
    sums of three terms from the first, as numpy's np.cross, np.linalg.norm and np.mean
    compute them (the same bits: `tests/test_mesh.py` checks them); no fastmath."""
    for f in range(len(faces)):
        a, b, c = local[faces[f, 0]], local[faces[f, 1]], local[faces[f, 2]]
        x, y, z = edge_cross(a, b, c)
        cross[f, 0], cross[f, 1], cross[f, 2] = x, y, z
        norm[f] = np.sqrt(x * x + y * y + z * z)
        for j in range(3):
            mean[f, j] = (a[j] + b[j] + c[j]) / 3.0


@nb.njit(cache=True, nogil=True, error_model="numpy")
def farthest(x, center):
    """(index, distance) of the row of ``x`` (n, 3), n >= 1, farthest from ``center``: the
    first of ties, and the same numbers as np.argmax and max of np.linalg.norm(x - center,
    axis=1) for finite ``x`` (each distance the root of ((dx^2 + dy^2) + dz^2)), without
    its (n, 3) and (n,) temporaries."""
    best, at = -1.0, 0
    for j in range(len(x)):
        a, b, c = x[j, 0] - center[0], x[j, 1] - center[1], x[j, 2] - center[2]
        d = np.sqrt(a * a + b * b + c * c)
        if d > best:
            best, at = d, j
    return at, best


@nb.njit(cache=True, nogil=True)
def edges_pair_up(corner, vertices):
    """Whether no face (row of ``corner``: its corners, integers in [0, ``vertices``)) has
    two equal corners and every directed edge (corner k to corner k + 1) of the faces
    appears exactly once, and its reverse exactly once. That is, that the sorted arrays of
    the edges a -> b and of their reverses b -> a are equal and hold no value twice, found
    in linear time: the edges are bucketed by their lower end, and in each bucket the
    other ends, each with its direction, must come in pairs (one each way)."""
    n = len(corner)
    for f in range(n):
        a, b, c = corner[f, 0], corner[f, 1], corner[f, 2]
        if a == b or b == c or c == a:
            return False
    start = np.zeros(vertices + 1, np.int64)
    for f in range(n):
        for k in range(3):
            a, b = corner[f, k], corner[f, (k + 1) % 3]
            start[min(a, b) + 1] += 1
    for v in range(vertices):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    key = np.empty(3 * n, np.int64)  # in the bucket of the lower end: 2 x upper + (a < b)
    for f in range(n):
        for k in range(3):
            a, b = corner[f, k], corner[f, (k + 1) % 3]
            lo, hi = min(a, b), max(a, b)
            key[fill[lo]] = 2 * np.int64(hi) + (1 if a < b else 0)
            fill[lo] += 1
    for v in range(vertices):
        s, e = start[v], start[v + 1]
        if (e - s) % 2:
            return False
        part = key[s:e]
        if e - s > 32:
            part.sort()
        else:  # a few edges a vertex: insertion sort, in place
            for i in range(1, e - s):
                x, j = part[i], i - 1
                while j >= 0 and part[j] > x:
                    part[j + 1] = part[j]
                    j -= 1
                part[j + 1] = x
        for i in range(0, e - s, 2):
            if part[i] % 2 != 0 or part[i + 1] != part[i] + 1:
                return False
    return True
