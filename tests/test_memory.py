"""Bounded sizes (issue 14 item 11): memory estimates against the peaks tracemalloc measures,
refusals before allocating, the bound on n in select_views, MemoryError in the CLI."""

from __future__ import annotations

import gc
import os
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import trimesh

import vpq_jax as vq
import vpq_jax._cli._common
from vpq_jax import _memory
from vpq_jax._cli._main import main
from vpq_jax._exact._view import exact_view_bytes
from vpq_jax._memory import Available, MemoryLimitError
from vpq_jax._search._select import MAX_N, check_selection

ROOT = Path(__file__).resolve().parents[1]


def _traced_peak(fn) -> int:
    """Peak bytes that numpy allocates while ``fn()`` runs (tracemalloc traces every
    numpy buffer; the independent measure the estimates are checked against)."""
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        fn()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def _assert_estimate(estimate: int, peak: int) -> None:
    # never below the measured peak, and not far above it (the margin is 10%)
    assert peak <= estimate <= 1.35 * peak, (estimate, peak, estimate / peak)


def test_sphere_points_estimate() -> None:
    n = 300_000
    _assert_estimate(_memory.sphere_points_bytes(n), _traced_peak(lambda: vq.sphere_points(n)))


@pytest.mark.parametrize(
    "subdivisions, eye, resolution, tight",
    [
        (5, (1.2, 0.3, 0.2), 2048, True),  # the image full of mesh: the per-pixel terms
        (7, (3.0, 2.0, 1.0), 256, True),  # 327680 faces: the per-face tables
        (1, (3.0, 2.0, 1.0), 640, False),  # a mesh on part of the image: above, not tight
    ],
)
def test_exact_view_estimate(subdivisions: int, eye: tuple, resolution: int, tight: bool) -> None:
    # a new Mesh has a new renderer: this is a first view, which builds its tables; the
    # kernels it calls are compiled (or loaded from numba's cache) first, on another mesh:
    # numba's own first-use allocations are not the view's
    vq.exact_view(vq.load_mesh(trimesh.creation.icosphere(1)), np.array(eye), resolution=64)
    mesh = vq.load_mesh(trimesh.creation.icosphere(subdivisions))
    peak = _traced_peak(lambda: vq.exact_view(mesh, np.array(eye), resolution=resolution))
    estimate = exact_view_bytes(resolution, mesh.num_faces)
    if tight:
        _assert_estimate(estimate, peak)
    else:
        assert peak <= estimate <= 2.0 * peak, (estimate, peak)


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "open"])
def test_soft_build_estimate(closed: bool) -> None:
    sphere = trimesh.creation.icosphere(3)  # 1280 faces
    tm = sphere if closed else trimesh.Trimesh(sphere.vertices, sphere.faces[:1000])
    mesh = vq.load_mesh(tm)
    samples, points = 900, 8192
    vq.SoftModel.build(mesh, samples=20, points=512)  # Embree scene and imports first
    peak = _traced_peak(lambda: vq.SoftModel.build(mesh, samples=samples, points=points))
    estimate = _memory.soft_build_bytes(mesh.num_faces, samples, points)
    if closed:  # the estimate is an open mesh's, the worst case: above, not tight
        assert peak <= estimate <= 1.5 * peak, (estimate, peak)
    else:
        _assert_estimate(estimate, peak)


@pytest.fixture
def one_gib(monkeypatch):
    """The process has 1 GiB available, whatever the machine."""
    monkeypatch.setattr(_memory, "available", lambda: Available(2**30, "a test limit"))


def test_require_names_need_and_limit(one_gib) -> None:
    _memory.require(2**30, "this")  # exactly what is available fits
    with pytest.raises(
        MemoryLimitError,
        match=r"^that needs about 1\.5 GiB of memory, but only 1\.0 GiB is available "
        r"\(a test limit\)$",
    ):
        _memory.require(3 * 2**29, "that")


def test_api_refuses_before_allocating(one_gib) -> None:
    mesh = vq.load_mesh(trimesh.creation.box())
    with pytest.raises(MemoryLimitError, match=r"a sphere of 1000000000 points needs about"):
        vq.sphere_points(10**9)
    with pytest.raises(MemoryLimitError, match=r"an exact view of 16384x16384 pixels needs"):
        vq.exact_view(mesh, np.array([3.0, 2.0, 1.0]), resolution=16384)
    with pytest.raises(MemoryLimitError, match=r"an exact view of 12288x12288 pixels needs"):
        vq.exact_sweep(mesh, np.array([[3.0, 2.0, 1.0]]), resolution=12288)
    with pytest.raises(
        MemoryLimitError, match=r"a soft model of 12 faces with 1000000000 sample views .*needs"
    ):
        vq.SoftModel.build(mesh, samples=10**9)


def test_available_is_the_least_limit(monkeypatch) -> None:
    monkeypatch.setattr(_memory, "_meminfo", lambda: Available(8 * 2**30, "meminfo"))
    monkeypatch.setattr(_memory, "_cgroup", lambda: Available(3 * 2**30, "cgroup"))
    monkeypatch.setattr(_memory, "_address_space", lambda: None)
    assert _memory.available() == Available(3 * 2**30, "cgroup")
    monkeypatch.setattr(_memory, "_cgroup", lambda: None)
    assert _memory.available() == Available(8 * 2**30, "meminfo")
    monkeypatch.setattr(_memory, "_meminfo", lambda: None)
    assert _memory.available() is None  # nothing known: nothing refused
    _memory.require(2**50, "anything")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_address_space_limit_is_read() -> None:
    """In a child with RLIMIT_AS = 3 GiB, the headroom is 3 GiB minus its VmSize."""
    code = (
        "import resource; hard = resource.getrlimit(resource.RLIMIT_AS)[1]; "
        "resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, hard)); "
        "from vpq_jax import _memory; a = _memory._address_space(); "
        "vm = _memory._kib_field(open('/proc/self/status').read(), 'VmSize'); "
        "print(a.bytes, vm)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    headroom, vm = map(int, out.stdout.split())
    assert 0 <= 3 * 2**30 - headroom - vm < 2**24  # VmSize may grow between the reads


def _run_limited(argv: list[str], limit: int) -> subprocess.CompletedProcess:
    """``vpq argv`` in a child whose address space is limited to ``limit`` bytes (set by
    the child itself before it imports anything: a preexec_fn would fork this
    multithreaded process)."""
    code = (
        "import resource, sys; hard = resource.getrlimit(resource.RLIMIT_AS)[1]; "
        f"resource.setrlimit(resource.RLIMIT_AS, ({limit}, hard)); "
        "from vpq_jax._cli._main import main; sys.exit(main(sys.argv[1:]))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "VPQ_COMPILATION_CACHE": "0"}
    return subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env, timeout=300
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS and /proc")
@pytest.mark.parametrize(
    "argv, estimate, limit",
    [
        # the tiled exact pass holds the item buffer and a few tiles: 16384^2 (~2.4 GiB
        # estimated, 1.2 GB measured) fits under 6 GiB now, so the case runs under 2.5 GiB
        (
            ["measure", "{mesh}", "--eye", "3,2,1", "--resolution", "16384"],
            exact_view_bytes(16384, 12),
            5 * 2**29,
        ),
        (
            ["sphere", "{mesh}", "--views", "1000000000", "--out", "{out}", "--quiet"],
            _memory.sphere_points_bytes(10**9),
            6 * 2**30,
        ),
        (
            ["verify", "{mesh}", "--samples", "1000000000", "--out", "{out}", "--quiet"],
            _memory.soft_build_bytes(12, 10**9, 8192),
            6 * 2**30,
        ),
    ],
    ids=["measure-16384", "sphere-1e9-views", "verify-1e9-samples"],
)
def test_cli_refuses_under_an_address_space_limit(tmp_path: Path, argv, estimate, limit) -> None:
    """The issue's cases under an address-space limit (6 GiB, the issue's): one line naming
    the memory needed, exit 2 (they were MemoryError tracebacks), and no output left."""
    mesh = tmp_path / "box.obj"
    trimesh.creation.box().export(mesh)
    out = tmp_path / "out"
    run = _run_limited([a.format(mesh=mesh, out=out) for a in argv], limit)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), run.stderr
    need = re.escape(_memory.format_bytes(estimate))
    assert re.search(
        rf"needs about {need} of memory, but only [\d.]+ [GM]iB is available", lines[0]
    ), lines[0]
    assert not out.exists()


def test_cli_memory_error_is_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    def load(spec):
        raise MemoryError

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    argv = ["measure", "x.obj", "--eye", "3,2,1"]
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: out of memory"), lines


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"n": MAX_N + 1}, r"n = 65 views is more than max_n = 64.*raise max_n \(--max-n\)"),
        ({"n": 10000, "max_n": 20000}, r"n = 10000 views is more than the 2562 candidates"),
        ({"n": 13, "candidates": 12}, r"n = 13 views is more than the 12 candidates"),
        ({"threshold": 0.1, "max_views": 100}, r"max_views = 100 is more than max_n = 64"),
        ({"n": 2, "max_n": 0}, r"max_n must be an integer >= 1, got 0"),
    ],
)
def test_select_bounds_n(kwargs, pattern) -> None:
    mesh = vq.load_mesh(trimesh.creation.box())
    with pytest.raises(vq.VPQError, match=pattern):
        vq.select_views(mesh, **kwargs)  # refused before any work


def test_select_bound_can_be_raised() -> None:
    check_selection(100, None, 12, 2562, max_n=100)  # no error
    check_selection(None, 0.1, 100, 2562, max_n=100)


def test_cli_select_n_bound(tmp_path: Path, monkeypatch, capsys) -> None:
    def load(spec):
        raise RuntimeError("work started before n was checked")

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    out = tmp_path / "o"
    assert main(["select", "box.obj", "--n", "10000", "--out", str(out), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and re.search(r"n = 10000 views is more than max_n = 64", lines[0])
    assert not out.exists()


def test_return_large_frees_fixes_the_mmap_threshold() -> None:
    """On glibc, after `return_large_frees` (called first thing, as `vpq` does) a freed
    array above the threshold leaves the resident set at once, every time; elsewhere it
    says it did nothing. In a fresh process: in one that has already freed large blocks
    into its heap, malloc serves the next ones from those (so `vpq` calls it before any
    work)."""
    import platform

    child = """
import os, sys, numpy as np
from vpq_jax._memory import MMAP_THRESHOLD, return_large_frees
done = return_large_frees()
def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
size = 2 * MMAP_THRESHOLD
out = []
for _ in range(3):
    a = np.ones(size, np.uint8)
    before = resident()
    del a
    out.append((before - resident()) / size)
print(done, *out)
"""
    res = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    done, *freed = res.stdout.split()
    if platform.libc_ver()[0] != "glibc":
        assert done == "False"
        return
    # without the call: 1.0, then 0.0 and 0.0 (measured): the first free raises glibc's
    # threshold above 8 MiB and the next arrays stay in the heap
    assert done == "True" and all(float(x) > 0.9 for x in freed), res.stdout
