"""Regression guard for jax-ml/jax#39103: jax/jaxlib 0.10.2 miscompiled jitted sums on CPU.

A jitted ``2 * sum(n * (v - c), -1)`` over >= 64 views x 1000 faces came out ~100 % wrong
(YNNPACK reduce fusion). The reference is the same formula in numpy float64.
"""

import jax
import jax.numpy as jnp
import numpy as np


def test_jitted_vmapped_sum_matches_numpy_float64():
    rng = np.random.default_rng(39103)
    views, faces = 96, 1500
    n = rng.normal(size=(faces, 3)).astype(np.float32)
    c = rng.normal(size=(faces, 3)).astype(np.float32)
    eyes = (3 * rng.normal(size=(views, 3))).astype(np.float32)

    @jax.jit
    def batch(e):
        return jax.vmap(lambda v: 2 * jnp.sum(n * (v - c), -1))(e)

    got = np.asarray(batch(jnp.asarray(eyes)))
    assert got.dtype == np.float32
    ref = 2 * np.sum(n.astype(np.float64) * (eyes[:, None, :] - c[None]), axis=-1)
    scale = np.abs(ref).max()
    assert np.max(np.abs(got - ref)) <= 1e-5 * scale


def test_installed_jax_is_not_the_broken_release():
    assert jax.__version__ != "0.10.2"
    import jaxlib

    assert jaxlib.__version__ != "0.10.2"
