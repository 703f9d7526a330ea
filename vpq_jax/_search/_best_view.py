"""Continuous best-view search: multi-start gradient descent on the soft model, exact
re-scoring of the best candidates.

1. A coarse soft sweep over ``coarse`` Fibonacci directions; its best views, at least
   ``separation`` apart, are the starts (a cube has flat local minima at edge-on views, so
   a single start is not enough).
2. All starts are optimised together (`jax.vmap`) with an optimistix minimiser on the
   pole-free parameterisation of `_minimise`. On CPU in float32 (the default) the sums over
   faces and their derivatives come from the host (`_soft._backend._host.model_sums`: numpy and the
   numba kernels), so the compiled program is the optimiser alone, the same for every
   mesh; it is compiled in a thread while the coarse sweep runs. Elsewhere (GPU, float64,
   the heuristic's surrogate) the whole soft model is one JAX program.
3. The ``rescore`` best distinct end points, plus the best coarse sample, are scored with
   the exact pass (`exact_view`: converged values by default, each with its error
   estimate) and `choose` picks the answer: the best exact value, unless other candidates
   are tied with it within their error bars, in which case the best soft value among them;
   a view that sees nothing never wins (`_sweep.ranking`). So the answer is never worse, in
   the exact measure and beyond the error bars, than the best coarse sample, and a gradient
   end point that truly beats that sample is kept.

`best_view` runs these as stages, each a function of the previous ones' outputs:
`check_search` (arguments), `plan_search` (the program and its arguments, `_Plan`),
`coarse_starts` (step 1), `optimise` (2), `rescore_ends` (3) and `assemble` (the
`BestView`); `exact_calls` and `compile_calls` are what the background threads
(`_stages.Background`) prepare meanwhile.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, Int

from .._errors import EmptyViewError, VPQError, check_int, check_resolution
from .._exact._sweep import compile_scores, kl_error, view_measures
from .._exact._view import ExactView, exact_view, renderer
from .._geometry._mesh import Mesh, load_mesh
from .._geometry._pose import DEFAULT_FOV
from .._geometry._viewpoints import DEFAULT_DISTANCE_FACTOR, sphere_points
from .._measures._formulas import kl
from .._measures._registry import (
    MAXIMISE,
    PIXEL_MEASURES,
    SEARCH_MEASURES,
    SOLID_ANGLE_MEASURES,
    goal_sign,
)
from .._progress import Report, reporter
from .._soft._backend import _host
from .._soft._backend._host import model_sums
from .._soft._finish import finish, pixel_scale
from .._soft._free import FreeModel
from .._soft._model import SoftModel
from . import _minimise, _vmi
from ._region import region_best_view
from ._result import BestView as BestView, choose
from ._stages import Background, timed

MEASURES = SEARCH_MEASURES  # `best_view`'s measures (the registry's searchable ones)
# The model `best_view` and `select_views` build when none is given refines its sample
# views (`SoftModel.build(min_samples=...)`): from `SEARCH_MIN_SAMPLES` on, it doubles
# them until the model's ranking of views stops changing, up to as many as
# `SEARCH_MASK_BYTES` of masks allow (at most 2562, at least `SEARCH_FLOOR_SAMPLES`).
# On the eight meshes of bench/soft_accuracy.py it stopped at 642 (lucy, bunny, chair,
# mug, truck), 1284 (armadillo, knot) and 2562 (TestScene) views.
SEARCH_MIN_SAMPLES = 642
SEARCH_FLOOR_SAMPLES = 300
SEARCH_MASK_BYTES = 2**28
# From this many faces on, the exact pass is prepared (`exact_calls`) only after the
# search, and the search model `best_view` built is freed first (`release`): beside the
# model (~750 B per face on a 1.31 M-face icosphere) the preparation's tables and
# transients (~300 B per face kept, as much again while it runs) would raise the peak by
# half. Smaller meshes prepare it in a thread from the start, where it costs no wall time.
OVERLAP_FACES = 2**18


def check_measure(measure: str) -> str:
    if measure not in MEASURES:
        raise VPQError(f"unknown measure {measure!r}: use one of {', '.join(MEASURES)}")
    return measure


def distance_bounds(distance) -> tuple[float, float]:
    """(min, max) eye distance in bounding radii from ``distance``: None (the default
    `DEFAULT_DISTANCE_FACTOR`), a number (fixed) or a pair (free within it)."""
    if distance is None:
        return DEFAULT_DISTANCE_FACTOR, DEFAULT_DISTANCE_FACTOR
    pair = (distance, distance) if np.ndim(distance) == 0 else tuple(distance)
    if len(pair) != 2:
        raise VPQError(f"distance must be a number or a (min, max) pair, got {distance!r}")
    lo, hi = (float(x) for x in pair)
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 1.0 or hi < lo:
        raise VPQError(
            f"distance must be > 1 bounding radius (eyes outside the object), with min <= "
            f"max; got {distance!r}"
        )
    return lo, hi


def _search_samples(mesh: Mesh) -> tuple[int, int]:
    """(most, first) sample views of the default search model (see `SEARCH_MASK_BYTES`)."""
    most = int(np.clip(SEARCH_MASK_BYTES // mesh.num_faces, SEARCH_FLOOR_SAMPLES, 2562))
    return most, min(most, SEARCH_MIN_SAMPLES)


def check_model(mesh: Mesh) -> None:
    """Raise now what `build_model` would raise before it allocates (`SoftModel.check`)."""
    most, first = _search_samples(mesh)
    SoftModel.check(mesh, samples=most, min_samples=first, corners=True)


def build_model(mesh: Mesh, distance: float = DEFAULT_DISTANCE_FACTOR) -> SoftModel:
    """The soft model `best_view` and `select_views` build by default (see
    `SEARCH_MIN_SAMPLES`), with its occlusion masks sampled at ``distance`` radii."""
    most, first = _search_samples(mesh)
    return SoftModel.build(mesh, samples=most, min_samples=first, distance=distance, corners=True)


def model_for(mesh: Mesh, model: SoftModel | None, distance: float, report: Report) -> SoftModel:
    """``model``, checked to be one of ``mesh``; or, if None, the default `build_model`
    (the stage "build" reported first: ``report("build", 0, 0)``)."""
    if model is None:
        report("build", 0, 0)
        return build_model(mesh, distance)
    if model.num_faces != mesh.num_faces:
        raise VPQError(f"model has {model.num_faces} faces but the mesh has {mesh.num_faces}")
    return model


def search_model(model: SoftModel, measure: str, distance: float) -> tuple[SoftModel, str]:
    """The soft model and soft measure name the search optimises for ``measure``."""
    if measure == "vmi":
        return _vmi.soft_model(model, distance), "kl"
    return model, measure


# The search optimises c . (soft measures NAMES) with a coefficient vector c that is an
# array, so that one compiled program serves kl, entropy, entropy with background and VMI
# (and both signs); only the heuristic, which needs a per-face exponential, has its own.
_GROUPS = (SOLID_ANGLE_MEASURES, PIXEL_MEASURES)


def _program(name: str, sign: float) -> tuple[tuple[str, ...], np.ndarray]:
    names = next(g for g in _GROUPS if name in g)
    return names, np.array([sign if n == name else 0.0 for n in names])


@eqx.filter_jit
def _search(model, y0s, bounds, coef, solver, names: tuple[str, ...], max_steps: int):
    """All starts optimised together (`_minimise.minimise_many`: the solver's step under
    `jax.vmap`) on the JAX soft model (any device and dtype; the heuristic)."""

    def fn(y, args):
        m, b, c = args
        vals = m.measures(_minimise.eye(y, m.center, m.radius, b), names)
        return sum(c[i] * vals[n] for i, n in enumerate(names)) + _minimise.radial_penalty(y)

    traces = _minimise.minimise_many(fn, solver, y0s, (model, bounds, coef), max_steps)
    eyes = jax.vmap(lambda p: _minimise.eye(p, model.center, model.radius, bounds))
    return traces, eyes(traces.y), jax.vmap(eyes)(traces.path)


# XLA's backend optimisation level for the host search's program: at 0 XLA compiled
# optimistix's BFGS loop around a host callback in 0.52 against 0.71-0.77 s, and the program
# runs in milliseconds either way (its time goes into the callbacks).
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}


@functools.partial(
    jax.jit, static_argnames=("solver", "names", "max_steps"), compiler_options=FAST_COMPILE
)
def _search_host(
    center,
    radius,
    y0s,
    bounds,
    coef,
    token,
    resolution,
    solver,
    names: tuple[str, ...],
    max_steps: int,
):
    """`_search` with the sums over faces on the host (`_host.model_sums`, CPU,
    float32): the program holds the optimiser and a few scalar operations, none of the
    mesh's arrays, so it compiles in ~1 s and serves every mesh (same starts and steps).
    ``resolution``: the model's (an array, so that it is no part of the program);
    ``solver`` is static (optimistix minimisers are hashable modules of floats)."""

    def fn(y, args):
        (b, c, tok, res), active = args
        e = _minimise.distance(y, b) * _minimise.direction(y)  # normalised frame
        px, _ = pixel_scale(e, res)
        vals = finish(model_sums(tok, e, active), names, px)
        return sum(c[i] * vals[n] for i, n in enumerate(names)) + _minimise.radial_penalty(y)

    args = (bounds, coef, token, resolution)
    traces = _minimise.minimise_many(fn, solver, y0s, args, max_steps, pass_active=True)
    eyes = jax.vmap(lambda p: _minimise.eye(p, center, radius, bounds))
    return traces, eyes(traces.y), jax.vmap(eyes)(traces.path)


def soft_values(model: SoftModel, eyes: np.ndarray, name: str, pad: np.ndarray) -> np.ndarray:
    """Soft ``name`` at ``eyes``. Swept on the host if it can be (nothing to compile);
    else together with rows of ``pad`` up to ``len(pad)`` eyes, so that the JAX sweep
    compiled for the coarse sweep is reused (no new shapes)."""
    n = len(eyes)
    if model.host_unusable() is None:
        return np.asarray(model.sweep(eyes, names=(name,))[name])
    batch = np.concatenate([eyes, pad[: max(len(pad) - n, 0)]])
    return np.asarray(model.sweep(batch, names=(name,))[name])[:n]


def pick_separated(
    dirs: Float[np.ndarray, "n 3"], score: Float[np.ndarray, " n"], count: int, angle: float
) -> Int[np.ndarray, " k"]:
    """Indices of up to ``count`` best (lowest ``score``) directions, each at least
    ``angle`` radians from the ones picked before it (greedy non-maximum suppression)."""
    order = np.argsort(score, kind="stable")
    cos = np.cos(angle)
    picked: list[int] = []
    for i in order:
        if all(dirs[i] @ dirs[j] < cos for j in picked):
            picked.append(int(i))
            if len(picked) == count:
                break
    return np.array(picked, dtype=int)


def exact_value(
    mesh: Mesh, view: ExactView, measure: str, distance: float, resolution: int | str
) -> tuple[float, float, dict[str, float]]:
    """The exact value of ``measure`` for ``view``, its error estimate, and all exact
    measures with theirs (`view_measures`). The heuristic is defined on its image's pixels
    (error 0); VMI, the KL to the reference views' distribution, gets the KL estimate of
    the view against that distribution (`_sweep.kl_error`; the reference's own error is
    not in it)."""
    values = view_measures(mesh, view)
    if measure == "vmi":
        ref = _vmi.exact_reference(mesh, distance, resolution)
        values["vmi"] = float(kl(view.solid_angles, ref))
        values["vmi_error"] = kl_error(view, ref)  # the view's part (not the reference's)
    error = values.get(f"{measure}_error", 0.0)  # the heuristic is exact on its image
    return values[measure], float(error), values


def check_search(
    measure: str, starts: int, coarse: int, rescore: int, max_steps: int, resolution, distance
) -> tuple[int | str, tuple[float, float]]:
    """`best_view`'s arguments checked before any work (`VPQError` naming the argument):
    the exact pass's resolution and the (min, max) distance in bounding radii."""
    check_measure(measure)
    for name, v, low in (
        ("starts", starts, 1),
        ("coarse", coarse, 1),
        ("rescore", rescore, 1),
        ("max_steps", max_steps, 1),
    ):
        check_int(name, v, low)
    resolution = check_resolution("resolution", resolution, 8)
    if starts > coarse:
        raise VPQError(f"starts ({starts}) cannot exceed the coarse sweep's {coarse} views")
    return resolution, distance_bounds(distance)


def exact_calls(mesh: Mesh, geometry: bool = True) -> list[Callable[[], object]]:
    """The exact pass's score programs and (with ``geometry``) its scene and geometry
    (crossing curves, coinciding faces), to prepare in a thread: from the start, while the
    model is built and searched, or (a large mesh, `OVERLAP_FACES`) the programs alone
    while the first exact view builds the geometry. `rescore_ends` waits for the i-th
    call before it needs it."""
    calls = [lambda: compile_scores(mesh), lambda: renderer(mesh).geometry()]
    return calls[: 1 + geometry]


@dataclasses.dataclass(frozen=True, eq=False)
class _Plan:
    """What the gradient search runs: the model and soft measure it optimises (VMI: the KL
    of `_vmi.soft_model`), the program's coefficients and arguments, and where the sums
    over faces are computed (``host``: `_search_host`; else `_search`)."""

    model: SoftModel | None  # None once `release`d
    measure: str  # the measure asked for
    name: str  # the soft measure optimised
    names: tuple[str, ...]  # the program's soft measures (`_program`)
    sign: float  # `goal_sign(measure)`: minimise sign * value
    coef: Array
    bounds: Array  # (min, max) distance in bounding radii
    mid: float  # the middle of the distance range: the coarse sweep's and the VMI's
    free: bool  # the distance is optimised too (y in R^4)
    host: bool
    token: Any  # `SoftModel.host_token`'s, when ``host``
    resolution: Array  # the model's (an array: no part of the program)
    solver: optx.AbstractMinimiser
    max_steps: int


def plan_search(
    model: SoftModel, measure: str, lo: float, hi: float, solver, max_steps: int
) -> _Plan:
    """The search of ``measure`` on ``model`` between ``lo`` and ``hi`` radii (`_Plan`)."""
    mid = 0.5 * (lo + hi)
    smodel, name = search_model(model, measure, mid)
    dtype = model.center.dtype
    sign = goal_sign(measure)
    names, coef = _program(name, sign)
    host = smodel.host_unusable() is None and "heuristic" not in names
    token = smodel.host_token() if host else None
    return _Plan(
        model=smodel,
        measure=measure,
        name=name,
        names=names,
        sign=sign,
        coef=jnp.asarray(coef, dtype),
        bounds=jnp.asarray([lo, hi], dtype),
        mid=mid,
        free=hi > lo,
        host=host,
        token=token,
        resolution=jnp.asarray(float(smodel.resolution), dtype),
        solver=solver,
        max_steps=int(max_steps),
    )


def release(plan: _Plan) -> _Plan:
    """``plan`` without its model, which the host registry no longer holds either: once
    the search is over, what it built can go before the exact pass needs the memory."""
    _host.unregister(plan.model)  # the host sweeps register it even when the search is JAX's
    return dataclasses.replace(plan, model=None, token=None)


def _host_args(plan: _Plan, y0s: Array) -> tuple:
    m = plan.model
    return (m.center, m.radius, y0s, plan.bounds, plan.coef, plan.token, plan.resolution,
            plan.solver, plan.names, plan.max_steps)  # fmt: skip


def compile_calls(plan: _Plan, starts: int) -> list[Callable[[], object]]:
    """The host search's program, to compile while the coarse sweep runs (XLA compiles
    without the GIL; the sweep is numba's): the search then finds it compiled."""
    if not plan.host:
        return []
    y0s = jnp.zeros((int(starts), 4 if plan.free else 3), plan.coef.dtype)
    args = _host_args(plan, y0s)
    return [lambda: _search_host.lower(*args).compile()]


@dataclasses.dataclass(frozen=True, eq=False)
class _Starts:
    """The coarse soft sweep and the starts picked from it."""

    dirs: Float[np.ndarray, "coarse 3"]
    eyes: Float[np.ndarray, "coarse 3"]
    values: Float[np.ndarray, " coarse"]
    picked: Int[np.ndarray, " starts"]


def coarse_starts(
    mesh: Mesh, plan: _Plan, coarse: int, starts: int, separation: float | None
) -> _Starts:
    """The ``starts`` best of ``coarse`` Fibonacci views (soft), at least ``separation``
    apart (default: twice the coarse spacing)."""
    dirs = sphere_points(int(coarse))
    eyes = mesh.center + plan.mid * mesh.radius * dirs
    values = np.asarray(plan.model.sweep(eyes, names=(plan.name,))[plan.name])
    sep = 2.0 * np.sqrt(4.0 * np.pi / coarse) if separation is None else float(separation)
    picked = pick_separated(dirs, plan.sign * values, int(starts), sep)
    return _Starts(dirs=dirs, eyes=eyes, values=values, picked=picked)


@dataclasses.dataclass(frozen=True, eq=False)
class _Ends:
    """Where the starts ended: the optimiser's trace, end eyes, paths and soft values."""

    traces: _minimise.Trace
    eyes: Float[np.ndarray, "starts 3"]
    paths: Array
    values: Float[np.ndarray, " starts"]


def optimise(plan: _Plan, begin: _Starts, compiling: Background) -> _Ends:
    """All starts optimised together, and their end points' soft values."""
    s0 = 0.0  # the middle of the distance range
    y0s = _minimise.initial(jnp.asarray(begin.dirs[begin.picked], plan.coef.dtype), plan.free, s0)
    if plan.host:
        compiling.wait(0)
        traces, ends, paths = _search_host(*_host_args(plan, y0s))
    else:
        traces, ends, paths = _search(
            plan.model, y0s, plan.bounds, plan.coef, plan.solver, plan.names, plan.max_steps
        )
    ends = np.asarray(ends, np.float64)
    values = soft_values(plan.model, ends, plan.name, begin.eyes)
    return _Ends(traces=traces, eyes=ends, paths=paths, values=values)


@dataclasses.dataclass(frozen=True, eq=False)
class _Candidates:
    """The exactly re-scored candidates and the one `choose` picked (``win``)."""

    eyes: Float[np.ndarray, "n 3"]
    values: Float[np.ndarray, " n"]
    errors: Float[np.ndarray, " n"]
    soft: Float[np.ndarray, " n"]
    exact: list[dict[str, float]]  # every exact measure of each (`exact_value`)
    views: list[ExactView]
    win: int


def rescore_ends(
    mesh: Mesh,
    plan: _Plan,
    begin: _Starts,
    ends: _Ends,
    rescore: int,
    resolution: int | str,
    exact_ready: Background,
) -> _Candidates:
    """The ``rescore`` best distinct finite end points and the best coarse sample, scored
    with the exact pass (once ``exact_ready`` has prepared it); `choose` picks the answer.
    `EmptyViewError` if none of them sees the mesh."""
    ok = np.isfinite(ends.values) & np.all(np.isfinite(ends.eyes), axis=1)
    end_dirs = ends.eyes - mesh.center
    end_dirs /= np.linalg.norm(end_dirs, axis=1, keepdims=True)
    score = np.where(ok, plan.sign * ends.values, np.inf)
    best = pick_separated(end_dirs, score, int(rescore), np.radians(0.5))
    best = best[ok[best]]
    eyes = np.concatenate([ends.eyes[best], begin.eyes[begin.picked[:1]]])
    scored = []
    for e in eyes:
        exact_ready.wait(1)  # the geometry, when a thread prepares it (`exact_calls`)
        view = exact_view(mesh, e, resolution=resolution)
        exact_ready.wait(0)  # the score programs
        scored.append((*exact_value(mesh, view, plan.measure, plan.mid, resolution), view))
    values = np.array([s[0] for s in scored])
    errors = np.array([s[1] for s in scored])
    empty = np.array([s[2]["visible_faces"] == 0 for s in scored])
    if empty.all():
        raise EmptyViewError(
            f"none of the {len(eyes)} candidate views sees the mesh (a flat mesh seen "
            "edge-on from every start?); use a larger coarse sweep"
        )
    soft = np.concatenate([ends.values[best], begin.values[begin.picked[:1]]])
    win = choose(values, errors, soft, MAXIMISE[plan.measure], empty)
    return _Candidates(
        eyes=eyes,
        values=values,
        errors=errors,
        soft=soft,
        exact=[s[2] for s in scored],
        views=[s[3] for s in scored],
        win=win,
    )


def assemble(
    mesh: Mesh,
    plan: _Plan,
    begin: _Starts,
    ends: _Ends,
    cands: _Candidates,
    t_start: float,
    timings: dict[str, float],
) -> BestView:
    """The `BestView` of the stages' outputs (``t_start``: when the call began)."""
    win = cands.win
    eye = cands.eyes[win]
    rel = eye - mesh.center
    dist = float(np.linalg.norm(rel))
    return BestView(
        eye=eye,
        direction=rel / dist,
        distance=dist / mesh.radius,
        value=float(cands.soft[win]),
        exact_value=float(cands.values[win]),
        exact_error=float(cands.errors[win]),
        exact=cands.exact[win],
        measure=plan.measure,
        maximise=MAXIMISE[plan.measure],
        start_eyes=begin.eyes[begin.picked],
        start_values=begin.values[begin.picked],
        final_eyes=ends.eyes,
        final_values=ends.values,
        statuses=_minimise.status_names(ends.traces.result),
        iterations=np.asarray(ends.traces.steps),
        trace=np.asarray(ends.paths, np.float64),
        candidate_eyes=cands.eyes,
        candidate_values=cands.values,
        candidate_errors=cands.errors,
        candidate_soft_values=cands.soft,
        coarse_eyes=begin.eyes,
        coarse_values=begin.values,
        view=cands.views[win],
        seconds=time.perf_counter() - t_start,
        timings=timings,
    )


def best_view(
    mesh,
    measure: str = "kl",
    *,
    starts: int = 16,
    solver: optx.AbstractMinimiser | None = None,
    distance=None,
    model: SoftModel | None = None,
    coarse: int = 642,
    separation: float | None = None,
    rescore: int = 4,
    max_steps: int = 100,
    resolution: int | str = "auto",
    progress: bool | Callable | None = None,
    region=None,
    clearance: float | None = None,
    fov: float | None = None,
) -> BestView:
    """Best viewpoint of ``mesh`` for ``measure`` by multi-start gradient search.

    With ``region`` = (lo, hi), a box in mesh units, the camera is a `Pose` in it
    (`_region.region_best_view`: ``model`` a `FreeModel`, ``clearance`` checked exactly,
    ``fov`` default 60, the answer in ``.pose``).

    Args:
        mesh: a `Mesh` or anything `load_mesh` reads.
        measure: "kl" (default), "entropy", "entropy_background", "heuristic" (a soft
            surrogate in the search, exact in the final score) or "vmi" (reference views
            of `vpq_jax._search._vmi`).
        starts: number of starts, optimised together under `jax.vmap`.
        solver: any optimistix minimiser; ``optx.BFGS(rtol=1e-3, atol=1e-6)`` by default.
        distance: eye distance in bounding radii: None (3), a number, or a (min, max) pair
            within which the distance is optimised too.
        model: a prebuilt `SoftModel` of this mesh (default: `build_model`, a model with a
            third of `SoftModel.build`'s occlusion rays).
        coarse: Fibonacci directions of the coarse sweep that picks the starts.
        separation: minimum angle between starts, radians (default: twice the coarse
            spacing, ``2 sqrt(4 pi / coarse)``).
        rescore: how many of the best distinct end points are scored exactly.
        max_steps: solver steps per start.
        resolution: the exact pass's: ``"auto"`` (converged values; the heuristic and
            ``view`` from a 512x512 image) or an item buffer of that many pixels a side.
        progress: `vpq_jax._progress.reporter`'s: ``progress(stage, 0, 0)`` as each stage
            ("build", "starts", "optimise", "rescore") starts, or True for stderr (a
            callable of one argument gets the stage name, as in earlier releases).

    Raises:
        VPQError: unknown measure, bad counts, resolution or distances; `MeshError` for
            bad meshes.
        EmptyViewError: no exactly re-scored candidate sees the mesh (a flat mesh whose
            coarse sweep lies in its plane).
    """
    if region is None and clearance is None and fov is None:
        return around_object(
            mesh, measure, starts, solver, distance, model, coarse, separation, rescore,
            max_steps, resolution, progress,
        )  # fmt: skip
    return _in_region(
        mesh, measure, region, clearance, fov, model, starts, rescore, max_steps, resolution,
        solver, progress, distance, coarse, separation,
    )  # fmt: skip


def around_object(
    mesh, measure, starts, solver, distance, model, coarse, separation, rescore, max_steps,
    resolution, progress,
) -> BestView:  # fmt: skip
    """`best_view` of object-centred views (the module docstring's stages)."""
    t_start = time.perf_counter()
    resolution, (lo, hi) = check_search(
        measure, starts, coarse, rescore, max_steps, resolution, distance
    )
    mesh = load_mesh(mesh)
    solver = _minimise.default_solver() if solver is None else solver
    report = reporter(progress)
    timings: dict[str, float] = {}
    owned = model is None  # built here: freed before the exact pass
    early = mesh.num_faces < OVERLAP_FACES
    with Background(exact_calls(mesh) if early else []) as exact_ready:
        model, timings["build"] = timed(model_for, mesh, model, 0.5 * (lo + hi), report)
        report("starts", 0, 0)
        t0 = time.perf_counter()
        plan = plan_search(model, measure, lo, hi, solver, max_steps)
        del model  # the plan holds it
        with Background(compile_calls(plan, starts)) as compiling:
            begin = coarse_starts(mesh, plan, coarse, starts, separation)
            timings["starts"] = time.perf_counter() - t0
            report("optimise", 0, 0)
            ends, timings["optimise"] = timed(optimise, plan, begin, compiling)
        if owned:
            plan = release(plan)
        report("rescore", 0, 0)
        with Background([] if early else exact_calls(mesh, geometry=False)) as late:
            cands, timings["rescore"] = timed(
                rescore_ends, mesh, plan, begin, ends, rescore, resolution,
                exact_ready if early else late,
            )  # fmt: skip
        return assemble(mesh, plan, begin, ends, cands, t_start, timings)


def _in_region(
    mesh, measure, region, clearance, fov, model, starts, rescore, max_steps, resolution,
    solver, progress, distance, coarse, separation,
) -> BestView:  # fmt: skip
    """`best_view` with a region: the arguments of object-centred views refused, then
    `_region.region_best_view`."""
    if region is None:
        raise VPQError("clearance and fov are for a search in a region: give region=(lo, hi)")
    for name, v, default in (("distance", distance, None), ("coarse", coarse, 642),
                             ("separation", separation, None)):  # fmt: skip
        if v != default:
            raise VPQError(f"{name} is for object-centred views, not a search in a region")
    if model is not None and not isinstance(model, FreeModel):
        raise VPQError("a search in a region takes a FreeModel (vq.FreeModel.build)")
    return region_best_view(
        load_mesh(mesh), measure, region, clearance=clearance,
        fov=DEFAULT_FOV if fov is None else fov, model=model, starts=starts,
        rescore=rescore, max_steps=max_steps, resolution=resolution, solver=solver,
        progress=progress,
    )  # fmt: skip
