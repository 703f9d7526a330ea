"""JAX's persistent compilation cache for vpq_jax's jitted searches.

Compiling the vmapped multi-start search takes seconds (XLA on CPU), the search itself
often less. JAX can keep compiled programs on disk and reuse them in later processes for
the same shapes and options, which is what a command line tool run again on the same mesh
needs. The ``vpq`` command turns it on (`enable_compilation_cache` with the default
directory) unless ``VPQ_COMPILATION_CACHE=0``; library users call it themselves, since the
setting is global to JAX.

AVX-512 hosts. XLA:CPU (jaxlib 0.10) records the target machine's features with every
compiled program and checks them when it loads one from the cache: each recorded
``+feature`` must be a feature of the host CPU, else it logs a multi-kilobyte error that
warns of SIGILL. On a host with AVX-512 it adds two LLVM tuning flags to the recorded
features, ``+prefer-no-gather`` and ``+prefer-no-scatter`` (`EnableFeaturesIfAVX512` in
xla/backends/cpu/target_machine_options.cc), which no host lists, so every load from the
cache fails that check even on the machine that wrote the entry (openxla/xla#44565). XLA
adds them only when AVX-512 is enabled for code generation, so on such hosts
`enable_compilation_cache` caps XLA's instruction set at AVX2 (``--xla_cpu_max_isa=AVX2``
in ``XLA_FLAGS``, unless the user set a cap): the programs then record only features the
host has, and load silently. The flag must be in place before JAX starts its CPU backend;
if that has already happened, the cache is left off (None is returned) rather than filled
with programs whose every load would print the error.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

from ._internal import backends_started as _backends_started  # a seam tests replace

MIN_COMPILE_SECONDS = 0.2  # cache only programs that took at least this long to compile
AVX512_CAP = "AVX2"  # XLA's instruction-set cap on AVX-512 hosts (see the module docstring)
_MAX_ISA = "--xla_cpu_max_isa"


def default_cache_dir() -> Path:
    """``$VPQ_CACHE_DIR``, else ``$XDG_CACHE_HOME/vpq_jax/jax``, else ``~/.cache/vpq_jax/jax``."""
    if os.environ.get("VPQ_CACHE_DIR"):
        return Path(os.environ["VPQ_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vpq_jax" / "jax"


def enable_compilation_cache(path: str | os.PathLike[str] | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default
    `default_cache_dir`) and return the directory in use. If a cache directory is already
    configured (by the user or an earlier call) it is left as it is and returned. On an
    AVX-512 host, call it before JAX's first computation (see the module docstring);
    afterwards it returns None and leaves the cache off."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    flags = os.environ.get("XLA_FLAGS", "")
    wanted = xla_flags_for_cache(flags, _host_cpu_flags(), platform.machine())
    if wanted != flags:
        if _backends_started():
            return None  # too late for the cap: keep these programs out of the cache
        os.environ["XLA_FLAGS"] = wanted
    d = Path(path) if path is not None else default_cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return d


def xla_flags_for_cache(xla_flags: str, cpu_flags: frozenset[str], machine: str) -> str:
    """``xla_flags`` (the value of ``XLA_FLAGS``) with ``--xla_cpu_max_isa=AVX2`` added if
    the host is x86-64 with AVX-512 (``cpu_flags``: the flags of /proc/cpuinfo) and no cap
    is set already; otherwise unchanged."""
    x86 = machine.lower() in ("x86_64", "amd64")
    if not x86 or not any(f.startswith("avx512") for f in cpu_flags):
        return xla_flags
    if any(f == _MAX_ISA or f.startswith(_MAX_ISA + "=") for f in xla_flags.split()):
        return xla_flags
    return f"{xla_flags} {_MAX_ISA}={AVX512_CAP}".strip()


def _host_cpu_flags() -> frozenset[str]:
    """The CPU flags the kernel reports (the first processor's), empty if unknown."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key.strip() == "flags":
                    return frozenset(value.split())
    except OSError:
        pass
    return frozenset()
