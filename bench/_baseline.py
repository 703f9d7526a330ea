"""The host backend of an earlier commit, loaded next to the current one in this process, so
that a benchmark can time the old kernels against the new ones as a ratio measured under the
same machine load (the package keeps no dead copy of the old kernels for this).

``baseline_host_model(model, ref)`` extracts ``vpq_jax/`` at ``ref`` (``git archive``) into
a cache directory under the name ``vpq_jax_<short hash>`` (its imports are relative, so it
imports as a package of its own; numba caches its kernels there too) and returns that
version's ``HostModel.of(model)``, whose ``sums(eyes, scales)`` is the old sweep's sums.
"""

from __future__ import annotations

import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
CACHE = Path(tempfile.gettempdir()) / "vpq_bench_baseline"


def resolve(ref: str) -> str:
    """The full commit hash of ``ref`` in this repository."""
    out = subprocess.run(
        ["git", "rev-parse", "--verify", f"{ref}^{{commit}}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


def baseline_package(ref: str) -> str:
    """Import ``vpq_jax`` at ``ref`` as a package of its own; returns its name."""
    commit = resolve(ref)
    name = f"vpq_jax_{commit[:10]}"
    root = CACHE / commit[:10]
    if not (root / name / "__init__.py").is_file():
        tar = subprocess.run(
            ["git", "archive", "--format=tar", commit, "vpq_jax"],
            cwd=REPO,
            capture_output=True,
            check=True,
        ).stdout
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=root) as tmp:
            with tarfile.open(fileobj=io.BytesIO(tar)) as t:
                t.extractall(tmp, filter="data")
            try:
                (Path(tmp) / "vpq_jax").rename(root / name)
            except OSError:  # another process extracted it first
                if not (root / name / "__init__.py").is_file():
                    raise
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    importlib.import_module(name)
    return name


def baseline_host_model(model: Any, ref: str) -> Any:
    """``HostModel.of(model)`` of the host backend at ``ref`` (the old kernels)."""
    pkg = baseline_package(ref)
    return importlib.import_module(f"{pkg}._soft._backend._host_sums").HostModel.of(model)
