"""A signed distance field of a mesh over a box, for keeping cameras clear of surfaces by
gradient: the exact distance to the nearest surface (`vpq_jax.free_space`), negative
inside a solid, sampled on a regular grid and interpolated trilinearly in JAX (continuous,
with a gradient almost everywhere and a finite one everywhere).

Values and positions are in the bounding-sphere frame (bounding radii), so the field does
not depend on the mesh's scale or position. Its error against the exact distance is at
most half the grid's diagonal step (the distance is 1-Lipschitz), so a search keeps
its eyes `DistanceField.margin` beyond the clearance, and checks the result exactly.

The grid also answers which parts of the box's free space are connected
(`DistanceField.components`: 6-connected cells at the clearance, `scipy.ndimage.label`)
and gives shortest paths between cells through free space (`DistanceField.route`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._errors import CameraError
from .._exact._view import free_space
from .._geometry._mesh import Mesh

CELLS = 30_000  # grid points of a field by default (town, 5664 faces: 2.8 s on 2 cores)


class DistanceField(eqx.Module):
    """Signed distance (bounding radii) on a grid over [lo, lo + step (shape - 1)]."""

    values: Float[Array, "nx ny nz"]
    lo: Float[Array, "3"]
    step: Float[Array, "3"]

    @staticmethod
    def build(mesh: Mesh, lo, hi, cells: int = CELLS, dtype=jnp.float32) -> DistanceField:
        """The field of ``mesh`` over the box [lo, hi] (mesh units) with about ``cells``
        grid points, spaced about equally on every axis."""
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        ext = hi - lo
        h = (np.prod(ext) / cells) ** (1 / 3)
        n = np.maximum(np.ceil(ext / h).astype(int) + 1, 2)
        axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        fs = free_space(mesh, pts)
        sdf = np.where(fs.inside, -fs.distance, fs.distance) / mesh.radius
        return DistanceField(
            jnp.asarray(sdf.reshape(n), dtype), jnp.asarray(mesh.local(lo), dtype),
            jnp.asarray(ext / (n - 1) / mesh.radius, dtype),
        )  # fmt: skip

    @property
    def margin(self) -> float:
        """Half the grid's diagonal step: the interpolation's worst error (bounding radii)."""
        return 0.5 * float(np.linalg.norm(np.asarray(self.step)))

    def __call__(self, u: Float[Array, "3"]) -> Float[Array, ""]:
        """The field at ``u`` (bounding-sphere frame): trilinear inside the grid; outside
        it, the nearest boundary value less the distance to the grid (a lower bound)."""
        n = jnp.asarray(self.values.shape)
        g = (u - self.lo) / self.step
        inside = jnp.clip(g, 0.0, n - 1.0)
        outside = jnp.sum(jnp.abs(g - inside) * self.step)
        i0 = jnp.clip(jnp.floor(inside).astype(jnp.int32), 0, n - 2)
        f = inside - i0
        v = self.values
        total = 0.0
        for corner in np.ndindex(2, 2, 2):
            c = jnp.asarray(corner)
            w = jnp.prod(jnp.where(c == 1, f, 1.0 - f))
            total = total + w * v[i0[0] + c[0], i0[1] + c[1], i0[2] + c[2]]
        return total - outside

    def cell(self, u: Float[np.ndarray, "3"]) -> tuple[int, int, int]:
        """The grid point nearest to ``u`` (bounding-sphere frame)."""
        n = np.asarray(self.values.shape)
        g = np.rint((np.asarray(u) - np.asarray(self.lo)) / np.asarray(self.step))
        return tuple(int(x) for x in np.clip(g, 0, n - 1).astype(int))

    def components(self, clearance: float) -> Int[np.ndarray, "nx ny nz"]:
        """Labels of the 6-connected parts of the grid points at least ``clearance``
        (bounding radii) from every surface and outside every solid (0: not free)."""
        from scipy import ndimage

        labels, _ = ndimage.label(np.asarray(self.values) >= clearance)
        return labels

    def route(
        self, a: Float[np.ndarray, "3"], b: Float[np.ndarray, "3"], clearance: float
    ) -> Float[np.ndarray, "k 3"]:
        """A shortest 26-connected path of free grid points (bounding-sphere frame) from
        the one nearest ``a`` to the one nearest ``b``, with ``a`` and ``b`` at its ends;
        `CameraError` if free space does not connect them."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        free = np.asarray(self.values) >= clearance
        ia, ib = self.cell(a), self.cell(b)
        labels = self.components(clearance)
        if labels[ia] == 0 or labels[ia] != labels[ib]:
            raise CameraError(
                f"free space does not connect the keyframes at {np.round(a, 4).tolist()} and "
                f"{np.round(b, 4).tolist()} (bounding-sphere frame): no path at the clearance"
            )
        idx = np.full(free.shape, -1)
        part = labels == labels[ia]
        idx[part] = np.arange(part.sum())
        pts = np.argwhere(part)
        step = np.asarray(self.step, np.float64)
        rows, cols, w = [], [], []
        for off in np.ndindex(3, 3, 3):
            o = np.asarray(off) - 1
            if not o.any():
                continue
            q = pts + o
            ok = np.all((q >= 0) & (q < free.shape), axis=1)
            j = np.full(len(pts), -1)
            j[ok] = idx[tuple(q[ok].T)]
            ok &= j >= 0
            rows.append(np.flatnonzero(ok))
            cols.append(j[ok])
            w.append(np.full(ok.sum(), np.linalg.norm(o * step)))
        graph = coo_matrix(
            (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
            shape=(len(pts), len(pts)),
        ).tocsr()
        _, pred = dijkstra(graph, indices=idx[ia], return_predecessors=True)
        chain = [idx[ib]]
        while chain[-1] != idx[ia]:
            chain.append(pred[chain[-1]])
        cells = pts[np.array(chain[::-1])]
        mid = np.asarray(self.lo, np.float64) + cells * step
        return np.vstack([np.asarray(a, float), mid[1:-1], np.asarray(b, float)])
