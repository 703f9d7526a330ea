"""The whole soft model on the host: its sums over faces, and their derivatives by the eye,
from numpy and the numba kernels, with no per-face XLA program.

`HostModel.sums(eyes)` gives, per eye (normalised frame), the sums s0 = sum a_i,
s1 = sum a_i log a_i, s2 = sum a_i log q_i and s3 (the heuristic's, when pixel scales are
given) that `_finish.sums_to_measures` turns into the measures; `HostModel.sums_grad(eyes)`
gives s0..s2 and d s_k / d e. It computes what `SoftModel._parts` computes:

* the k = `_layout.K` sample views nearest the eye (`_numba_shared.nearest`: per eye in
  numba, 3 ms for 2562 eyes against 60 ms for numpy's argpartition over the eyes x
  samples similarities, same neighbours) and their weights (`SoftModel._weights`), and
  the weights' derivatives by the eye, in numpy (`weights`);
* the exact-form faces in `_numba_exact`, the point-form faces in `_numba_point`; each
  returns its sums' derivatives by the eye and by the weights (`_layout`), chained here.
  `sums` gives the point-form kernel its eyes in blocks of neighbours and, for a closed
  mesh, the cones of its chunks of faces, so that it skips those turned away (`_cull`).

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
from . import _cull
from ._layout import D_EYE, D_WEIGHTS, GRAD_SIZE, SUMS, K, exact_rows, inv_width, point_rows


def weights(
    dirs: Float[np.ndarray, "samples 3"],
    kappa: float,
    eyes: Float[np.ndarray, "views 3"],
    grad: bool = True,
) -> tuple[Int[np.ndarray, "views 6"], Float[np.ndarray, "views 6"], np.ndarray | None]:
    """`SoftModel._weights` for many eyes, and d w / d e (views, 6, 3) if ``grad``.

    u = e / |e|, s_j = d_j . u over the k + 1 nearest sample directions
    (`_numba_shared.nearest`: computed per eye, so a batch worker on 1 CPU gets the
    weights this process gets, tests/test_batch.py), kern_j = exp(kappa (s_j - 1)),
    r_j = kern_j - kern_(k+1), w_j = r_j / (LEVELS sum r). The neighbour set is piecewise
    constant, so the derivative flows through the s_j only."""
    from ._numba_shared import nearest

    eyes = np.asarray(eyes, np.float64)
    norm = np.linalg.norm(eyes, axis=1, keepdims=True)
    u = np.ascontiguousarray(eyes / norm)
    idx = np.empty((len(u), K + 1), np.int64)
    s = np.empty((len(u), K + 1), np.float64)
    nearest(u, np.ascontiguousarray(dirs, np.float64), idx, s)
    kern = np.exp(kappa * (s - 1.0))
    raw = kern[:, :K] - kern[:, K:]
    total = np.maximum(raw.sum(axis=1, keepdims=True), 1e-30)
    w = raw / (LEVELS * total)
    dw = None
    if grad:
        d = dirs[idx]  # (views, k + 1, 3)
        dkern = (kappa * kern)[..., None] * d  # d kern_j / d u
        draw = dkern[:, :K] - dkern[:, K:]
        dtotal = draw.sum(axis=1, keepdims=True)
        dw_du = (draw * total[..., None] - raw[..., None] * dtotal) / (
            LEVELS * total[..., None] ** 2
        )
        # d u / d e = (I - u u^T) / |e|
        proj = (np.eye(3)[None] - u[:, :, None] * u[:, None, :]) / norm[..., None]
        dw = np.einsum("vji,vik->vjk", dw_du, proj)
    return np.ascontiguousarray(idx[:, :K]), w.astype(np.float32), dw


@dataclasses.dataclass(frozen=True, eq=False)
class PointFaces:
    """The point-form faces as the kernels read them: their rows, the masks (the model's,
    from column ``col0``), valid flags, and for a closed mesh the cones of their chunks
    (`_cull.cones`; cones that cull nothing for an open mesh, whose back sides are seen)."""

    rows: tuple[np.ndarray, ...]  # 8 (faces,) rows, `_layout.point_rows`
    masks: tuple[np.ndarray, np.ndarray, int]  # front, back, first column of these faces
    valid: np.ndarray
    cull: tuple[tuple[np.ndarray, ...], int]  # 9 (chunks,) rows (`_cull.cones`), chunk size

    @staticmethod
    def of(model, front: np.ndarray, back: np.ndarray, closed: bool) -> PointFaces:
        """The point-form faces of ``model`` (a `SoftModel`; ``front``, ``back``: the host
        views of its masks). Culling works in any face order and gains most in the one
        `SoftModel.build` stores them in (`_solid_angle.split_faces`: `_cull.face_order`)."""
        rows, ne = point_rows(model), int(model.n_exact)
        valid = np.ascontiguousarray(np.asarray(model.valid)[ne:], np.float32)
        if closed:
            n, c = (np.stack(r, axis=1).astype(np.float64) for r in (rows[0:3], rows[3:6]))
            cones = _cull.cones(n, c, _cull.CHUNK)
        else:
            cones = _cull.never_cones(len(valid), _cull.CHUNK)
        return PointFaces(rows, (front, back, ne), valid, (cones, _cull.CHUNK))


@dataclasses.dataclass(frozen=True, eq=False)
class HostModel:
    """Host (numpy) views of a `SoftModel`'s arrays, in the dtypes and layout the numba
    kernels were compiled for."""

    exact_rows: tuple[np.ndarray, ...]  # 18 (exact faces,) rows, `_layout.exact_rows`
    point: PointFaces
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
        closed = bool(model.closed)
        back = front if closed else np.ascontiguousarray(np.asarray(model.back_masks))
        return HostModel(
            exact_rows=exact_rows(model),
            point=PointFaces.of(model, front, back, closed),
            front=front,
            back=back,
            valid=np.ascontiguousarray(np.asarray(model.valid), np.float32),
            dirs=np.asarray(model.sample_dirs, np.float64),
            kappa=float(model.kappa),
            closed=closed,
            inv_width=inv_width(model.width),
            n_exact=int(model.n_exact),
        )

    @property
    def n_point(self) -> int:
        return int(self.point.rows[0].shape[0])

    def sums(
        self, eyes: Float[np.ndarray, "views 3"], scales: Float[np.ndarray, " views"] | None = None
    ) -> Float[np.ndarray, "views 4"]:
        """(s0, s1, s2, s3) per eye (normalised frame); s3 only where ``scales`` (the
        heuristic's pixels per steradian) is given and positive, else 0."""
        from . import _numba_exact, _numba_point

        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        scales = np.zeros(n, np.float32) if scales is None else scales
        scales = np.ascontiguousarray(scales, np.float32)
        idx, w, _ = weights(self.dirs, self.kappa, eyes, grad=False)
        out = np.zeros((n, 4), np.float32)
        if self.n_exact:
            args = (self.exact_rows, self.front, self.back, self.closed, self.inv_width)
            _numba_exact.views(eyes, idx, w, *args, scales, self.valid, out, _threads())
        if self.n_point:
            order, starts = _cull.view_blocks(eyes, _threads())
            p = self.point
            cones, chunk = p.cull
            opts = (self.closed, self.inv_width, chunk)
            part = np.zeros((n, 4), np.float64)
            by = (eyes[order], idx[order], w[order])
            _numba_point.views(
                *by, p.masks, p.rows, cones, opts, scales[order], p.valid, starts, part
            )
            out[order] += part.astype(np.float32)
        return out

    def sums_grad(self, eyes: Float[np.ndarray, "views 3"]) -> Float[np.ndarray, "views 12"]:
        """(s0, s1, s2) per eye and d s_k / d e (3 x 3, row-major): 12 values per eye."""
        from . import _numba_exact, _numba_point

        eyes = np.array(eyes, np.float32)  # a writable copy: one numba signature
        n = len(eyes)
        idx, w, dw = weights(self.dirs, self.kappa, eyes)
        raw = np.zeros((n, GRAD_SIZE), np.float64)
        groups = []
        if self.n_exact:
            groups.append((_numba_exact, (self.exact_rows, self.front, self.back)))
        if self.n_point:
            front, back, col0 = self.point.masks
            groups.append((_numba_point, (self.point.rows, front, back, col0)))
        for kernel, args in groups:
            part = np.zeros((n, GRAD_SIZE), np.float32)
            kernel.views_grad(eyes, idx, w, *args, self.closed, self.inv_width, part, _threads())
            raw += part
        je = raw[:, D_EYE].reshape(n, SUMS, 3)
        jw = raw[:, D_WEIGHTS].reshape(n, SUMS, K)
        jac = je + np.einsum("vkj,vji->vki", jw, dw)
        return np.concatenate([raw[:, :SUMS], jac.reshape(n, SUMS * 3)], axis=1).astype(np.float32)


def _threads() -> int:
    import numba

    return numba.get_num_threads()
