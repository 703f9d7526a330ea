"""n-view selection inside a region: `select_views(mesh, n, region=(lo, hi))`, a set of
interior poses by the mixture KL (Sbert et al. 2005, Eq. 6), the image-based modelling
application for cameras inside a scene.

- **Candidates**: up to `CANDIDATE_EYES` probes of the free-space model (points of the
  region's free space, at the clearance) with each of `CANDIDATE_DIRECTIONS` Fibonacci
  directions, and their soft per-face solid angles (`FreeModel.grid_solid_angles`; fewer
  eyes when the candidates' distributions would pass `CANDIDATE_BYTES`).
- **Greedy, soft**: the first pose is the least-KL candidate; each next one the candidate
  whose mixture with the poses chosen, (sum_j p(.|v_j) + p(.|v)) / (k + 1), has the least KL
  to the true area distribution.
- **Exact**: each chosen pose is rendered by the exact pass (converged, with error
  estimates); a pose whose exact view sees nothing is passed over for the next best
  candidate. The exact mixture KL after each pose (`exact_kl_curve`, `mixture_error`) and
  each pose's own KL are reported.
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from .._errors import EmptyViewError, VPQError, check_int
from .._exact._clearance import clearance_of
from .._exact._sweep import view_measures
from .._exact._view import exact_view
from .._geometry._mesh import Mesh
from .._geometry._pose import DEFAULT_FOV, Pose, check_fov
from .._geometry._viewpoints import sphere_points
from .._measures._formulas import mixture_kl
from .._soft._free import FreeModel, check_region
from ._selection import MAX_N, Selection, mixture_error

CANDIDATE_EYES = 96
CANDIDATE_DIRECTIONS = 26
CANDIDATE_BYTES = 2**28  # of the candidates' per-face distributions


def candidates(
    mesh: Mesh, model: FreeModel, fov: float, seed: int
) -> tuple[np.ndarray, np.ndarray, Float[np.ndarray, "c faces"]]:
    """(eyes, directions, p): the candidate poses (world eyes, unit directions) and their
    soft distributions p(.|v) (rows summing to 1; zero rows for poses that see nothing)."""
    probes = np.asarray(model.probes, np.float64)
    per_eye = CANDIDATE_DIRECTIONS * mesh.num_faces * 4
    count = int(max(1, min(CANDIDATE_EYES, len(probes), CANDIDATE_BYTES // per_eye)))
    pick = np.random.default_rng(seed).permutation(len(probes))[:count]
    world = probes[pick] * model.radius + np.asarray(model.center, np.float64)
    dirs = sphere_points(CANDIDATE_DIRECTIONS)
    dt = model.probes.dtype
    a = np.asarray(
        model.grid_solid_angles(jnp.asarray(world, dt), jnp.asarray(dirs, dt), fov), np.float64
    ).reshape(count * len(dirs), -1)
    total = a.sum(axis=1, keepdims=True)
    p = a / np.where(total > 0, total, 1.0)
    return np.repeat(world, len(dirs), 0), np.tile(dirs, (count, 1)), p


def mixture_kls(
    chosen: Float[np.ndarray, " faces"], k: int, p: Float[np.ndarray, "c faces"], q: np.ndarray
) -> Float[np.ndarray, " c"]:
    """KL to ``q`` of the mixture of the ``k`` distributions summed in ``chosen`` with each
    candidate's (a candidate that sees nothing: +inf)."""
    mix = (chosen[None] + p) / (k + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(mix > 0, mix * np.log(mix / np.where(q > 0, q, 1.0)), 0.0)
    out = terms.sum(axis=1)
    return np.where(p.sum(axis=1) > 0, out, np.inf)


def region_select_views(
    mesh: Mesh, n: int, region, *, clearance: float | None = None, fov: float = DEFAULT_FOV,
    model: FreeModel | None = None, resolution: int | str = "auto", errors: bool = True,
    seed: int = 0,
) -> Selection:  # fmt: skip
    """`select_views` of ``n`` poses in ``region`` (module docstring)."""
    t_start = time.perf_counter()
    if check_int("n", n, 1) > MAX_N:
        raise VPQError(f"n must be at most {MAX_N} poses, got {n}")
    region, fov = check_region(region), check_fov(fov)
    c = clearance_of(mesh, clearance)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if model is None:
        model = FreeModel.build(mesh, region, clearance=c)
    timings["build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    eyes, dirs, p = candidates(mesh, model, fov, seed)
    q = np.asarray(mesh.area_fractions, np.float64)
    chosen, picked, soft_curve, views = np.zeros_like(q), [], [], []
    for k in range(n):
        kls = mixture_kls(chosen, k, p, q)
        kls[picked] = np.inf
        for i in np.argsort(kls, kind="stable"):
            if not np.isfinite(kls[i]):
                raise EmptyViewError(f"no candidate pose left in the region sees the mesh "
                                     f"({k} chosen)")  # fmt: skip
            view = exact_view(mesh, Pose(eyes[i], dirs[i], fov=fov), resolution=resolution,
                              clearance=c)  # fmt: skip
            if view.solid_angles.sum() > 0:
                break
            kls[i] = np.inf
        picked.append(int(i))
        views.append(view)
        soft_curve.append(float(kls[i]))
        chosen += p[i]
    timings["greedy"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    sa = np.stack([v.solid_angles for v in views])
    curve = np.array([float(mixture_kl(sa[: k + 1], q)) for k in range(n)])
    curve_err = np.array(
        [mixture_error(mesh, views[: k + 1], curve[k]) if errors else np.nan for k in range(n)]
    )
    own = [view_measures(mesh, v, errors=errors) for v in views]
    timings["exact"] = time.perf_counter() - t0
    poses = [Pose(eyes[i], dirs[i], fov=fov) for i in picked]
    e = np.stack([x.eye for x in poses])
    rel = e - mesh.center
    soft = np.array(soft_curve)
    return Selection(
        eyes=e, directions=rel / np.linalg.norm(rel, axis=1, keepdims=True), kl_curve=soft,
        exact_kl_curve=curve, exact_kl_curve_errors=curve_err, greedy_eyes=e.copy(),
        exact_kl=float(curve[-1]), exact_kl_error=float(curve_err[-1]),
        exact_values=np.array([x["kl"] for x in own]),
        exact_errors=np.array([x.get("kl_error", np.nan) for x in own]),
        increases=[int(k) for k in np.flatnonzero(np.diff(soft) > 0) + 1], stop="n",
        joint=None, seconds=time.perf_counter() - t_start, timings=timings, poses=poses,
    )  # fmt: skip
