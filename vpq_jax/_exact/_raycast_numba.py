"""The numba code of `vpq_jax._exact._raycast`: the triangles' altitudes, from the merged
vertices without a (faces, 3, 3) temporary. Module-level functions, so that numba caches
the compiled code on disk."""

import numba as nb
import numpy as np

from .._geometry._mesh_numba import edge_cross


@nb.njit(cache=True, nogil=True, error_model="numpy")  # x / 0: inf or nan, no raise
def altitudes(vpos, corner, out):
    """Into ``out[f, k]``: triangle f's (corners ``vpos[corner[f]]``) altitude from corner
    k, twice its area over the length of the edge opposite k; 0 where that is not finite
    (a degenerate triangle). In float64, without fastmath: the bits of the same operations
    in numpy (``np.cross``, ``np.linalg.norm``), which `tests/test_exact.py` checks."""
    for f in range(len(corner)):
        x, y, z = edge_cross(vpos[corner[f, 0]], vpos[corner[f, 1]], vpos[corner[f, 2]])
        twice_area = np.sqrt(x * x + y * y + z * z)
        for k in range(3):
            p, q = vpos[corner[f, (k + 2) % 3]], vpos[corner[f, (k + 1) % 3]]
            d0, d1, d2 = p[0] - q[0], p[1] - q[1], p[2] - q[2]
            h = twice_area / np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            out[f, k] = h if np.isfinite(h) else 0.0
