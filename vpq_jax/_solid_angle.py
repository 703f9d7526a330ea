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
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._mesh import Mesh

FORMS = ("exact", "point")


class FaceTable(eqx.Module):
    """Per-face rows in the normalised frame ((x - center) / radius)."""

    v: Float[Array, "9 faces"]  # v0x v0y v0z v1x v1y v1z v2x v2y v2z
    n: Float[Array, "3 faces"]  # N = (v1 - v0) x (v2 - v0) = 2 A n
    nn: Float[Array, " faces"]  # |N| = 2 A
    d: Float[Array, " faces"]  # N . v0
    sq: Float[Array, "3 faces"]  # |v0|^2, |v1|^2, |v2|^2
    dots: Float[Array, "3 faces"]  # v0.v1, v0.v2, v1.v2
    c: Float[Array, "3 faces"]  # centroid
    csq: Float[Array, " faces"]  # |c|^2

    @staticmethod
    def build(mesh: Mesh, dtype=jnp.float32) -> FaceTable:
        t = (mesh.triangles - mesh.center) / mesh.radius  # (F, 3, 3), float64
        v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
        n = np.cross(v1 - v0, v2 - v0)
        n[mesh.degenerate] = 0.0
        c = t.mean(axis=1)
        rows = {
            "v": t.reshape(-1, 9).T,
            "n": n.T,
            "nn": np.linalg.norm(n, axis=1),
            "d": np.einsum("ij,ij->i", n, v0),
            "sq": np.stack([(v0 * v0).sum(1), (v1 * v1).sum(1), (v2 * v2).sum(1)]),
            "dots": np.stack([(v0 * v1).sum(1), (v0 * v2).sum(1), (v1 * v2).sum(1)]),
            "c": c.T,
            "csq": (c * c).sum(1),
        }
        arrays = {k: jnp.asarray(np.ascontiguousarray(x), dtype) for k, x in rows.items()}
        return FaceTable(**arrays)


def atan2(y: Array, x: Array) -> Array:
    """atan2 from arithmetic only (XLA's CPU atan2 costs ~8 ns a call, this ~1 ns).

    float32: range reduction to |t| <= tan(pi/8) and the degree-9 odd minimax polynomial
    of Cephes' atanf (S. Moshier), relative error ~1e-7. float64 uses `jnp.arctan2`.
    Gradients are finite everywhere except at y = x = 0.
    """
    if x.dtype != jnp.float32:
        return jnp.arctan2(y, x)
    ay, ax = jnp.abs(y), jnp.abs(x)
    big = ay > ax  # reduce to t = min/max in [0, 1]
    hi = jnp.where(big, ay, ax)
    lo = jnp.where(big, ax, ay)
    t = lo / jnp.where(hi > 0, hi, 1.0)
    mid = t > 0.41421356237  # tan(pi/8): atan(t) = pi/4 + atan((t - 1) / (t + 1))
    r = jnp.where(mid, (t - 1.0) / (t + 1.0), t)
    z = r * r
    p = (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
         - 3.33329491539e-1) * z * r + r
    a = jnp.where(mid, 0.78539816339 + p, p)
    a = jnp.where(big, 1.57079632679 - a, a)
    a = jnp.where(x < 0, 3.14159265359 - a, a)
    return jnp.where(y < 0, -a, a)


def smooth_abs(x: Array, delta: Array) -> Array:
    """|x| for |x| >= delta; delta t^2 (2 - t), t = |x| / delta, inside: C^1, 0 at 0.

    Finite gradients everywhere; plain |x| where delta = 0.
    """
    ax = jnp.abs(x)
    pos = delta > 0
    ds = jnp.where(pos, delta, 1.0)
    t = ax / ds
    inner = ds * t * t * (2.0 - t)
    return jnp.where(pos & (ax < ds), inner, ax)


def signed_solid_angles(
    table: FaceTable, e: Float[Array, "3"], form: str = "exact"
) -> tuple[Float[Array, " faces"], Float[Array, " faces"]]:
    """Signed unoccluded solid angles from the eye ``e`` (normalised frame), positive where
    the face's normal points at the eye, and each face's face-on solid angle |N| / (2 d^2)
    (the unit of the silhouette clamp's width)."""
    ee = jnp.dot(e, e)
    v = table.v
    ev0 = e[0] * v[0] + e[1] * v[1] + e[2] * v[2]
    ev1 = e[0] * v[3] + e[1] * v[4] + e[2] * v[5]
    ev2 = e[0] * v[6] + e[1] * v[7] + e[2] * v[8]
    num = e[0] * table.n[0] + e[1] * table.n[1] + e[2] * table.n[2] - table.d  # N.(e - v0)
    dist2 = table.csq - (2.0 / 3.0) * (ev0 + ev1 + ev2) + ee  # |e - c|^2
    if form == "exact":
        la = jnp.sqrt(table.sq[0] - 2.0 * ev0 + ee)
        lb = jnp.sqrt(table.sq[1] - 2.0 * ev1 + ee)
        lc = jnp.sqrt(table.sq[2] - 2.0 * ev2 + ee)
        ab = table.dots[0] - ev0 - ev1 + ee
        ac = table.dots[1] - ev0 - ev2 + ee
        bc = table.dots[2] - ev1 - ev2 + ee
        den = la * lb * lc + ab * lc + ac * lb + bc * la
        omega = 2.0 * atan2(num, den)
    elif form == "point":
        omega = num / (2.0 * dist2 * jnp.sqrt(dist2))
    else:
        raise ValueError(f"unknown solid angle form {form!r}: use one of {FORMS}")
    return omega, table.nn / (2.0 * dist2)


def solid_angles(
    table: FaceTable, e: Float[Array, "3"], form: str = "exact", width: float = 0.02
) -> Float[Array, " faces"]:
    """Unoccluded solid angles of the face sides facing ``e`` (two-sided), smoothed at
    edge-on within ``width`` (units of cos theta)."""
    omega, scale = signed_solid_angles(table, e, form)
    return smooth_abs(omega, width * scale)
