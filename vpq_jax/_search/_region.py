"""Best view inside a region of free space: `best_view(mesh, measure, region=(lo, hi))`,
a search over the eye's position and the viewing direction on the free-space soft model
(`_soft._free.FreeModel`), each candidate checked and scored by the exact pass.

1. **Coarse sweep.** `COARSE_EYES` of the model's probes (points of the region's free
   space, at the clearance) with each of `COARSE_DIRECTIONS` Fibonacci directions
   (`FreeModel.grid`).
2. **Gradient search.** The ``starts`` best coarse poses, pairwise apart (eyes
   `SEPARATION` probe spacings apart, or directions `START_ANGLE`), are optimised
   together (`_minimise.minimise_many`, BFGS by default) over y = (eye, direction) in the
   bounding-sphere frame. The objective is the measure (signed: minimised) over its spread
   in the coarse sweep (median less best: frames of sky are outliers), plus `PROXIMITY`
   ((d - h)_+ / h)^2, d the eye's distance to the nearest probe and h the probes' spacing
   (and as much for leaving the region): the model knows visibility only near its probes,
   which all lie in free space.
3. **Clearance is a constraint.** Along each start's iterates, the last eye that lies in
   the region and in free space, checked exactly (`vpq_jax.free_space`: outside every
   solid and at least the clearance from every surface), is that start's end. A start is a
   probe, so every start has one.
4. **Exact choice.** The ``rescore`` best distinct ends and the best coarse pose are scored
   by the exact pass (`exact_view` of the `Pose`: converged values within the frustum, with
   error estimates) and `_best_view.choose` picks the answer, so it is never worse, beyond
   the error bars, than the best coarse pose.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._errors import EmptyViewError, VPQError, check_int
from .._exact._clearance import clearance_of
from .._exact._sweep import view_measures
from .._exact._view import ExactView, exact_view, free_space
from .._geometry._mesh import Mesh
from .._geometry._pose import DEFAULT_FOV, Pose, check_fov
from .._geometry._viewpoints import sphere_points
from .._measures._registry import MAXIMISE, SOLID_ANGLE_MEASURES
from .._progress import reporter
from .._soft._free import FreeModel, check_region, pose_measures
from . import _minimise
from ._result import BestView, choose
from ._stages import timed

COARSE_EYES = 192  # probes of the coarse sweep
COARSE_DIRECTIONS = 48  # Fibonacci directions per probe
SEPARATION = 2.0  # probe spacings between two starts' eyes ...
START_ANGLE = np.radians(30.0)  # ... or this between their directions
PROXIMITY = 1.0  # weight of the distance-to-probes penalty, in measure ranges


def check_region_measure(measure: str) -> str:
    """Only the solid-angle measures are defined for poses (`SOLID_ANGLE_MEASURES`)."""
    if measure not in SOLID_ANGLE_MEASURES:
        raise VPQError(
            f"measure {measure!r} is not defined for cameras in a region: use one of "
            f"{', '.join(SOLID_ANGLE_MEASURES)}"
        )
    return measure


def probe_spacing(probes: Float[np.ndarray, "p 3"]) -> float:
    """The median distance from a probe to its nearest other probe."""
    p = np.asarray(probes, np.float64)
    near = np.empty(len(p))
    for a in range(0, len(p), 512):
        d2 = ((p[a : a + 512, None] - p[None]) ** 2).sum(-1)
        d2[np.arange(len(d2)), np.arange(a, a + len(d2))] = np.inf
        near[a : a + 512] = d2.min(axis=1)
    return float(np.sqrt(np.median(near))) if len(p) > 1 else 1.0


def in_free_space(
    mesh: Mesh, eyes: Float[np.ndarray, "n 3"], region: tuple, clearance: float
) -> Bool[np.ndarray, " n"]:
    """Whether each eye (mesh units) lies in the region and in free space (exactly)."""
    lo, hi = region
    e = np.asarray(eyes, np.float64).reshape(-1, 3)
    return np.all((e >= lo) & (e <= hi), axis=1) & free_space(mesh, e).clear(clearance)


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What the search needs: the model, the region (bounding-sphere frame), the probes'
    spacing, the measure's sign and scale and the fov."""

    model: FreeModel
    region: tuple[np.ndarray, np.ndarray]  # mesh units
    lo: np.ndarray
    hi: np.ndarray
    spacing: float
    measure: str
    sign: float
    fov: float


def problem(mesh: Mesh, model: FreeModel, region: tuple, measure: str, fov: float) -> _Problem:
    lo, hi = (mesh.local(np.asarray(r)) for r in region)
    sign = -1.0 if MAXIMISE[measure] else 1.0
    spacing = probe_spacing(np.asarray(model.probes))
    return _Problem(model, region, lo, hi, spacing, measure, sign, fov)


@eqx.filter_jit
def _grid(model: FreeModel, eyes, directions, fov, measure: str):
    return model.grid(eyes, directions, fov)[measure]


@dataclasses.dataclass(frozen=True)
class _Coarse:
    """The coarse sweep's poses (world eyes, unit directions) and soft values."""

    eyes: Float[np.ndarray, "n 3"]
    directions: Float[np.ndarray, "n 3"]
    values: Float[np.ndarray, " n"]


def coarse_sweep(prob: _Problem, eyes: int, directions: int, seed: int) -> _Coarse:
    """Soft values of ``eyes`` probes (a seeded sample) with ``directions`` directions."""
    m = prob.model
    probes = np.asarray(m.probes, np.float64)
    pick = np.random.default_rng(seed).permutation(len(probes))[:eyes]
    world = probes[pick] * m.radius + np.asarray(m.center, np.float64)
    dirs = sphere_points(directions)
    dt = m.probes.dtype
    vals = _grid(m, jnp.asarray(world, dt), jnp.asarray(dirs, dt), prob.fov, prob.measure)
    n = len(world) * len(dirs)
    return _Coarse(
        np.repeat(world, len(dirs), 0), np.tile(dirs, (len(world), 1)),
        np.asarray(vals, np.float64).reshape(n),
    )  # fmt: skip


def pick_starts(
    coarse: _Coarse, sign: float, count: int, min_distance: float
) -> Int[np.ndarray, " k"]:
    """Up to ``count`` best finite coarse poses, each apart from those picked before it:
    eyes at least ``min_distance`` apart (mesh units) or directions `START_ANGLE`."""
    score = np.where(np.isfinite(coarse.values), sign * coarse.values, np.inf)
    cos = np.cos(START_ANGLE)
    picked: list[int] = []
    for i in np.argsort(score, kind="stable"):
        if not np.isfinite(score[i]):
            break
        e, d = coarse.eyes[i], coarse.directions[i]
        if all(
            np.linalg.norm(e - coarse.eyes[j]) >= min_distance or d @ coarse.directions[j] < cos
            for j in picked
        ):
            picked.append(int(i))
            if len(picked) == count:
                break
    return np.array(picked, dtype=int)


def _objective(y: Float[Array, "6"], args) -> Float[Array, ""]:
    m, lo, hi, h, coef, worst, fov, measure = args
    e = y[:3]
    v = m.measures(m.center + m.radius * e, y[3:], fov)[measure]
    v = jnp.where(jnp.isfinite(v), v, worst)  # a frame that sees nothing: KL +inf
    d2 = jnp.min(jnp.sum((m.probes - e) ** 2, axis=1))
    ok = d2 > 1e-20  # at a probe (every start): no gradient of sqrt (double where)
    near = jnp.where(ok, jnp.sqrt(jnp.where(ok, d2, 1.0)), 0.0)
    out = jnp.sum(jnp.maximum(lo - e, 0.0) + jnp.maximum(e - hi, 0.0))
    pen = jnp.square(jnp.maximum(near - h, 0.0) / h) + jnp.square(out / h)
    return coef * v + PROXIMITY * pen + _minimise.radial_penalty(y[3:])


@eqx.filter_jit
def _search(model, y0s, lo, hi, h, coef, worst, fov, measure: str, solver, max_steps: int):
    args = (model, lo, hi, h, coef, worst, fov, measure)
    return _minimise.minimise_many(_objective, solver, y0s, args, max_steps)


@dataclasses.dataclass(frozen=True)
class _Ends:
    """Each start's end: the last iterate in free space (world eye, unit direction), its
    soft value, and the solver's report."""

    eyes: Float[np.ndarray, "s 3"]
    directions: Float[np.ndarray, "s 3"]
    values: Float[np.ndarray, " s"]
    statuses: list[str]
    iterations: Int[np.ndarray, " s"]
    trace: Float[np.ndarray, "s steps 3"]
    clipped: Int[np.ndarray, " s"]  # iterates dropped at the end for leaving free space


def optimise(
    mesh: Mesh, prob: _Problem, coarse: _Coarse, picked: np.ndarray, clearance: float,
    solver: optx.AbstractMinimiser, max_steps: int,
) -> _Ends:  # fmt: skip
    """The gradient search from the picked coarse poses, each cut back to its last
    iterate in free space (module docstring, step 3)."""
    m = prob.model
    dt = m.probes.dtype
    y0 = np.concatenate([mesh.local(coarse.eyes[picked]), coarse.directions[picked]], axis=1)
    v = prob.sign * coarse.values[np.isfinite(coarse.values)]
    span = max(float(np.median(v) - v.min()), 1e-12)  # robust: frames of sky are outliers
    worst = prob.sign * float(v.max())
    tr = _search(
        m, jnp.asarray(y0, dt), jnp.asarray(prob.lo, dt), jnp.asarray(prob.hi, dt),
        jnp.asarray(prob.spacing, dt), jnp.asarray(prob.sign / span, dt),
        jnp.asarray(worst, dt), prob.fov, prob.measure, solver, max_steps,
    )  # fmt: skip
    path = np.asarray(tr.path, np.float64)  # (S, steps + 1, 6), bounding-sphere frame
    steps = np.asarray(tr.steps)
    s, t = path.shape[:2]
    world = path[..., :3] * m.radius + np.asarray(m.center, np.float64)
    ok = in_free_space(mesh, world.reshape(-1, 3), prob.region, clearance).reshape(s, t)
    ok &= np.all(np.isfinite(path), axis=2)
    ok[:, 0] = True  # a probe
    last = np.array([np.flatnonzero(ok[i, : steps[i] + 1]).max() for i in range(s)])
    y = path[np.arange(s), last]
    d = y[:, 3:] / np.linalg.norm(y[:, 3:], axis=1, keepdims=True)
    e = world[np.arange(s), last]
    vals = np.asarray(
        pose_measures(m, jnp.asarray(e, dt), jnp.asarray(d, dt), prob.fov)[prob.measure]
    )
    return _Ends(
        e, d, vals.astype(np.float64), _minimise.status_names(tr.result), steps,
        world, steps - last,
    )  # fmt: skip


@dataclasses.dataclass(frozen=True)
class _Candidates:
    poses: list[Pose]
    values: Float[np.ndarray, " n"]
    errors: Float[np.ndarray, " n"]
    soft: Float[np.ndarray, " n"]
    exact: list[dict[str, float]]
    views: list[ExactView]
    win: int


def rescore_poses(
    mesh: Mesh, prob: _Problem, coarse: _Coarse, ends: _Ends, rescore: int, clearance: float,
    resolution: int | str,
) -> _Candidates:  # fmt: skip
    """The ``rescore`` best distinct ends and the best coarse pose, scored exactly;
    `_best_view.choose` picks one. `EmptyViewError` if none of them sees the mesh."""
    order = np.argsort(np.where(np.isfinite(ends.values), prob.sign * ends.values, np.inf))
    keep: list[int] = []
    for i in order:
        if len(keep) == rescore:
            break
        if all(
            np.linalg.norm(ends.eyes[i] - ends.eyes[j]) > 1e-3 * mesh.radius
            or ends.directions[i] @ ends.directions[j] < np.cos(np.radians(0.5))
            for j in keep
        ):
            keep.append(int(i))
    first = int(np.argsort(prob.sign * coarse.values, kind="stable")[0])
    eyes = np.concatenate([ends.eyes[keep], coarse.eyes[first : first + 1]])
    dirs = np.concatenate([ends.directions[keep], coarse.directions[first : first + 1]])
    soft = np.concatenate([ends.values[keep], coarse.values[first : first + 1]])
    poses = [Pose(e, d, fov=prob.fov) for e, d in zip(eyes, dirs, strict=True)]
    views = [exact_view(mesh, p, resolution=resolution, clearance=clearance) for p in poses]
    exact = [view_measures(mesh, v) for v in views]
    values = np.array([x[prob.measure] for x in exact])
    errors = np.array([x[f"{prob.measure}_error"] for x in exact])
    empty = np.array([x["visible_faces"] == 0 for x in exact])
    if empty.all():
        raise EmptyViewError(
            f"none of the {len(poses)} candidate poses in the region sees the mesh"
        )
    win = choose(values, errors, soft, MAXIMISE[prob.measure], empty)
    return _Candidates(poses, values, errors, soft, exact, views, win)


def check_region_search(
    measure: str, region, starts: int, rescore: int, max_steps: int, fov: float,
    coarse_eyes: int, coarse_directions: int,
) -> tuple[tuple[np.ndarray, np.ndarray], float]:  # fmt: skip
    """The region search's arguments checked before any work (`VPQError`/`CameraError`
    naming the argument): the region and the fov."""
    check_region_measure(measure)
    counts = {"starts": starts, "rescore": rescore, "max_steps": max_steps,
              "coarse_eyes": coarse_eyes, "coarse_directions": coarse_directions}  # fmt: skip
    for name, v in counts.items():
        check_int(name, v, 1)
    return check_region(region), check_fov(fov)


def region_best_view(
    mesh: Mesh,
    measure: str,
    region,
    *,
    clearance: float | None = None,
    fov: float = DEFAULT_FOV,
    model: FreeModel | None = None,
    starts: int = 8,
    rescore: int = 4,
    max_steps: int = 60,
    coarse_eyes: int = COARSE_EYES,
    coarse_directions: int = COARSE_DIRECTIONS,
    resolution: int | str = "auto",
    solver: optx.AbstractMinimiser | None = None,
    seed: int = 0,
    progress: bool | Callable | None = None,
):
    """`best_view` in ``region`` (module docstring); the `BestView` has ``.pose``."""
    t_start = time.perf_counter()
    region, fov = check_region_search(
        measure, region, starts, rescore, max_steps, fov, coarse_eyes, coarse_directions
    )
    c = clearance_of(mesh, clearance)
    report = reporter(progress)
    solver = _minimise.default_solver() if solver is None else solver
    timings: dict[str, float] = {}
    report("build", 0, 0)
    if model is None:
        model, timings["build"] = timed(FreeModel.build, mesh, region, clearance=c)
    prob = problem(mesh, model, region, measure, fov)
    report("starts", 0, 0)
    coarse, timings["starts"] = timed(coarse_sweep, prob, coarse_eyes, coarse_directions, seed)
    picked = pick_starts(coarse, prob.sign, starts, SEPARATION * prob.spacing * mesh.radius)
    if len(picked) == 0:
        raise EmptyViewError("no pose of the coarse sweep in the region sees the mesh")
    report("optimise", 0, 0)
    ends, timings["optimise"] = timed(optimise, mesh, prob, coarse, picked, c, solver, max_steps)
    report("rescore", 0, 0)
    cands, timings["rescore"] = timed(
        rescore_poses, mesh, prob, coarse, ends, rescore, c, resolution
    )  # fmt: skip
    pose = cands.poses[cands.win]
    rel = pose.eye - mesh.center
    dist = float(np.linalg.norm(rel))
    return BestView(
        eye=pose.eye, direction=rel / max(dist, 1e-300), distance=dist / mesh.radius,
        value=float(cands.soft[cands.win]), exact_value=float(cands.values[cands.win]),
        exact_error=float(cands.errors[cands.win]), exact=cands.exact[cands.win],
        measure=measure, maximise=MAXIMISE[measure],
        start_eyes=coarse.eyes[picked], start_values=coarse.values[picked],
        final_eyes=ends.eyes, final_values=ends.values, statuses=ends.statuses,
        iterations=ends.iterations, trace=ends.trace,
        candidate_eyes=np.stack([p.eye for p in cands.poses]), candidate_values=cands.values,
        candidate_errors=cands.errors, candidate_soft_values=cands.soft,
        coarse_eyes=coarse.eyes, coarse_values=coarse.values, view=cands.views[cands.win],
        seconds=time.perf_counter() - t_start, timings=timings, pose=pose,
    )  # fmt: skip
