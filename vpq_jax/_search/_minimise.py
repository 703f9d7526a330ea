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


def default_solver(rtol: float = 1e-3, atol: float = 1e-6) -> optx.AbstractMinimiser:
    """BFGS, the minimiser of every search of vpq_jax unless one is given. The default
    tolerances suit viewpoint measures: it stops when a step moves the direction by less
    than ~1e-3 rad (0.06 degrees) and changes the value by less than 1e-3 relative, far
    below what the exact pass can tell apart at 512^2. A caller that needs others (the
    camera path: `vpq_jax._path._camera_path.PATH_RTOL`) passes them and says why."""
    return optx.BFGS(rtol=rtol, atol=atol)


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


# optimistix statuses by the names vpq_jax reports; any other status is "failed"
STATUSES = (
    (optx.RESULTS.successful, "successful"),
    (optx.RESULTS.nonlinear_max_steps_reached, "max_steps"),
    (optx.RESULTS.nonfinite, "nonfinite"),
)


def status_names(results: optx.RESULTS) -> list[str]:
    """Readable names of a batch of optimistix statuses ("successful", "max_steps", ...),
    by optimistix's own elementwise comparison (``results == optx.RESULTS.successful``),
    on host copies of the statuses: comparing jax arrays would compile a program (30-50
    ms); on host copies the first comparison of each batch shape costs ~12 ms (equinox
    returns a jax array), later ones 0.1 ms."""
    host = jax.tree.map(np.asarray, results)
    found = [(np.atleast_1d(np.asarray(host == status)), name) for status, name in STATUSES]
    names = np.full(found[0][0].shape, "failed", object)
    for mask, name in found:
        names[mask] = name
    return names.tolist()


def _where(pred, a, b):
    """`optx.RESULTS.where` for a batch of statuses (it takes a scalar predicate)."""
    return jax.vmap(optx.RESULTS.where)(pred, a, b)


class _OneStart:
    """The solver's ``init`` / ``terminate`` / ``step`` / ``postprocess`` for one start, as
    ``optimistix.minimise`` calls them (``fn`` returning ``(value, None)``; no tags), each
    with the start's ``active`` flag, which reaches ``fn`` only under ``pass_active``.
    `minimise_many` runs them under `jax.vmap`."""

    def __init__(self, fn, solver, args, options: dict, pass_active: bool):
        self.solver, self.args, self.options = solver, args, options
        self.pass_active, self.tags = pass_active, frozenset()

        def fn_aux(y, a):
            return jnp.asarray(fn(y, a)), None

        self.fn = fn_aux

    def full(self, active):
        return (self.args, active) if self.pass_active else self.args

    def init(self, y, active, f_struct):
        return self.solver.init(
            self.fn, y, self.full(active), self.options, f_struct, None, self.tags
        )

    def stop(self, y, state, active):
        done, result = self.solver.terminate(
            self.fn, y, self.full(active), self.options, state, self.tags
        )
        return done, optx.RESULTS.where(jnp.all(jnp.isfinite(y)), result, optx.RESULTS.nonfinite)

    def step(self, y, state, active):
        y, state, _ = self.solver.step(
            self.fn, y, self.full(active), self.options, state, self.tags
        )
        return y, state

    def post(self, y, state, result, active):
        out = self.solver.postprocess(
            self.fn, y, None, self.full(active), self.options, state, self.tags, result
        )
        return out[0]


def _loop(one: _OneStart, y0s: Array, on: Array, max_steps: int):
    """The solver's steps from every start at once (``on``: all active) until each has
    stopped (optimistix's termination, a non-finite iterate, or ``max_steps``): (y, steps,
    state, done, result, path) with every accepted iterate in ``path``."""
    n = y0s.shape[0]
    f_struct = jax.ShapeDtypeStruct((), y0s.dtype)
    states0 = jax.vmap(lambda y, a: one.init(y, a, f_struct))(y0s, on)
    dynamic0, static = eqx.partition(states0, eqx.is_array)
    done0, result0 = jax.vmap(one.stop)(y0s, states0, on)
    path0 = jnp.broadcast_to(y0s[:, None], (n, max_steps + 1, y0s.shape[1]))
    rows = jnp.arange(max_steps + 1)

    def running(steps, done, result):
        return (~done) & (result == optx.RESULTS.successful) & (steps < max_steps)

    def cond(carry):
        _, steps, _, done, result, _ = carry
        return jnp.any(running(steps, done, result))

    def body(carry):
        y, steps, dynamic, done, result, path = carry
        active = running(steps, done, result)
        new_y, new_state = jax.vmap(one.step)(y, eqx.combine(static, dynamic), active)
        new_done, new_result = jax.vmap(one.stop)(new_y, new_state, active)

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
    return y, steps, eqx.combine(static, dynamic), done, result, path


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
    one = _OneStart(fn, solver, args, options, pass_active)
    on = jnp.ones(y0s.shape[0], bool)
    y, steps, state, done, result, path = _loop(one, y0s, on, max_steps)
    limit = jax.vmap(lambda _: optx.RESULTS.nonlinear_max_steps_reached)(steps)
    result = _where((result == optx.RESULTS.successful) & ~done, limit, result)
    y = jax.vmap(one.post)(y, state, result, on)
    return Trace(y=y, steps=steps, result=result, path=path)
