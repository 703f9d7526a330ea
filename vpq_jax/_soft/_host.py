"""The whole soft model on the host: its sums over faces, and their derivatives by the eye,
from numpy and the numba kernels, with no per-face XLA program.

`HostModel.sums(eyes)` gives, per eye (normalised frame), the sums s0 = sum a_i,
s1 = sum a_i log a_i, s2 = sum a_i log q_i and s3 (the heuristic's, when pixel scales are
given) that `SoftModel._finish` turns into the measures; `HostModel.sums_grad(eyes)` gives
s0..s2 and d s_k / d e. It computes what `SoftModel._parts` computes:

* the k = 6 sample views nearest the eye and their weights (`SoftModel._weights`), and the
  weights' derivatives by the eye, in numpy (`weights`);
* the exact-form faces in `_kernel_exact_numba`, the point-form faces in `_kernel_numba`;
  each returns its sums' derivatives by the eye and by the weights, chained here.

Why: XLA on CPU spent 2-5 s compiling the per-face programs of every new mesh (their
shapes differ), which dominated a `best_view` call. With the faces on the host, the
gradient search compiles one small program (the optimiser around a callback,
`_kernel_jax.model_sums`) that does not depend on the mesh, and the sweeps compile nothing.
CPU, float32 and k = 6 only (`SoftModel._kernel_unusable` says when it cannot be used);
the JAX functions remain the reference and the path for other devices and float64.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from . import _kernel
from ._occlusion import LEVELS

K = 6  # sample views interpolated per eye (the kernels' fixed k)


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
    """Host (numpy) views of a `SoftModel`'s arrays, for the kernels."""

    exact_rows: tuple[np.ndarray, ...]  # 18 (exact faces,) rows, `_kernel_exact_numba`
    point_rows: tuple[np.ndarray, ...]  # 8 (point faces,) rows, `SoftModel.kernel_rows`
    front: np.ndarray
    back: np.ndarray
    valid: np.ndarray
    dirs: np.ndarray  # (samples, 3) float64
    kappa: float
    closed: bool
    width: float
    n_exact: int

    @staticmethod
    def of(model) -> HostModel:
        t = model.exact_faces
        ne = model.n_exact
        host = [np.asarray(a) for a in (t.v, t.n, t.d, t.c, t.inv_nn, model.log_q)]
        v, n, d, c, inv_nn, log_q = host  # numpy before slicing: no XLA programs
        exact_rows = (*v, *n, d, *c, inv_nn, log_q[:ne])
        f32 = np.float32
        return HostModel(
            exact_rows=tuple(np.ascontiguousarray(np.asarray(r), f32) for r in exact_rows),
            point_rows=tuple(np.ascontiguousarray(r, f32) for r in _point_rows(model)),
            front=np.ascontiguousarray(np.asarray(model.front_masks)),
            back=np.ascontiguousarray(
                np.asarray(model.front_masks if model.closed else model.back_masks)
            ),
            valid=np.ascontiguousarray(np.asarray(model.valid), f32),
            dirs=np.asarray(model.sample_dirs, np.float64),
            kappa=float(model.kappa),
            closed=bool(model.closed),
            width=float(model.width),
            n_exact=int(ne),
        )

    @property
    def n_point(self) -> int:
        return int(self.point_rows[0].shape[0])

    def _inv_width(self) -> np.float32:
        # as `_kernel._kernel_args`: width 0 is the plain |omega|
        return np.float32(1e30) if self.width == 0 else np.float32(1.0 / self.width)

    def sums(
        self, eyes: Float[np.ndarray, "views 3"], scales: Float[np.ndarray, " views"] | None = None
    ) -> Float[np.ndarray, "views 4"]:
        """(s0, s1, s2, s3) per eye (normalised frame); s3 only where ``scales`` (the
        heuristic's pixels per steradian) is given and positive, else 0."""
        from . import _kernel_exact_numba

        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        scales = np.zeros(n, np.float32) if scales is None else np.asarray(scales, np.float32)
        idx, w, _ = weights(self.dirs, self.kappa, eyes)
        out = np.zeros((n, 4), np.float32)
        if self.n_exact:
            part = np.zeros((n, 4), np.float32)
            _kernel_exact_numba.views(
                eyes, idx, w, self.exact_rows, self.front, self.back, self.closed,
                self._inv_width(), scales, self.valid[: self.n_exact], part, _threads(),
            )  # fmt: skip
            out += part
        if self.n_point:
            out += _kernel.point_sums(
                eyes, idx, w, self.point_rows, self.front, self.back, self.n_exact,
                self.closed, self.width, scales, self.valid[self.n_exact :],
            )  # fmt: skip
        return out

    def sums_grad(self, eyes: Float[np.ndarray, "views 3"]) -> Float[np.ndarray, "views 12"]:
        """(s0, s1, s2) per eye and d s_k / d e (3 x 3, row-major): 12 values per eye."""
        from . import _kernel_exact_numba

        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        idx, w, dw = weights(self.dirs, self.kappa, eyes)
        raw = np.zeros((n, _kernel.GRAD_SIZE), np.float64)
        if self.n_exact:
            part = np.zeros((n, _kernel.GRAD_SIZE), np.float32)
            _kernel_exact_numba.views_grad(
                eyes, idx, w, self.exact_rows, self.front, self.back, self.closed,
                self._inv_width(), part, _threads(),
            )  # fmt: skip
            raw += part
        if self.n_point:
            raw += _kernel.point_sums_grad(
                eyes, idx, w, self.point_rows, self.front, self.back, self.n_exact,
                self.closed, self.width,
            )  # fmt: skip
        je = raw[:, 3:12].reshape(n, 3, 3)
        jw = raw[:, 12:30].reshape(n, 3, K)
        jac = je + np.einsum("vkj,vji->vki", jw, dw)
        return np.concatenate([raw[:, :3], jac.reshape(n, 9)], axis=1).astype(np.float32)


def _point_rows(model) -> tuple[np.ndarray, ...]:
    """`SoftModel.kernel_rows`, sliced on the host."""
    t = model.point_faces
    n, c = np.asarray(t.n), np.asarray(t.c)
    return (*n, *c, np.asarray(t.inv_nn), np.asarray(model.log_q)[model.n_exact :])


def _threads() -> int:
    import numba

    return numba.get_num_threads()
