"""The soft model's two evaluation backends, chosen in one place (`_choose`): JAX (`_jax`,
the model's own jitted functions: any device and dtype, gradients) and the host (`_host`,
the one bridge and registry, over `_host_sums`: numpy and the numba kernels `_numba_point`
and `_numba_exact`, which share `_numba_shared` and the layout of `_layout`; `_cull` orders
and culls the point-form faces, and blocks the eyes, for the forward kernel)."""
