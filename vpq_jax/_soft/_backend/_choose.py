"""Which backend evaluates the soft model, decided here alone.

The host backend (`_host`: numpy and the numba kernels) serves CPU arrays in float32 with
k = `_layout.K`, outside traced code, when numba is installed; the JAX backend serves
everything (other devices, float64, any k, inside jit, vmap or grad). `host_unusable`
says why the host cannot be used (None if it can), and `sweep_backend` applies a sweep's
``backend=`` choice to it; `path_backend` picks the camera path's.
"""

from __future__ import annotations

import importlib.util

import jax
import jax.numpy as jnp

from ._layout import K

SWEEP_BACKENDS = ("auto", "jax", "kernel")  # `SoftModel.sweep`'s choices ("kernel": host)
# The camera path (`vpq_jax._path`) sums the faces on the host (a callback,
# `SoftModel.host_measures`) only from this many point-form faces: there it runs ~3x faster
# than XLA's program (lucy: 0.7 against 2.2 s for 16 starts); below, the two run alike.
KERNEL_MIN_FACES = 20_000


def numba_available() -> bool:
    """True if numba is installed (checked without importing it)."""
    return importlib.util.find_spec("numba") is not None


def host_unusable(model, eyes=None) -> str | None:
    """Why the host backend cannot evaluate ``model`` (a `SoftModel`) at ``eyes``, or None
    if it can (``eyes`` None: untraced eyes)."""
    if any(isinstance(x, jax.core.Tracer) for x in (eyes, model.log_q)):
        return "the eyes or the model are traced (inside jit, vmap or grad)"
    if model.log_q.dtype != jnp.float32:
        return f"the model is {model.log_q.dtype} (the kernel is float32)"
    if model.k != K:
        return f"the model interpolates k = {model.k} sample views (the kernel does {K})"
    platforms = {d.platform for d in model.log_q.devices()}
    if platforms != {"cpu"}:
        return f"the model's arrays are on {sorted(platforms)}, not the CPU"
    if not numba_available():
        return "numba is not installed"
    return None


def sweep_backend(model, eyes, backend: str) -> str:
    """The backend, "jax" or "host", of `SoftModel.sweep` asked for ``backend``: "jax";
    "kernel" (the host; `ValueError` with the reason if it cannot be used); "auto" (the
    host wherever it can be used, `SoftModel.host_unusable`, else JAX)."""
    if backend not in SWEEP_BACKENDS:
        raise ValueError(f"unknown sweep backend {backend!r}: use one of {SWEEP_BACKENDS}")
    if backend == "jax":
        return "jax"
    reason = model.host_unusable(eyes)
    if reason is None:
        return "host"
    if backend == "kernel":
        raise ValueError(f"backend='kernel' cannot be used here: {reason}")
    return "jax"


def path_backend(model) -> str:
    """The backend, "jax" or "host", of the camera path's objective on ``model``: the host
    from `KERNEL_MIN_FACES` point-form faces, where it can be used."""
    point_faces = model.num_faces - model.n_exact
    if point_faces >= KERNEL_MIN_FACES and model.host_unusable() is None:
        return "host"
    return "jax"
