"""Camera paths of free-space poses: `smooth_path(mesh, poses)` for a recorded walkthrough
and `camera_path(mesh, region=..., keyframes=...)` between keyframes (`vq.Pose`).

Eyes and viewing directions are optimised together. The solver's variables are z with
y = P z (`_objective.preconditioner`), y (T, 6) = each frame's eye (bounding-sphere
frame) and direction (unnormalised; a small `_minimise.radial_penalty` keeps it near unit
length); fixed frames (keyframes) keep their poses. The objective is the weighted sum of
dimensionless terms (`FreePathWeights`):

- ``quality``: the mean soft measure per frame (`FreeModel`; signed, so minimised) over the
  spread of the start path's values (90th less 10th percentile);
- ``smooth``: the bending energy of the eyes (`_terms.smoothness`, T^4 mean |D2 u|^2 /
  (2 pi)^4: 1 for a great circle of the bounding sphere travelled once);
- ``turn``: the same of the unit directions (1 for a direction turning once around);
- ``speed``: the variance of the eyes' step lengths over their squared mean;
- ``returns``: `_terms.returns` of the eyes (no quick returns): reach twice the start
  path's median step, for frames at least an eighth of the path apart;
- ``anchor``: the mean squared distance from the start path, in its median steps;
- ``clearance``: mean ((m - s(u)) / m)_+^2, s the signed distance field of the path's box
  (`_distance_field`), m the clearance plus the field's interpolation margin.

The rules are checked exactly, before and after:
- a frame of the input whose eye is inside a solid or nearer than the clearance to a
  surface (a jittered frame in a wall) is moved to the nearest free point (`repair`) and
  counted (``repaired``);
- after the optimisation every eye is checked (`free_space`) and every segment between
  consecutive frames cast (`segments_blocked`); a frame that breaks a rule, or ends a
  segment through geometry, is moved back towards the (repaired) start by bisection
  (`pull_back`) and counted (``pulled_back``). What still breaks a rule after that (a
  segment of the start path itself through geometry) is reported, never hidden.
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
from jaxtyping import Array, Bool, Float

from .._errors import CameraError, VPQError, check_int
from .._exact._clearance import clearance_of
from .._exact._sweep import view_measures
from .._exact._view import exact_view, free_space, segments_blocked
from .._geometry._mesh import Mesh
from .._geometry._pose import DEFAULT_FOV, Pose, as_poses
from .._measures._registry import MAXIMISE, SOLID_ANGLE_MEASURES
from .._progress import reporter
from .._search import _minimise
from .._search._stages import timed
from .._soft._distance_field import DistanceField
from .._soft._free import FreeModel, check_region, pose_measures
from . import _objective as po, _terms as pt

PAD_STEPS = 4.0  # the path's box: its eyes' box padded by this many median steps ...
PAD_RADII = 0.02  # ... and at least this many bounding radii
PATH_PROBES = 1536  # of a path's own model (its box is smaller than a region's)
BISECTIONS = 12  # of `pull_back`
SHAPE_STEPS = 3000  # of the first stage, on the terms without the model
SHAPE_MASK = (1.0, 0.0, 1.0, 1.0, 1.0, 1.0)  # the first stage's terms (`shape_terms`)
PULL_ROUNDS = 8
REPAIR_TRIES = 512  # candidate points per frame of `repair`


@dataclasses.dataclass(frozen=True)
class FreePathWeights:
    """Weights of the free-space path objective's terms (module docstring)."""

    quality: float = 1.0
    smooth: float = 0.2
    turn: float = 0.01
    speed: float = 0.2
    returns: float = 0.5
    anchor: float = 0.02
    clearance: float = 200.0

    def __post_init__(self):
        pt.check_weights(self, VPQError)

    def array(self) -> np.ndarray:
        return pt.weight_array(self)


FREE_TERMS = tuple(f.name for f in dataclasses.fields(FreePathWeights))


def bending(x: Float[np.ndarray, "T 3"], closed: bool) -> float:
    """The bending energy of the acceptance figures: the sum over frames of
    |x[t+1] - 2 x[t] + x[t-1]|^2 (around the loop when ``closed``), in x's units."""
    terms = len(x) if closed else len(x) - 2  # second differences
    return pt.mean_squared_second_difference(x, closed) * terms


def unit(d: Float[np.ndarray, "T 3"]) -> Float[np.ndarray, "T 3"]:
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclasses.dataclass(frozen=True, eq=False)
class FreePath:
    """Result of `smooth_path` and `camera_path` for free-space poses.

    Attributes:
        eyes, directions: (T, 3) every frame's eye and unit viewing direction.
        fov: the frames' field of view, degrees; closed: whether the path loops.
        measure: the quality measure of the objective; soft: (T,) its soft value per frame.
        exact: per-frame exact measures (`view_measures`: converged values and their error
            estimates), each (T,), or None; initial_exact: the same of the start path.
        initial_eyes, initial_directions: the path the optimisation started from (the
            input after `repair`).
        input_eyes: the input's eyes, before the repair.
        repaired: (T,) frames of the input moved into free space before the optimisation.
        pulled_back: (T,) frames moved back towards the start after it (exact checks).
        fixed: (T,) frames held fixed (keyframes).
        gaps: (T,) exact distance of every eye to the nearest surface; clearance: the rule.
        blocked: (T - 1,) or (T,) segments between frames that pass through geometry
            (exact; all False for a valid path).
        terms, initial_terms: the objective's terms (unweighted) after and before.
        weights, status, iterations, seconds, timings: as `CameraPath`'s.
    """

    eyes: Float[np.ndarray, "T 3"]
    directions: Float[np.ndarray, "T 3"]
    fov: float
    closed: bool
    measure: str
    soft: Float[np.ndarray, " T"]
    exact: dict[str, np.ndarray] | None
    initial_eyes: Float[np.ndarray, "T 3"]
    initial_directions: Float[np.ndarray, "T 3"]
    initial_exact: dict[str, np.ndarray] | None
    input_eyes: Float[np.ndarray, "T 3"]
    repaired: Bool[np.ndarray, " T"]
    pulled_back: Bool[np.ndarray, " T"]
    fixed: Bool[np.ndarray, " T"]
    gaps: Float[np.ndarray, " T"]
    clearance: float
    blocked: Bool[np.ndarray, " segments"]
    terms: dict[str, float]
    initial_terms: dict[str, float]
    weights: FreePathWeights
    status: str
    iterations: int
    seconds: float
    timings: dict[str, float]

    @property
    def frames(self) -> int:
        return len(self.eyes)

    @property
    def poses(self) -> list[Pose]:
        return [Pose(e, d, fov=self.fov) for e, d in zip(self.eyes, self.directions, strict=True)]

    @property
    def array(self) -> Float[np.ndarray, "T 6"]:
        """The path as (T, 6) rows of eye and direction."""
        return np.hstack([self.eyes, self.directions])

    def to_dict(self) -> dict:
        """JSON-ready record."""

        def lists(d):
            return None if d is None else {k: np.asarray(v).tolist() for k, v in d.items()}

        return {
            "frames": self.frames, "closed": self.closed, "measure": self.measure,
            "fov": self.fov, "eyes": self.eyes.tolist(), "directions": self.directions.tolist(),
            "soft": self.soft.tolist(), "exact": lists(self.exact),
            "initial_eyes": self.initial_eyes.tolist(),
            "initial_directions": self.initial_directions.tolist(),
            "initial_exact": lists(self.initial_exact), "input_eyes": self.input_eyes.tolist(),
            "repaired": int(self.repaired.sum()), "pulled_back": int(self.pulled_back.sum()),
            "fixed": self.fixed.tolist(), "gaps": self.gaps.tolist(),
            "clearance": self.clearance, "blocked_segments": int(self.blocked.sum()),
            "bending_eyes": bending(self.eyes, self.closed),
            "bending_directions": bending(self.directions, self.closed),
            "terms": self.terms, "initial_terms": self.initial_terms,
            "weights": dataclasses.asdict(self.weights), "status": self.status,
            "iterations": self.iterations, "seconds": self.seconds, "timings": self.timings,
        }  # fmt: skip


def free_weights(weights) -> FreePathWeights:
    if weights is None:
        return FreePathWeights()
    if isinstance(weights, FreePathWeights):
        return weights
    if isinstance(weights, dict):
        unknown = set(weights) - set(FREE_TERMS)
        if unknown:
            raise VPQError(
                f"unknown weights {sorted(unknown)}: a free-space path has {', '.join(FREE_TERMS)}"
            )
        return FreePathWeights(**weights)
    raise VPQError(f"weights must be a FreePathWeights or a dict, got {type(weights).__name__}")


def check_measure(measure: str | None) -> str:
    m = "entropy" if measure is None else measure
    if m not in SOLID_ANGLE_MEASURES:
        raise VPQError(
            f"measure {m!r} is not defined for free-space poses: use one of "
            f"{', '.join(SOLID_ANGLE_MEASURES)}"
        )
    return m


def is_valid(mesh: Mesh, eyes: Float[np.ndarray, "n 3"], clearance: float) -> np.ndarray:
    """(n,) whether each eye is outside every solid and at least ``clearance`` from
    every surface (exact)."""
    return free_space(mesh, np.asarray(eyes, np.float64).reshape(-1, 3)).clear(clearance)


def repair(
    mesh: Mesh, eyes: Float[np.ndarray, "T 3"], clearance: float, seed: int = 0,
    closed: bool = False,
) -> tuple[Float[np.ndarray, "T 3"], Bool[np.ndarray, " T"]]:  # fmt: skip
    """The eyes with every invalid one moved to the nearest valid point found among
    `REPAIR_TRIES` seeded points in a ball around it (radius doubling from twice the
    clearance until one is valid, up to the bounding radius), preferring one from which
    the segments to the neighbouring frames pass through nothing (a frame inside a wall
    goes back to the side its neighbours are on); which ones moved. `CameraError` if a
    frame has no free point within the bounding radius."""
    out = np.asarray(eyes, np.float64).copy()
    bad = ~is_valid(mesh, out, clearance)
    rng = np.random.default_rng(seed)
    t = len(out)
    for i in np.flatnonzero(bad):
        near = [j % t for j in (i - 1, i + 1) if closed or 0 <= j < t]
        r, fallback = 2.0 * clearance, None
        while True:
            d = rng.standard_normal((REPAIR_TRIES, 3))
            d *= (r * rng.uniform(0, 1, (REPAIR_TRIES, 1)) ** (1 / 3)) / np.linalg.norm(
                d, axis=1, keepdims=True
            )
            cand = out[i] + d
            ok = is_valid(mesh, cand, 1.5 * clearance)  # a little beyond: room to move
            if ok.any():
                dist = np.linalg.norm(d[ok], axis=1)
                fallback = cand[ok][np.argmin(dist)] if fallback is None else fallback
                found = _reachable(mesh, cand[ok], dist, out[near])
                if found is not None:
                    out[i] = found
                    break
            if r > mesh.radius:
                if fallback is None:
                    raise CameraError(
                        f"frame {i}: no free space within the bounding radius of its eye "
                        f"{np.round(eyes[i], 4).tolist()}"
                    )
                out[i] = fallback  # free, though not in sight of its neighbours
                break
            r *= 2.0
    return out, bad


def _reachable(
    mesh: Mesh, cand: np.ndarray, dist: np.ndarray, neighbours: np.ndarray
) -> np.ndarray | None:
    """The nearest of the candidate points whose segments to every neighbour pass through
    no geometry, or None."""
    order = np.argsort(dist)[:64]
    clear = np.ones(len(order), bool)
    for n in neighbours:
        clear &= ~segments_blocked(mesh, cand[order], np.broadcast_to(n, (len(order), 3)))
    return cand[order[int(np.argmax(clear))]] if clear.any() else None


class FreePathProblem(eqx.Module):
    """Everything the free path's objective needs besides z."""

    y_fixed: Float[Array, "T 6"]  # the start path (fixed frames keep it)
    fixed: Array  # (T,) bool
    precond: Float[Array, "T T"]
    u0: Float[Array, "T 3"]  # start eyes, bounding-sphere frame (the anchor)
    step: Float[Array, ""]  # start path's median step (bounding radii)
    spread: Float[Array, ""]
    reach: Float[Array, ""]
    margin: Float[Array, ""]  # clearance + the field's margin (bounding radii)
    weights: Float[Array, " terms"]
    gap: Array
    fov: Float[Array, ""]
    sign: float = eqx.field(static=True)
    measure: str = eqx.field(static=True)
    closed: bool = eqx.field(static=True)


def frame_params(z: Array, prob: FreePathProblem) -> Float[Array, "T 6"]:
    y = prob.precond @ z
    return jnp.where(prob.fixed[:, None], prob.y_fixed, y)


def quality(model: FreeModel, y: Float[Array, "T 6"], prob: FreePathProblem) -> Array:
    """(T,) soft measure per frame. Each frame's value is rematerialised in the gradient
    (`jax.checkpoint`): its intermediates are per piece, and keeping them for every frame
    held 2.6 GB on the town's 80-frame walkthrough."""

    @jax.checkpoint
    def one(e, d):
        return model.measures(e, d, prob.fov)[prob.measure]

    return jax.vmap(one)(model.center + model.radius * y[:, :3], y[:, 3:])


def shape_terms(field: DistanceField, y: Float[Array, "T 6"], prob: FreePathProblem) -> Array:
    """The terms that do not need the model: smooth, turn, speed, returns, anchor and
    clearance."""
    u = y[:, :3]
    w = y[:, 3:] / pt.norm(y[:, 3:])[:, None]
    s = jax.vmap(field)(u)
    return jnp.stack([
        pt.smoothness(u, prob.closed),
        pt.smoothness(w, prob.closed),
        pt.speed_variation(u, prob.closed),
        pt.returns(u, prob.closed, prob.gap, prob.reach),
        pt.anchor(u, prob.u0, prob.step),
        jnp.mean(jnp.square(jnp.maximum(prob.margin - s, 0.0) / prob.margin)),
    ])  # fmt: skip


def free_terms(
    model: FreeModel, field: DistanceField, z: Array, prob: FreePathProblem
) -> Float[Array, " terms"]:
    """Every term (`FREE_TERMS` order) at solver variables ``z``."""
    y = frame_params(z, prob)
    q = quality(model, y, prob)
    worst = jnp.max(jnp.where(jnp.isfinite(q), q, -jnp.inf))
    q = jnp.where(jnp.isfinite(q), q, worst)  # a frame of sky has KL +inf
    first = prob.sign * jnp.mean(q) / prob.spread
    return jnp.concatenate([first[None], shape_terms(field, y, prob)])


def _radial(z: Array, prob: FreePathProblem) -> Array:
    return jax.vmap(_minimise.radial_penalty)(frame_params(z, prob)[:, 3:]).mean()


def _objective(z: Array, args) -> Array:
    model, field, prob = args
    return jnp.dot(prob.weights, free_terms(model, field, z, prob)) + _radial(z, prob)


def _shape_objective(z: Array, args) -> Array:
    field, prob = args
    shape = shape_terms(field, frame_params(z, prob), prob)
    w = prob.weights[1:] * jnp.asarray(SHAPE_MASK)  # not the turn: directions need quality
    return jnp.dot(w, shape) + _radial(z, prob)


@eqx.filter_jit
def _optimise(model, field, z0, prob, solver, max_steps: int):
    """The two stages: the shape alone (`SHAPE_STEPS` cheap steps: no model), then every
    term from there."""
    shape = optx.minimise(
        _shape_objective, solver, z0, (field, prob), max_steps=SHAPE_STEPS, throw=False
    )
    sol = optx.minimise(
        _objective, solver, shape.value, (model, field, prob), max_steps=max_steps, throw=False
    )
    y = frame_params(sol.value, prob)
    steps = shape.stats["num_steps"] + sol.stats["num_steps"]
    return y, sol.result, steps, free_terms(model, field, sol.value, prob), quality(model, y, prob)


@eqx.filter_jit
def _evaluate(model, field, z, prob):
    return free_terms(model, field, z, prob), quality(model, frame_params(z, prob), prob)


def path_box(
    mesh: Mesh, eyes: Float[np.ndarray, "T 3"], step: float
) -> tuple[np.ndarray, np.ndarray]:
    """The box of the eyes, padded (`PAD_STEPS`, `PAD_RADII`), mesh units."""
    pad = max(PAD_STEPS * step, PAD_RADII * mesh.radius)
    return eyes.min(axis=0) - pad, eyes.max(axis=0) + pad


def median_step(eyes: Float[np.ndarray, "T 3"], closed: bool) -> float:
    d = np.diff(np.vstack([eyes, eyes[:1]]) if closed else eyes, axis=0)
    return float(np.median(np.linalg.norm(d, axis=1)))


@dataclasses.dataclass(frozen=True)
class FreeStart:
    """The start of an optimisation: eyes and unit directions (mesh units, valid), the
    input's eyes, which frames were repaired and which are fixed."""

    eyes: Float[np.ndarray, "T 3"]
    directions: Float[np.ndarray, "T 3"]
    input_eyes: Float[np.ndarray, "T 3"]
    repaired: Bool[np.ndarray, " T"]
    fixed: Bool[np.ndarray, " T"]
    closed: bool
    fov: float


def free_problem(
    mesh: Mesh, model: FreeModel, field: DistanceField, start: FreeStart, measure: str,
    weights: FreePathWeights, clearance: float, dtype,
) -> tuple[FreePathProblem, Float[np.ndarray, "T 6"]]:  # fmt: skip
    """The problem of a start path (scales from the start, the preconditioner for the
    smoothness against the per-frame terms' curvature) and the start's z."""
    t = len(start.eyes)
    u0 = mesh.local(start.eyes)
    step = max(median_step(u0, start.closed), 1e-9)
    n = pt.intervals(t, start.closed)
    stiff = 2.0 * max(weights.smooth, weights.turn) * n**4 / pt.TWO_PI_4
    per_frame = (2.0 * weights.anchor + weights.quality) / step**2
    precond, unprecond = po.preconditioner(t, start.closed, stiff / max(per_frame, 1e-9))
    y0 = np.hstack([u0, start.directions])
    q0 = np.asarray(
        pose_measures(model, jnp.asarray(start.eyes, dtype), jnp.asarray(start.directions, dtype),
                      start.fov)[measure]
    )  # fmt: skip
    q0 = q0[np.isfinite(q0)]
    spread = float(np.percentile(q0, 90) - np.percentile(q0, 10)) if len(q0) else 1.0
    spread = max(spread, 1e-3 * abs(float(np.median(q0))) if len(q0) else 1.0, 1e-6)

    def arr(x):
        return jnp.asarray(x, dtype)

    return FreePathProblem(
        y_fixed=arr(y0), fixed=jnp.asarray(start.fixed), precond=arr(precond), u0=arr(u0),
        step=arr(step), spread=arr(spread), reach=arr(2.0 * step),
        margin=arr(clearance / mesh.radius + field.margin), weights=arr(weights.array()),
        gap=jnp.asarray(max(2, t // 8)), fov=arr(start.fov),
        sign=-1.0 if MAXIMISE[measure] else 1.0, measure=measure, closed=start.closed,
    ), unprecond @ y0  # fmt: skip


def _segments(eyes: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices (a, b) of every segment of the path."""
    t = len(eyes)
    a = np.arange(t if closed else t - 1)
    return a, (a + 1) % t


def blocked_segments(mesh: Mesh, eyes: np.ndarray, closed: bool) -> np.ndarray:
    a, b = _segments(eyes, closed)
    return segments_blocked(mesh, eyes[a], eyes[b])


def _bad_frames(mesh: Mesh, eyes: np.ndarray, clearance: float, closed: bool) -> np.ndarray:
    bad = ~is_valid(mesh, eyes, clearance)
    a, b = _segments(eyes, closed)
    hit = blocked_segments(mesh, eyes, closed)
    bad[a[hit]] = True
    bad[b[hit]] = True
    return bad


def pull_back(
    mesh: Mesh, eyes: np.ndarray, dirs: np.ndarray, start: FreeStart, clearance: float
) -> tuple[np.ndarray, np.ndarray, Bool[np.ndarray, " T"]]:
    """Frames that break a rule (an eye not in free space, or an end of a segment through
    geometry) moved back along the straight line to their start (valid) by bisection, for
    up to `PULL_ROUNDS` rounds; the eyes, directions and which frames moved."""
    eyes, dirs = eyes.copy(), dirs.copy()
    moved = np.zeros(len(eyes), bool)
    for _ in range(PULL_ROUNDS):
        bad = _bad_frames(mesh, eyes, clearance, start.closed) & ~start.fixed
        bad &= np.any(eyes != start.eyes, axis=1)  # at its start: nothing to pull back
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        lo, hi = np.zeros(len(idx)), np.ones(len(idx))
        e0, e1 = start.eyes[idx], eyes[idx]
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            trial = eyes.copy()
            trial[idx] = e0 + mid[:, None] * (e1 - e0)
            ok = ~_bad_frames(mesh, trial, clearance, start.closed)[idx]
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        eyes[idx] = e0 + lo[:, None] * (e1 - e0)
        dirs[idx] = unit(start.directions[idx] + lo[:, None] * (dirs[idx] - start.directions[idx]))
        moved[idx] = True
    return eyes, dirs, moved


def exact_poses(
    mesh: Mesh, eyes: np.ndarray, dirs: np.ndarray, fov: float, clearance: float,
    resolution: int | str,
) -> dict[str, np.ndarray]:  # fmt: skip
    """`view_measures` of every frame (each (T,))."""
    rows = [
        view_measures(mesh, exact_view(mesh, Pose(e, d, fov=fov), resolution=resolution,
                                       clearance=clearance))
        for e, d in zip(eyes, dirs, strict=True)
    ]  # fmt: skip
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


@dataclasses.dataclass(frozen=True)
class FreeSettings:
    measure: str
    weights: FreePathWeights
    clearance: float
    solver: optx.AbstractMinimiser
    max_steps: int
    exact: bool
    exact_initial: bool
    resolution: int | str


def free_settings(
    mesh: Mesh, measure, weights, clearance, solver, max_steps, exact, exact_initial,
    resolution, default_weights: FreePathWeights | None = None,
) -> FreeSettings:  # fmt: skip
    check_int("max_steps", max_steps, 0)
    w = free_weights(weights) if weights is not None or default_weights is None else default_weights
    solver = _minimise.default_solver(rtol=1e-4, atol=1e-7) if solver is None else solver
    return FreeSettings(check_measure(measure), w, clearance_of(mesh, clearance), solver,
                        int(max_steps), bool(exact), bool(exact_initial), resolution)  # fmt: skip


def optimise_free(
    mesh: Mesh, start: FreeStart, s: FreeSettings, model: FreeModel | None, region,
    report: Callable, t_start: float, timings: dict[str, float],
) -> FreePath:  # fmt: skip
    """Build what is missing (model and distance field over the path's box or the
    region), optimise from ``start``, check and pull back, score exactly."""
    step = median_step(start.eyes, start.closed)
    lo, hi = path_box(mesh, start.eyes, step) if region is None else region
    if model is None:
        report("build", 0, 0)
        model, timings["build"] = timed(
            FreeModel.build, mesh, (lo, hi), PATH_PROBES, clearance=s.clearance
        )
    field, timings["field"] = timed(DistanceField.build, mesh, lo, hi)
    dt = model.probes.dtype
    prob, z0 = free_problem(mesh, model, field, start, s.measure, s.weights, s.clearance, dt)
    z0 = jnp.asarray(z0, dt)
    init_terms, _ = _evaluate(model, field, z0, prob)
    report("optimise", 0, 0)
    t0 = time.perf_counter()
    y, result, steps, _, _ = _optimise(model, field, z0, prob, s.solver, s.max_steps)
    y = np.asarray(y, np.float64)
    eyes = y[:, :3] * model.radius + np.asarray(model.center, np.float64)
    eyes[start.fixed] = start.eyes[start.fixed]
    dirs = unit(y[:, 3:])
    timings["optimise"] = time.perf_counter() - t0
    report("check", 0, 0)
    (eyes, dirs, pulled), timings["check"] = timed(pull_back, mesh, eyes, dirs, start, s.clearance)
    z = np.linalg.solve(np.asarray(prob.precond, np.float64), np.hstack([mesh.local(eyes), dirs]))
    terms, soft = _evaluate(model, field, jnp.asarray(z, dt), prob)
    gaps = free_space(mesh, eyes).distance
    blocked = blocked_segments(mesh, eyes, start.closed)
    report("exact", 0, 0)
    t0 = time.perf_counter()
    exact = exact_poses(mesh, eyes, dirs, start.fov, s.clearance, s.resolution) if s.exact else None
    init = (exact_poses(mesh, start.eyes, start.directions, start.fov, s.clearance, s.resolution)
            if s.exact_initial else None)  # fmt: skip
    timings["exact"] = time.perf_counter() - t0
    return FreePath(
        eyes=eyes, directions=dirs, fov=start.fov, closed=start.closed, measure=s.measure,
        soft=np.asarray(soft, np.float64), exact=exact, initial_eyes=start.eyes,
        initial_directions=start.directions, initial_exact=init, input_eyes=start.input_eyes,
        repaired=start.repaired, pulled_back=pulled, fixed=start.fixed, gaps=gaps,
        clearance=s.clearance, blocked=blocked,
        terms=dict(zip(FREE_TERMS, np.asarray(terms, float).tolist(), strict=True)),
        initial_terms=dict(zip(FREE_TERMS, np.asarray(init_terms, float).tolist(), strict=True)),
        weights=s.weights, status=_minimise.status_names(result)[0], iterations=int(steps),
        seconds=time.perf_counter() - t_start, timings=timings,
    )  # fmt: skip


def _one_fov(poses: list[Pose]) -> float:
    fovs = {p.fov for p in poses}
    if len(fovs) > 1:
        raise CameraError(f"the poses of a path share one fov, got {sorted(fovs)}")
    return fovs.pop()


def smooth_free_path(
    mesh: Mesh, poses, *, closed: bool = False, measure: str | None = None,
    clearance: float | None = None, weights=None, model: FreeModel | None = None,
    solver: optx.AbstractMinimiser | None = None, max_steps: int = 200, exact: bool = True,
    exact_initial: bool = False, resolution: int | str = "auto", fov: float = DEFAULT_FOV,
    progress=None,
) -> FreePath:  # fmt: skip
    """`smooth_path` of free-space poses (module docstring)."""
    t_start = time.perf_counter()
    s = free_settings(mesh, measure, weights, clearance, solver, max_steps, exact,
                      exact_initial, resolution)  # fmt: skip
    ps = as_poses(poses, fov=fov)
    if len(ps) < 3:
        raise VPQError(f"a path needs at least 3 frames, got {len(ps)}")
    eyes = np.stack([p.eye for p in ps])
    dirs = np.stack([p.direction for p in ps])
    timings: dict[str, float] = {}
    (start_eyes, repaired), timings["repair"] = timed(
        repair, mesh, eyes, s.clearance, closed=bool(closed)
    )
    none = np.zeros(len(ps), bool)
    start = FreeStart(start_eyes, dirs, eyes, repaired, none, bool(closed), _one_fov(ps))
    return optimise_free(mesh, start, s, model, None, reporter(progress), t_start, timings)


def route_start(
    mesh: Mesh, field: DistanceField, keys: list[Pose], frames: int, closed: bool,
    clearance: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The start of a keyframed path: the shortest routes through free space between
    consecutive keyframes (`DistanceField.route`; around to the first when ``closed``),
    resampled to ``frames`` frames evenly by length, each keyframe on a frame (fixed),
    the other frames looking ahead. `CameraError` if free space does not connect two
    keyframes. (eyes, directions, fixed)"""
    u = [mesh.local(k.eye) for k in keys]
    order = list(range(len(keys))) + ([0] if closed else [])
    need = clearance / mesh.radius + field.margin
    legs = [field.route(u[a], u[b], need) for a, b in zip(order[:-1], order[1:], strict=True)]
    lengths = np.array([np.linalg.norm(np.diff(g, axis=0), axis=1).sum() for g in legs])
    total = lengths.sum()
    slots = frames if closed else frames - 1
    at = np.round(np.concatenate([[0], np.cumsum(lengths)]) / total * slots).astype(int)
    if len(np.unique(at)) < len(at):
        raise VPQError(f"{frames} frames are too few for {len(keys)} keyframes")
    eyes = np.empty((frames, 3))
    for g, a, b in zip(legs, at[:-1], at[1:], strict=True):
        s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(g, axis=0), axis=1))])
        ts = np.linspace(0, s[-1], b - a + 1)
        pts = np.column_stack([np.interp(ts, s, g[:, i]) for i in range(3)])
        eyes[a : min(b, frames)] = pts[: min(b, frames) - a]
    if not closed:
        eyes[-1] = u[-1]
    world = eyes * mesh.radius + mesh.center
    ahead = np.roll(world, -1, 0) - world
    if not closed:
        ahead[-1] = world[-1] - world[-2]
    dirs = unit(ahead + 1e-12)
    fixed = np.zeros(frames, bool)
    fixed[at[: len(keys)] % frames] = True
    for k, a in zip(keys, at[: len(keys)], strict=True):
        world[a % frames], dirs[a % frames] = k.eye, k.direction
    return world, dirs, fixed


def free_camera_path(
    mesh: Mesh, region, keyframes, *, frames: int = 60, closed: bool = False,
    measure: str | None = None, clearance: float | None = None, weights=None,
    model: FreeModel | None = None, solver: optx.AbstractMinimiser | None = None,
    max_steps: int = 200, exact: bool = True, resolution: int | str = "auto",
    fov: float = DEFAULT_FOV, progress=None,
) -> FreePath:  # fmt: skip
    """`camera_path` in ``region`` through ``keyframes`` (poses, fixed): module docstring.
    `CameraError` for a keyframe outside free space or the region, or two keyframes that
    free space in the region does not connect."""
    t_start = time.perf_counter()
    region = check_region(region)
    s = free_settings(mesh, measure, weights, clearance, solver, max_steps, exact, False,
                      resolution, FreePathWeights(anchor=0.0))  # fmt: skip
    check_int("frames", frames, 3)
    if keyframes is None:
        raise VPQError("a camera path in a region needs keyframes (two poses at least)")
    keys = as_poses(keyframes, fov=fov)
    if len(keys) < 2:
        raise VPQError(f"a camera path in a region needs two keyframes at least, got {len(keys)}")
    k_eyes = np.stack([k.eye for k in keys])
    out = np.flatnonzero(np.any((k_eyes < region[0]) | (k_eyes > region[1]), axis=1))
    if len(out):
        raise CameraError(f"keyframe {out[0]} at {k_eyes[out[0]].tolist()} is outside the region")
    bad = np.flatnonzero(~is_valid(mesh, k_eyes, s.clearance))
    if len(bad):
        raise CameraError(
            f"keyframe {bad[0]} at {k_eyes[bad[0]].tolist()} is not in free space (inside a "
            f"solid or nearer than the clearance {s.clearance:.4g})"
        )
    timings: dict[str, float] = {}
    field, timings["route"] = timed(DistanceField.build, mesh, *region)
    eyes, dirs, fixed = route_start(mesh, field, keys, frames, bool(closed), s.clearance)
    eyes, repaired = repair(mesh, eyes, s.clearance, closed=bool(closed))
    start = FreeStart(eyes, dirs, eyes, repaired & ~fixed, fixed, bool(closed), _one_fov(keys))
    return optimise_free(mesh, start, s, model, region, reporter(progress), t_start, timings)
