"""The geometric terms of the camera-path objective, as pure JAX functions of the frame
positions ``u`` (T, 3) in units of the viewpoint sphere's radius, and the weights.

Each term is dimensionless and does not depend on the number of frames, the mesh's size
or its position, so one set of default weights serves every mesh:

- ``smooth``: the bending energy ``T^4 mean |u[t+1] - 2 u[t] + u[t-1]|^2 / (2 pi)^4``
  (T intervals; T - 1 for an open path): 1 for a great circle travelled once at even
  speed, ~ r^2 for a small circle of radius r, and large at every corner of a tour.
- ``speed``: the variance of the step lengths over their squared mean (0 at even speed).
- ``returns``: for every frame, the sum over frames at least ``gap`` frames away in time
  of ``max(0, 1 - |u_i - u_j| / reach)^2``: a frame pays for coming back within ``reach``
  of a place the camera has already left (a closed path's end meeting its start is not a
  return; on a closed path the time gap is taken around the loop).
- ``anchor`` (`smooth_path` only): the mean squared distance from the input path, in
  units of the input's median step.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

TWO_PI_4 = (2.0 * np.pi) ** 4


@dataclasses.dataclass(frozen=True)
class PathWeights:
    """Weights of the camera-path objective's terms (all terms are dimensionless).

    Attributes:
        quality: mean soft measure per frame (KL, or minus the entropy), as a fraction of
            the measure's range over the viewpoint sphere (0 = every frame at the best
            view of a 642-view soft sweep). Both ranges are at least a quarter of the best
            view's KL, so that a near-uniform object (a sphere) does not have the tiny
            differences between its views blown up.
        coverage: soft mixture KL of the frames to the true area distribution (the whole
            path should see the whole object), as a fraction of the KL's range over the
            viewpoint sphere.
        smooth: bending energy (1 = a great circle; see the module docstring).
        speed: variance of the step lengths over their squared mean.
        returns: coming back near frames left earlier (see the module docstring).
        anchor: distance from the input path (`smooth_path` only).
    """

    quality: float = 1.0
    coverage: float = 1.0
    smooth: float = 0.02
    speed: float = 1.0
    returns: float = 0.5
    anchor: float = 0.05

    def __post_init__(self):
        check_weights(self)

    def array(self) -> np.ndarray:
        return weight_array(self)


TERMS = tuple(f.name for f in dataclasses.fields(PathWeights))


def check_weights(weights, error: type[Exception] = ValueError) -> None:
    """``error`` unless every field of the weights dataclass is a finite number >= 0."""
    for f in dataclasses.fields(weights):
        v = getattr(weights, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise error(f"weight {f.name} must be a finite number, got {v!r}")
        if v < 0:
            raise error(f"weight {f.name} must be >= 0, got {v!r}")


def weight_array(weights) -> np.ndarray:
    """The fields of a weights dataclass, in order."""
    return np.array([getattr(weights, f.name) for f in dataclasses.fields(weights)])


def _neighbours(u: Float[Array, "T 3"], closed: bool) -> tuple[Array, Array, Array]:
    if closed:
        return jnp.roll(u, 1, axis=0), u, jnp.roll(u, -1, axis=0)
    return u[:-2], u[1:-1], u[2:]


def intervals(frames: int, closed: bool) -> int:
    return frames if closed else frames - 1


def smoothness(u: Float[Array, "T 3"], closed: bool) -> Float[Array, ""]:
    prev, cur, nxt = _neighbours(u, closed)
    d2 = nxt - 2.0 * cur + prev
    return jnp.mean(jnp.sum(d2 * d2, axis=-1)) * intervals(u.shape[0], closed) ** 4 / TWO_PI_4


def norm(x: Array, axis: int = -1) -> Array:
    """|x| with a finite gradient at x = 0 (double where)."""
    sq = jnp.sum(x * x, axis=axis)
    ok = sq > 1e-30
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def step_lengths(u: Float[Array, "T 3"], closed: bool) -> Float[Array, " steps"]:
    nxt = jnp.roll(u, -1, axis=0) if closed else u[1:]
    cur = u if closed else u[:-1]
    return norm(nxt - cur)


def speed_variation(u: Float[Array, "T 3"], closed: bool) -> Float[Array, ""]:
    step = step_lengths(u, closed)
    mean = jnp.mean(step)
    return jnp.var(step) / jnp.maximum(mean * mean, 1e-30)


def time_gaps(frames: int, closed: bool) -> np.ndarray:
    i = np.arange(frames)
    gap = np.abs(i[:, None] - i[None])
    return np.minimum(gap, frames - gap) if closed else gap


def returns(
    u: Float[Array, "T 3"], closed: bool, gap: int | Array, reach: Float[Array, ""]
) -> Float[Array, ""]:
    far = jnp.asarray(time_gaps(u.shape[0], closed)) >= gap
    d = norm(u[:, None] - u[None])
    pen = jnp.square(jnp.maximum(1.0 - d / reach, 0.0))
    return jnp.sum(jnp.where(far, pen, 0.0)) / u.shape[0]


def anchor(u: Float[Array, "T 3"], u0: Float[Array, "T 3"], scale: Float[Array, ""]) -> Array:
    return jnp.mean(jnp.sum(jnp.square(u - u0), axis=-1)) / (scale * scale)


def mean_squared_second_difference(eyes: Float[np.ndarray, "T 3"], closed: bool) -> float:
    """mean_t |e[t+1] - 2 e[t] + e[t-1]|^2 in the eyes' own units (around the loop when
    ``closed``): the roughness figure of the acceptance tests."""
    e = np.asarray(eyes, dtype=np.float64)
    prev, cur, nxt = (
        (np.roll(e, 1, 0), e, np.roll(e, -1, 0)) if closed else (e[:-2], e[1:-1], e[2:])
    )
    return float(np.mean(np.sum(np.square(nxt - 2 * cur + prev), axis=-1)))
