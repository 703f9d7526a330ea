"""Gradient search over eyes: the pole-free parameterisation and an optimistix loop that
keeps its trace.

An eye is parameterised by y = x in R^3 (direction x / |x|, at a fixed distance) or by
y = (x, s) in R^4 with the distance ``d_min + (d_max - d_min) sigmoid(s)``. Neither has
poles or seams, so any optimistix minimiser works on it unconstrained. The objective is
flat along x (only the direction counts); a small penalty ``(log |x|)^2`` keeps |x| near 1
so quasi-Newton curvature estimates stay well scaled. It is zero on the unit sphere and
does not move the optimum.

`minimise_many` runs an optimistix minimiser's own ``init`` / ``step`` / ``terminate`` /
``postprocess`` (the loop of ``optimistix.minimise``) from several starts at once and also
records every accepted iterate, so that searches can be drawn on the viewpoint sphere.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float, Int

RADIAL_PENALTY = 1e-2
# Gradients by forward mode (optimistix's "autodiff_mode" option): y has 3 or 4 entries,
# and XLA compiles forward mode of the soft measures in ~0.6x the time of reverse mode
# (1.6-1.7 s against 2.8-2.9 s on chair and lucy) for the same run time.
FORWARD = {"autodiff_mode": "fwd"}


def default_solver() -> optx.AbstractMinimiser:
    """BFGS with tolerances suited to viewpoint measures: it stops when a step moves the
    direction by less than ~1e-3 rad (0.06 degrees) and changes the value by less than
    1e-3 relative, far below what the exact pass can tell apart at 512^2."""
    return optx.BFGS(rtol=1e-3, atol=1e-6)


def direction(y: Float[Array, " p"]) -> Float[Array, "3"]:
    """Unit view direction of a parameter vector (its first three entries, normalised)."""
    x = y[:3]
    return x / jnp.sqrt(jnp.maximum(jnp.dot(x, x), 1e-30))


def distance(y: Float[Array, " p"], bounds: Float[Array, "2"]) -> Float[Array, ""]:
    """Eye distance from the centre in bounding radii: fixed (bounds[0] = bounds[1]) for
    y in R^3, ``bounds[0] + (bounds[1] - bounds[0]) sigmoid(y[3])`` for y in R^4."""
    if y.shape[0] == 3:
        return bounds[0]
    return bounds[0] + (bounds[1] - bounds[0]) * jax.nn.sigmoid(y[3])


def eye(
    y: Float[Array, " p"], center: Float[Array, "3"], radius: Float[Array, ""], bounds: Array
) -> Float[Array, "3"]:
    """World-space eye of parameter ``y``."""
    return center + radius * distance(y, bounds) * direction(y)


def radial_penalty(y: Float[Array, " p"]) -> Float[Array, ""]:
    """``RADIAL_PENALTY (log |x|)^2``: pins the free scale of x, zero on the unit sphere."""
    x = y[:3]
    return RADIAL_PENALTY * jnp.square(0.5 * jnp.log(jnp.maximum(jnp.dot(x, x), 1e-30)))


def initial(dirs: Float[Array, "n 3"], free_distance: bool, s0: float = 0.0) -> Array:
    """Parameters of unit directions ``dirs`` (and distance parameter ``s0``)."""
    dirs = jnp.asarray(dirs)
    if not free_distance:
        return dirs
    return jnp.concatenate([dirs, jnp.full((dirs.shape[0], 1), s0, dirs.dtype)], axis=1)


class Trace(eqx.Module):
    """Runs of a minimiser from several starts, with their accepted iterates."""

    y: Float[Array, "starts p"]  # final parameters
    steps: Int[Array, " starts"]  # solver steps taken
    result: optx.RESULTS  # optimistix's status of each start
    path: Float[Array, "starts steps1 p"]  # y after each step (path[:, 0] = y0); rows past
    # a start's last step repeat its final y


def status_names(results: optx.RESULTS) -> list[str]:
    """Readable names of a batch of optimistix statuses ("successful", "max_steps", ...)."""
    codes = np.atleast_1d(np.asarray(results._value))  # host: iterating a jax array compiles
    names = {
        int(optx.RESULTS.successful._value): "successful",
        int(optx.RESULTS.nonlinear_max_steps_reached._value): "max_steps",
        int(optx.RESULTS.nonfinite._value): "nonfinite",
    }
    return [names.get(int(c), "failed") for c in codes]


def _where(pred, a, b):
    """`optx.RESULTS.where` for a batch of statuses (it takes a scalar predicate)."""
    return jax.vmap(optx.RESULTS.where)(pred, a, b)


def minimise_many(
    fn: Callable[[Array, Any], Array],
    solver: optx.AbstractMinimiser,
    y0s: Float[Array, "starts p"],
    args: Any,
    max_steps: int,
    options: dict | None = None,
    pass_active: bool = False,
) -> Trace:
    """Minimise ``fn(y, args)`` from every row of ``y0s`` with ``solver``, recording the
    iterates: one loop whose body is the solver's step under `jax.vmap`, finished starts
    frozen. (``jax.vmap`` of a single-start loop computes the same, but JAX then runs the
    batching rule of a while loop, which retraces its body: tracing took 1.6x longer.)

    Mirrors ``optimistix.minimise``'s loop (same termination and statuses, including
    ``nonlinear_max_steps_reached`` and ``nonfinite``) without ``throw``: a failed start
    is reported in ``result``, never raised, so that one bad start does not stop the
    others. Differentiating through it is not supported. The objective is not evaluated
    at the end (that would compile it once more): callers score the end points themselves.
    Every field of the returned `Trace` has a leading axis of starts.

    ``pass_active``: ``fn`` gets ``(args, active)``, ``active`` a boolean scalar per start
    that is False once the start has stopped (its steps are computed, under vmap, and
    thrown away), so that an objective evaluated on the host can skip it."""
    options = FORWARD if options is None else options
    tags = frozenset()

    def fn_aux(y, a):
        return jnp.asarray(fn(y, a)), None

    def full(active):
        return (args, active) if pass_active else args

    f_struct = jax.ShapeDtypeStruct((), y0s.dtype)
    on = jnp.ones(y0s.shape[0], bool)

    def init(y, a):
        return solver.init(fn_aux, y, full(a), options, f_struct, None, tags)

    states0 = jax.vmap(init)(y0s, on)
    dynamic0, static = eqx.partition(states0, eqx.is_array)

    def stop(y, state, a):
        done, result = solver.terminate(fn_aux, y, full(a), options, state, tags)
        return done, optx.RESULTS.where(jnp.all(jnp.isfinite(y)), result, optx.RESULTS.nonfinite)

    def step(y, state, a):
        y, state, _ = solver.step(fn_aux, y, full(a), options, state, tags)
        return y, state

    def running(steps, done, result):
        return (~done) & (result == optx.RESULTS.successful) & (steps < max_steps)

    n = y0s.shape[0]
    done0, result0 = jax.vmap(stop)(y0s, states0, on)
    path0 = jnp.broadcast_to(y0s[:, None], (n, max_steps + 1, y0s.shape[1]))
    rows = jnp.arange(max_steps + 1)

    def cond(carry):
        _, steps, _, done, result, _ = carry
        return jnp.any(running(steps, done, result))

    def body(carry):
        y, steps, dynamic, done, result, path = carry
        active = running(steps, done, result)
        new_y, new_state = jax.vmap(step)(y, eqx.combine(static, dynamic), active)
        new_done, new_result = jax.vmap(stop)(new_y, new_state, active)

        def keep(new, old):
            return jnp.where(active.reshape((n,) + (1,) * (new.ndim - 1)), new, old)

        new_dynamic = jax.tree.map(keep, eqx.partition(new_state, eqx.is_array)[0], dynamic)
        y = keep(new_y, y)
        steps = steps + active.astype(steps.dtype)
        # rows from the new step on hold the new y, so plots need no masking
        fill = (rows[None, :] >= steps[:, None]) & active[:, None]
        path = jnp.where(fill[..., None], y[:, None, :], path)
        done = jnp.where(active, new_done, done)
        result = _where(active, new_result, result)
        return y, steps, new_dynamic, done, result, path

    carry = (y0s, jnp.zeros(n, jnp.int32), dynamic0, done0, result0, path0)
    y, steps, dynamic, done, result, path = jax.lax.while_loop(cond, body, carry)
    limit = jax.vmap(lambda _: optx.RESULTS.nonlinear_max_steps_reached)(steps)
    result = _where((result == optx.RESULTS.successful) & ~done, limit, result)
    state = eqx.combine(static, dynamic)

    def post(y, state, result, a):
        return solver.postprocess(fn_aux, y, None, full(a), options, state, tags, result)[0]

    y = jax.vmap(post)(y, state, result, on)
    return Trace(y=y, steps=steps, result=result, path=path)
