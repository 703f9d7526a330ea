"""The persistent compilation cache (issue 14 item 12): a second CLI run prints nothing, and
on AVX-512 hosts XLA's instruction set is capped so that cached programs record only
features the host has (see vpq_jax/_cache.py)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from vpq_jax._cache import AVX512_CAP, xla_flags_for_cache

ROOT = Path(__file__).resolve().parents[1]
AVX512_HOST = frozenset({"sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl"})
AVX2_HOST = frozenset({"sse4_2", "avx", "avx2", "fma"})


def _vpq(cache: Path, argv: list[str], setup: str = "pass") -> subprocess.CompletedProcess:
    """``vpq argv`` in a new process with the cache in ``cache``, every program cached
    however fast it compiled (so that the run does not depend on the machine's speed),
    after the Python statements ``setup``."""
    code = (
        f"import sys, vpq_jax._cache as c; c.MIN_COMPILE_SECONDS = 0; {setup}; "
        f"from vpq_jax._cli._main import main; sys.exit(main({argv!r}))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "VPQ_CACHE_DIR": str(cache)}
    env["VPQ_COMPILATION_CACHE"] = "1"  # conftest turns it off for in-process tests
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )


def test_second_run_prints_nothing(tmp_path: Path) -> None:
    """The issue's check: the second `vpq measure demo:mug --eye 3,2,1` loads its programs
    from the cache and prints nothing on stderr (it printed two multi-KB XLA lines)."""
    cache = tmp_path / "cache"
    runs = []
    for _ in range(2):
        run = _vpq(cache, ["measure", "demo:mug", "--eye", "3,2,1"])
        assert run.returncode == 0, run.stderr
        runs.append(run)
        if len(runs) == 1:
            entries = sorted(p.name for p in cache.iterdir())
            assert entries, "the first run cached nothing: the test would prove nothing"
    assert runs[1].stderr == ""
    assert runs[1].stdout == runs[0].stdout  # the same measures from the cached programs
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing compiled again


@pytest.mark.parametrize(
    "flags, cpu, machine, expected",
    [
        ("", AVX512_HOST, "x86_64", f"--xla_cpu_max_isa={AVX512_CAP}"),
        ("--xla_foo=1", AVX512_HOST, "x86_64", f"--xla_foo=1 --xla_cpu_max_isa={AVX512_CAP}"),
        ("--xla_cpu_max_isa=AVX512", AVX512_HOST, "x86_64", "--xla_cpu_max_isa=AVX512"),
        ("", AVX512_HOST, "AMD64", f"--xla_cpu_max_isa={AVX512_CAP}"),
        ("", AVX2_HOST, "x86_64", ""),  # nothing to cap: XLA records no tuning flags
        ("--xla_foo=1", AVX2_HOST, "x86_64", "--xla_foo=1"),
        ("", frozenset({"asimd", "sve"}), "aarch64", ""),
        ("", frozenset(), "x86_64", ""),  # unknown CPU: leave XLA alone
    ],
)
def test_xla_flags_for_cache(flags, cpu, machine, expected) -> None:
    assert xla_flags_for_cache(flags, cpu, machine) == expected


def _recorded_features(cache: Path) -> list[str]:
    """The target machine features XLA recorded in the cache's entries (zlib-compressed
    serialized executables holding the feature string of their compile options)."""
    found = []
    for entry in cache.iterdir():
        try:
            data = zlib.decompress(entry.read_bytes())
        except zlib.error:
            continue
        found += re.findall(rb"[+-][a-z0-9.-]+(?:,[+-][a-z0-9.-]+){10,}", data)
    return sorted({f.decode() for f in found})


def test_the_cap_reaches_xla(tmp_path: Path) -> None:
    """What `enable_compilation_cache` puts in XLA_FLAGS governs the features XLA records,
    as the CLI runs (jax imported first, the cache turned on, then the first program).
    Shown with a cap below this host's instruction set: pretend the host has AVX-512 and
    cap at AVX, and the recorded features must then disable AVX2."""
    cache = tmp_path / "cache"
    pretend = "c._host_cpu_flags = lambda: frozenset({'avx', 'avx2', 'avx512f'}); "
    argv = ["measure", "demo:blocks", "--eye", "3,2,1", "--resolution", "32"]
    run = _vpq(cache, argv, setup=pretend + "c.AVX512_CAP = 'AVX'")
    assert run.returncode == 0, run.stderr
    features = _recorded_features(cache)
    if not features:
        pytest.skip("this jaxlib records no target machine features in its cache entries")
    for feature_string in features:
        recorded = feature_string.split(",")
        assert "-avx2" in recorded and "+avx2" not in recorded, feature_string
        assert "+prefer-no-gather" not in recorded and "+prefer-no-scatter" not in recorded


def test_too_late_for_the_cap_leaves_the_cache_off(tmp_path: Path, monkeypatch) -> None:
    """On an AVX-512 host after JAX has started, the cap cannot apply any more: the cache
    stays off (None) instead of collecting programs whose every load prints the error."""
    import jax

    import vpq_jax._cache as cache

    assert not jax.config.jax_compilation_cache_dir  # conftest: the cache is off in tests
    monkeypatch.setattr(cache, "_host_cpu_flags", lambda: AVX512_HOST)
    monkeypatch.setattr(cache.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(cache, "_backends_started", lambda: True)
    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1")
    assert cache.enable_compilation_cache(tmp_path / "c") is None
    assert not jax.config.jax_compilation_cache_dir
    assert os.environ["XLA_FLAGS"] == "--xla_foo=1"
    assert not (tmp_path / "c").exists()
