"""Camera paths for exploring an object (Sbert et al. 2005, Sec. 4): `camera_path` builds
one through the selected views (or keyframes) and optimises it by gradient; `smooth_path`
smooths a given path while keeping its view quality.

A path is ``frames`` eyes on the viewpoint sphere (or in a shell of distances), looking at
the bounding sphere's centre. The objective (`_objective`, weights `PathWeights`)
balances the view quality along the path, how much of the object the whole path sees,
smoothness, even speed, not coming back to places already seen, and (for `smooth_path`)
closeness to the input. The optimised path is re-scored frame by frame with the exact pass.

Both functions check their shared options into one `PathSettings`, make their initial
path (a `PathStart`: `camera_path` a tour through views or keyframes, `tour_start`;
`smooth_path` the input) and hand both to `optimise_path`, whose stages are `normalise`
(the objective's ranges and arguments), `minimise` (the solver), `exact_scores` (the
exact pass) and `assemble` (the `CameraPath`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._errors import VPQError, check_int, check_resolution
from .._geometry._mesh import Mesh, load_mesh
from .._geometry._pose import Pose
from .._geometry._viewpoints import check_eye, sphere_points
from .._measures._registry import PATH_MEASURES
from .._progress import Report, reporter
from .._search import _minimise
from .._search._best_view import distance_bounds, model_for
from .._search._stages import timed
from .._soft._backend._choose import path_backend
from .._soft._model import SoftModel
from . import _objective as po, _terms as pt
from ._exact import exact_frames
from ._free_path import free_camera_path, smooth_free_path
from ._orient import up_vectors
from ._tour import great_circle_path, tour_order, unit

DEFAULT_VIEWS = 6  # views of `select_views` the initial tour goes through
COVERAGE_FRAMES = 32  # frames whose soft mixture is the coverage term (spread evenly)
RETURN_ANGLE = np.radians(20.0)  # the returns term's reach, as an angle on the sphere
NORMALISING_VIEWS = 642
# The quality and coverage terms' ranges are at least this fraction of the best view's KL
# (in nats, like both measures), so that the tiny differences between the views of a
# near-uniform object (a sphere) are not blown up into the path's main concern
SPREAD_FLOOR = 0.25
# Typical curvature of the normalised quality term per frame and unit of u, which sets the
# preconditioner's balance between the smoothness and the per-frame terms (a scale, not a
# fit: 1-10 all converge; it does not change the optimum)
PER_FRAME_CURVATURE = 4.0  # soft sweep that gives the quality's best value and range
# The path's solver is `_minimise.default_solver` with a tighter relative tolerance than
# the single-view search's 1e-3: a path has hundreds of parameters and its objective a
# wide range of curvatures
PATH_RTOL = 1e-4


@dataclasses.dataclass(frozen=True, eq=False)
class CameraPath:
    """Result of `camera_path` and `smooth_path`.

    Attributes:
        eyes, targets, up: (T, 3) eye, point looked at (the bounding sphere's centre) and
            unit up vector of every frame; the up vectors turn as little as possible
            (`vpq_jax._path._orient`), without flips.
        closed: whether the path loops back to its first frame.
        measure: "kl" or "entropy", the quality measure of the objective.
        soft: (T,) the soft measure per frame.
        exact: per-frame exact measures ("kl", "entropy", "entropy_background",
            "heuristic", "visible_faces"; converged under ``resolution="auto"``) and the
            error estimates "kl_error", "entropy_error", "entropy_background_error" (unless
            ``errors=False``), each (T,), or None when not computed.
        coverage: (T,) cumulative fraction of the surface area seen (exact), or None.
        initial_eyes: (T, 3) the path the optimisation started from.
        initial_exact: the exact per-frame measures of ``initial_eyes``, with their
            cumulative "coverage" among them (or None).
        key_frames: frame index of each view or keyframe the initial path went through.
        fixed: (T,) True for frames held fixed (keyframes).
        terms, initial_terms: the objective's terms (unweighted, `PathWeights` order)
            after and before; "anchor" is the distance from the start path, weighted only
            by `smooth_path`.
        weights: the `PathWeights` used.
        status, iterations: optimistix's status and the number of solver steps.
        seconds, timings: wall time, and per stage.
    """

    eyes: Float[np.ndarray, "T 3"]
    targets: Float[np.ndarray, "T 3"]
    up: Float[np.ndarray, "T 3"]
    closed: bool
    measure: str
    soft: Float[np.ndarray, " T"]
    exact: dict[str, np.ndarray] | None
    coverage: Float[np.ndarray, " T"] | None
    initial_eyes: Float[np.ndarray, "T 3"]
    initial_exact: dict[str, np.ndarray] | None
    key_frames: Int[np.ndarray, " k"]
    fixed: np.ndarray
    terms: dict[str, float]
    initial_terms: dict[str, float]
    weights: pt.PathWeights
    status: str
    iterations: int
    seconds: float
    timings: dict[str, float]

    @property
    def frames(self) -> int:
        return len(self.eyes)

    def to_dict(self) -> dict:
        """JSON-ready record (lists and floats)."""

        def lists(d):
            return None if d is None else {k: np.asarray(v).tolist() for k, v in d.items()}

        return {
            "frames": self.frames,
            "closed": self.closed,
            "measure": self.measure,
            "eyes": self.eyes.tolist(),
            "targets": self.targets.tolist(),
            "up": self.up.tolist(),
            "soft": self.soft.tolist(),
            "exact": lists(self.exact),
            "coverage": None if self.coverage is None else self.coverage.tolist(),
            "initial_eyes": self.initial_eyes.tolist(),
            "initial_exact": lists(self.initial_exact),
            "key_frames": self.key_frames.tolist(),
            "fixed": self.fixed.tolist(),
            "terms": self.terms,
            "initial_terms": self.initial_terms,
            "weights": dataclasses.asdict(self.weights),
            "status": self.status,
            "iterations": self.iterations,
            "mean_squared_second_difference": pt.mean_squared_second_difference(
                self.eyes, self.closed
            ),
            "seconds": self.seconds,
            "timings": self.timings,
        }

    def summary(self) -> dict:
        """`to_dict` (its name before release 0.2)."""
        return self.to_dict()


def _weights(weights) -> pt.PathWeights:
    if weights is None:
        return pt.PathWeights()
    if isinstance(weights, pt.PathWeights):
        return weights
    if isinstance(weights, dict):
        unknown = set(weights) - set(pt.TERMS)
        if unknown:
            raise VPQError(f"unknown weights {sorted(unknown)}: use {', '.join(pt.TERMS)}")
        try:
            return pt.PathWeights(**weights)
        except ValueError as exc:
            raise VPQError(str(exc)) from None
    raise VPQError(f"weights must be a PathWeights or a dict, got {type(weights).__name__}")


def _eyes(mesh: Mesh, eyes, name: str) -> np.ndarray:
    e = np.asarray(eyes, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != 3:
        raise VPQError(f"{name} must have shape (k, 3), got {e.shape}")
    for i, x in enumerate(e):
        check_eye(mesh, x, f"{name}[{i}]")
    return e


def _shell(mesh: Mesh, distance, eyes: np.ndarray | None, name: str) -> tuple[float, float]:
    """Distance range in bounding radii: given, or spanned by ``eyes`` (keyframes, an
    input path), or the default sphere."""
    if distance is not None or eyes is None:
        lo, hi = distance_bounds(distance)
        if eyes is not None:
            d = np.linalg.norm(eyes - mesh.center, axis=1) / mesh.radius
            out = (d < lo * (1 - 1e-6)) | (d > hi * (1 + 1e-6))
            if out.any():
                raise VPQError(
                    f"{name}[{int(np.argmax(out))}] is at {d[out][0]:.4g} bounding radii, "
                    f"outside the distance range [{lo:.4g}, {hi:.4g}]"
                )
        return lo, hi
    d = np.linalg.norm(eyes - mesh.center, axis=1) / mesh.radius
    lo, hi = float(d.min()), float(d.max())
    if hi - lo <= 1e-6 * lo:
        return lo, lo
    return lo, hi


def _start(dirs: np.ndarray, dist: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Parameters (T, 3 or 4) of unit directions and distances (`_minimise.eye`)."""
    if hi <= lo:
        return dirs
    frac = np.clip((dist - lo) / (hi - lo), 1e-3, 1 - 1e-3)
    return np.concatenate([dirs, np.log(frac / (1 - frac))[:, None]], axis=1)


def _normalisers(model: SoftModel, mesh: Mesh, measure: str, mid: float, backend: str):
    eyes = mesh.center + mid * mesh.radius * sphere_points(NORMALISING_VIEWS)
    sweep = model.sweep(jnp.asarray(eyes, model.center.dtype), names=PATH_MEASURES, backend=backend)
    kl = np.asarray(sweep["kl"], np.float64)
    q = kl if measure == "kl" else -np.asarray(sweep["entropy"], np.float64)
    seen = np.isfinite(kl)  # views that see nothing (KL +inf) do not set the ranges
    kl, q = kl[seen], q[seen]
    floor = SPREAD_FLOOR * max(float(kl.min()), 1e-12)
    return float(q.min()), max(float(np.ptp(q)), floor), max(float(np.ptp(kl)), floor)


def _check_measure(measure: str) -> str:
    if measure not in PATH_MEASURES:
        raise VPQError(f"unknown path measure {measure!r}: use one of {', '.join(PATH_MEASURES)}")
    return measure


@dataclasses.dataclass(frozen=True)
class PathSettings:
    """The options `camera_path` and `smooth_path` share, checked (`path_settings`)."""

    measure: str
    weights: pt.PathWeights
    solver: optx.AbstractMinimiser
    max_steps: int
    coverage_frames: int
    exact: bool
    exact_initial: bool
    resolution: int | str
    errors: bool


def path_settings(
    measure,
    weights,
    solver,
    max_steps,
    coverage_frames,
    exact,
    exact_initial,
    resolution,
    errors,
) -> PathSettings:
    """The options of `camera_path` and `smooth_path` checked (`VPQError`), with the
    defaults filled in (the solver: `_minimise.default_solver` at `PATH_RTOL`)."""
    check_int("max_steps", max_steps, 1)
    check_int("coverage_frames", coverage_frames, 1)
    resolution = check_resolution("resolution", resolution, 8)
    return PathSettings(
        measure=_check_measure(measure),
        weights=_weights(weights),
        solver=_minimise.default_solver(rtol=PATH_RTOL) if solver is None else solver,
        max_steps=int(max_steps),
        coverage_frames=coverage_frames,
        exact=exact,
        exact_initial=exact_initial,
        resolution=resolution,
        errors=bool(errors),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class PathStart:
    """The path the optimisation starts from (`path_start`).

    Attributes:
        dirs, dist, eyes: (T, 3) unit directions, (T,) distances in bounding radii and
            (T, 3) the eyes they make.
        fixed: (T,) True for frames held fixed (keyframes).
        key_frames: frame index of each view or keyframe the path goes through.
        bounds: (min, max) distance in bounding radii.
        closed: the path loops back to its first frame.
        anchor: (T, 3) the input path to stay near (`smooth_path`), or None.
    """

    dirs: Float[np.ndarray, "T 3"]
    dist: Float[np.ndarray, " T"]
    eyes: Float[np.ndarray, "T 3"]
    fixed: Bool[np.ndarray, " T"]
    key_frames: Int[np.ndarray, " k"]
    bounds: tuple[float, float]
    closed: bool
    anchor: Float[np.ndarray, "T 3"] | None


def path_start(
    mesh: Mesh, dirs, dist, fixed, key_frames, bounds, closed: bool, anchored: bool = False
) -> PathStart:
    """The `PathStart` of per-frame directions and distances around ``mesh``; with
    ``anchored`` (`smooth_path`), the path is also the anchor to stay near."""
    eyes = mesh.center + mesh.radius * dist[:, None] * dirs
    anchor = eyes if anchored else None
    return PathStart(dirs, dist, eyes, fixed, np.asarray(key_frames), bounds, closed, anchor)


def _preconditioners(
    start: PathStart, weights: pt.PathWeights, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """`po.preconditioner` for the smoothness term's curvature over that of the per-frame
    terms (quality: about PER_FRAME_CURVATURE per unit of u; anchor: 2 / step^2)."""
    frames = len(start.dirs)
    n = pt.intervals(frames, start.closed)
    stiff = 2.0 * weights.smooth * n**4 / pt.TWO_PI_4
    soft = PER_FRAME_CURVATURE * weights.quality + (
        0.0 if start.anchor is None else 2.0 * weights.anchor / max(step, 1e-9) ** 2
    )
    return po.preconditioner(frames, start.closed, stiff / max(soft, 1e-9))


def path_problem(
    mesh: Mesh,
    model: SoftModel,
    start: PathStart,
    s: PathSettings,
    ranges: tuple[float, float, float],
) -> tuple[po.PathProblem, Array]:
    """The objective's arguments for ``start`` with the quality's best value and range and
    the KL's range (``ranges``, `_normalisers`), and the solver's first iterate."""
    lo, hi = start.bounds
    dtype = model.center.dtype
    frames = len(start.dirs)
    init_eyes = start.eyes
    scale = 0.5 * (lo + hi) * mesh.radius
    u0 = (init_eyes - mesh.center) / scale
    closed, anchor = start.closed, start.anchor
    steps0 = np.linalg.norm(np.diff(np.concatenate([u0, u0[:1]]) if closed else u0, axis=0), axis=1)
    step = float(np.median(steps0))
    reach = 2.0 * np.sin(RETURN_ANGLE / 2)
    gap = int(max(3, np.ceil(2.0 * reach / max(step, 1e-9))))
    w = s.weights.array()
    if anchor is None:
        w[pt.TERMS.index("anchor")] = 0.0
    precond, unprecond = _preconditioners(start, s.weights, step)
    best, spread, kl_spread = ranges
    prob = po.PathProblem(
        fixed_eyes=jnp.asarray(init_eyes, dtype),
        fixed=jnp.asarray(start.fixed),
        precond=jnp.asarray(precond, dtype),
        bounds=jnp.asarray([lo, hi], dtype),
        scale=jnp.asarray(scale, dtype),
        best=jnp.asarray(best, dtype),
        spread=jnp.asarray(spread, dtype),
        kl_spread=jnp.asarray(kl_spread, dtype),
        reach=jnp.asarray(reach, dtype),
        anchor_u=jnp.asarray(u0 if anchor is None else (anchor - mesh.center) / scale, dtype),
        anchor_scale=jnp.asarray(max(step, 1e-9), dtype),
        weights=jnp.asarray(w, dtype),
        coverage_index=jnp.asarray(po.coverage_frames(frames, s.coverage_frames)),
        sign=1.0 if s.measure == "kl" else -1.0,
        measure=s.measure,
        closed=closed,
        gap=jnp.asarray(gap),
    )
    y0 = jnp.asarray(unprecond @ _start(start.dirs, start.dist, lo, hi), dtype)
    return prob, y0


@dataclasses.dataclass(frozen=True, eq=False)
class _Objective:
    """The objective ready to minimise: its arguments, the first iterate, the host
    kernel's token (None: the JAX model), and its terms at the start."""

    problem: po.PathProblem
    y0: Array
    token: Any
    terms0: Array


def normalise(mesh: Mesh, model: SoftModel, start: PathStart, s: PathSettings) -> _Objective:
    """The objective's ranges from a soft sweep (`_normalisers`), its arguments, and its
    terms at the start, on the backend `path_backend` picks."""
    lo, hi = start.bounds
    mid = 0.5 * (lo + hi)
    big = path_backend(model) == "host"
    ranges = _normalisers(model, mesh, s.measure, mid, "auto" if big else "jax")
    token = model.host_token() if big else None
    prob, y0 = path_problem(mesh, model, start, s, ranges)
    terms0, _, _ = po.evaluate(model, y0, prob, token)
    return _Objective(problem=prob, y0=y0, token=token, terms0=terms0)


@dataclasses.dataclass(frozen=True, eq=False)
class _Minimum:
    """Where the solver ended: eyes (keyframes exactly as given), the terms and the soft
    quality per frame there, optimistix's status and the number of steps."""

    eyes: Float[np.ndarray, "T 3"]
    terms: Array
    soft: Array
    status: str
    steps: Array


def minimise(model: SoftModel, start: PathStart, obj: _Objective, s: PathSettings) -> _Minimum:
    """The objective minimised from its first iterate with ``s.solver``; `VPQError` if
    that ends at non-finite eyes."""
    y, result, steps = po.optimise(model, obj.y0, obj.problem, s.solver, s.max_steps, obj.token)
    terms, soft, eyes = po.evaluate(model, y, obj.problem, obj.token)
    eyes = np.asarray(eyes, np.float64)
    eyes[start.fixed] = start.eyes[start.fixed]  # keyframes exactly as given, not rounded
    status = _minimise.status_names(result)[0]
    if not np.all(np.isfinite(eyes)):
        raise VPQError(f"the path optimisation failed ({status}): non-finite eyes")
    return _Minimum(eyes=eyes, terms=terms, soft=soft, status=status, steps=steps)


def _targets(mesh: Mesh, frames: int) -> Float[np.ndarray, "T 3"]:
    """Every frame looks at the bounding sphere's centre."""
    return np.repeat(mesh.center[None], frames, axis=0)


def exact_scores(
    mesh: Mesh, eyes: np.ndarray, up: np.ndarray, start: PathStart, s: PathSettings
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """The exact measures of every frame of the path ``eyes`` (up vectors ``up``) and, with
    ``s.exact_initial``, of the start's (each with its "coverage")."""
    ex = exact_frames(mesh, eyes, up, resolution=s.resolution, errors=s.errors)
    ex0 = None
    if s.exact_initial:
        up0 = up_vectors(start.eyes, _targets(mesh, len(eyes)), start.closed)
        ex0 = exact_frames(mesh, start.eyes, up0, resolution=s.resolution, errors=s.errors)
    return ex, ex0


def assemble(
    mesh: Mesh,
    start: PathStart,
    s: PathSettings,
    obj: _Objective,
    end: _Minimum,
    up: np.ndarray,
    exact: tuple[dict | None, dict | None],
    t_start: float,
    timings: dict[str, float],
) -> CameraPath:
    """The `CameraPath` of the stages' outputs."""
    ex, ex0 = exact

    def as_dict(t):
        return {n: float(v) for n, v in zip(pt.TERMS, np.asarray(t), strict=True)}

    coverage = None if ex is None else ex.pop("coverage")
    return CameraPath(
        eyes=end.eyes,
        targets=_targets(mesh, len(end.eyes)),
        up=up,
        closed=start.closed,
        measure=s.measure,
        soft=np.asarray(end.soft, np.float64) * (1.0 if s.measure == "kl" else -1.0),
        exact=ex,
        coverage=coverage,
        initial_eyes=start.eyes,
        initial_exact=ex0,
        key_frames=np.asarray(start.key_frames, int),
        fixed=start.fixed.copy(),
        terms=as_dict(end.terms),
        initial_terms=as_dict(obj.terms0),
        weights=s.weights,
        status=end.status,
        iterations=int(end.steps),
        seconds=time.perf_counter() - t_start,
        timings=timings,
    )


def optimise_path(
    mesh: Mesh,
    model: SoftModel,
    start: PathStart,
    s: PathSettings,
    report: Report,
    t_start: float,
    timings: dict[str, float],
) -> CameraPath:
    """The path optimised from ``start`` and re-scored: the stages `normalise`,
    `minimise`, `exact_scores` (with ``s.exact``) and `assemble`. ``timings``: the
    earlier stages' seconds (build, select), which the result's timings begin with."""
    if start.fixed.all():
        raise VPQError("every frame is a keyframe: nothing to optimise; use more frames")
    timings = dict(timings)
    report("normalise", 0, 0)
    obj, timings["normalise"] = timed(normalise, mesh, model, start, s)
    report("optimise", 0, 0)
    end, timings["optimise"] = timed(minimise, model, start, obj, s)
    up = up_vectors(end.eyes, _targets(mesh, len(end.eyes)), start.closed)
    exact = None, None
    if s.exact:
        report("exact", 0, 0)
        exact, timings["exact"] = timed(exact_scores, mesh, end.eyes, up, start, s)
    return assemble(mesh, start, s, obj, end, up, exact, t_start, timings)


def check_keys(mesh: Mesh, views, keyframes, frames: int) -> tuple[np.ndarray | None, ...]:
    """`camera_path`'s keyframes and view eyes, checked (`VPQError`; `CameraError` for an
    eye inside the bounding sphere): (keyframes or None, view eyes or None, None when
    ``views`` is a count or a `Selection`)."""
    kf = None if keyframes is None else _eyes(mesh, keyframes, "keyframes")
    if kf is not None and len(np.unique(kf, axis=0)) < 2:
        where = "the only keyframe is" if len(kf) == 1 else f"all {len(kf)} keyframes are"
        raise VPQError(f"a path needs at least 2 distinct keyframes; {where} at {kf[0].tolist()}")
    if kf is not None and len(kf) >= frames:
        raise VPQError(f"frames ({frames}) must exceed the number of keyframes ({len(kf)})")
    view_eyes = None
    if (
        views is not None
        and not isinstance(views, (int, np.integer))
        and not hasattr(views, "eyes")
    ):
        view_eyes = _eyes(mesh, views, "views")
    return kf, view_eyes


def selected_eyes(
    mesh: Mesh, model: SoftModel, views, distance: float, resolution: int | str
) -> Float[np.ndarray, "k 3"]:
    """The eyes of ``views`` when it is a `Selection`, else of `DEFAULT_VIEWS` (None) or
    ``views`` views selected now (`select_views` with ``model`` at ``distance``)."""
    from .._search._select import select_views

    if hasattr(views, "eyes"):
        return np.asarray(views.eyes, np.float64)
    n = DEFAULT_VIEWS if views is None else views
    sel = select_views(
        mesh,
        n=check_int("views", n, 2),
        model=model,
        distance=distance,
        resolution=resolution,
        errors=False,  # only its eyes are used
    )
    return np.asarray(sel.eyes, np.float64)


def tour_start(
    mesh: Mesh,
    keys: np.ndarray,
    frames: int,
    closed: bool,
    bounds: tuple[float, float],
    keyframes: bool,
) -> PathStart:
    """The initial path along great circles through the eyes ``keys`` at an even speed:
    in their order and held fixed when they are ``keyframes``, else (views) in a short
    tour order at the middle of the distance range."""
    mid = 0.5 * (bounds[0] + bounds[1])
    if keyframes:
        key_dirs = unit(keys - mesh.center)
        key_dist = np.linalg.norm(keys - mesh.center, axis=1) / mesh.radius
    else:
        if len(keys) < 2:
            raise VPQError("a path needs at least 2 views")
        if len(keys) >= frames:
            raise VPQError(f"frames ({frames}) must exceed the number of views ({len(keys)})")
        key_dirs = unit(keys - mesh.center)[tour_order(unit(keys - mesh.center), closed)]
        key_dist = np.full(len(key_dirs), mid)
    dirs, dist, key_frames = great_circle_path(key_dirs, frames, closed, key_dist)
    fixed = np.zeros(frames, bool)
    if keyframes:
        fixed[key_frames] = True
    return path_start(mesh, dirs, dist, fixed, key_frames, bounds, closed)


def camera_path(
    mesh,
    *,
    views=None,
    keyframes=None,
    frames: int = 120,
    closed: bool | None = None,
    measure: str | None = None,
    distance=None,
    weights: pt.PathWeights | dict | None = None,
    model: SoftModel | None = None,
    solver: optx.AbstractMinimiser | None = None,
    max_steps: int = 300,
    coverage_frames: int = COVERAGE_FRAMES,
    exact: bool = True,
    exact_initial: bool = False,
    resolution: int | str = "auto",
    errors: bool = True,
    progress: bool | Callable | None = None,
    region=None,
    clearance: float | None = None,
) -> CameraPath:
    """An exploration path around ``mesh``, optimised by gradient.

    With ``region`` = (lo, hi), frames are free-space poses (`_free_path.free_camera_path`).

    The initial path runs along great circles through ``views`` in a short tour order
    (nearest neighbour, then 2-opt), or through ``keyframes`` in their given order, at an
    even speed; every view or keyframe is a frame. It is then optimised with an
    optimistix minimiser on the objective of `PathWeights` (keyframes stay fixed).

    Args:
        mesh: a `Mesh` or anything `load_mesh` reads.
        views: None (the `DEFAULT_VIEWS` views of `select_views`), a number of views to
            select, a `Selection`, or eyes (k, 3) to visit (their directions are used).
        keyframes: eyes (k, 3) the path must pass through, in this order (instead of
            ``views``); each must be outside the bounding sphere.
        frames: number of frames (>= 3, and more than the keyframes).
        closed: the path loops back to its start.
        measure: "kl" (minimised) or "entropy" (maximised) along the path.
        distance: None (the keyframes' distances, or 3 bounding radii), a number, or a
            (min, max) shell in bounding radii within which eyes may move.
        weights: `PathWeights` (or a dict of some of its fields).
        model, solver, max_steps: soft model (default: `vpq_jax._search._best_view.build_model`),
            optimistix minimiser (BFGS by default, relative tolerance `PATH_RTOL`) and its
            step limit.
        coverage_frames: how many frames, spread evenly, form the coverage term's mixture.
        exact, exact_initial: re-score the optimised (and the initial) path exactly.
        resolution: the exact pass's: ``"auto"`` (converged values) or an item buffer of
            that many pixels a side.
        errors: estimate each exact value's error (for an item buffer this computes the
            converged views too).
        progress: `vpq_jax._progress.reporter`'s: ``progress(stage, 0, 0)`` as each stage
            ("build", "select", "normalise", "optimise", "exact") starts, or True.

    Raises:
        VPQError: bad counts, measure, weights or distances; `CameraError` for a keyframe
        inside the bounding sphere; `MeshError` for bad meshes.
    """
    if region is not None:
        return _free_camera_path(
            mesh, region, views, keyframes, frames, closed, measure, clearance, weights,
            model, solver, max_steps, exact, resolution, progress, distance,
        )  # fmt: skip
    closed, measure = _object_defaults(clearance, closed, measure)
    return around_object(
        mesh, views, keyframes, frames, closed, measure, distance, weights, model, solver,
        max_steps, coverage_frames, exact, exact_initial, resolution, errors, progress,
    )  # fmt: skip


def around_object(
    mesh, views, keyframes, frames, closed, measure, distance, weights, model, solver,
    max_steps, coverage_frames, exact, exact_initial, resolution, errors, progress,
) -> CameraPath:  # fmt: skip
    """`camera_path` around an object (its docstring)."""
    t_start = time.perf_counter()
    frames = check_int("frames", frames, 3)
    s = path_settings(
        measure, weights, solver, max_steps, coverage_frames, exact, exact_initial, resolution,
        errors,
    )  # fmt: skip
    report = reporter(progress)
    if views is not None and keyframes is not None:
        raise VPQError("give views or keyframes, not both")
    mesh = load_mesh(mesh)
    kf, view_eyes = check_keys(mesh, views, keyframes, frames)
    lo, hi = _shell(mesh, distance, kf, "keyframes")
    timings: dict[str, float] = {}
    model, timings["build"] = timed(model_for, mesh, model, 0.5 * (lo + hi), report)
    keys = kf if kf is not None else view_eyes
    if keys is None:
        report("select", 0, 0)
        keys, timings["select"] = timed(
            selected_eyes, mesh, model, views, 0.5 * (lo + hi), s.resolution
        )
    start = tour_start(mesh, keys, frames, closed, (lo, hi), keyframes=kf is not None)
    return optimise_path(mesh, model, start, s, report, t_start, timings)


def smooth_path(
    mesh,
    eyes,
    *,
    closed: bool = False,
    measure: str | None = None,
    distance=None,
    weights: pt.PathWeights | dict | None = None,
    model: SoftModel | None = None,
    solver: optx.AbstractMinimiser | None = None,
    max_steps: int | None = None,
    coverage_frames: int = COVERAGE_FRAMES,
    exact: bool = True,
    exact_initial: bool = False,
    resolution: int | str = "auto",
    errors: bool = True,
    progress: bool | Callable | None = None,
    clearance: float | None = None,
) -> CameraPath:
    """Smooth a given (recorded, jittery) path ``eyes`` (T, 3) while keeping its view
    quality: the objective of `camera_path` plus the ``anchor`` term (distance from the
    input), started from the input. ``distance`` defaults to the shell spanned by the
    input's distances. Other arguments as in `camera_path`.

    Free-space poses (a sequence of `Pose`, or (T, 6) rows of eye and direction) are
    smoothed by `vpq_jax._path._free_path.smooth_free_path` (a `FreePath` result, with
    ``.eyes`` and ``.directions``): eyes and directions together, frames that break the
    rules repaired and counted, ``clearance`` (default 0.5 % of the bounding radius) at
    every frame and no segment through geometry, both checked exactly; the default
    measure is "entropy"."""
    if is_pose_path(eyes):
        return _smooth_free(
            mesh, eyes, closed, measure, clearance, weights, model, solver, max_steps, exact,
            exact_initial, resolution, progress, distance,
        )  # fmt: skip
    if clearance is not None:
        raise VPQError("clearance is for free-space paths: give poses (T, 6) or Pose objects")
    measure = "kl" if measure is None else measure
    max_steps = 300 if max_steps is None else max_steps
    t_start = time.perf_counter()
    s = path_settings(
        measure, weights, solver, max_steps, coverage_frames, exact, exact_initial, resolution,
        errors,
    )  # fmt: skip
    report = reporter(progress)
    mesh = load_mesh(mesh)
    e = _eyes(mesh, eyes, "eyes")
    if len(e) < 3:
        raise VPQError(f"a path needs at least 3 frames, got {len(e)}")
    lo, hi = _shell(mesh, distance, e if distance is None else None, "eyes")
    timings: dict[str, float] = {}
    model, timings["build"] = timed(model_for, mesh, model, 0.5 * (lo + hi), report)
    rel = e - mesh.center
    dist = np.clip(np.linalg.norm(rel, axis=1) / mesh.radius, lo, hi)
    fixed, keys = np.zeros(len(e), bool), np.zeros(0, int)
    start = path_start(mesh, unit(rel), dist, fixed, keys, (lo, hi), closed, anchored=True)
    return optimise_path(mesh, model, start, s, report, t_start, timings)


def is_pose_path(poses) -> bool:
    """Whether a path is given as free-space poses: `Pose` objects or (T, 6) rows."""
    if isinstance(poses, Pose) or (
        isinstance(poses, (list, tuple)) and poses and isinstance(poses[0], Pose)
    ):
        return True
    try:
        return np.asarray(poses, dtype=np.float64).shape[-1:] == (6,)
    except (TypeError, ValueError):
        return False


def _free_only(distance) -> None:
    if distance is not None:
        raise VPQError("distance is for object-centred paths, not free-space poses")


def _smooth_free(
    mesh, poses, closed, measure, clearance, weights, model, solver, max_steps, exact,
    exact_initial, resolution, progress, distance,
):  # fmt: skip
    _free_only(distance)
    return smooth_free_path(
        load_mesh(mesh), poses, closed=closed, measure=measure, clearance=clearance,
        weights=weights, model=model, solver=solver,
        max_steps=200 if max_steps is None else max_steps, exact=exact,
        exact_initial=exact_initial, resolution=resolution, progress=progress,
    )  # fmt: skip


def _free_camera_path(
    mesh, region, views, keyframes, frames, closed, measure, clearance, weights, model,
    solver, max_steps, exact, resolution, progress, distance,
):  # fmt: skip
    _free_only(distance)
    if views is not None:
        raise VPQError("a camera path in a region goes through keyframes, not views")
    return free_camera_path(
        load_mesh(mesh), region, keyframes, frames=frames,
        closed=False if closed is None else closed, measure=measure, clearance=clearance,
        weights=weights, model=model, solver=solver, max_steps=min(max_steps, 200),
        exact=exact, resolution=resolution, progress=progress,
    )  # fmt: skip


def _object_defaults(clearance, closed, measure) -> tuple[bool, str]:
    """`camera_path`'s defaults around an object (a closed path, KL); a clearance is
    refused (it is for free-space paths)."""
    if clearance is not None:
        raise VPQError("clearance is for free-space paths: give region=(lo, hi) or poses")
    return True if closed is None else bool(closed), "kl" if measure is None else measure
