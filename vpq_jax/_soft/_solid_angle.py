"""Unoccluded per-face solid angles as JAX functions of the eye (one eye, vmap for more).

Faces are stored as structure-of-arrays rows (`FaceTable`, each row an (F,) vector) in the
frame centred on the bounding sphere and scaled by its radius, so that every per-pair
quantity is a handful of fused multiply-adds on contiguous rows:

    a = v0 - e, b = v1 - e, c = v2 - e
    a.(b x c) = D - e.N            with N = (v1 - v0) x (v2 - v0), D = N.v0
    a.b = v0.v1 - e.v0 - e.v1 + |e|^2, |a|^2 = |v0|^2 - 2 e.v0 + |e|^2, ...

Two forms (both signed: positive for faces whose normal points at the eye):

* ``"exact"``: the triangle's solid angle, Van Oosterom & Strackee (IEEE TBME 30, 1983):
  tan(Omega/2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|);
* ``"point"``: the card's form A cos(theta) / d^2 about the centroid.

Both sides of a face can be seen (the exact pass does not cull back faces); which side
faces the eye is the sign. At edge-on the magnitude is smoothed (`smooth_abs`, C^1, 0 at
edge-on) within ``width`` times the face's face-on solid angle A / d^2 (i.e. in units of
cos(theta)), so gradients exist at silhouettes; width 0 is the plain |Omega|.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._geometry._mesh import Mesh
from ._backend._cull import face_order

FORMS = ("auto", "exact", "point")
# form="auto": faces whose extent (largest centroid-to-vertex distance) exceeds this many
# bounding radii use the exact form, smaller ones the point form. Measured at the default
# distance (3 radii) the point form's error grows as extent^2: 2.6e-6 (L1, relative) on
# lucy (extents <= 0.065) and 1.7e-4 on quadknot (<= 0.135), so below 0.02 it is ~1e-6.
AUTO_EXACT_EXTENT = 0.02


def face_extents(mesh: Mesh) -> Float[np.ndarray, " faces"]:
    """Largest centroid-to-vertex distance of each face, in bounding radii
    (`_solid_angle_numba.face_extents`)."""
    from ._solid_angle_numba import face_extents as kernel

    out = np.empty(mesh.num_faces)
    kernel(mesh.vertices, mesh.faces, mesh.centroids, float(mesh.radius), out)
    return out


def split_faces(mesh: Mesh, form: str) -> tuple[np.ndarray, np.ndarray]:
    """Face indices for the exact and for the point form under ``form``: the exact-form
    faces in mesh order, the point-form faces in the order the host's forward kernel culls
    them in (`_backend._cull.face_order`: consecutive faces lie close and face alike)."""
    if form not in FORMS:
        raise ValueError(f"unknown solid angle form {form!r}: use one of {FORMS}")
    every, none = np.arange(mesh.num_faces), np.zeros(0, dtype=np.int64)
    if form == "exact":
        return every, none
    if form == "point":
        exact, point = none, every
    else:
        big = face_extents(mesh) > AUTO_EXACT_EXTENT
        exact, point = every[big], every[~big]
    order = face_order(mesh.face_normals[point], mesh.local(mesh.centroids[point]))
    return exact, point[order]


class FaceTable(eqx.Module):
    """Per-face rows in the normalised frame ((x - center) / radius)."""

    v: Float[Array, "9 faces"]  # v0x v0y v0z v1x v1y v1z v2x v2y v2z
    n: Float[Array, "3 faces"]  # N = (v1 - v0) x (v2 - v0) = 2 A n
    inv_nn: Float[Array, " faces"]  # 2 / |N| = 1 / A, 0 for degenerate faces
    d: Float[Array, " faces"]  # N . v0
    sq: Float[Array, "3 faces"]  # |v0|^2, |v1|^2, |v2|^2
    dots: Float[Array, "3 faces"]  # v0.v1, v0.v2, v1.v2
    c: Float[Array, "3 faces"]  # centroid
    csq: Float[Array, " faces"]  # |c|^2

    @staticmethod
    def build(mesh: Mesh, dtype=jnp.float32, faces: np.ndarray | None = None) -> FaceTable:
        """Rows of the faces ``faces`` (indices; all by default), in that order: computed
        in float64 from the triangle t = (v - center) / radius and rounded once to
        ``dtype`` (`_solid_angle_numba.face_rows`, one pass over the faces)."""
        from ._solid_angle_numba import ROWS, face_rows

        idx = np.arange(mesh.num_faces) if faces is None else np.asarray(faces, np.int64)
        out = np.empty((sum(k for _, k in ROWS), len(idx)), np.dtype(dtype))
        face_rows(
            mesh.vertices, mesh.faces, idx, mesh.degenerate, mesh.center, float(mesh.radius), out
        )
        return FaceTable.of_rows(out, dtype)

    @staticmethod
    def of_rows(out: np.ndarray, dtype) -> FaceTable:
        """The table of `_solid_angle_numba.face_rows`'s output ``out`` (its `ROWS`)."""
        from ._solid_angle_numba import ROWS

        rows, r = {}, 0
        for name, k in ROWS:
            rows[name] = jnp.asarray(out[r] if k == 1 else out[r : r + k], dtype)
            r += k
        return FaceTable(**rows)


# atan(t) = t + t^3 Q(t^2) on [-1, 1]: Q fitted here (weighted least squares towards minimax
# relative error, the coefficient of t fixed at 1); float32 relative error <= 2e-7.
ATAN_Q = (
    -0.33332391,
    0.19974212,
    -0.14041312,
    0.09968428,
    -0.06020245,
    0.02473356,
    -0.00482239,
)


def _atan_unit(t: Array) -> Array:
    """atan(t) for |t| <= 1 by a polynomial: no branches, no divisions."""
    z = t * t
    q = ATAN_Q[-1]
    for c in ATAN_Q[-2::-1]:
        q = q * z + c
    return t + t * z * q


def atan2(y: Array, x: Array) -> Array:
    """atan2 from arithmetic only (XLA's CPU atan2 costs ~12 ns a call, this ~1 ns).

    Half-angle form: with s = y / (sqrt(x^2 + y^2) + |x|), |s| <= 1 and no cancellation,
    atan2(y, x) = 2 atan(s) for x >= 0 and 2 (+-pi/2 - atan(s)) for x < 0, one polynomial
    for both. float32 relative error ~2e-7; other dtypes use `jnp.arctan2`. Finite
    gradients except at y = x = 0.
    """
    if x.dtype != jnp.float32:
        return jnp.arctan2(y, x)
    dd = jnp.sqrt(x * x + y * y) + jnp.abs(x)
    ok = dd > 0
    a = _atan_unit(jnp.where(ok, y / jnp.where(ok, dd, 1.0), 0.0))
    half_pi = jnp.where(y < 0, -jnp.pi / 2, jnp.pi / 2)
    return 2.0 * jnp.where(x < 0, half_pi - a, a)


def smooth_abs(x: Array, inv_delta: Array) -> Array:
    """|x| for |x| >= delta; |x| t (2 - t) = delta t^2 (2 - t), t = |x| / delta, inside:
    C^1 and 0 at 0. Takes 1 / delta so that no division or `where` on delta is needed
    (for delta = 0 call `jnp.abs`). Finite gradients everywhere."""
    ax = jnp.abs(x)
    t = ax * inv_delta
    return jnp.where(t < 1.0, ax * t * (2.0 - t), ax)


def facing_back(table: FaceTable, e: Float[Array, "3"]) -> Bool[Array, " faces"]:
    """True where the eye sees the face's back: N.(e - c) < 0, the sign of the signed
    solid angle (N.c = N.v0 for a flat triangle). Only multiply-adds on the rows n and c,
    so XLA recomputes it inside each fusion instead of materialising the (expensive)
    solid angles for a second consumer."""
    c0, c1, c2 = e[0] - table.c[0], e[1] - table.c[1], e[2] - table.c[2]
    return table.n[0] * c0 + table.n[1] * c1 + table.n[2] * c2 < 0


def signed_solid_angles(
    table: FaceTable, e: Float[Array, "3"], form: str = "exact"
) -> tuple[Float[Array, " faces"], Float[Array, " faces"]]:
    """Signed unoccluded solid angles from the eye ``e`` (normalised frame), positive where
    the face's normal points at the eye, and the inverse of each face's face-on solid angle,
    2 d^2 / |N| (0 for degenerate faces): the unit of the silhouette clamp's width."""
    ee = jnp.dot(e, e)
    if form == "exact":
        num = e[0] * table.n[0] + e[1] * table.n[1] + e[2] * table.n[2] - table.d  # N.(e - v0)
        v = table.v
        ev0 = e[0] * v[0] + e[1] * v[1] + e[2] * v[2]
        ev1 = e[0] * v[3] + e[1] * v[4] + e[2] * v[5]
        ev2 = e[0] * v[6] + e[1] * v[7] + e[2] * v[8]
        dist2 = table.csq - (2.0 / 3.0) * (ev0 + ev1 + ev2) + ee  # |e - c|^2
        la = jnp.sqrt(table.sq[0] - 2.0 * ev0 + ee)
        lb = jnp.sqrt(table.sq[1] - 2.0 * ev1 + ee)
        lc = jnp.sqrt(table.sq[2] - 2.0 * ev2 + ee)
        ab = table.dots[0] - ev0 - ev1 + ee
        ac = table.dots[1] - ev0 - ev2 + ee
        bc = table.dots[2] - ev1 - ev2 + ee
        den = la * lb * lc + ab * lc + ac * lb + bc * la
        omega = 2.0 * atan2(num, den)
    elif form == "point":
        # from the rows n and c alone (|c|^2 and N.c recomputed, not loaded): the sweep
        # reads every face row once per view, so fewer rows is less memory traffic
        c0, c1, c2 = e[0] - table.c[0], e[1] - table.c[1], e[2] - table.c[2]  # e - c
        num = table.n[0] * c0 + table.n[1] * c1 + table.n[2] * c2  # N.(e - c) = N.(e - v0)
        dist2 = c0 * c0 + c1 * c1 + c2 * c2  # |e - c|^2
        r = jax.lax.rsqrt(dist2)
        omega = 0.5 * num * (r * r * r)  # A cos / d^2 = N.(e - c) / (2 d^3)
    else:
        raise ValueError(f"unknown solid angle form {form!r}: use 'exact' or 'point'")
    return omega, dist2 * table.inv_nn
