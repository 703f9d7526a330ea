"""The differentiable soft visibility model: per-face visible solid angles as a JAX function
of the eye.

a_i(V) = Omega_i(V) * vis_i(V): Omega_i is the unoccluded solid angle of the face's side
that looks at V (`_solid_angle`), vis_i that side's visible fraction interpolated from
occlusion masks precomputed at M sample viewpoints (`_occlusion`). The interpolation uses
the k sample directions nearest to the eye's direction u with weights

    w_j = exp(kappa (u.d_j - 1)) - exp(kappa (u.d_(k+1) - 1))   (j = 1..k),

which fall to 0 as a sample leaves the k-neighbourhood (continuous in u), and
vis_i = sum_j w_j m_ij / sum_j w_j, from the mask of the side of face i that the eye
sees (`_masks.MaskBuild.masks` fills the entries a side could not be measured from).

Build once on the host (`SoftModel.build`), then query with cheap jitted calls. The model
is an `equinox.Module`: pass it as an argument to jitted functions (as `sweep` does) rather
than closing over it, so that its arrays are not baked into the compiled program.

Two backends evaluate it (`_backend`, chosen by `_backend._choose`): its own JAX functions
(`measures`, `sweep(backend="jax")`: any device and dtype, gradients) and the host
(`host_measures`, `sweep(backend="kernel")`: numpy and numba kernels on CPU in float32,
with analytic derivatives); both reduce a view to the same sums over faces, which
`_finish` turns into the measures.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, UInt8

from .._compat import renamed
from .._geometry._mesh import Mesh, check_frame
from .._geometry._sorting import inverse_permutation
from .._geometry._viewpoints import DEFAULT_DISTANCE_FACTOR, sphere_points
from .._measures._formulas import plogq, safe_normalise
from .._measures._registry import MAXIMISE, SOFT_MEASURES, SOLID_ANGLE_MEASURES
from .._memory import require_soft_build
from ._backend import _choose, _host, _jax
from ._backend._choose import SWEEP_BACKENDS as SWEEP_BACKENDS
from ._backend._layout import K
from ._finish import faint_weight, pixel_scale, sums_to_measures
from ._masks import RAYS, MaskBuild, coarse_min, levels
from ._occlusion import LEVELS, MaskBuilder, is_closed, sample_points
from ._solid_angle import FaceTable, facing_back, signed_solid_angles, smooth_abs, split_faces

DEFAULT_POINTS = 8192
# With ``corners`` (the search model), a mesh of fewer than DEFAULT_POINTS / 8 faces gets
# 8 points a face on average instead of the fixed density, so that its build scales with
# it (`_point_count`). Measured against the converged exact values at 642 views (search
# model, Spearman rho and exact regret % of range, entropy / KL, 8192 points -> 8 F): the
# mug (524 faces) 0.998 / 0.996, 0.00 / 0.75 -> 0.998 / 0.996, 0.00 / 0.00, build
# 0.29 -> 0.20 s; suzanne (968) 1.000 / 0.989, 0.00 / 1.32 -> 1.000 / 0.989, 0.00 / 1.19;
# trimesh's teapot (894) 1.000 / 0.989, 1.05 / 0.86 -> 1.000 / 0.987, 2.50 / 0.86;
# wallhole (66) 0.996 / 0.995, 0.89 / 1.23 -> 0.997 / 0.996, 0.89 / 1.23; not_convex (96)
# 1.000 / 0.999, 0.00 / 0.00 -> 0.992 / 0.995, 0.35 / 0.60; two_objects (16) 0.980 /
# 0.980, 1.13 / 1.13 -> the same. At 4 F (2048 points on the mug) the mug's refinement
# went on to 1284 views and its entropy regret to 3.0 %.
POINTS_PER_FACE = 8
RAY_BUDGET = 130_000_000  # default samples x max(faces, points)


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
    front_masks: UInt8[Array, "samples faces"]  # visibility of the front sides
    back_masks: UInt8[Array, "samples faces"]  # of the back sides; (samples, 0) if closed
    sample_dirs: Float[Array, "samples 3"]
    center: Float[Array, "3"]
    radius: Float[Array, ""]
    closed: bool = eqx.field(static=True)
    n_exact: int = eqx.field(static=True)  # faces with the exact form (first internally)
    k: int = eqx.field(static=True)
    kappa: float = eqx.field(static=True)
    form: str = eqx.field(static=True)
    width: float = eqx.field(static=True)
    resolution: int = eqx.field(static=True)
    # an array, not a static field: a static float would differ between two builds of the
    # same mesh and make every jitted function that takes the model recompile
    build_seconds: Float[Array, ""]

    @staticmethod
    def check(
        mesh: Mesh,
        *,
        samples: int | None = None,
        points: int | None = None,
        k: int = K,
        width: float = 0.02,
        dtype=jnp.float32,
        threads: int = 2,
        rays: str = "adaptive",
        min_samples: int | None = None,
        corners: bool = False,
    ) -> tuple[int, int]:
        """Check `build`'s arguments, that ``dtype`` can hold the mesh's frame and that the
        build fits in memory, before anything is allocated (`build` calls it; the CLI calls
        it before it says that it builds). Returns the (samples, points) `build` uses."""
        if samples is not None and (not isinstance(samples, (int, np.integer)) or samples < k + 1):
            raise ValueError(f"samples must be an integer > k = {k}, got {samples!r}")
        if not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        if width < 0:
            raise ValueError(f"width must be >= 0, got {width}")
        if rays not in RAYS:
            raise ValueError(f"rays must be one of {RAYS}, got {rays!r}")
        if min_samples is not None and (
            not isinstance(min_samples, (int, np.integer)) or min_samples < k + 1
        ):
            raise ValueError(f"min_samples must be an integer > k = {k}, got {min_samples!r}")
        check_frame(mesh, dtype, "the soft model")
        count = _point_count(mesh, points, corners)
        if samples is None:
            samples = int(np.clip(RAY_BUDGET // max(count, mesh.num_faces), 642, 2562))
        # at most count + F points: own points of the faces with a share of one or more
        # (at most count and one per such face), corners of the others (at most one each)
        require_soft_build(mesh.num_faces, int(samples), count + mesh.num_faces, threads)
        return int(samples), count

    @staticmethod
    @renamed(distance_factor="distance")
    def build(
        mesh: Mesh,
        *,
        samples: int | None = None,
        points: int | None = None,
        k: int = K,
        kappa: float | None = None,
        form: str = "auto",
        width: float = 0.02,
        distance: float = DEFAULT_DISTANCE_FACTOR,
        resolution: int = 512,
        seed: int = 0,
        dtype=jnp.float32,
        threads: int = 2,
        rays: str = "adaptive",
        min_samples: int | None = None,
        corners: bool = False,
    ) -> SoftModel:
        """Precompute the model for ``mesh``.

        Args:
            samples: M, number of sample viewpoints (Fibonacci directions) with masks.
                Default: as many as `RAY_BUDGET` allows, as M x max(faces, ``points``),
                between 642 and 2562 (1300 for lucy, 100k faces). Accuracy, build time and mask
                memory (M x F bytes per face side) grow with M.
            points: surface sample points for the masks (default max(F, 8192)), one per
                face at least, the rest area-weighted; with ``corners``, a density
                (default min(8192, 8 F): `POINTS_PER_FACE`).
            k: sample directions interpolated per eye (default `_backend._layout.K` = 6,
                the number the host backend's kernels interpolate).
            kappa: von Mises-Fisher concentration; default 2 / s^2 with s the mean
                spacing of the sample directions, so the kernel's scale is one spacing.
            form: "exact" (triangle solid angle), "point" (A cos / d^2 at the centroid) or
                "auto" (exact for faces wider than `AUTO_EXACT_EXTENT` bounding radii,
                point for the rest, whose relative error is then ~1e-6).
            width: width of the edge-on smoothing of |Omega|, in units of cos(theta).
            distance: sample eyes at ``center + distance * radius * d`` (old spelling
                ``distance_factor=``, accepted for one release).
            resolution: image side the soft heuristic imitates (pixels).
            seed: seed of the surface sample points.
            dtype: float32 (default) or float64 (needs ``jax_enable_x64``).
            threads: host threads casting the occlusion rays.
            rays: "adaptive" (default: a point casts from a sample view only where the
                neighbouring sample views disagree, `_masks`) or "all" (every ray).
            min_samples: if given, ``samples`` is the most sample views: the build
                refines from ``min_samples`` (in doubling prefixes of a coarse-to-fine
                order) and stops when the model no longer changes (`converged`).
            corners: sample faces below one point's share at a cover of their corners
                (`_masks.mask_points`; the search model of `best_view` uses it): a
                third of the rays on lucy, the same ranking of views, but a smoother
                visibility (the bunny's soft KL 2.5 % below the exact value, not 0.8 %).
        """
        samples, count = SoftModel.check(
            mesh, samples=samples, points=points, k=k, width=width, dtype=dtype,
            threads=threads, rays=rays, min_samples=min_samples, corners=corners,
        )  # fmt: skip
        exact_idx, point_idx = split_faces(mesh, form)
        order = np.concatenate([exact_idx, point_idx])
        t0 = time.perf_counter()
        closed = is_closed(mesh)
        q = mesh.face_areas / mesh.face_areas.sum()
        log_q = np.log(np.where(q > 0, q, 1.0))
        parts = dict(
            exact_faces=FaceTable.build(mesh, dtype, exact_idx),
            point_faces=FaceTable.build(mesh, dtype, point_idx),
            order=jnp.asarray(order, jnp.int32),
            inverse=jnp.asarray(inverse_permutation(order), jnp.int32),
            log_q=jnp.asarray(log_q[order], dtype),
            valid=jnp.asarray(~mesh.degenerate[order], dtype),
            center=jnp.asarray(mesh.center, dtype),
            radius=jnp.asarray(mesh.radius, dtype),
            closed=closed,
            n_exact=len(exact_idx),
            k=int(k),
            form=form,
            width=float(width),
            resolution=int(resolution),
        )
        args = (mesh, order, closed, count, seed, distance, threads, rays, corners)
        return _refine(parts, args, int(samples), min_samples, kappa, t0)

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

    def _weights(self, eye: Float[Array, "3"]) -> tuple[Array, Array]:
        """The k nearest sample views of ``eye`` and their normalised weights (scaled by
        1 / LEVELS so that mask bytes multiply straight into fractions)."""
        e = self.local(eye)
        u = e / jnp.linalg.norm(e)
        sims, idx = jax.lax.top_k(self.sample_dirs @ u, self.k + 1)
        kern = jnp.exp(self.kappa * (sims - 1.0))
        w = kern[: self.k] - kern[self.k]
        return idx[: self.k], w / (LEVELS * jnp.maximum(w.sum(), 1e-30))

    def _mask(self, masks: Array, idx: Array, w: Array, cols: slice) -> Array:
        return sum(w[j] * masks[idx[j], cols].astype(w.dtype) for j in range(self.k))

    def _visibility_part(self, idx: Array, w: Array, back: Array, cols: slice) -> Array:
        """Visible fraction of the side of each face (internal columns ``cols``) that looks
        at the eye (``back``: that side is the back; always 0 for closed meshes),
        interpolated over the k nearest sample views from that side's mask."""
        front = self._mask(self.front_masks, idx, w, cols)
        if self.closed:
            return jnp.where(back, 0.0, front)
        return jnp.where(back, self._mask(self.back_masks, idx, w, cols), front)

    def _groups(self) -> tuple[tuple[FaceTable, str, slice], ...]:
        """(face table, solid-angle form, internal columns) of the two face groups."""
        ne = self.n_exact
        return (
            (self.exact_faces, "exact", slice(0, ne)),
            (self.point_faces, "point", slice(ne, None)),
        )

    def _parts(
        self,
        eye: Float[Array, "3"],
        visibility: Array | None = None,
        groups: tuple[tuple[FaceTable, str, slice], ...] | None = None,
    ) -> list[Array]:
        """Soft solid angles in the internal order, one array per face group (both groups
        by default: [exact-form faces, point-form faces]); the measures sum each part on
        its own (no concatenated temporary)."""
        e = self.local(eye)
        idx, w = self._weights(eye)
        out = []
        for table, form, cols in self._groups() if groups is None else groups:
            omega, inv_scale = signed_solid_angles(table, e, form)
            if visibility is None:
                vis = self._visibility_part(idx, w, facing_back(table, e), cols)
            else:
                vis = visibility[cols]
            out.append(self._magnitude(omega, inv_scale) * vis)
        return out

    def internal_solid_angles(
        self, eye: Float[Array, "3"], visibility: Array | None = None
    ) -> Float[Array, " faces"]:
        """Soft solid angles in the internal face order (`order`); ``visibility`` in that
        order too (see `solid_angles`)."""
        return jnp.concatenate(self._parts(eye, visibility))

    def distribution(self, eye: Float[Array, "3"]) -> tuple[Array, Array]:
        """(p, penalty) at ``eye``: the soft distribution p(.|v) over the faces in the
        internal order (zeros for a view that sees nothing), and what `finish` adds to the
        KL for its faintness, -log w (0 unless the view is faint, +inf if it is empty).
        The mixture KL of view selection is built from these."""
        a = self.internal_solid_angles(eye)
        s0 = a.sum()
        px, _ = self._pixel_scale(eye)
        penalty = jnp.where(s0 > 0, -jnp.log(faint_weight(s0, px)), jnp.inf)
        return safe_normalise(a), penalty

    def visibility(self, eye: Float[Array, "3"]) -> Float[Array, " faces"]:
        """Soft visible fraction in [0, 1] of the side of each face that looks at ``eye``
        (mesh face order)."""
        e = self.local(eye)
        idx, w = self._weights(eye)
        parts = [
            self._visibility_part(idx, w, facing_back(table, e), cols)
            for table, _, cols in self._groups()
        ]
        return jnp.concatenate(parts)[self.inverse]

    def unoccluded(self, eye: Float[Array, "3"]) -> Float[Array, " faces"]:
        """Solid angles of the face sides facing ``eye`` without occlusion (two-sided),
        in mesh face order."""
        e = self.local(eye)
        parts = [
            self._magnitude(*signed_solid_angles(table, e, form))
            for table, form, _ in self._groups()
        ]
        return jnp.concatenate(parts)[self.inverse]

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
        return self.internal_solid_angles(eye, vis)[self.inverse]

    def measures(
        self, eye: Float[Array, "3"], names: tuple[str, ...] = SOFT_MEASURES
    ) -> dict[str, Float[Array, ""]]:
        """Soft measures ``names`` at one eye, from fused sums over faces (the heuristic's
        extra per-face exponential is only computed when asked for)."""
        _check_names(names)
        groups = self._groups()
        sums = self._sums(eye, self._parts(eye, groups=groups), groups, "heuristic" in names)
        return sums_to_measures(sums, names, self.local(eye), self.resolution, self.valid.sum())

    def host_measures(
        self,
        eye: Float[Array, "3"],
        token: Array,
        names: tuple[str, ...] = SOLID_ANGLE_MEASURES,
    ) -> dict[str, Float[Array, ""]]:
        """`measures` with the sums over faces on the host (`_backend._host.model_sums`:
        numpy and the numba kernels, with their analytic derivatives; ``token`` from
        `host_token`, taken outside jit): jit, vmap, grad and forward mode work, and the
        program holds none of the per-face work. CPU, float32 and k = 6 only (see
        `host_unusable`); no heuristic."""
        if "heuristic" in names:
            raise ValueError("host_measures does not compute the heuristic; use measures")
        _check_names(names)
        e = self.local(eye)
        sums = _host.model_sums(token, e)
        return sums_to_measures(sums, names, e, self.resolution, self.valid.sum())

    def host_token(self) -> Array:
        """The token (an int32 scalar) naming this model in the host backend's registry
        (`_backend._host.register`), for `host_measures` and `_host.model_sums`; call it
        outside jit."""
        return _host.register(self)

    def host_unusable(self, eyes: Array | None = None) -> str | None:
        """Why the host backend cannot evaluate this model (at ``eyes``), or None if it can
        (`_backend._choose.host_unusable`: CPU arrays, float32, k = 6, numba installed,
        nothing traced)."""
        return _choose.host_unusable(self, eyes)

    def _pixel_scale(self, eye: Float[Array, "3"]) -> tuple[Array, Array]:
        """`pixel_scale` at ``eye`` (world)."""
        return pixel_scale(self.local(eye), self.resolution)

    def _sums(
        self,
        eye: Float[Array, "3"],
        parts: list[Array],
        groups: tuple[tuple[FaceTable, str, slice], ...],
        heuristic: bool,
    ) -> Float[Array, "4"]:
        """The sums over faces that the measures need, over the face groups ``groups``
        (``parts``: their soft solid angles a_i): sum a, sum a log a, sum a log q and, for
        the heuristic, sum_i valid_i (1 - exp(-a_i k)), the faces seen with pixel counts
        P_i ~ a_i k (0 when ``heuristic`` is False)."""
        zero = jnp.zeros((), self.log_q.dtype)
        pairs = list(zip(parts, [g[2] for g in groups], strict=True))
        s0 = sum((a.sum() for a, _ in pairs), zero)
        s1 = sum((plogq(a, a).sum() for a, _ in pairs), zero)
        s2 = sum(((a * self.log_q[cols]).sum() for a, cols in pairs), zero)
        s3 = zero
        if heuristic:
            px, _ = self._pixel_scale(eye)
            s3 = sum((((1.0 - jnp.exp(-a * px)) * self.valid[c]).sum() for a, c in pairs), zero)
        return jnp.stack([s0, s1, s2, s3])

    def measure(self, eye: Float[Array, "3"], name: str = "kl") -> Float[Array, ""]:
        """One soft measure at ``eye``: "kl", "entropy", "entropy_background" or "heuristic"."""
        if name not in SOFT_MEASURES:
            raise ValueError(f"unknown measure {name!r}: use one of {SOFT_MEASURES}")
        return self.measures(eye, (name,))[name]

    def sweep(
        self,
        eyes: Float[Array, "views 3"],
        batch_size: int = 16,
        names: tuple[str, ...] = SOFT_MEASURES,
        backend: str = "auto",
    ) -> dict[str, Float[Array, " views"]]:
        """Soft measures ``names`` (all by default) for many eyes, with memory bounded by
        a few batch_size x faces temporaries whatever the number of views.

        backend: "jax" runs the jitted JAX functions (`jax.lax.map` over batches of
        ``batch_size`` views; any device and dtype); "kernel" computes the sums over faces
        on the host (`_backend._host`: numpy and the numba CPU kernels, the same formulas,
        ~2x faster on CPU, forward only, and no per-mesh XLA program to compile); "auto"
        (default) takes the kernel wherever it applies (arrays on CPU, float32, k = 6,
        numba importable, eyes not traced: `host_unusable`) and JAX otherwise. The two
        agree to float32 rounding (tests/test_kernel.py). The choice is
        `_backend._choose.sweep_backend`'s.
        """
        if not isinstance(eyes, jax.core.Tracer):
            eyes = np.asarray(eyes, self.center.dtype)  # checked on the host: no programs
            if eyes.ndim == 2 and eyes.shape[1] == 3 and not np.isfinite(eyes).all():
                bad = int((~np.isfinite(eyes)).sum())
                raise ValueError(f"eyes contain NaN or inf: {bad} values")
        eyes = jnp.asarray(eyes, self.center.dtype)
        if eyes.ndim != 2 or eyes.shape[1] != 3:
            raise ValueError(f"eyes must have shape (views, 3), got {eyes.shape}")
        names = tuple(names)
        _check_names(names)
        if _choose.sweep_backend(self, eyes, backend) == "host":
            return _host.sweep(self, eyes, names)
        return _jax.sweep(self, eyes, int(batch_size), names)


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


def _point_count(mesh: Mesh, points: int | None, corners: bool = False) -> int:
    """The masks' points: ``points``, or by default max(F, `DEFAULT_POINTS`); with
    ``corners``, `DEFAULT_POINTS` (lucy: 21.5k points, most of them corners; measured
    against F / 2, 29k points: the same rho and regret to the fourth digit on lucy,
    armadillo, the bunny and the chair), or `POINTS_PER_FACE` F if that is fewer."""
    if points is not None:
        return int(points)
    if corners:
        return min(DEFAULT_POINTS, POINTS_PER_FACE * mesh.num_faces)
    return max(mesh.num_faces, DEFAULT_POINTS)


# `_refine` stops where a model of n sample views ranks the n / 2 sample eyes it added as
# the model without them does, to this rank correlation, and each model's best of those
# eyes is within this fraction of the range of the other's best (for each solid-angle
# measure). Over the eight meshes of bench/soft_accuracy.py this stopped at 642 views on
# lucy, the bunny, the chair, the mug and the truck, 1284 on armadillo, 2562 on the knot
# and the TestScene; each then had rho >= 0.99 against the converged exact values (the
# README). Without the second rule the knot stopped at 1284, where its best sample view's
# exact KL regret was 0.8 % or 2.05 % of the range by the points' seed (0-3).
CONVERGE_RHO = 0.99
CONVERGE_REGRET = 0.01


def _reach(distance: float, samples: int) -> float:
    """How far (in n . (E - c)) the interpolation's k-neighbourhood reaches past a face's
    silhouette: it spans ~1.5 sample spacings, and moving an eye at distance D by an angle
    a changes n . (E - c) by at most D a."""
    return 1.5 * distance * np.sqrt(4 * np.pi / samples)


def _refine(parts: dict, args: tuple, samples: int, min_samples, kappa, t0) -> SoftModel:
    """The model of ``samples`` sample views; or, with ``min_samples``, of the first prefix
    of n >= ``min_samples`` rows (coarse to fine, `_masks.levels`) whose model agrees with
    that of n / 2 rows at the n / 2 sample eyes between (`converged`), up to ``samples``."""
    mesh, order, closed, count, seed, distance, threads, rays, corners = args
    dirs = sample_directions(samples)
    eyes = distance * dirs
    with MaskBuild(mesh, eyes, order, closed, count, seed, threads, rays, corners) as mb:
        model, before = None, None
        steps = levels(samples, min_samples, coarse_min(len(mb.builder.points)))
        for i, (lo, hi) in enumerate(steps):
            # the band of this level's model (a fixed band, the final model's, let coarse
            # levels infer more: 9 % fewer rays on lucy, but a 2.3 % regret on the chair)
            mb.cast(lo, hi, _reach(distance, hi))
            if hi == samples:  # the last level's model is the answer: nothing to compare
                break
            if min_samples is not None and 2 * hi >= min_samples:
                if before is None and steps[i + 1][1] == samples:
                    continue  # a model only the last level's could be compared with
                new = _assemble(parts, mb, hi, distance, kappa, t0)
                done = before is not None and converged(before, _world_sweep(new, mb, lo, hi))
                if model is not None:  # the coarser model's host registration (its sweeps)
                    _host.unregister(model)  # would hold the masks after the model is gone
                if done:
                    return new  # the rows past hi were never written: no pages behind them
                model = new
                # its values at the next level's eyes, before it is refilled (unless the
                # next level is the last, whose model is returned whatever they say)
                nxt = steps[i + 1]
                before = _world_sweep(model, mb, *nxt) if nxt[1] < samples else None
        if model is not None:
            _host.unregister(model)
        return _assemble(parts, mb, samples, distance, kappa, t0)


def _world_sweep(model: SoftModel, mb: MaskBuild, lo: int, hi: int) -> dict:
    """The solid-angle measures of ``model`` at the sample eyes of rows ``lo:hi``."""
    eyes = np.asarray(model.center) + float(model.radius) * mb.eyes[lo:hi]
    return jax.tree.map(np.asarray, model.sweep(eyes, names=SOLID_ANGLE_MEASURES))


def converged(
    before: dict, after: dict, rho: float = CONVERGE_RHO, regret: float = CONVERGE_REGRET
) -> bool:
    """Whether two models rank the same eyes alike: for each measure, the rank correlation
    of their values is at least ``rho`` (values constant over the eyes agree), and the eye
    each model finds best is within ``regret`` of the range of the other's best, by the
    other's values."""
    return all(
        rank_correlation(before[name], new) >= rho
        and top_regret(before[name], new, MAXIMISE[name]) <= regret
        and top_regret(new, before[name], MAXIMISE[name]) <= regret
        for name, new in after.items()
    )


def top_regret(a: Float[np.ndarray, " n"], b: Float[np.ndarray, " n"], maximise: bool) -> float:
    """How much worse, by the values ``b``, the eye that is best by ``a`` is than the best
    by ``b``, as a fraction of ``b``'s range (0 if ``b`` is constant)."""
    sign = 1.0 if maximise else -1.0
    a, b = sign * np.asarray(a, np.float64), sign * np.asarray(b, np.float64)
    span = np.ptp(b)
    return 0.0 if span == 0 else float((b.max() - b[np.argmax(a)]) / span)


def rank_correlation(a: Float[np.ndarray, " n"], b: Float[np.ndarray, " n"]) -> float:
    """Spearman's rho of ``a`` and ``b`` (ties broken by position; 1 if either is
    constant)."""
    ra, rb = (np.argsort(np.argsort(x, kind="stable")).astype(np.float64) for x in (a, b))
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 1.0
    return float(np.corrcoef(ra, rb)[0, 1])


def _assemble(parts: dict, mb: MaskBuild, n: int, distance: float, kappa, t0) -> SoftModel:
    """The model of the first ``n`` rows of ``mb`` (masks filled for them)."""
    front, back = mb.masks(n, _reach(distance, n))
    dtype = parts["center"].dtype
    return SoftModel(
        **parts,
        # device_put, not asarray: on the CPU it takes the aligned buffers, no copy
        front_masks=jax.device_put(front),
        back_masks=jax.device_put(back),
        sample_dirs=jnp.asarray(mb.dirs[:n], dtype),
        kappa=float(2.0 / (4.0 * np.pi / n) if kappa is None else kappa),
        build_seconds=jnp.asarray(time.perf_counter() - t0, jnp.float32),
    )


def _check_names(names: tuple[str, ...]) -> None:
    bad = [n for n in names if n not in SOFT_MEASURES]
    if bad or not names:
        raise ValueError(f"unknown measure(s) {bad}: use names from {SOFT_MEASURES}")


def exact_visibility(
    mesh: Mesh, eye: Float[np.ndarray, "3"], points: int | None = None, seed: int = 0
) -> Float[np.ndarray, " faces"]:
    """Visible fraction of the side of every face that looks at ``eye``, by ray casting
    surface sample points (host). Use as `SoftModel.solid_angles(eye, visibility=...)`."""
    pts, owner = sample_points(mesh, _point_count(mesh, points), seed)
    e = (np.asarray(eye, np.float64) - mesh.center) / mesh.radius
    frac, _ = MaskBuilder(mesh, pts, owner, closed=is_closed(mesh)).visible_fraction(e)
    return frac
