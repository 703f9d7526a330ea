"""What the host kernels read and write, defined once for the host bridge and both numba
kernels: k, the layout of the sums and their derivatives, the face rows, and 1 / width.

Per eye the kernels give the sums s0 = sum a_i, s1 = sum a_i log a_i and s2 = sum a_i log q_i
(`SUMS` values; the forward kernels add s3, the heuristic's), and with derivatives
`GRAD_SIZE` values: the sums, d s_k / d e (3 x 3, row k = d s_k / d e, `D_EYE`) and
d s_k / d w_j by the k interpolation weights (3 x K, `D_WEIGHTS`), which the host bridge
chains with d w / d e (`_host_sums.weights`).

numpy only: the host bridge reads it without importing numba.
"""

from __future__ import annotations

import numpy as np

K = 6  # sample views interpolated per eye: the kernels unroll this many (w0..w5)
SUMS = 3  # s0, s1, s2
D_EYE = slice(SUMS, SUMS + SUMS * 3)
D_WEIGHTS = slice(D_EYE.stop, D_EYE.stop + SUMS * K)
GRAD_SIZE = D_WEIGHTS.stop  # 30


def inv_width(width: float) -> np.float32:
    """1 / ``width`` for the kernels' edge-on smoothing u = min(|cos theta| / width, 1).

    Width 0 is the plain |omega|: u = 1 wherever omega > 0. 1 / width is then a large
    finite number (fastmath assumes no infinities, and |cos theta| * 1e30 cannot
    overflow); omega = 0 still gives u = 0."""
    return np.float32(1e30) if width == 0 else np.float32(1.0 / width)


def _host_rows(rows) -> tuple[np.ndarray, ...]:
    # numpy before slicing or casting: no XLA programs
    return tuple(np.ascontiguousarray(np.asarray(r), np.float32) for r in rows)


def point_rows(model) -> tuple[np.ndarray, ...]:
    """The 8 (point faces,) float32 rows `_numba_point` reads: nx, ny, nz, cx, cy, cz,
    inv_nn and log_q (``model``: a `SoftModel`; its point-form faces come after its
    ``n_exact`` exact-form faces)."""
    t = model.point_faces
    n, c, log_q = np.asarray(t.n), np.asarray(t.c), np.asarray(model.log_q)
    return _host_rows((*n, *c, np.asarray(t.inv_nn), log_q[model.n_exact :]))


def exact_rows(model) -> tuple[np.ndarray, ...]:
    """The 18 (exact faces,) float32 rows `_numba_exact` reads: v0x, v0y, v0z, v1x, ...,
    v2z, nx, ny, nz, d, cx, cy, cz, inv_nn and log_q."""
    t = model.exact_faces
    v, n, d, c, inv_nn, log_q = (np.asarray(a) for a in (t.v, t.n, t.d, t.c, t.inv_nn, model.log_q))
    return _host_rows((*v, *n, d, *c, inv_nn, log_q[: model.n_exact]))
