"""The soft measures from sums over faces: one set of formulas for both backends.

Both backends of the soft model (`_backend`: JAX, and the host's numpy and numba kernels)
reduce a view to the sums over faces s0 = sum a_i, s1 = sum a_i log a_i,
s2 = sum a_i log q_i and, for the heuristic, s3 = sum_i valid_i (1 - exp(-a_i k)); the
functions here turn them into the measures, with ``xp`` = `jax.numpy` (inside programs,
differentiable) or `numpy` (sums computed on the host: no XLA program to compile).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._constants import tol
from .._measures._formulas import plogq

FOUR_PI = 4.0 * np.pi
LOG_FOUR_PI = float(np.log(FOUR_PI))  # a Python float: weakly typed in JAX


def finish(
    sums: Float[Array, "3 ..."], names: tuple[str, ...], px: Array, xp=jnp
) -> dict[str, Array]:
    """Entropy, KL and entropy with background (those in ``names``) from the sums over faces
    s0 = sum a_i, s1 = sum a_i log a_i and s2 = sum a_i log q_i: with p_i = a_i / s0,
    H = log s0 - s1 / s0, KL = s1 / s0 - log s0 - s2 / s0; with a_0 = 4 pi - s0 over 4 pi,
    H_0 = log 4 pi - (s1 + a_0 log a_0) / 4 pi. ``px``: pixels per steradian of the image
    the model imitates (`pixel_scale`). ``xp``: `jax.numpy` (default), or `numpy` for sums
    computed on the host (no XLA program to compile).

    A view that sees nothing (s0 = 0) has the empty-view values H = H_0 = 0, KL = +inf.
    So that the soft measures reach them continuously (an edge-on view of a flat mesh must
    not be rewarded), a view expected to cover n = s0 px < 1 pixel (`tol.faint_view`) is
    faded: H is multiplied by w = n (2 - n) and KL raised by -log w, both C^1 at n = 1, so
    H -> 0 and KL -> +inf as n -> 0 (H_0 -> 0 by itself). Gradients are finite everywhere
    (double `where`; n is floored at `tol.faint_floor` inside the fade)."""
    s0, s1, s2 = sums[0], sums[1], sums[2]
    ok = s0 > 0
    s0s = xp.where(ok, s0, 1.0)
    log_s0 = xp.log(s0s)
    w = faint_weight(s0, px, xp)
    out = {}
    if "entropy" in names:
        out["entropy"] = xp.where(ok, w * (log_s0 - s1 / s0s), 0.0)
    if "kl" in names:
        out["kl"] = xp.where(ok, s1 / s0s - log_s0 - s2 / s0s - xp.log(w), xp.inf)
    if "entropy_background" in names:
        a0 = xp.maximum(FOUR_PI - s0, 0.0)
        a0_log_a0 = plogq(a0, a0, xp)
        h0 = LOG_FOUR_PI - (s1 + a0_log_a0) / FOUR_PI  # >= 0 but for rounding
        out["entropy_background"] = xp.where(ok, xp.maximum(h0, 0.0), 0.0)
    return out


def finish_heuristic(sums: Float[Array, "4 ..."], valid: Array, omega_img: Array, xp=jnp):
    """The soft heuristic (Eq. 1: fraction of the faces seen + projected area / image
    area) from the sums s0 and s3, ``valid`` non-degenerate faces and the image's solid
    angle; 0 for a view that sees nothing (s0 = 0; the CPU kernels' floor of a_i at 1e-30
    leaves s3 ~ 1e-24 there)."""
    value = sums[3] / valid + sums[0] / omega_img
    return xp.where(sums[0] > 0, value, 0.0)


def sums_to_measures(
    sums: Float[Array, "4 ..."],
    names: tuple[str, ...],
    e: Float[Array, "*views 3"],
    resolution,
    valid: Array,
    xp=jnp,
) -> dict[str, Array]:
    """The soft measures ``names`` (in that order) from the sums s0..s3 at the normalised
    eye(s) ``e`` of a model imitating ``resolution``^2 images with ``valid``
    non-degenerate faces (`finish`, and `finish_heuristic` if asked for)."""
    px, omega_img = pixel_scale(e, resolution, xp)
    out = finish(sums[:3], names, px, xp)
    if "heuristic" in names:
        out["heuristic"] = finish_heuristic(sums, valid, omega_img, xp)
    return {k: out[k] for k in names}


def faint_weight(s0: Array, px: Array, xp=jnp) -> Array:
    """The fade w of `finish` for a view of total soft solid angle ``s0`` and ``px`` pixels
    per steradian: w = n (2 - n) for n = s0 px / `tol.faint_view` below 1 (n floored at
    `tol.faint_floor`), else 1; also 1 where s0 = 0 (the empty view is the caller's)."""
    n = xp.clip(s0 * px, tol.faint_floor, tol.faint_view) / tol.faint_view
    return xp.where(s0 > 0, n * (2.0 - n), 1.0)


def finite_kl(kl: Array) -> Array:
    """``kl`` with +inf (a view, or set of views, that sees nothing) replaced by the fade's
    largest penalty, -log w at `tol.faint_floor` pixels (~45 nats): for objectives that add
    up views and must stay finite (one edge-on keyframe must not make a camera path's
    objective infinite). The gradient there is 0, as at the empty view itself."""
    n = tol.faint_floor / tol.faint_view
    return jnp.where(jnp.isfinite(kl), kl, -float(np.log(n * (2.0 - n))))


def pixel_scale(e: Float[Array, "*views 3"], resolution, xp=jnp) -> tuple[Array, Array]:
    """(pixels per steradian, image solid angle) of the image the soft heuristic and the
    fade of `finish` imitate: ``resolution``^2 pixels fitting the bounding sphere from the
    normalised eye ``e``, Omega_img = 4 asin(1 / |e|^2)."""
    ee = (e * e).sum(axis=-1)
    omega_img = 4.0 * xp.arcsin(xp.minimum(1.0 / ee, 1.0))
    return resolution**2 / omega_img, omega_img
