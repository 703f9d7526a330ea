"""The host backend's bridge: the one registry of host models, the differentiable sums
inside JAX programs, and the host sweep.

* `register(model)` names the model's `HostModel` (`_host_sums`: numpy views of its arrays
  for the numba kernels) by a token, an int32 scalar. Passing the masks through a callback
  would copy them on every call (90 ms for lucy's 130 MB); `np.asarray` of a CPU array is
  a view, so the callback reads them from here and only the token travels.
* `model_sums(token, e)`: (s0, s1, s2) over all faces at the normalised eye ``e`` as a
  `jax.pure_callback`, with a custom JVP from the kernels' analytic derivatives: `grad`,
  `jacfwd` and `vmap` (one callback per batch) work, and a program calling it holds no
  array of the mesh, so one compilation serves every mesh of a process (`best_view`'s
  search; camera paths' per-frame quality, `SoftModel.host_measures`). Camera paths once
  had a mixed path of their own (the point-form faces on the host, the others in JAX);
  on lucy (120 frames) the whole model on the host evaluated the path objective and its
  gradient as fast (0.515 against 0.519 s, medians of 7 alternating calls in one process)
  and compiled faster (16.8 against 21.7 s), so it went.
* `sweep(model, eyes, names)`: `SoftModel.sweep` on the host (the measures from the sums by
  `_finish` in numpy): no XLA program is compiled or run.

CPU, float32 and k = 6 only: `_choose.host_unusable` says when it cannot be used.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..._state import Tokens
from .._finish import pixel_scale, sums_to_measures
from ._host_sums import HostModel

# The one registry of host models: tokens keyed by the model's arrays, which it holds
# while registered (`vpq_jax._state.Tokens`: why a token never names another model).
MAX_MODELS = 8  # the oldest registration is dropped beyond this many
_MODELS: Tokens[HostModel] = Tokens(MAX_MODELS)


def register(model) -> np.ndarray:
    """A token (int32 scalar) naming ``model``'s `HostModel` for `model_sums`; call it
    outside jit (on a `SoftModel`, not a traced one)."""
    # every array `HostModel.of` reads: models can share some (VMI's search model is the
    # base model with another log_q, and the same masks)
    return np.int32(_MODELS.token(tuple(jax.tree.leaves(model)), lambda: HostModel.of(model)))


def unregister(model) -> None:
    """Drop ``model``'s registration (its token is then unknown): the registry no longer
    holds its arrays."""
    _MODELS.drop(tuple(jax.tree.leaves(model)))


def host_model(model) -> HostModel:
    """The `HostModel` of ``model`` (registered if it was not)."""
    return _MODELS[int(register(model))]


def _callback(grad: bool, token, e, active) -> np.ndarray:
    """The host side of `model_sums`; any leading batch axes on ``e`` (``vmap_method=
    "expand_dims"``; the token comes with size-1 leading axes)."""
    host = _MODELS[int(np.asarray(token).reshape(-1)[0])]
    e = np.asarray(e)
    batch = e.shape[:-1]
    flat = e.reshape(-1, 3)
    on = np.broadcast_to(np.asarray(active), batch).reshape(-1)
    out = np.zeros((len(flat), 12 if grad else 3), np.float32)
    if on.any():  # the eyes of stopped searches are not computed (their results are dropped)
        out[on] = host.sums_grad(flat[on]) if grad else host.sums(flat[on])[:, :3]
    return out.reshape(*batch, out.shape[-1])


def _call(grad: bool, token, e: Array, active) -> Array:
    shape = jax.ShapeDtypeStruct((12 if grad else 3,), jnp.float32)
    host = functools.partial(_callback, grad)
    return jax.pure_callback(host, shape, token, e, active, vmap_method="expand_dims")


@jax.custom_jvp
def model_sums(token, e: Float[Array, "3"], active=True) -> Float[Array, "3"]:
    """(s0, s1, s2) over all faces of the model named by ``token`` (`register`) at the
    normalised eye ``e``, computed on the host (`HostModel`); differentiable in ``e``
    (forward and reverse mode, vmap: one callback per batch). Where ``active`` (a boolean)
    is False nothing is computed and the sums are 0 (`_minimise.minimise_many`'s stopped
    starts)."""
    return _call(False, token, e, active)


@model_sums.defjvp
def _model_sums_jvp(primals, tangents):
    token, e, active = primals
    out = _call(True, token, e, active)
    return out[:3], out[3:].reshape(3, 3) @ tangents[1]


def sweep(model, eyes: Array, names: tuple[str, ...]) -> dict[str, Array]:
    """`SoftModel.sweep` of ``model`` at the world ``eyes`` on the host."""
    host = host_model(model)
    c, r = np.asarray(model.center, np.float64), float(model.radius)
    e = (np.asarray(eyes, np.float64) - c) / r
    px, _ = pixel_scale(e, model.resolution, xp=np)
    sums = host.sums(e, px if "heuristic" in names else None).astype(np.float64).T
    out = sums_to_measures(sums, names, e, model.resolution, host.valid.sum(), xp=np)
    return {k: jnp.asarray(out[k], model.center.dtype) for k in names}
