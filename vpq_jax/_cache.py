"""JAX's persistent compilation cache for vpq_jax's jitted searches.

Compiling the vmapped multi-start search takes seconds (XLA on CPU), the search itself
often less. JAX can keep compiled programs on disk and reuse them in later processes for
the same shapes and options, which is what a command line tool run again on the same mesh
needs. The ``vpq`` command turns it on (`enable_compilation_cache` with the default
directory) unless ``VPQ_COMPILATION_CACHE=0``; library users call it themselves, since the
setting is global to JAX.
"""

from __future__ import annotations

import os
from pathlib import Path

MIN_COMPILE_SECONDS = 0.2  # cache only programs that took at least this long to compile


def default_cache_dir() -> Path:
    """``$VPQ_CACHE_DIR``, else ``$XDG_CACHE_HOME/vpq_jax/jax``, else ``~/.cache/vpq_jax/jax``."""
    if os.environ.get("VPQ_CACHE_DIR"):
        return Path(os.environ["VPQ_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vpq_jax" / "jax"


def enable_compilation_cache(path: str | os.PathLike[str] | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default
    `default_cache_dir`) and return the directory in use. If a cache directory is already
    configured (by the user or an earlier call) it is left as it is and returned."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    d = Path(path) if path is not None else default_cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return d
