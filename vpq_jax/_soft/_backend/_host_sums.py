"""The whole soft model on the host: its sums over faces, and their derivatives by the eye,
from numpy and the numba kernels, with no per-face XLA program.

`HostModel.sums(eyes)` gives, per eye (normalised frame), the sums s0 = sum a_i,
s1 = sum a_i log a_i, s2 = sum a_i log q_i and s3 (the heuristic's, when pixel scales are
given) that `_finish.sums_to_measures` turns into the measures; `HostModel.sums_grad(eyes)`
gives s0..s2 and d s_k / d e. It computes what `SoftModel._parts` computes:

* the k = `_layout.K` sample views nearest the eye and their weights
  (`SoftModel._weights`), and the weights' derivatives by the eye, in numpy (`weights`);
* the exact-form faces in `_numba_exact`, the point-form faces in `_numba_point`; each
  returns its sums' derivatives by the eye and by the weights (`_layout`), chained here.

Why: XLA on CPU spent 2-5 s compiling the per-face programs of every new mesh (their
shapes differ), which dominated a `best_view` call. With the faces on the host, the
gradient search compiles one small program (the optimiser around a callback,
`_host.model_sums`) that does not depend on the mesh, and the sweeps compile nothing.
CPU, float32 and k = 6 only (`_choose.host_unusable` says when it cannot be used); the JAX
functions remain the reference and the backend for other devices and float64.

The kernels share their per-face helpers (`_numba_shared`: the masks' interpolation, the
side seen, s1 and the 27 derivative accumulators), inlined into each loop at no measured
cost (figures in `_numba_shared`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from .._occlusion import LEVELS
from ._layout import D_EYE, D_WEIGHTS, GRAD_SIZE, SUMS, K, exact_rows, inv_width, point_rows


def weights(
    dirs: Float[np.ndarray, "samples 3"], kappa: float, eyes: Float[np.ndarray, "views 3"]
) -> tuple[Int[np.ndarray, "views 6"], Float[np.ndarray, "views 6"], np.ndarray]:
    """`SoftModel._weights` for many eyes, and d w / d e (views, 6, 3).

    u = e / |e|, s_j = d_j . u over the k + 1 nearest sample directions, kern_j =
    exp(kappa (s_j - 1)), r_j = kern_j - kern_(k+1), w_j = r_j / (LEVELS sum r). The
    neighbour set is piecewise constant, so the derivative flows through the s_j only."""
    eyes = np.asarray(eyes, np.float64)
    norm = np.linalg.norm(eyes, axis=1, keepdims=True)
    u = eyes / norm
    # einsum, not matmul: BLAS may split the sums differently with the thread count, and
    # a batch worker (1 CPU) must get the eyes this process gets (tests/test_batch.py)
    sims = np.einsum("vi,mi->vm", u, dirs)
    top = np.argpartition(-sims, K, axis=1)[:, : K + 1]
    order = np.argsort(-np.take_along_axis(sims, top, axis=1), axis=1, kind="stable")
    idx = np.take_along_axis(top, order, axis=1)
    s = np.take_along_axis(sims, idx, axis=1)
    kern = np.exp(kappa * (s - 1.0))
    raw = kern[:, :K] - kern[:, K:]
    total = np.maximum(raw.sum(axis=1, keepdims=True), 1e-30)
    w = raw / (LEVELS * total)
    d = dirs[idx]  # (views, k + 1, 3)
    dkern = (kappa * kern)[..., None] * d  # d kern_j / d u
    draw = dkern[:, :K] - dkern[:, K:]
    dtotal = draw.sum(axis=1, keepdims=True)
    dw_du = (draw * total[..., None] - raw[..., None] * dtotal) / (LEVELS * total[..., None] ** 2)
    # d u / d e = (I - u u^T) / |e|
    proj = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / norm[..., None]
    dw = np.einsum("vji,vik->vjk", dw_du, proj)
    return np.ascontiguousarray(idx[:, :K]), w.astype(np.float32), dw


@dataclasses.dataclass(frozen=True, eq=False)
class HostModel:
    """Host (numpy) views of a `SoftModel`'s arrays, in the dtypes and layout the numba
    kernels were compiled for."""

    exact_rows: tuple[np.ndarray, ...]  # 18 (exact faces,) rows, `_layout.exact_rows`
    point_rows: tuple[np.ndarray, ...]  # 8 (point faces,) rows, `_layout.point_rows`
    front: np.ndarray
    back: np.ndarray  # the front masks again for a closed mesh (not read there)
    valid: np.ndarray
    dirs: np.ndarray  # (samples, 3) float64
    kappa: float
    closed: bool
    inv_width: np.float32  # `_layout.inv_width`
    n_exact: int

    @staticmethod
    def of(model) -> HostModel:
        """The host views of ``model`` (a `SoftModel`; `np.asarray` of a CPU array is a
        view, so only the float32 rows are copies)."""
        front = np.ascontiguousarray(np.asarray(model.front_masks))
        return HostModel(
            exact_rows=exact_rows(model),
            point_rows=point_rows(model),
            front=front,
            back=front if model.closed else np.ascontiguousarray(np.asarray(model.back_masks)),
            valid=np.ascontiguousarray(np.asarray(model.valid), np.float32),
            dirs=np.asarray(model.sample_dirs, np.float64),
            kappa=float(model.kappa),
            closed=bool(model.closed),
            inv_width=inv_width(model.width),
            n_exact=int(model.n_exact),
        )

    @property
    def n_point(self) -> int:
        return int(self.point_rows[0].shape[0])

    def _groups(self) -> tuple:
        """(kernel module, its arguments after (eyes, idx, w), the faces' valid flags) of
        the face groups that have faces: the exact form's, then the point form's."""
        from . import _numba_exact, _numba_point

        ne, masks = self.n_exact, (self.front, self.back)
        out = []
        if ne:
            args = (self.exact_rows, *masks, self.closed, self.inv_width)
            out.append((_numba_exact, args, self.valid[:ne]))
        if self.n_point:
            args = (self.point_rows, *masks, ne, self.closed, self.inv_width)
            out.append((_numba_point, args, self.valid[ne:]))
        return tuple(out)

    def sums(
        self, eyes: Float[np.ndarray, "views 3"], scales: Float[np.ndarray, " views"] | None = None
    ) -> Float[np.ndarray, "views 4"]:
        """(s0, s1, s2, s3) per eye (normalised frame); s3 only where ``scales`` (the
        heuristic's pixels per steradian) is given and positive, else 0."""
        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        scales = np.zeros(n, np.float32) if scales is None else scales
        scales = np.ascontiguousarray(scales, np.float32)
        idx, w, _ = weights(self.dirs, self.kappa, eyes)
        out = np.zeros((n, 4), np.float32)
        for kernel, args, valid in self._groups():
            part = np.zeros((n, 4), np.float32)
            kernel.views(eyes, idx, w, *args, scales, valid, part, _threads())
            out += part
        return out

    def sums_grad(self, eyes: Float[np.ndarray, "views 3"]) -> Float[np.ndarray, "views 12"]:
        """(s0, s1, s2) per eye and d s_k / d e (3 x 3, row-major): 12 values per eye."""
        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        idx, w, dw = weights(self.dirs, self.kappa, eyes)
        raw = np.zeros((n, GRAD_SIZE), np.float64)
        for kernel, args, _ in self._groups():
            part = np.zeros((n, GRAD_SIZE), np.float32)
            kernel.views_grad(eyes, idx, w, *args, part, _threads())
            raw += part
        je = raw[:, D_EYE].reshape(n, SUMS, 3)
        jw = raw[:, D_WEIGHTS].reshape(n, SUMS, K)
        jac = je + np.einsum("vkj,vji->vki", jw, dw)
        return np.concatenate([raw[:, :SUMS], jac.reshape(n, SUMS * 3)], axis=1).astype(np.float32)


def _threads() -> int:
    import numba

    return numba.get_num_threads()
