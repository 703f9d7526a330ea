"""The sweeps of `verify` for free-space poses: the free-space soft model (`FreeModel`) and
the exact pass (converged by default) over poses inside a scene, for the measures a pose
has (`SOLID_ANGLE_MEASURES`); `_verify` compares them as it does the object model's.
The poses are given, or drawn at random in a region: eyes uniform, kept where they are in
free space at the clearance, directions uniform on the sphere (seeded), fov 60."""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from .._errors import VPQError, check_int
from .._exact._clearance import clearance_of
from .._exact._sweep import view_measures
from .._exact._view import exact_view, free_space
from .._geometry._mesh import Mesh
from .._geometry._pose import DEFAULT_FOV, Pose, as_poses
from .._measures._registry import SOLID_ANGLE_MEASURES
from .._soft._free import FreeModel, check_region, pose_measures


def random_poses(
    mesh: Mesh, region, n: int, clearance: float, seed: int = 0, fov: float = DEFAULT_FOV
) -> list[Pose]:
    """``n`` random valid poses in ``region`` (the module docstring's distribution)."""
    lo, hi = check_region(region)
    rng = np.random.default_rng(seed)
    out: list[Pose] = []
    for _ in range(1000):
        eyes = rng.uniform(lo, hi, size=(max(64, 2 * n), 3))
        for e in eyes[free_space(mesh, eyes).clear(clearance)]:
            out.append(Pose(e, rng.standard_normal(3), fov=fov))
        if len(out) >= n:
            return out[:n]
    raise VPQError(f"the region holds too little free space for {n} random poses")


def _soft(model: FreeModel, poses: list[Pose]) -> dict[str, np.ndarray]:
    dt = model.probes.dtype
    e = jnp.asarray(np.stack([p.eye for p in poses]), dt)
    d = jnp.asarray(np.stack([p.direction for p in poses]), dt)
    fov = jnp.asarray([p.fov for p in poses], dt)
    out = pose_measures(model, e, d, fov)
    return {k: np.asarray(out[k], np.float64) for k in SOLID_ANGLE_MEASURES}


def pose_sweeps(
    mesh: Mesh, poses=None, *, region=None, views: int = 200, model: FreeModel | None = None,
    clearance: float | None = None, resolution: int | str = "auto", errors: bool = True,
    seed: int = 0,
) -> tuple[list[Pose], FreeModel, dict, dict, dict[str, float]]:  # fmt: skip
    """(poses, model, soft, exact, seconds) of ``poses``, or of ``views`` random poses in
    ``region``; the model given, or built over the region (or the box of the poses' eyes).
    ``seconds``: "build_s", "soft_first_call_s", "soft_sweep_s", "exact_sweep_s"."""
    c = clearance_of(mesh, clearance)
    if poses is None:
        if region is None:
            raise VPQError("verify of poses needs poses or a region to draw them in")
        ps = random_poses(mesh, region, check_int("views", views, 2), c, seed)
    else:
        ps = as_poses(poses)
    eyes = np.stack([p.eye for p in ps])
    box = region if region is not None else (eyes.min(axis=0) - c, eyes.max(axis=0) + c)
    t0 = time.perf_counter()
    if model is None:
        model = FreeModel.build(mesh, box, clearance=c)
    build = time.perf_counter() - t0
    t0 = time.perf_counter()
    _soft(model, ps)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    soft = _soft(model, ps)
    soft_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    rows = [view_measures(mesh, exact_view(mesh, p, resolution=resolution, clearance=c),
                          errors=errors) for p in ps]  # fmt: skip
    seconds = {"build_s": build, "soft_first_call_s": first, "soft_sweep_s": soft_s,
               "exact_sweep_s": time.perf_counter() - t0}  # fmt: skip
    exact = {k: np.array([r[k] for r in rows], np.float64) for k in rows[0]}
    return ps, model, soft, exact, seconds
