"""The numba code of `vpq_jax._soft._solid_angle`: a face table's rows in one pass over
the faces, without (faces, 3, 3) temporaries. Module-level functions, so that numba
caches the compiled code on disk."""

import numba as nb
import numpy as np

from .._geometry._mesh_numba import edge_cross

# the rows of `face_rows`'s output, in order: `FaceTable`'s fields and their row counts
ROWS = (("v", 9), ("n", 3), ("inv_nn", 1), ("d", 1), ("sq", 3), ("dots", 3), ("c", 3), ("csq", 1))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def face_rows(vertices, faces, idx, degenerate, center, radius, out):
    """Into the columns of ``out`` (24 rows, `ROWS`; float32 or float64), for the faces
    ``idx`` in that order, the `FaceTable` rows of the triangle in the bounding-sphere
    frame, t_k = (vertices[faces[f, k]] - center) / radius: t, N = (t1 - t0) x (t2 - t0)
    (0 for a degenerate face), 2 / |N| (0 where |N| = 0), N . t0, |t_k|^2, t_a . t_b, the
    centroid c and |c|^2. Each in float64, sums of three terms from the first (as numpy's
    np.cross, np.mean and np.linalg.norm), then rounded once to ``out``'s type; no
    fastmath. `tests/test_soft.py` checks them against numpy: the float32 rows bit for
    bit."""
    t = np.empty((3, 3))
    for col in range(len(idx)):
        f = idx[col]
        for k in range(3):
            for j in range(3):
                t[k, j] = (vertices[faces[f, k], j] - center[j]) / radius
        n0, n1, n2 = edge_cross(t[0], t[1], t[2])
        if degenerate[f]:
            n0, n1, n2 = 0.0, 0.0, 0.0
        for k in range(3):
            for j in range(3):
                out[3 * k + j, col] = t[k, j]
        out[9, col], out[10, col], out[11, col] = n0, n1, n2
        half = 0.5 * np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        out[12, col] = 1.0 / half if half > 0 else 0.0
        out[13, col] = n0 * t[0, 0] + n1 * t[0, 1] + n2 * t[0, 2]
        for k in range(3):
            out[14 + k, col] = t[k, 0] * t[k, 0] + t[k, 1] * t[k, 1] + t[k, 2] * t[k, 2]
        out[17, col] = t[0, 0] * t[1, 0] + t[0, 1] * t[1, 1] + t[0, 2] * t[1, 2]
        out[18, col] = t[0, 0] * t[2, 0] + t[0, 1] * t[2, 1] + t[0, 2] * t[2, 2]
        out[19, col] = t[1, 0] * t[2, 0] + t[1, 1] * t[2, 1] + t[1, 2] * t[2, 2]
        c0 = (t[0, 0] + t[1, 0] + t[2, 0]) / 3.0
        c1 = (t[0, 1] + t[1, 1] + t[2, 1]) / 3.0
        c2 = (t[0, 2] + t[1, 2] + t[2, 2]) / 3.0
        out[20, col], out[21, col], out[22, col] = c0, c1, c2
        out[23, col] = c0 * c0 + c1 * c1 + c2 * c2


@nb.njit(cache=True, nogil=True, error_model="numpy")
def face_extents(vertices, faces, centroids, radius, out):
    """Into ``out[f]``: face f's largest corner-to-centroid distance over ``radius`` (the
    float64 operations of np.linalg.norm on the corners minus the centroid, then the
    maximum and the division)."""
    for f in range(len(faces)):
        r = 0.0
        for k in range(3):
            v = vertices[faces[f, k]]
            d0, d1, d2 = v[0] - centroids[f, 0], v[1] - centroids[f, 1], v[2] - centroids[f, 2]
            r = max(r, np.sqrt(d0 * d0 + d1 * d1 + d2 * d2))
        out[f] = r / radius
