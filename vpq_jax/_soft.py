"""The differentiable soft visibility model: per-face visible solid angles as a JAX function
of the eye.

a_i(V) = Omega_i(V) * vis_i(V): Omega_i is the unoccluded front-face solid angle
(`_solid_angle`), vis_i the face's visible fraction interpolated from occlusion masks
precomputed at M sample viewpoints (`_occlusion`). The interpolation uses the k sample
directions nearest to the eye's direction u with weights

    w_j = exp(kappa (u.d_j - 1)) - exp(kappa (u.d_(k+1) - 1))   (j = 1..k),

which fall to 0 as a sample leaves the k-neighbourhood (continuous in u), and for each
face only the samples from which it is front-facing:
vis_i = (sum_j w_j m_ij + eps) / (sum_j w_j [front_ij] + eps).

Build once on the host (`SoftModel.build`), then query with cheap jitted calls. The model
is an `equinox.Module`: pass it as an argument to jitted functions (as `sweep` does) rather
than closing over it, so that its arrays are not baked into the compiled program.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, UInt8

from ._measures import plogq
from ._mesh import Mesh
from ._occlusion import BACK_BIT, LEVELS, MaskBuilder, is_closed, sample_points
from ._solid_angle import FaceTable, signed_solid_angles, smooth_abs, split_faces
from ._viewpoints import DEFAULT_DISTANCE_FACTOR, sphere_points

SOFT_MEASURES = ("entropy", "entropy_background", "kl", "heuristic")
FOUR_PI = 4.0 * np.pi


class SoftModel(eqx.Module):
    """Soft visible solid angles of one mesh. Build with `SoftModel.build`."""

    # Faces are held in an internal order: those with the exact form first, then those with
    # the point form (`order[i]` is the mesh face at internal position i). Per-face arrays
    # below use the internal order; `solid_angles` returns mesh order.
    exact_faces: FaceTable
    point_faces: FaceTable
    order: Int[Array, " faces"]
    inverse: Int[Array, " faces"]
    log_q: Float[Array, " faces"]  # log(A_i / A_T), 0 for degenerate faces
    valid: Float[Array, " faces"]  # 1 for non-degenerate faces
    masks: UInt8[Array, "samples faces"]
    sample_dirs: Float[Array, "samples 3"]
    center: Float[Array, "3"]
    radius: Float[Array, ""]
    closed: bool = eqx.field(static=True)
    k: int = eqx.field(static=True)
    kappa: float = eqx.field(static=True)
    form: str = eqx.field(static=True)
    width: float = eqx.field(static=True)
    resolution: int = eqx.field(static=True)
    build_seconds: float = eqx.field(static=True)

    @staticmethod
    def build(
        mesh: Mesh,
        *,
        samples: int = 642,
        points: int | None = None,
        k: int = 6,
        kappa: float | None = None,
        form: str = "auto",
        width: float = 0.02,
        distance_factor: float = DEFAULT_DISTANCE_FACTOR,
        resolution: int = 512,
        seed: int = 0,
        dtype=jnp.float32,
        threads: int = 2,
    ) -> SoftModel:
        """Precompute the model for ``mesh``.

        Args:
            samples: M, number of sample viewpoints (Fibonacci directions) with masks.
            points: surface sample points for the masks (default max(F, 32768)); at least
                one per non-degenerate face, the rest area-weighted.
            k: sample directions interpolated per eye.
            kappa: von Mises-Fisher concentration; default 2 / s^2 with s the mean
                spacing of the sample directions, so the kernel's scale is one spacing.
            form: "exact" (triangle solid angle), "point" (A cos / d^2 at the centroid) or
                "auto" (exact for faces wider than `AUTO_EXACT_EXTENT` bounding radii,
                point for the rest, whose relative error is then ~1e-6).
            width: back-face clamp width, in units of cos(theta).
            distance_factor: sample eyes at ``center + distance_factor * radius * d``.
            resolution: image side the soft heuristic imitates (pixels).
            seed: seed of the surface sample points.
            dtype: float32 (default) or float64 (needs ``jax_enable_x64``).
        """
        exact_idx, point_idx = split_faces(mesh, form)
        order = np.concatenate([exact_idx, point_idx])
        if not isinstance(samples, (int, np.integer)) or samples < k + 1:
            raise ValueError(f"samples must be an integer > k = {k}, got {samples!r}")
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        if width < 0:
            raise ValueError(f"width must be >= 0, got {width}")
        t0 = time.perf_counter()
        dirs = sample_directions(int(samples))
        if kappa is None:
            kappa = 2.0 / (4.0 * np.pi / samples)
        count = max(mesh.num_faces, 32768) if points is None else int(points)
        pts, owner = sample_points(mesh, count, seed)
        closed = is_closed(mesh)
        builder = MaskBuilder(mesh, pts, owner, closed)
        masks = builder.masks(distance_factor * dirs, threads=threads)
        q = mesh.face_areas / mesh.face_areas.sum()
        log_q = np.log(np.where(q > 0, q, 1.0))
        return SoftModel(
            exact_faces=FaceTable.build(mesh, dtype, exact_idx),
            point_faces=FaceTable.build(mesh, dtype, point_idx),
            order=jnp.asarray(order, jnp.int32),
            inverse=jnp.asarray(np.argsort(order), jnp.int32),
            log_q=jnp.asarray(log_q[order], dtype),
            valid=jnp.asarray(~mesh.degenerate[order], dtype),
            masks=jnp.asarray(masks[:, order]),
            sample_dirs=jnp.asarray(dirs, dtype),
            center=jnp.asarray(mesh.center, dtype),
            radius=jnp.asarray(mesh.radius, dtype),
            closed=closed,
            k=int(k),
            kappa=float(kappa),
            form=form,
            width=float(width),
            resolution=int(resolution),
            build_seconds=time.perf_counter() - t0,
        )

    def _magnitude(self, omega: Array, inv_scale: Array) -> Array:
        """|omega| smoothed at edge-on within ``width`` (plain |omega| for width 0)."""
        if self.width == 0:
            return jnp.abs(omega)
        return smooth_abs(omega, inv_scale * (1.0 / self.width))

    @property
    def num_faces(self) -> int:
        return int(self.log_q.shape[0])

    def local(self, eye: Float[Array, "3"]) -> Float[Array, "3"]:
        """The eye in the normalised frame ((eye - center) / radius)."""
        eye = jnp.asarray(eye, self.center.dtype)
        if eye.shape != (3,):
            raise ValueError(f"eye must have shape (3,), got {eye.shape}; vmap for batches")
        return (eye - self.center) / self.radius

    def visibility(self, eye: Float[Array, "3"]) -> Float[Array, " faces"]:
        """Soft visible fraction in [0, 1] of the side of each face that looks at ``eye``
        (mesh face order)."""
        omega, _ = self._signed(self.local(eye))
        return self._visibility(eye, omega < 0)[self.inverse]

    def _visibility(
        self, eye: Float[Array, "3"], back: Bool[Array, " faces"]
    ) -> Float[Array, " faces"]:
        """Internal order. The visible fraction of the side of each face that looks at
        ``eye`` (``back``: that side is the back), from the k nearest sample views that see
        the same side. Without such samples: 1 for a front side, and for a back side 0 if
        the mesh is closed, else 1."""
        e = self.local(eye)
        u = e / jnp.linalg.norm(e)
        sims, idx = jax.lax.top_k(self.sample_dirs @ u, self.k + 1)
        kern = jnp.exp(self.kappa * (sims - 1.0))
        w = kern[: self.k] - kern[self.k]
        eps = 1e-3 * (w.sum() + 1e-30)
        num = jnp.zeros(back.shape, w.dtype)
        den = jnp.zeros(back.shape, w.dtype)
        for j in range(self.k):  # unrolled: one elementwise fusion, no (k, F) temporary
            row = self.masks[idx[j]]
            same = (row >= BACK_BIT) == back
            num = num + jnp.where(same, w[j] * (1.0 / LEVELS), 0.0) * (row & LEVELS).astype(w.dtype)
            den = den + jnp.where(same, w[j], 0.0)
        fallback = jnp.where(back, 0.0 if self.closed else 1.0, 1.0)
        return (num + eps * fallback) / (den + eps)

    def _signed(self, e: Float[Array, "3"]) -> tuple[Array, Array]:
        oe, ie = signed_solid_angles(self.exact_faces, e, "exact")
        op, ip = signed_solid_angles(self.point_faces, e, "point")
        return jnp.concatenate([oe, op]), jnp.concatenate([ie, ip])

    def _internal(self, eye: Float[Array, "3"], visibility: Array | None = None) -> Array:
        """Soft solid angles in the internal face order."""
        omega, inv_scale = self._signed(self.local(eye))
        vis = self._visibility(eye, omega < 0) if visibility is None else visibility
        return self._magnitude(omega, inv_scale) * vis

    def unoccluded(self, eye: Float[Array, "3"]) -> Float[Array, " faces"]:
        """Solid angles of the face sides facing ``eye`` without occlusion (two-sided),
        in mesh face order."""
        omega, inv_scale = self._signed(self.local(eye))
        return self._magnitude(omega, inv_scale)[self.inverse]

    def solid_angles(
        self, eye: Float[Array, "3"], visibility: Float[Array, " faces"] | None = None
    ) -> Float[Array, " faces"]:
        """Soft visible solid angle of every face from ``eye`` (3,), steradians, in mesh
        face order.

        ``visibility`` (mesh face order) replaces the interpolated masks, e.g. exact visible
        fractions at this eye from `exact_visibility`, held constant by the caller with
        `jax.lax.stop_gradient`.
        """
        vis = None if visibility is None else jnp.asarray(visibility)[self.order]
        return self._internal(eye, vis)[self.inverse]

    def measures(self, eye: Float[Array, "3"]) -> dict[str, Float[Array, ""]]:
        """All soft measures at one eye, from three fused sums over faces."""
        a = self._internal(eye)
        s0 = a.sum()
        s1 = plogq(a, a).sum()
        s2 = (a * self.log_q).sum()
        ok = s0 > 0
        s0s = jnp.where(ok, s0, 1.0)
        log_s0 = jnp.log(s0s)
        h = jnp.where(ok, log_s0 - s1 / s0s, 0.0)
        kl = jnp.where(ok, s1 / s0s - log_s0 - s2 / s0s, 0.0)
        a0 = jnp.maximum(FOUR_PI - s0, 0.0)
        h_bg = jnp.log(FOUR_PI) - (s1 + plogq(a0, a0)) / FOUR_PI
        # heuristic (Eq. 1) with pixel counts P_i ~ a_i / (pixel solid angle) of an image
        # that fits the bounding sphere at this distance: Omega_img = 4 asin(1 / |e|^2)
        e = self.local(eye)
        omega_img = 4.0 * jnp.arcsin(jnp.minimum(1.0 / jnp.dot(e, e), 1.0))
        pix = a * (self.resolution**2 / omega_img)
        seen = (1.0 - jnp.exp(-pix)) * self.valid
        heur = seen.sum() / self.valid.sum() + s0 / omega_img
        return {"entropy": h, "entropy_background": h_bg, "kl": kl, "heuristic": heur}

    def measure(self, eye: Float[Array, "3"], name: str = "kl") -> Float[Array, ""]:
        """One soft measure at ``eye``: "kl", "entropy", "entropy_background" or "heuristic"."""
        if name not in SOFT_MEASURES:
            raise ValueError(f"unknown measure {name!r}: use one of {SOFT_MEASURES}")
        return self.measures(eye)[name]

    def sweep(
        self, eyes: Float[Array, "views 3"], batch_size: int = 32
    ) -> dict[str, Float[Array, " views"]]:
        """All soft measures for many eyes; memory is bounded by ``batch_size`` views."""
        eyes = jnp.asarray(eyes, self.center.dtype)
        if eyes.ndim != 2 or eyes.shape[1] != 3:
            raise ValueError(f"eyes must have shape (views, 3), got {eyes.shape}")
        return _sweep(self, eyes, int(batch_size))


def sample_directions(m: int) -> Float[np.ndarray, "m 3"]:
    """M Fibonacci directions under a fixed generic rotation, so that the model's sample
    views never coincide with a user's Fibonacci or icosphere views (which would make the
    interpolation look better than it is)."""
    a, b, c = 0.5772156649, 1.2020569031, 0.9159655942  # fixed irrational Euler angles
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return sphere_points(m) @ (rz @ ry @ rx).T


@eqx.filter_jit
def _sweep(model: SoftModel, eyes: Array, batch_size: int) -> dict[str, Array]:
    return jax.lax.map(model.measures, eyes, batch_size=batch_size)


def exact_visibility(
    mesh: Mesh, eye: Float[np.ndarray, "3"], points: int | None = None, seed: int = 0
) -> Float[np.ndarray, " faces"]:
    """Visible fraction of the side of every face that looks at ``eye``, by ray casting
    surface sample points (host). Use as `SoftModel.solid_angles(eye, visibility=...)`."""
    count = max(mesh.num_faces, 32768) if points is None else int(points)
    pts, owner = sample_points(mesh, count, seed)
    e = (np.asarray(eye, np.float64) - mesh.center) / mesh.radius
    frac, _ = MaskBuilder(mesh, pts, owner, closed=is_closed(mesh)).visible_fraction(e)
    return frac
