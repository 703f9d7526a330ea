"""The CPU kernel's sums over point-form faces inside jitted JAX code, with derivatives.

`point_sums(model, e, idx, w)` returns (s0, s1, s2) of the point-form faces (see
`vpq_jax._soft._kernel`) as a `jax.pure_callback` into the numba kernel, and its custom JVP uses
the kernel's analytic derivatives by the eye and by the k interpolation weights: so
`grad`, `jacfwd`, `linearize` and `vmap` (one callback for the whole batch) all work on
CPU without XLA compiling, or running, the per-face program of the point form. It serves
the gradient search (`_best_view`), where XLA's version of that program dominated both the
compile time and each step; float32, k = 6, arrays on the CPU (`SoftModel._kernel_unusable`
says when it cannot be used).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from . import _kernel

# Host views of the models' arrays, by token. Passing the masks through the callback
# would copy them on every call (90 ms for lucy's 130 MB); `np.asarray` of a CPU array is a
# view, so the callback reads them from here instead and only a token travels.
_HOST: dict[int, tuple] = {}
_TOKENS: dict[tuple[int, ...], int] = {}
_MAX_MODELS = 8


def register(model) -> np.ndarray:
    """A token (int32 scalar) naming ``model``'s host arrays for the callback."""
    t = model.point_faces
    arrays = (*model.kernel_rows(), model.front_masks, model.back_masks)
    key = (
        id(t.n),
        id(t.c),
        id(t.inv_nn),
        id(model.log_q),
        id(model.front_masks),
        id(model.back_masks),
    )
    if key not in _TOKENS:
        if len(_HOST) >= _MAX_MODELS:
            old = next(iter(_TOKENS))
            del _HOST[_TOKENS.pop(old)]
        token = max(_HOST, default=0) + 1
        host = tuple(np.asarray(a) for a in arrays)
        # keep the model's arrays alive with their views, so that the ids stay unique
        _HOST[token] = (
            host,
            (t.n, t.c, t.inv_nn, model.log_q, model.front_masks, model.back_masks),
        )
        _TOKENS[key] = token
    return np.int32(_TOKENS[key])


def _host(closed: bool, width: float, col0: int, grad: bool, token, e, idx, w) -> np.ndarray:
    """The callback; any leading batch axes on e, idx and w (``vmap_method=
    "expand_dims"``; the token comes with size-1 leading axes). ``grad``: the sums and
    their derivatives (`_kernel.point_sums_grad`), else the sums alone (`point_sums`)."""
    arrays = _HOST[int(np.asarray(token).reshape(-1)[0])][0]
    e = np.asarray(e)
    batch = e.shape[:-1]
    e, idx, w = e.reshape(-1, 3), np.asarray(idx).reshape(-1, 6), np.asarray(w).reshape(-1, 6)
    rows, front, back = arrays[:8], arrays[8], arrays[9]
    if grad:
        out = _kernel.point_sums_grad(e, idx, w, rows, front, back, col0, closed, width)
    else:
        none = np.zeros(len(e), np.float32)  # scale 0: the heuristic's sum is not computed
        out = _kernel.point_sums(e, idx, w, rows, front, back, col0, closed, width, none, rows[7])[
            :, :3
        ]
    return out.reshape(*batch, out.shape[-1])


def _call(static: tuple, grad: bool, token, e: Array, idx: Array, w: Array) -> Array:
    host = functools.partial(_host, *static, grad)
    shape = jax.ShapeDtypeStruct((_kernel.GRAD_SIZE if grad else 3,), jnp.float32)
    return jax.pure_callback(host, shape, token, e, idx, w, vmap_method="expand_dims")


# static = (closed, width, first point-form column): hashable, so a nondiff argument.
# Evaluated without derivatives (e.g. a sweep), it runs the forward kernel only.
@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _sums(static: tuple, token, e: Array, idx: Array, w: Array) -> Array:
    return _call(static, False, token, e, idx, w)


@_sums.defjvp
def _sums_jvp(static, primals, tangents):
    token, e, idx, w = primals
    _, de, _, dw = tangents
    out = _call(static, True, token, e, idx, w)
    je = out[3:12].reshape(3, 3)
    jw = out[12:30].reshape(3, 6)
    return out[:3], je @ de + jw @ dw


def point_sums(model, token, e: Float[Array, "3"], idx: Int[Array, "6"], w: Float[Array, "6"]):
    """(s0, s1, s2) over the point-form faces of ``model`` (``token`` from `register`) at
    the normalised eye ``e`` with the sample views ``idx`` and weights ``w`` of
    `SoftModel._weights`; differentiable in ``e`` and ``w``."""
    return _sums((model.closed, model.width, model.n_exact), token, e, idx, w)


# The whole model on the host (`_host.HostModel`), by token: `model_sums` and its JVP need
# nothing but the token and the eye, so a program calling them does not depend on the mesh
# (one compilation serves every mesh of a process).
_MODELS: dict[int, tuple] = {}
_MODEL_TOKENS: dict[tuple[int, ...], int] = {}


def register_model(model) -> np.ndarray:
    """A token (int32 scalar) naming ``model``'s `HostModel` for `model_sums`."""
    from ._host import HostModel

    # every array `HostModel.of` reads: models can share some (VMI's search model is the
    # base model with another log_q, and the same masks)
    key = tuple(id(a) for a in jax.tree.leaves(model))
    if key not in _MODEL_TOKENS:
        if len(_MODELS) >= _MAX_MODELS:
            del _MODELS[_MODEL_TOKENS.pop(next(iter(_MODEL_TOKENS)))]
        token = max(_MODELS, default=0) + 1
        # the model stays referenced with its host views, so that its id stays unique
        _MODELS[token] = (HostModel.of(model), model)
        _MODEL_TOKENS[key] = token
    return np.int32(_MODEL_TOKENS[key])


def host_model(model):
    """The `HostModel` of ``model`` (registered if it was not)."""
    return _MODELS[int(register_model(model))][0]


def _model_host(grad: bool, token, e, active) -> np.ndarray:
    host = _MODELS[int(np.asarray(token).reshape(-1)[0])][0]
    e = np.asarray(e)
    batch = e.shape[:-1]
    flat = e.reshape(-1, 3)
    on = np.broadcast_to(np.asarray(active), batch).reshape(-1)
    out = np.zeros((len(flat), 12 if grad else 3), np.float32)
    if on.any():  # the eyes of stopped searches are not computed (their results are dropped)
        out[on] = host.sums_grad(flat[on]) if grad else host.sums(flat[on])[:, :3]
    return out.reshape(*batch, out.shape[-1])


def _model_call(grad: bool, token, e: Array, active) -> Array:
    shape = jax.ShapeDtypeStruct((12 if grad else 3,), jnp.float32)
    host = functools.partial(_model_host, grad)
    return jax.pure_callback(host, shape, token, e, active, vmap_method="expand_dims")


@jax.custom_jvp
def model_sums(token, e: Float[Array, "3"], active=True) -> Float[Array, "3"]:
    """(s0, s1, s2) over all faces of the model named by ``token`` (`register_model`) at
    the normalised eye ``e``, computed on the host (`_host.HostModel`); differentiable in
    ``e`` (forward and reverse mode, vmap: one callback per batch). Where ``active`` (a
    boolean) is False nothing is computed and the sums are 0 (`_minimise.minimise_many`'s
    stopped starts)."""
    return _model_call(False, token, e, active)


@model_sums.defjvp
def _model_sums_jvp(primals, tangents):
    token, e, active = primals
    out = _model_call(True, token, e, active)
    return out[:3], out[3:].reshape(3, 3) @ tangents[1]
