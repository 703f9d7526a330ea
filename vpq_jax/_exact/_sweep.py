"""All measures of many exact views: the reference sweep over a viewpoint sphere."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from .._geometry._mesh import Mesh
from .._measures import _registry
from .._measures._formulas import entropy, heuristic, kl
from ._view import ExactView, exact_views

# Every measure's name and whether larger is better (`vq.MAXIMISE`; the registry's).
MAXIMISE = _registry.MAXIMISE
# The measures of one exact view, in the order of its measure dict.
EXACT_MEASURES = _registry.EXACT_MEASURES
# The measures that carry an error estimate (the heuristic is defined on its image's
# pixels: it has none), each reported as "<name>_error".
ERROR_MEASURES = _registry.ERROR_MEASURES
# A converged value's error is estimated from the change of its last subdivision level
# (the view's ``step``): where a contour crosses a piece of a face, the piece's centroid
# ray errs by up to its area, and cutting it in four halves that error (measured: the
# change of KL from level L - 1 to L ~ the error left at L - 1 / 2), so the error left is
# about the change itself. The estimate is |M - M_coarse| plus the root sum of squares of
# the faces' first-order changes (which the total may hide by cancelling).
# Relative floor of every estimate: float32 rounding of sums over ~1e5 faces.
ERROR_FLOOR = 2e-6


def ranking(
    values: Float[np.ndarray, " views"], maximise: bool, empty: np.ndarray | None = None
) -> np.ndarray:
    """Indices of ``values`` from the best view to the worst: by value (larger first if
    ``maximise``), then NaN, then the views that see nothing (``empty``, bool) whatever
    their value (an empty view's entropy 0 can tie with a view of one face); ties keep
    index order. The one ordering of every sweep, search and selection."""
    v = np.asarray(values, np.float64).reshape(-1)
    e = np.zeros(len(v), bool) if empty is None else np.asarray(empty, bool).reshape(-1)
    score = -v if maximise else v
    return np.lexsort((np.nan_to_num(score, nan=0.0), np.isnan(v), e))


def best_index(values, maximise: bool, empty: np.ndarray | None = None) -> int:
    """The first view of `ranking` (the first index among equals)."""
    return int(ranking(values, maximise, empty)[0])


def worst_index(values, maximise: bool, empty: np.ndarray | None = None) -> int:
    """The worst view: an empty one if any, else the worst value (the first index among
    equals)."""
    v = np.asarray(values, np.float64).reshape(-1)
    e = np.zeros(len(v), bool) if empty is None else np.asarray(empty, bool).reshape(-1)
    score = v if maximise else -v
    return int(np.lexsort((np.nan_to_num(score, nan=0.0), ~np.isnan(v), ~e))[0])


@jax.jit
def _scores(sa, background, counts, num_pixels, areas, valid):
    values = (
        entropy(sa),
        entropy(sa, background),
        kl(sa, areas),
        heuristic(counts, num_pixels, valid=valid),
    )
    return dict(zip(EXACT_MEASURES, values, strict=True))


def _three(a, areas, total):
    """Entropy, entropy with background and KL of solid angles ``a`` (the background is
    ``total`` - sum(a), so that it moves with them: ``total`` is 4 pi, or a pose's
    frustum)."""
    bg = jnp.maximum(total - a.sum(), 0.0)
    return jnp.stack([entropy(a), entropy(a, bg), kl(a, areas)])


@jax.jit
def _step_terms(sa, step, areas, total):
    """For the three `ERROR_MEASURES`: the values at ``sa`` and one level coarser
    (``sa - step``), and the root sum of squares of the per-face first-order changes
    (gradients at the midpoint), which do not cancel between faces as the total may."""
    coarse = jnp.maximum(sa - step, 0.0)
    mid = 0.5 * (sa + coarse)
    jac = jax.jacrev(_three)(mid, areas, total)  # (3, F)
    rss = jnp.sqrt(((jac * (sa - coarse)) ** 2).sum(axis=-1))
    return _three(sa, areas, total), _three(coarse, areas, total), rss


def _converged_errors(mesh: Mesh, view: ExactView) -> dict[str, float]:
    """Error estimates of a converged view's `ERROR_MEASURES`: |M - M_coarse| + rss, plus
    `ERROR_FLOOR` |M|; 0 for a view that sees nothing, +inf if only the coarser level
    sees nothing (there is then no estimate of how far off the value is)."""
    if not np.any(view.solid_angles > 0):
        return dict.fromkeys(ERROR_MEASURES, 0.0)
    total = view.background + float(view.solid_angles.sum())  # 4 pi, or a pose's frustum
    fine, coarse, rss = (
        np.asarray(x, np.float64)
        for x in _step_terms(view.solid_angles, view.step, mesh.area_fractions, total)
    )
    with np.errstate(invalid="ignore"):
        err = np.abs(fine - coarse) + rss + ERROR_FLOOR * np.abs(fine)
    err = np.where(np.isfinite(err), err, np.inf)
    return {k: float(e) for k, e in zip(ERROR_MEASURES, err, strict=True)}


def kl_error(view: ExactView, q: Float[np.ndarray, " faces"]) -> float:
    """The error estimate of KL(p_view || q) for any reference distribution ``q`` (VMI's
    reference views' distribution, or the areas), as `measure_errors` estimates KL's
    (for an item buffer: its distance from the converged value plus that one's)."""
    conv = view.converged_view()
    if not np.any(conv.solid_angles > 0):
        return 0.0
    total = conv.background + float(conv.solid_angles.sum())  # 4 pi, or a pose's frustum
    fine, coarse, rss = (
        np.asarray(x, np.float64)[2] for x in _step_terms(conv.solid_angles, conv.step, q, total)
    )
    with np.errstate(invalid="ignore"):
        err = abs(fine - coarse) + rss + ERROR_FLOOR * abs(fine)
    if conv is not view:
        err += abs(float(kl(view.solid_angles, q)) - float(fine))
    return float(err) if np.isfinite(err) else float("inf")


def measure_errors(mesh: Mesh, view: ExactView, values: dict[str, float]) -> dict[str, float]:
    """``"<measure>_error"`` for each of `ERROR_MEASURES` of ``view`` whose ``values`` are
    given: a converged view's own estimate; an item buffer's distance from the converged
    values (computed here) plus their estimate."""
    conv = view.converged_view()
    err = _converged_errors(mesh, conv)
    if conv is not view:
        ref = _scores_of(mesh, conv)
        for k in ERROR_MEASURES:
            gap = abs(values[k] - ref[k])
            err[k] = (
                err[k] + gap if np.isfinite(gap) else (0.0 if values[k] == ref[k] else float("inf"))
            )
    return {f"{k}_error": err[k] for k in ERROR_MEASURES}


def compile_scores(mesh: Mesh) -> None:
    """Compile `view_measures`'s program for ``mesh``'s face count ahead of its first
    view (`best_view` does it in a thread while its search runs)."""
    f = mesh.num_faces
    zeros = np.zeros(f)
    _scores.lower(
        zeros, np.asarray(0.0), np.zeros(f, np.int64), 1.0, mesh.area_fractions, ~mesh.degenerate
    ).compile()
    _step_terms.lower(zeros, zeros, mesh.area_fractions, 4.0 * np.pi).compile()


def _scores_of(mesh: Mesh, view: ExactView) -> dict[str, float]:
    out = _scores(
        view.solid_angles,
        np.asarray(view.background),
        view.pixel_counts,
        float(view.num_pixels),
        mesh.area_fractions,  # scale-free (areas ~ radius^2 may not fit float32)
        ~mesh.degenerate,
    )
    return {k: float(v) for k, v in out.items()}


def view_measures(mesh: Mesh, view: ExactView, *, errors: bool = True) -> dict[str, float]:
    """Entropy, entropy with background, KL, heuristic and visible-face count of one view
    (a view that sees nothing: 0, 0, +inf, 0 and 0), and with ``errors`` the estimate of
    each one's error, ``"<measure>_error"`` (`measure_errors`; for an item buffer of a
    fixed resolution this computes the converged values too)."""
    res = _scores_of(mesh, view)
    res["visible_faces"] = int(np.count_nonzero(view.visible))
    if errors:
        res.update(measure_errors(mesh, view, res))
    return res


def exact_sweep(
    mesh: Mesh,
    eyes: Float[np.ndarray, "views 3"],
    *,
    resolution: int | str = "auto",
    fov: float | None = None,
    errors: bool = True,
    progress: bool | Callable | None = None,
) -> dict[str, np.ndarray]:
    """Exact measures at every eye: a dict of (views,) arrays keyed by measure name, plus
    ``"visible_faces"`` (0 for a view that sees nothing, whose measures are the empty-view
    values; order views with `ranking`) and with ``errors`` the ``"<measure>_error"``
    estimates (`view_measures`). The Embree scene is built once for the batch.
    ``progress``: as `exact_views`'s (`vpq_jax._progress.reporter`)."""
    rows = [
        view_measures(mesh, v, errors=errors)
        for v in exact_views(mesh, eyes, resolution=resolution, fov=fov, progress=progress)
    ]
    keys = (*EXACT_MEASURES, "visible_faces")
    if errors:
        keys += tuple(f"{k}_error" for k in ERROR_MEASURES)
    return {k: np.array([r[k] for r in rows]) for k in keys}
