"""The camera-path objective on the soft model, and its minimisation with optimistix.

Every frame is parameterised as in `_minimise` (x in R^3, direction x/|x|; with a shell, a
fourth entry sets the distance); fixed frames (keyframes) then take their given eyes. The
solver does not see these parameters y (T, p) directly but z with y = P z, where
P = (I + c D^T D)^(-1/2) and D takes second differences along the path: the smoothness
term makes the objective's Hessian span many orders of magnitude (its stiffest modes
zig-zag from frame to frame), and in z it is near the identity, where a quasi-Newton
method starts. P is a fixed change of variables, so it does not move the optimum.
The objective is the weighted sum of the terms of `_terms` plus two that need the
model: the mean soft measure per frame and the mixture KL of (a subset of) the frames.
Gradients by reverse mode (there are 3-4 parameters per frame).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._measures._registry import PATH_MEASURES
from .._search import _minimise
from .._search._select import kl_to_q, soft_distribution
from .._soft._finish import finite_kl
from .._soft._model import SoftModel
from . import _terms as terms


class PathProblem(eqx.Module):
    """Everything the objective needs besides the parameters (arrays, and the static
    shape of the problem)."""

    fixed_eyes: Float[Array, "T 3"]  # eyes of the fixed frames (others ignored)
    fixed: Array  # (T,) bool: the frame is a keyframe
    precond: Float[Array, "T T"]  # P of the module docstring: y = P z
    bounds: Float[Array, "2"]  # distance range in bounding radii
    scale: Float[Array, ""]  # viewpoint sphere radius (world units): u = (e - c) / scale
    best: Float[Array, ""]  # best soft quality value of the normalising sweep
    spread: Float[Array, ""]  # quality range of the sweep
    kl_spread: Float[Array, ""]  # KL range of the sweep (normalises the coverage)
    reach: Float[Array, ""]  # the returns term's distance (units of u)
    anchor_u: Float[Array, "T 3"]  # input path (smooth_path), or zeros
    anchor_scale: Float[Array, ""]
    weights: Float[Array, " terms"]
    coverage_index: Array  # (C,) frames whose mixture is the coverage term
    sign: float = eqx.field(static=True)  # +1: minimise kl; -1: maximise entropy
    measure: str = eqx.field(static=True)
    gap: Array  # the returns term's minimum time gap, frames (an array: no recompilation)
    closed: bool = eqx.field(static=True)


def frame_eyes(model: SoftModel, z: Float[Array, "T p"], prob: PathProblem) -> Array:
    """World eyes (T, 3) of solver variables ``z``, fixed frames at their given eyes."""
    y = prob.precond @ z
    e = jax.vmap(lambda yi: _minimise.eye(yi, model.center, model.radius, prob.bounds))(y)
    return jnp.where(prob.fixed[:, None], prob.fixed_eyes, e)


def frame_quality(model: SoftModel, eyes: Array, prob: PathProblem, token) -> Array:
    """Soft quality value per frame, lower is better (KL, or minus the entropy)."""
    names = PATH_MEASURES
    if token is None:
        vals = jax.vmap(lambda e: model.measures(e, names))(eyes)
    else:
        vals = jax.vmap(lambda e: model.host_measures(e, token, names))(eyes)
    return prob.sign * vals[prob.measure]


def term_values(model: SoftModel, y: Array, prob: PathProblem, token) -> Float[Array, " terms"]:
    """The objective's terms, unweighted, in the order of `PathWeights` fields."""
    eyes = frame_eyes(model, y, prob)
    u = (eyes - model.center) / prob.scale
    # a frame that sees nothing (KL +inf; a keyframe in a flat mesh's plane) counts with
    # the soft KL's largest finite value, so that the objective stays finite
    quality = finite_kl(frame_quality(model, eyes, prob, token)).mean()
    quality = (quality - prob.best) / prob.spread
    sub = eyes[prob.coverage_index]
    mix = jax.lax.map(lambda e: soft_distribution(model, e), sub, batch_size=8).mean(axis=0)
    coverage = finite_kl(kl_to_q(model, mix)) / prob.kl_spread
    return jnp.stack(
        [
            quality,
            coverage,
            terms.smoothness(u, prob.closed),
            terms.speed_variation(u, prob.closed),
            terms.returns(u, prob.closed, prob.gap, prob.reach),
            terms.anchor(u, prob.anchor_u, prob.anchor_scale),
        ]
    )


def objective(z: Array, args) -> Array:
    model, prob, token = args
    value = jnp.dot(prob.weights, term_values(model, z, prob, token))
    return value + jax.vmap(_minimise.radial_penalty)(prob.precond @ z).mean()


@eqx.filter_jit
def evaluate(model: SoftModel, y: Array, prob: PathProblem, token=None):
    """(terms, per-frame soft quality, eyes) at parameters ``y``."""
    eyes = frame_eyes(model, y, prob)
    return term_values(model, y, prob, token), frame_quality(model, eyes, prob, token), eyes


@eqx.filter_jit
def optimise(
    model: SoftModel,
    y0: Array,
    prob: PathProblem,
    solver: optx.AbstractMinimiser,
    max_steps: int,
    token=None,
):
    """Minimise the objective from ``y0``: (y, optimistix result, steps)."""
    sol = optx.minimise(
        objective, solver, y0, (model, prob, token), max_steps=max_steps, throw=False
    )
    return sol.value, sol.result, sol.stats["num_steps"]


def preconditioner(frames: int, closed: bool, c: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, P^-1) for P = (I + c D^T D)^(-1/2), D the second differences (around the loop
    when ``closed``)."""
    eye = np.eye(frames)
    if closed:
        d = np.roll(eye, 1, 0) - 2 * eye + np.roll(eye, -1, 0)
    else:
        d = eye[:-2] - 2 * eye[1:-1] + eye[2:]
    lam, vec = np.linalg.eigh(eye + c * d.T @ d)
    return (vec / np.sqrt(lam)) @ vec.T, (vec * np.sqrt(lam)) @ vec.T


def coverage_frames(frames: int, count: int) -> np.ndarray:
    """``count`` frame indices spread evenly over ``frames`` (all of them if fewer)."""
    if count >= frames:
        return np.arange(frames)
    return np.unique(np.linspace(0, frames, count, endpoint=False).astype(int))
