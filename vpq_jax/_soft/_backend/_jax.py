"""The JAX backend's sweep: `SoftModel.measures` under `jax.lax.map`, in batches of
``batch_size`` views, so that memory is bounded by a few batch_size x faces temporaries
whatever the number of views (any device and dtype). The model is an argument of the
jitted function, so its arrays are not baked into the program."""

from __future__ import annotations

import equinox as eqx
import jax
from jaxtyping import Array, Float


@eqx.filter_jit
def sweep(
    model, eyes: Float[Array, "views 3"], batch_size: int, names: tuple[str, ...]
) -> dict[str, Float[Array, " views"]]:
    """The soft measures ``names`` of ``model`` (a `SoftModel`) at every eye."""
    return jax.lax.map(lambda e: model.measures(e, names), eyes, batch_size=batch_size)
