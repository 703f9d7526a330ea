"""Viewpoint quality measures: pure JAX functions of per-face arrays.

They work on exact (item-buffer) and soft (differentiable) areas alike, are safe under
`jax.jit`, `jax.vmap` and `jax.grad`, and keep gradients finite where faces are invisible
(p_i = 0) through the double-`where` trick (jax-md `safe_mask`, optax `safe_norm`): the
unsafe branch of a `where` is fed a harmless value so that its derivative is finite too.

A view that sees nothing (all a_i = 0) has no distribution p; it gets the empty-view values
(README, Conventions): entropy 0 (with or without background), KL +inf, VMI +inf and
heuristic 0, each the worst value of its measure, so that it never wins a search. Their
gradients are finite (0) there.

References: M. Sbert, D. Plemenos, M. Feixas, F. Gonzalez, "Viewpoint Quality: Measures and
Applications", Computational Aesthetics 2005 (Eqs. 1, 3, 5, 6); M. Feixas, M. Sbert,
F. Gonzalez, "A unified information-theoretic framework for viewpoint selection and mesh
saliency", ACM TAP 6(1), 2009 (viewpoint mutual information).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from .._custom_types import PerFaceLike, Scalar


def _check_last_axis(name_a: str, a: Array, name_b: str, b: Array) -> None:
    if a.shape[-1] != b.shape[-1]:
        raise ValueError(
            f"{name_a} has {a.shape[-1]} faces (shape {a.shape}) but {name_b} has "
            f"{b.shape[-1]} (shape {b.shape}); both must index the same faces"
        )


def _as_float(x: ArrayLike) -> Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def safe_normalise(a: Float[Array, "*batch n"]) -> Float[Array, "*batch n"]:
    """``a / sum(a)`` along the last axis; all zeros (and finite gradients) if the sum is 0."""
    total = a.sum(axis=-1, keepdims=True)
    ok = total > 0
    return jnp.where(ok, a / jnp.where(ok, total, 1.0), 0.0)


def nonempty(a: Float[Array, "*batch n"]) -> Bool[Array, "*batch"]:
    """Whether a view sees anything: its total ``sum(a)`` along the last axis is > 0."""
    return a.sum(axis=-1) > 0


def plogq(p: Array, q: Array, xp=jnp) -> Array:
    """``p * log(q)`` with the convention 0 log 0 = 0 and finite gradients at p = 0 or q = 0
    (``xp=np`` for host code: the soft model's host backend, `vpq_jax._soft._finish`)."""
    ok = (p > 0) & (q > 0)
    return xp.where(ok, p * xp.log(xp.where(ok, q, 1.0)), 0.0)


def entropy(
    solid_angles: PerFaceLike,
    background: Float[ArrayLike, "*views"] | None = None,
    *,
    base: float | None = None,
) -> Scalar:
    """Viewpoint entropy (Vazquez et al. 2001; Sbert et al. 2005, Eq. 3). **Maximise.**

    H(V) = -sum_i p_i log p_i with p_i = a_i / a_t, a_i the visible solid angle of face i
    from V. With ``background`` (a_0 = 4 pi - sum a_i, as in the paper) a_0 joins the
    distribution: p_i = a_i / (a_0 + a_t) for i = 0..F. A view that sees nothing has H = 0
    (with the background too: p_0 = 1).

    Args:
        solid_angles: (..., F) visible solid angles (or projected areas).
        background: optional (...,) background solid angle a_0.
        base: logarithm base; natural log (nats) by default, 2 for bits.
    """
    a = _as_float(solid_angles)
    if background is not None:
        b = jnp.asarray(background, dtype=a.dtype)
        if b.shape != a.shape[:-1]:
            raise ValueError(
                f"background must have shape {a.shape[:-1]} (one per view), got {b.shape}"
            )
        a = jnp.concatenate([jnp.maximum(b, 0.0)[..., None], a], axis=-1)
    p = safe_normalise(a)
    h = 0.0 - plogq(p, p).sum(axis=-1)  # +0.0, not -0.0, for one face or none
    return h if base is None else h / jnp.log(base)


def kl(solid_angles: PerFaceLike, face_areas: Float[ArrayLike, " faces"]) -> Scalar:
    """Viewpoint Kullback-Leibler distance (Sbert et al. 2005, Eq. 5). **Minimise.**

    KL(V) = sum_i p_i log(p_i / q_i), p_i = a_i / a_t (visible solid angles), q_i = A_i / A_T
    (true face areas). Insensitive to how finely a region is triangulated. Faces with
    A_i = 0 (degenerate) are skipped: their p_i is 0 in the exact pass and the soft model.
    A view that sees nothing has KL +inf (and gradient 0).
    """
    a = _as_float(solid_angles)
    areas = jnp.asarray(face_areas, dtype=a.dtype)
    _check_last_axis("solid_angles", a, "face_areas", areas)
    p = safe_normalise(a)
    q = safe_normalise(areas)
    return jnp.where(nonempty(a), (plogq(p, p) - plogq(p, q)).sum(axis=-1), jnp.inf)


def kl_log_q(a: Float[Array, "*batch faces"], log_q: Float[Array, " faces"]) -> Scalar:
    """`kl` with the true distribution given by its logarithm, log q_i = log(A_i / A_T)
    (0 for degenerate faces, whose p_i is 0): what the soft model holds (its ``log_q``), so
    that mixtures of soft views are scored without taking logarithms again. ``a`` is
    normalised to p; +inf where it sums to 0 (a view, or a mixture, that sees nothing)."""
    p = safe_normalise(a)
    return jnp.where(nonempty(a), (plogq(p, p) - p * log_q).sum(axis=-1), jnp.inf)


def mixture_kl(
    solid_angles: Float[ArrayLike, "*batch views faces"],
    face_areas: Float[ArrayLike, " faces"],
    weights: Float[ArrayLike, "*batch views"] | None = None,
) -> Scalar:
    """KL of a set of views (Sbert et al. 2005, Eq. 6). **Minimise.**

    The views' normalised distributions p(.|v_j) are averaged (``weights`` default uniform;
    they are normalised) and the KL of that mixture to q_i = A_i / A_T is returned. Views
    that see nothing have no distribution and are left out of the average (their weight
    is shared by the others); +inf if no view sees anything.
    """
    a = _as_float(solid_angles)
    if a.ndim < 2:
        raise ValueError(f"solid_angles must have shape (views, faces), got {a.shape}")
    p = safe_normalise(a)
    if weights is None:
        mix = p.mean(axis=-2)
    else:
        w = safe_normalise(jnp.asarray(weights, dtype=a.dtype))
        if w.shape != a.shape[:-1]:
            raise ValueError(f"weights must have shape {a.shape[:-1]}, got {w.shape}")
        mix = (w[..., None] * p).sum(axis=-2)
    return kl(mix, face_areas)


def vmi(solid_angles: Float[ArrayLike, "views faces"]) -> Float[Array, " views"]:
    """Viewpoint mutual information of each view in a set (Feixas et al. 2009). **Minimise.**

    I(v) = sum_z p(z|v) log(p(z|v) / p(z)), p(z|v) = a_z(v) / a_t(v),
    p(v) = a_t(v) / sum_v a_t(v), p(z) = sum_v p(v) p(z|v). The set of views (e.g. a
    viewpoint sphere) defines p(z); a single view has I = 0. A view that sees nothing has
    p(v) = 0 (it does not change p(z)) and I = +inf, as its KL.
    """
    a = _as_float(solid_angles)
    if a.ndim != 2:
        raise ValueError(f"solid_angles must have shape (views, faces), got {a.shape}")
    p_zv = safe_normalise(a)
    p_v = safe_normalise(a.sum(axis=-1))
    p_z = (p_v[:, None] * p_zv).sum(axis=0)
    i = (plogq(p_zv, p_zv) - plogq(p_zv, p_z[None, :])).sum(axis=-1)
    return jnp.where(nonempty(a), i, jnp.inf)


def heuristic(
    pixel_counts: Float[ArrayLike, "*views faces"],
    num_pixels: int | float,
    *,
    valid: Bool[ArrayLike, " faces"] | None = None,
) -> Scalar:
    """Plemenos's heuristic measure (Sbert et al. 2005, Eq. 1). **Maximise.**

    C(V) = (1/n) sum_i ceil(P_i / (P_i + 1)) + (sum_i P_i) / r: the fraction of faces with
    at least one pixel plus the fraction of the image the object covers. ``valid`` restricts
    the face count n to non-degenerate faces (a zero-area face can never be seen). A view
    that sees nothing has C = 0, and any other view C > 0.
    Piecewise constant in the eye: use it to score, not to differentiate.
    """
    counts = _as_float(pixel_counts)
    seen = (counts > 0).astype(counts.dtype)
    if valid is None:
        frac = seen.mean(axis=-1)
    else:
        mask = jnp.asarray(valid, dtype=counts.dtype)
        _check_last_axis("pixel_counts", counts, "valid", mask)
        frac = (seen * mask).sum(axis=-1) / jnp.maximum(mask.sum(), 1.0)
    return frac + counts.sum(axis=-1) / num_pixels
