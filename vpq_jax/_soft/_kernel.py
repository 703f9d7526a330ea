"""A fused CPU kernel (numba) for the soft model's sums over point-form faces.

`SoftModel.sweep` needs, per view, sums over faces of the soft solid angles a_i:

    s0 = sum a_i,  s1 = sum a_i log a_i,  s2 = sum a_i log q_i,  s3 = sum v_i (1 - exp(-a_i k))

(s3, with v_i = 1 for non-degenerate faces, only for the heuristic). XLA on CPU computes
a_i in one fused loop, but then writes it out and reduces each sum in its own scalar,
windowed pass, so each extra sum costs about as much as a_i itself: H and KL took ~1.0 s
for lucy at 2562 views, ~4 ns per face-view pair. This kernel evaluates the same formula as
the JAX point form (`_solid_angle.signed_solid_angles(form="point")`, `smooth_abs` and
`SoftModel._visibility_part`) in vectorised loops per view that accumulate the sums as they
go, with log and exp computed from the float bits and a polynomial so that they vectorise
too. It is a forward-only fast path for sweeps on CPU in float32; gradients, other devices
and float64 use the JAX functions, and the tests compare the two.

numba is imported on first use, so ``import vpq_jax`` does not pay for it; the compiled
code is cached on disk (numba ``cache=True``).
"""

from __future__ import annotations

import importlib.util

import numpy as np
from jaxtyping import Float, Int, UInt8


def available() -> bool:
    """True if numba is installed (checked without importing it)."""
    return importlib.util.find_spec("numba") is not None


def point_sums(
    eyes: Float[np.ndarray, "views 3"],
    idx: Int[np.ndarray, "views k"],
    w: Float[np.ndarray, "views k"],
    rows: tuple[np.ndarray, ...],
    front: UInt8[np.ndarray, "samples all_faces"],
    back: UInt8[np.ndarray, "samples all_faces"],
    col0: int,
    closed: bool,
    width: float,
    scales: Float[np.ndarray, " views"],
    valid: Float[np.ndarray, " faces"],
) -> Float[np.ndarray, "views 4"]:
    """(s0, s1, s2, s3) per view over the point-form faces (see the module docstring).

    ``eyes`` in the normalised frame; ``idx``, ``w`` the k = 6 sample views and weights of
    `SoftModel._weights` (scaled by 1 / LEVELS); ``rows`` the float32 (faces,) rows nx, ny,
    nz, cx, cy, cz, inv_nn and log_q of these faces, whose mask columns are
    ``front[:, col0:]`` and ``back[:, col0:]`` (``back`` unused if ``closed``); ``scales``
    the heuristic's pixels per steradian per view (0: s3 is not computed).
    """
    args = _kernel_args(eyes, idx, w, rows, front, back, col0, closed, width)
    import numba

    from . import _kernel_numba

    f32 = np.float32
    out = np.zeros((len(eyes), 4), f32)
    scales, valid = np.ascontiguousarray(scales, f32), np.ascontiguousarray(valid, f32)
    _kernel_numba.views(*args, scales, valid, out, numba.get_num_threads())
    return out


def _kernel_args(eyes, idx, w, rows, front, back, col0, closed, width) -> tuple:
    """The arguments both kernels take first, checked and in the dtypes and layout numba
    compiled them for."""
    if idx.shape[1] != 6:
        raise ValueError(f"the CPU kernel interpolates k = 6 sample views, got k = {idx.shape[1]}")
    f32 = np.float32
    # width 0 is the plain |omega|: u = min(|cos theta| / width, 1) = 1 wherever omega > 0.
    # 1 / width is then a large finite number (fastmath assumes no infinities, and
    # |cos theta| * 1e30 cannot overflow); omega = 0 still gives u = 0.
    inv_width = f32(1e30) if width == 0 else f32(1.0 / width)
    return (
        np.ascontiguousarray(eyes, f32),
        np.ascontiguousarray(idx, np.int64),
        np.ascontiguousarray(w, f32),
        tuple(np.ascontiguousarray(r, f32) for r in rows),
        np.ascontiguousarray(front),
        np.ascontiguousarray(front if closed else back),
        int(col0),
        bool(closed),
        inv_width,
    )


GRAD_SIZE = 3 + 9 + 18  # `_kernel_numba.GRAD_SIZE`, without importing numba


def point_sums_grad(
    eyes: Float[np.ndarray, "views 3"],
    idx: Int[np.ndarray, "views k"],
    w: Float[np.ndarray, "views k"],
    rows: tuple[np.ndarray, ...],
    front: UInt8[np.ndarray, "samples all_faces"],
    back: UInt8[np.ndarray, "samples all_faces"],
    col0: int,
    closed: bool,
    width: float,
) -> Float[np.ndarray, "views 30"]:
    """(s0, s1, s2) per view over the point-form faces and their derivatives: 3 sums,
    d s_k / d e (3 x 3, row-major) and d s_k / d w_j (3 x 6). Arguments as `point_sums`."""
    args = _kernel_args(eyes, idx, w, rows, front, back, col0, closed, width)
    import numba

    from . import _kernel_numba

    out = np.zeros((len(eyes), GRAD_SIZE), np.float32)
    _kernel_numba.views_grad(*args, out, numba.get_num_threads())
    return out
