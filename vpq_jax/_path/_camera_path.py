"""Camera paths for exploring an object (Sbert et al. 2005, Sec. 4): `camera_path` builds
one through the selected views (or keyframes) and optimises it by gradient; `smooth_path`
smooths a given path while keeping its view quality.

A path is ``frames`` eyes on the viewpoint sphere (or in a shell of distances), looking at
the bounding sphere's centre. The objective (`_path_objective`, weights `PathWeights`)
balances the view quality along the path, how much of the object the whole path sees,
smoothness, even speed, not coming back to places already seen, and (for `smooth_path`)
closeness to the input. The optimised path is re-scored frame by frame with the exact pass.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Float, Int

from .._errors import VPQError, check_int, check_resolution
from .._geometry._mesh import Mesh, load_mesh
from .._geometry._viewpoints import check_eye, sphere_points
from .._search import _minimise
from .._search._best_view import KERNEL_MIN_FACES, distance_bounds, model_for
from .._soft._model import SoftModel
from . import _objective as po, _terms as pt
from ._exact import exact_frames
from ._orient import up_vectors
from ._tour import great_circle_path, tour_order, unit

PATH_MEASURES = ("kl", "entropy")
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


def default_solver() -> optx.AbstractMinimiser:
    """BFGS, with a tighter relative tolerance than the single-view search: a path has
    hundreds of parameters and its objective a wide range of curvatures."""
    return optx.BFGS(rtol=1e-4, atol=1e-6)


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

    def summary(self) -> dict:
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


def _check_measure(measure: str) -> str:
    if measure not in PATH_MEASURES:
        raise VPQError(f"unknown path measure {measure!r}: use one of {', '.join(PATH_MEASURES)}")
    return measure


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
    sweep = model.sweep(
        jnp.asarray(eyes, model.center.dtype), names=("entropy", "kl"), backend=backend
    )
    kl = np.asarray(sweep["kl"], np.float64)
    q = kl if measure == "kl" else -np.asarray(sweep["entropy"], np.float64)
    seen = np.isfinite(kl)  # views that see nothing (KL +inf) do not set the ranges
    kl, q = kl[seen], q[seen]
    floor = SPREAD_FLOOR * max(float(kl.min()), 1e-12)
    return float(q.min()), max(float(np.ptp(q)), floor), max(float(np.ptp(kl)), floor)


def _options(
    measure,
    weights,
    solver,
    max_steps,
    coverage_frames,
    exact,
    exact_initial,
    resolution,
    errors,
    progress,
) -> dict:
    """The checked options `camera_path` and `smooth_path` pass on to `_optimise_path`."""
    check_int("max_steps", max_steps, 1)
    check_int("coverage_frames", coverage_frames, 1)
    resolution = check_resolution("resolution", resolution, 8)
    return dict(
        measure=_check_measure(measure),
        weights=_weights(weights),
        solver=default_solver() if solver is None else solver,
        max_steps=max_steps,
        coverage_frames=coverage_frames,
        exact=exact,
        exact_initial=exact_initial,
        resolution=resolution,
        errors=bool(errors),
        note=progress or (lambda stage: None),
    )


def _optimise_path(
    mesh: Mesh,
    model: SoftModel,
    *,
    dirs: np.ndarray,
    dist: np.ndarray,
    fixed: np.ndarray,
    key_frames: np.ndarray,
    bounds: tuple[float, float],
    closed: bool,
    measure: str,
    weights: pt.PathWeights,
    anchor: np.ndarray | None,
    solver,
    max_steps: int,
    coverage_frames: int,
    exact: bool,
    exact_initial: bool,
    resolution: int | str,
    errors: bool,
    note: Callable[[str], None],
    timings: dict[str, float],
    t_start: float,
) -> CameraPath:
    lo, hi = bounds
    mid = 0.5 * (lo + hi)
    dtype = model.center.dtype
    frames = len(dirs)
    init_eyes = mesh.center + mesh.radius * dist[:, None] * dirs
    if fixed.all():
        raise VPQError("every frame is a keyframe: nothing to optimise; use more frames")

    note("normalise")
    t0 = time.perf_counter()
    point_faces = model.num_faces - model.n_exact
    big = point_faces >= KERNEL_MIN_FACES and model.host_unusable() is None
    best, spread, kl_spread = _normalisers(model, mesh, measure, mid, "auto" if big else "jax")
    token = model.host_token() if big else None
    scale = mid * mesh.radius
    u0 = (init_eyes - mesh.center) / scale
    steps0 = np.linalg.norm(np.diff(np.concatenate([u0, u0[:1]]) if closed else u0, axis=0), axis=1)
    step = float(np.median(steps0))
    reach = 2.0 * np.sin(RETURN_ANGLE / 2)
    gap = int(max(3, np.ceil(2.0 * reach / max(step, 1e-9))))
    w = weights.array()
    if anchor is None:
        w[pt.TERMS.index("anchor")] = 0.0
    # the smoothness term's curvature over that of the per-frame terms (quality: about
    # PER_FRAME_CURVATURE per unit of u; anchor: 2 / step^2)
    n = pt.intervals(frames, closed)
    stiff = 2.0 * weights.smooth * n**4 / pt.TWO_PI_4
    soft = PER_FRAME_CURVATURE * weights.quality + (
        0.0 if anchor is None else 2.0 * weights.anchor / max(step, 1e-9) ** 2
    )
    precond, unprecond = po.preconditioner(frames, closed, stiff / max(soft, 1e-9))
    prob = po.PathProblem(
        fixed_eyes=jnp.asarray(init_eyes, dtype),
        fixed=jnp.asarray(fixed),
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
        coverage_index=jnp.asarray(po.coverage_frames(frames, coverage_frames)),
        sign=1.0 if measure == "kl" else -1.0,
        measure=measure,
        closed=closed,
        gap=jnp.asarray(gap),
    )
    y0 = jnp.asarray(unprecond @ _start(dirs, dist, lo, hi), dtype)
    terms0, _, _ = po.evaluate(model, y0, prob, token)
    timings["normalise"] = time.perf_counter() - t0

    note("optimise")
    t0 = time.perf_counter()
    y, result, steps = po.optimise(model, y0, prob, solver, int(max_steps), token)
    terms1, soft, eyes = po.evaluate(model, y, prob, token)
    eyes = np.asarray(eyes, np.float64)
    eyes[fixed] = init_eyes[fixed]  # keyframes exactly as given, not rounded by float32
    timings["optimise"] = time.perf_counter() - t0
    status = _minimise.status_names(result)[0]
    if not np.all(np.isfinite(eyes)):
        raise VPQError(f"the path optimisation failed ({status}): non-finite eyes")

    targets = np.repeat(mesh.center[None], frames, axis=0)
    up = up_vectors(eyes, targets, closed)
    ex = ex0 = None
    if exact:
        note("exact")
        t0 = time.perf_counter()
        ex = exact_frames(mesh, eyes, up, resolution=resolution, errors=errors)
        if exact_initial:
            up0 = up_vectors(init_eyes, targets, closed)
            ex0 = exact_frames(mesh, init_eyes, up0, resolution=resolution, errors=errors)
        timings["exact"] = time.perf_counter() - t0
    names = pt.TERMS

    def as_dict(t):
        return {n: float(v) for n, v in zip(names, np.asarray(t), strict=True)}

    coverage = None if ex is None else ex.pop("coverage")
    return CameraPath(
        eyes=eyes,
        targets=targets,
        up=up,
        closed=closed,
        measure=measure,
        soft=np.asarray(soft, np.float64) * (1.0 if measure == "kl" else -1.0),
        exact=ex,
        coverage=coverage,
        initial_eyes=init_eyes,
        initial_exact=ex0,
        key_frames=np.asarray(key_frames, int),
        fixed=fixed.copy(),
        terms=as_dict(terms1),
        initial_terms=as_dict(terms0),
        weights=weights,
        status=status,
        iterations=int(steps),
        seconds=time.perf_counter() - t_start,
        timings=timings,
    )


def camera_path(
    mesh,
    *,
    views=None,
    keyframes=None,
    frames: int = 120,
    closed: bool = True,
    measure: str = "kl",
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
    progress: Callable[[str], None] | None = None,
) -> CameraPath:
    """An exploration path around ``mesh``, optimised by gradient.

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
            optimistix minimiser (BFGS by default) and its step limit.
        coverage_frames: how many frames, spread evenly, form the coverage term's mixture.
        exact, exact_initial: re-score the optimised (and the initial) path exactly.
        resolution: the exact pass's: ``"auto"`` (converged values) or an item buffer of
            that many pixels a side.
        errors: estimate each exact value's error (for an item buffer this computes the
            converged views too).
        progress: called with a stage name as each starts.

    Raises:
        VPQError: bad counts, measure, weights or distances; `CameraError` for a keyframe
        inside the bounding sphere; `MeshError` for bad meshes.
    """
    t_start = time.perf_counter()
    frames = check_int("frames", frames, 3)
    opts = _options(
        measure,
        weights,
        solver,
        max_steps,
        coverage_frames,
        exact,
        exact_initial,
        resolution,
        errors,
        progress,
    )
    if views is not None and keyframes is not None:
        raise VPQError("give views or keyframes, not both")
    mesh = load_mesh(mesh)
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
    lo, hi = _shell(mesh, distance, kf, "keyframes")
    note = opts["note"]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    model = model_for(mesh, model, 0.5 * (lo + hi), note)
    timings["build"] = time.perf_counter() - t0

    if kf is not None:
        key_dirs = unit(kf - mesh.center)
        key_dist = np.linalg.norm(kf - mesh.center, axis=1) / mesh.radius
    else:
        if view_eyes is None:
            from .._search._select import select_views

            note("select")
            t0 = time.perf_counter()
            n = DEFAULT_VIEWS if views is None else views
            sel = (
                views
                if hasattr(views, "eyes")
                else select_views(
                    mesh,
                    n=check_int("views", n, 2),
                    model=model,
                    distance=0.5 * (lo + hi),
                    resolution=resolution,
                    errors=False,  # only its eyes are used
                )
            )
            view_eyes = np.asarray(sel.eyes, np.float64)
            timings["select"] = time.perf_counter() - t0
        if len(view_eyes) < 2:
            raise VPQError("a path needs at least 2 views")
        if len(view_eyes) >= frames:
            raise VPQError(f"frames ({frames}) must exceed the number of views ({len(view_eyes)})")
        key_dirs = unit(view_eyes - mesh.center)[tour_order(unit(view_eyes - mesh.center), closed)]
        key_dist = np.full(len(key_dirs), 0.5 * (lo + hi))
    dirs, dist, keys = great_circle_path(key_dirs, frames, closed, key_dist)
    fixed = np.zeros(frames, bool)
    if kf is not None:
        fixed[keys] = True
    return _optimise_path(
        mesh,
        model,
        dirs=dirs,
        dist=dist,
        fixed=fixed,
        key_frames=keys,
        bounds=(lo, hi),
        closed=closed,
        anchor=None,
        timings=timings,
        t_start=t_start,
        **opts,
    )


def smooth_path(
    mesh,
    eyes,
    *,
    closed: bool = False,
    measure: str = "kl",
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
    progress: Callable[[str], None] | None = None,
) -> CameraPath:
    """Smooth a given (recorded, jittery) path ``eyes`` (T, 3) while keeping its view
    quality: the objective of `camera_path` plus the ``anchor`` term (distance from the
    input), started from the input. ``distance`` defaults to the shell spanned by the
    input's distances. Other arguments as in `camera_path`."""
    t_start = time.perf_counter()
    opts = _options(
        measure,
        weights,
        solver,
        max_steps,
        coverage_frames,
        exact,
        exact_initial,
        resolution,
        errors,
        progress,
    )
    mesh = load_mesh(mesh)
    e = _eyes(mesh, eyes, "eyes")
    if len(e) < 3:
        raise VPQError(f"a path needs at least 3 frames, got {len(e)}")
    lo, hi = _shell(mesh, distance, e if distance is None else None, "eyes")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    model = model_for(mesh, model, 0.5 * (lo + hi), opts["note"])
    timings["build"] = time.perf_counter() - t0
    rel = e - mesh.center
    dist = np.clip(np.linalg.norm(rel, axis=1) / mesh.radius, lo, hi)
    dirs = unit(rel)
    start = mesh.center + mesh.radius * dist[:, None] * dirs
    return _optimise_path(
        mesh,
        model,
        dirs=dirs,
        dist=dist,
        fixed=np.zeros(len(e), bool),
        key_frames=np.zeros(0, int),
        bounds=(lo, hi),
        closed=closed,
        anchor=start,
        timings=timings,
        t_start=t_start,
        **opts,
    )
