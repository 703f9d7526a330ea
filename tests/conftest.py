"""Test configuration: float64 on (as optimistix/diffrax tests do), shared helpers."""

import os
from pathlib import Path

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
# the CLI turns on JAX's persistent compilation cache; tests must not write to ~/.cache
os.environ.setdefault("VPQ_COMPILATION_CACHE", "0")

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"

# Scheduling. The suite runs under pytest-xdist with --dist loadfile (pyproject addopts):
# each file is a unit that one worker runs. By default xdist hands out the files with the
# most tests first; the notebooks' file has 12 tests but takes ~5 minutes on 2 cores, so it
# started among the last and ran alone at the end of the run. Instead the files are handed
# out in collection order, arranged here with the slowest first (longest processing time
# first), then the others in their usual order. Ranked by a 2-worker run's per-file totals;
# a stale ranking costs only balance, never a test.
SLOW_FILES_FIRST = (
    "test_notebooks.py",
    "test_batch.py",
    "test_path.py",
    "test_kernel.py",
    "test_free.py",
    "test_free_search.py",
    "test_pose.py",
    "test_best_view.py",
    "test_empty_views.py",
    "test_soft.py",
    "test_cli.py",
    "test_select.py",
    "test_cli_path.py",
    "test_hostile.py",
    "test_converged.py",
    "test_memory.py",
)


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config.option, "loadscopereorder"):  # xdist: keep the order below
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(SLOW_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable


# Tolerances per dtype (jax-md `test_util.py` style): absolute tolerance for O(1) values.
TOL = {np.dtype(np.float32): 1e-5, np.dtype(np.float64): 1e-12}


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ../shared/meshes, skipping the test when it is absent."""
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"{path} not available")
    return path


def triangle_solid_angle(eye: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Solid angle of triangles (F,3,3) seen from ``eye``, float64 numpy.

    Van Oosterom & Strackee, IEEE Trans. Biomed. Eng. 30(2), 1983:
    tan(Omega/2) = |a.(b x c)| / (abc + (a.b)c + (a.c)b + (b.c)a), a, b, c = vertex - eye.
    Independent of vpq_jax's implementation on purpose.
    """
    r = tri - eye
    a, b, c = r[:, 0], r[:, 1], r[:, 2]
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", a, c) * lb
        + np.einsum("ij,ij->i", b, c) * la
    )
    return 2.0 * np.arctan2(num, den)
