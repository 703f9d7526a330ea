"""n-view selection by the mixture KL (Sbert et al. 2005, Sec. 3, Eq. 6).

Greedy: the first view is the minimum-KL candidate; each further view is the candidate
whose mixture with the views already chosen, (sum_j p(.|v_j) + p(.|v)) / (k + 1), has the
least KL to the true area distribution q. ``refine`` moves each new view by gradient
descent on that mixture KL (earlier views fixed); ``joint`` then optimises all views
together. Search values come from the soft model; the chosen views are re-scored exactly
(converged values by default, each with an error estimate).

A view that sees nothing has no distribution: it is left out of a mixture (as in
`mixture_kl`), a candidate that sees nothing scores +inf, a faint one (under a pixel) the
soft KL's penalty (`_soft.finish`), and a view whose exact view is empty is never chosen.

`select_views` runs in stages: `check_select` (the arguments, `_Settings`),
`candidate_pool`, `greedy` (one `next_picks` per view), `exact_curve`, `joint_views` (a
`JointResult`) and `assemble` (the `Selection`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._errors import EmptyViewError, VPQError, check_int, check_resolution
from .._exact._sweep import view_measures
from .._exact._view import ExactView, exact_view
from .._geometry._mesh import Mesh, load_mesh
from .._geometry._viewpoints import ICOSPHERE_COUNTS, sphere_points
from .._measures._formulas import kl_log_q, mixture_kl
from .._progress import Report, reporter
from .._soft._free import FreeModel
from .._soft._model import SoftModel
from . import _minimise
from ._best_view import distance_bounds, model_for
from ._region_select import region_select_views
from ._selection import (
    MAX_N as MAX_N,
    JointResult as JointResult,
    Selection as Selection,
    mixture_error,
)
from ._stages import timed

DEFAULT_THRESHOLD = 0.01  # nats; used when neither n nor threshold is given


def soft_distribution(model: SoftModel, e: Array) -> Array:
    """Soft distribution p(.|v) over faces (internal order) at eye ``e``."""
    return model.distribution(e)[0]


def kl_to_q(model: SoftModel, mix: Array) -> Array:
    """KL of a mixture over faces (internal order) to q = A / A_T (`kl_log_q` with the
    model's log q). The mixture is normalised, so views that see nothing (p = 0) are left
    out of it, as in `mixture_kl`; +inf if no view sees anything."""
    return kl_log_q(mix, model.log_q)


@eqx.filter_jit
def _mixture_scores(model: SoftModel, eyes: Array, total: Array, count: Array) -> Array:
    """Mixture KL of (total + p(.|e)) / (count + 1) for every candidate eye, plus the
    candidate's faintness penalty (+inf for a candidate that sees nothing)."""
    return jax.lax.map(lambda e: _added_value(model, total, count, e), eyes, batch_size=16)


def _added_value(model: SoftModel, total: Array, count: Array, e: Array) -> Array:
    """Soft mixture KL once the view from ``e`` joins ``count`` views whose distributions
    sum to ``total``, plus the new view's faintness penalty."""
    p, penalty = model.distribution(e)
    return kl_to_q(model, (total + p) / (count + 1.0)) + penalty


@eqx.filter_jit
def _distribution(model: SoftModel, e: Array) -> tuple[Array, Array]:
    return model.distribution(e)


def _eye(model, y, bounds):
    return _minimise.eye(y, model.center, model.radius, bounds)


@eqx.filter_jit
def _refine(model, y0, total, count, bounds, solver, max_steps: int):
    def fn(y, args):
        m, t, c, b = args
        return _added_value(m, t, c, _eye(m, y, b)) + _minimise.radial_penalty(y)

    tr = _minimise.minimise_many(fn, solver, y0[None], (model, total, count, bounds), max_steps)
    e = _eye(model, tr.y[0], bounds)
    return tr, e, _added_value(model, total, count, e)


def _set_value(model: SoftModel, eyes: Array) -> Array:
    """Soft mixture KL of a set of eyes (n, 3), plus the views' faintness penalties."""
    p, penalty = jax.vmap(model.distribution)(eyes)
    return kl_to_q(model, p.mean(axis=0)) + penalty.sum()


@eqx.filter_jit
def _joint(model, ys, bounds, solver, max_steps: int):
    def fn(y, args):
        m, b = args
        y = y.reshape(-1, 3)
        eyes = jax.vmap(lambda yi: _eye(m, yi, b))(y)
        return _set_value(m, eyes) + jax.vmap(_minimise.radial_penalty)(y).sum()

    tr = _minimise.minimise_many(fn, solver, ys.reshape(1, -1), (model, bounds), max_steps)
    eyes = jax.vmap(lambda yi: _eye(model, yi, bounds))(tr.y.reshape(-1, 3))
    return tr, eyes


@eqx.filter_jit
def _set_kl(model, eyes):
    return _set_value(model, eyes)


def check_selection(n, threshold, max_views, candidates, max_n: int = MAX_N) -> None:
    """Check `select_views`'s counts before any work (`VPQError` naming the argument)."""
    check_int("candidates", candidates, 2)
    check_int("max_n", max_n, 1)
    if n is not None:
        check_int("n", n, 1)
        if n > max_n:
            raise VPQError(
                f"n = {n} views is more than max_n = {max_n}: each view is refined, "
                "rendered exactly and pictured; raise max_n (--max-n) to allow more"
            )
        if n > candidates:
            raise VPQError(f"n = {n} views is more than the {candidates} candidates")
    if threshold is not None and not (np.isfinite(threshold) and threshold >= 0):
        raise VPQError(f"threshold must be a number >= 0, got {threshold!r}")
    check_int("max_views", max_views, 1)
    if n is None and max_views > max_n:
        raise VPQError(
            f"max_views = {max_views} is more than max_n = {max_n}; raise max_n (--max-n) "
            "to allow more"
        )


@dataclasses.dataclass(frozen=True)
class _Settings:
    """`select_views`'s arguments, checked (`check_select`)."""

    target: int  # views to select at most: n, or max_views in threshold mode
    stop: str  # why selection stops if it reaches ``target``: "n" or "max_views"
    threshold: float | None
    candidates: int
    distance: float
    refine: bool
    joint: bool
    solver: optx.AbstractMinimiser
    max_steps: int
    resolution: int | str
    errors: bool


def check_select(
    n,
    threshold,
    max_views,
    candidates,
    max_n,
    distance,
    solver,
    max_steps,
    resolution,
    *,
    refine: bool,
    joint: bool,
    errors: bool,
) -> _Settings:
    """`select_views`'s arguments checked before any work (`VPQError`), with the defaults
    filled in."""
    check_selection(n, threshold, max_views, candidates, max_n)
    resolution = check_resolution("resolution", resolution, 8)
    if n is None and threshold is None:
        threshold = DEFAULT_THRESHOLD
    lo, hi = distance_bounds(distance)
    if hi > lo:
        raise VPQError("select_views takes a fixed distance (a number), not a range")
    return _Settings(
        target=int(n) if n is not None else int(max_views),
        stop="max_views" if n is None else "n",
        threshold=threshold,
        candidates=int(candidates),
        distance=lo,
        solver=_minimise.default_solver() if solver is None else solver,
        max_steps=int(max_steps),
        resolution=resolution,
        refine=refine,
        joint=joint,
        errors=errors,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class _Pool:
    """The candidate views: unit directions and eyes (model dtype) at the distance."""

    dirs: Float[np.ndarray, "c 3"]
    eyes: Float[Array, "c 3"]
    bounds: Float[Array, "2"]  # (distance, distance)


def candidate_pool(mesh: Mesh, model: SoftModel, s: _Settings) -> _Pool:
    """Icosphere vertices when the count is one of `ICOSPHERE_COUNTS`, else Fibonacci."""
    dtype = model.center.dtype
    kind = "icosphere" if s.candidates in ICOSPHERE_COUNTS else "fibonacci"
    dirs = sphere_points(s.candidates, kind)
    eyes = jnp.asarray(mesh.center + s.distance * mesh.radius * dirs, dtype)
    return _Pool(dirs=dirs, eyes=eyes, bounds=jnp.asarray([s.distance, s.distance], dtype))


def next_picks(
    model: SoftModel,
    pool: _Pool,
    total: Array,
    count: Array,
    fixed: float,
    excluded: np.ndarray,
    s: _Settings,
) -> tuple[int, list[tuple[np.ndarray, float]]]:
    """The best candidate to join ``count`` views whose distributions sum to ``total``
    (and whose faintness penalties sum to ``fixed``), never an ``excluded`` one, and its
    (eye, soft mixture KL) picks, best first: with ``refine``, the refined eye if it is no
    worse, then the candidate itself. `EmptyViewError` if no candidate sees the mesh."""
    scores = np.asarray(_mixture_scores(model, pool.eyes, total, count), np.float64) + fixed
    scores[excluded] = np.inf
    best = int(np.argmin(scores))
    if not np.isfinite(scores[best]):
        raise EmptyViewError(
            f"none of the {len(pool.eyes)} candidate views sees the mesh (a flat mesh seen "
            "edge-on from every candidate?); use more candidates"
        )
    picks = [(np.asarray(pool.eyes[best], np.float64), float(scores[best]))]
    if s.refine:
        y0 = jnp.asarray(pool.dirs[best], model.center.dtype)
        _, e, refined = _refine(model, y0, total, count, pool.bounds, s.solver, s.max_steps)
        refined = float(refined) + fixed
        if np.isfinite(refined) and refined <= picks[0][1]:
            picks.insert(0, (np.asarray(e, np.float64), refined))
    return best, picks


@dataclasses.dataclass(frozen=True, eq=False)
class _Greedy:
    """The greedy selection: eyes, their exact views, the soft mixture KL after each,
    the steps at which it rose, and why it stopped."""

    eyes: Float[np.ndarray, "n 3"]
    views: list[ExactView]
    curve: list[float]
    increases: list[int]
    stop: str


def greedy(mesh: Mesh, model: SoftModel, pool: _Pool, s: _Settings, report: Report) -> _Greedy:
    """Views added one at a time (`next_picks`) until ``s.target`` or the threshold; a
    candidate whose exact view sees nothing is excluded instead."""
    dtype = model.center.dtype
    total = jnp.zeros(model.log_q.shape, dtype)
    chosen: list[np.ndarray] = []
    views: list[ExactView] = []  # the exact view of each chosen one
    curve: list[float] = []
    increases: list[int] = []
    stop = s.stop
    excluded = np.zeros(len(pool.eyes), bool)  # candidates whose exact view sees nothing
    fixed = 0.0  # faintness penalties of the chosen views (0 unless faint)
    while len(chosen) < s.target:
        report(f"view {len(chosen) + 1}", 0, 0)
        count = jnp.asarray(float(len(chosen)), dtype)
        best, picks = next_picks(model, pool, total, count, fixed, excluded, s)
        if chosen and s.threshold is not None and curve[-1] - picks[0][1] < s.threshold:
            stop = "threshold"
            break
        seen = _first_seen(mesh, picks, s.resolution)
        if seen is None:  # the soft model saw a view the exact pass does not: never pick it
            excluded[best] = True
            continue
        eye, value, view = seen
        if chosen and value > curve[-1]:
            increases.append(len(chosen))
        chosen.append(eye)
        views.append(view)
        curve.append(value)
        p, penalty = _distribution(model, jnp.asarray(eye, dtype))
        total, fixed = total + p, fixed + float(penalty)
    return _Greedy(np.array(chosen), views, curve, increases, stop)


def exact_curve(
    mesh: Mesh, views: list[ExactView], errors: bool
) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """The exact mixture KL of the first 1, 2, ... ``views`` and its error estimates."""
    rows = [_mixture(mesh, views[: i + 1], errors) for i in range(len(views))]
    curve, curve_errors = (np.array(c) for c in zip(*rows, strict=True))
    return curve, curve_errors


@dataclasses.dataclass(frozen=True, eq=False)
class _Views:
    """A set of views: eyes, exact views, exact mixture KL and its error estimate."""

    eyes: Float[np.ndarray, "n 3"]
    views: list[ExactView]
    kl: float
    kl_error: float


def joint_views(
    mesh: Mesh, model: SoftModel, before: _Views, bounds: Array, s: _Settings
) -> tuple[JointResult, _Views]:
    """All views of ``before`` optimised together (twice the refinement's steps), and the
    outcome: kept only if every view still sees the mesh and the exact mixture KL does
    not rise."""
    dtype = model.center.dtype
    rel = before.eyes - mesh.center
    ys = jnp.asarray(rel / np.linalg.norm(rel, axis=1, keepdims=True), dtype)
    tr, jeyes = _joint(model, ys, bounds, s.solver, s.max_steps * 2)
    jeyes = np.asarray(jeyes, np.float64)
    soft_before = float(_set_kl(model, jnp.asarray(before.eyes, dtype)))
    soft_after = float(_set_kl(model, jnp.asarray(jeyes, dtype)))
    jviews = [exact_view(mesh, e, resolution=s.resolution) for e in jeyes]
    exact_before = float(before.kl)
    exact_after, after_error = _mixture(mesh, jviews, s.errors)
    sees = all(v.solid_angles.sum() > 0 for v in jviews)  # never trade a view for none
    kept = bool(sees and np.isfinite(exact_after) and exact_after <= exact_before)
    result = JointResult(
        soft_before=soft_before,
        soft_after=soft_after,
        exact_before=exact_before,
        exact_before_error=float(before.kl_error),
        exact_after=exact_after,
        exact_after_error=after_error,
        kept=kept,
        steps=int(tr.steps[0]),
        status=_minimise.status_names(tr.result)[0],
    )
    return result, _Views(jeyes, jviews, exact_after, after_error)


def assemble(
    mesh: Mesh,
    found: _Greedy,
    curve: tuple[np.ndarray, np.ndarray],
    final: _Views,
    joint: JointResult | None,
    errors: bool,
    t_start: float,
    timings: dict[str, float],
) -> Selection:
    """The `Selection` of the stages' outputs (``final``: the views returned, the greedy
    ones unless the joint optimisation was kept), with each view's own exact KL."""
    singles = [view_measures(mesh, v, errors=errors) for v in final.views]
    rel = final.eyes - mesh.center
    return Selection(
        eyes=final.eyes,
        directions=rel / np.linalg.norm(rel, axis=1, keepdims=True),
        kl_curve=np.array(found.curve),
        exact_kl_curve=curve[0],
        exact_kl_curve_errors=curve[1],
        exact_values=np.array([m["kl"] for m in singles]),
        exact_errors=np.array([m.get("kl_error", np.nan) for m in singles]),
        greedy_eyes=found.eyes.copy(),
        exact_kl=float(final.kl),
        exact_kl_error=float(final.kl_error),
        increases=found.increases,
        stop=found.stop,
        joint=joint,
        seconds=time.perf_counter() - t_start,
        timings=timings,
    )


def select_views(
    mesh,
    n: int | None = None,
    *,
    threshold: float | None = None,
    max_views: int = 12,
    candidates: int = 2562,
    max_n: int = MAX_N,
    refine: bool = True,
    joint: bool = False,
    distance=None,
    model: SoftModel | None = None,
    solver: optx.AbstractMinimiser | None = None,
    max_steps: int = 60,
    resolution: int | str = "auto",
    errors: bool = True,
    progress: bool | Callable | None = None,
    region=None,
    clearance: float | None = None,
) -> Selection:
    """Greedy KL n-view selection (Sbert et al. 2005, Eq. 6). With ``region`` = (lo, hi),
    ``n`` poses inside it (`_region_select`; ``model`` a `FreeModel`; in ``.poses``).

    Args:
        mesh: a `Mesh` or anything `load_mesh` reads.
        n: number of views; stop there.
        threshold: stop when adding the best next view lowers the mixture KL by less
            than this (nats); that view is not added. With neither n nor threshold,
            ``threshold = DEFAULT_THRESHOLD``.
        max_views: upper bound on the number of views in threshold mode (a larger n
            wins).
        candidates: candidate directions: icosphere vertices when the count is one of
            12, 42, 162, 642, 2562, 10242, Fibonacci directions otherwise.
        max_n: the most views allowed (n, or max_views in threshold mode), `MAX_N` = 64
            unless raised; n can never exceed ``candidates``.
        refine: move each newly added view by gradient descent on the mixture KL.
        joint: after greedy selection, optimise all views together; kept only if the
            exact mixture KL does not rise.
        distance: eye distance in bounding radii (a number; default 3).
        model, solver, max_steps: soft model (default `vpq_jax._search._best_view.build_model`),
            optimistix minimiser (BFGS by default) and its step limit for refinement (twice
            that for the joint optimisation).
        resolution: the exact re-scoring's: ``"auto"`` (converged values) or an item
            buffer of that many pixels a side.
        errors: estimate the exact values' errors (for an item buffer this computes the
            converged views too); without, the ``*_error`` fields are NaN.
        progress: `vpq_jax._progress.reporter`'s: ``progress(stage, 0, 0)`` as each stage
            ("build", "view 1", "view 2", ..., "exact", "joint") starts, or True for
            stderr (a callable of one argument gets the stage name, as in earlier
            releases).

    Raises:
        VPQError: bad counts, threshold, resolution or distance; `MeshError` for bad
            meshes.
        EmptyViewError: no candidate view sees the mesh (a flat mesh seen edge-on from
            every candidate).
    """
    if region is not None or clearance is not None:
        return _in_region(mesh, n, region, clearance, model, resolution, errors, threshold)
    t_start = time.perf_counter()
    s = check_select(
        n, threshold, max_views, candidates, max_n, distance, solver, max_steps, resolution,
        refine=refine, joint=joint, errors=errors,
    )  # fmt: skip
    mesh = load_mesh(mesh)
    report = reporter(progress)
    timings: dict[str, float] = {}
    model, timings["build"] = timed(model_for, mesh, model, s.distance, report)
    pool = candidate_pool(mesh, model, s)
    found, timings["greedy"] = timed(greedy, mesh, model, pool, s, report)
    report("exact", 0, 0)
    curve, timings["exact"] = timed(exact_curve, mesh, found.views, s.errors)
    final = _Views(found.eyes.copy(), found.views, curve[0][-1], curve[1][-1])
    result = None
    if s.joint and len(found.eyes) > 1:
        report("joint", 0, 0)
        (result, moved), timings["joint"] = timed(joint_views, mesh, model, final, pool.bounds, s)
        final = moved if result.kept else final
    return assemble(mesh, found, curve, final, result, s.errors, t_start, timings)


def _first_seen(
    mesh: Mesh, picks: list[tuple[np.ndarray, float]], resolution: int | str
) -> tuple[np.ndarray, float, ExactView] | None:
    """The first (eye, value) of ``picks`` whose exact view sees the mesh, with that view;
    None if none does."""
    for eye, value in picks:
        view = exact_view(mesh, eye, resolution=resolution)
        if view.solid_angles.sum() > 0:
            return eye, value, view
    return None


def _mixture(mesh: Mesh, views: list[ExactView], errors: bool) -> tuple[float, float]:
    """The exact mixture KL of ``views`` and (with ``errors``) its `mixture_error`, else
    NaN."""
    value = float(mixture_kl(np.stack([v.solid_angles for v in views]), mesh.area_fractions))
    return value, mixture_error(mesh, views, value) if errors else float("nan")


def _in_region(mesh, n, region, clearance, model, resolution, errors, threshold) -> Selection:
    if region is None:
        raise VPQError("clearance is for a selection in a region: give region=(lo, hi)")
    if n is None or threshold is not None:
        raise VPQError("a selection in a region takes a number of poses n (no threshold)")
    if model is not None and not isinstance(model, FreeModel):
        raise VPQError("a selection in a region takes a FreeModel (vq.FreeModel.build)")
    return region_select_views(
        load_mesh(mesh), n, region, clearance=clearance, model=model, resolution=resolution,
        errors=errors,
    )  # fmt: skip
