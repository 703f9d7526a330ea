"""What the converged exact pass costs, against the biased 512^2 item buffer it replaces,
in the same process (issue 15's cost bounds).

* sweep: the equivalent of ``vpq sphere MESH --views 642`` through the API: ``exact_sweep``
  over 642 Fibonacci eyes at 3 radii, at ``resolution=512`` without error estimates (the
  old default) and at the default ``"auto"`` with them. Each is run ``--repeats`` times,
  alternating; medians. The bound: auto <= 2.5 x 512^2.
* cli: the command itself, ``vpq sphere MESH --views 642`` from a fresh process (start-up,
  loading, compiling and writing included), with the code of ``--baseline-src`` (a
  checkout of the revision whose biased sweep the bound is stated against: issue 15 was
  filed at c8be4ef, whose ``sphere`` cast a 512^2 item buffer on one core; ``git worktree
  add DIR c8be4ef``) and with this checkout's default ``auto`` (this checkout's
  ``--resolution 512`` also estimates that image's error, so it computes the converged
  values too: the sweep rows above time the bare 512^2 pass); alternating, ``--repeats``
  times, medians; ratios against the baseline revision. Skipped without
  ``--baseline-src``.
* rescore: the re-scoring stage of ``best_view`` (its ``timings["rescore"]``: the exact
  values of its candidates, converged, with errors; the first exact view of the mesh,
  which builds the Embree scene and the converged pass's geometry, included) against the
  same number of 512^2 views with ``view_measures(errors=False)``, scene included, in a
  fresh renderer. The bound: <= 2 s on lucy.

Run: ``python bench/exact_cost.py [--mesh lucy.obj] [--views 642] [--repeats 1]
[--skip-sweep] [--skip-rescore] [--baseline-src DIR]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

import vpq_jax  # noqa: E402
from vpq_jax._exact import _view as _exact  # noqa: E402


def fresh(mesh: vpq_jax.Mesh) -> None:
    """Forget ``mesh``'s cached Embree scene and geometry (so that they are built again)."""
    _exact._RENDERERS.pop(mesh, None)


def sweep_rows(mesh: vpq_jax.Mesh, views: int, repeats: int) -> list[list]:
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(views))
    vpq_jax.view_measures(mesh, vpq_jax.exact_view(mesh, eyes[0]))  # compiled, built
    times: dict[str, list[float]] = {"512": [], "auto": []}
    for _ in range(repeats):
        for name, kw in (("512", {"resolution": 512, "errors": False}), ("auto", {})):
            t = time.perf_counter()
            vpq_jax.exact_sweep(mesh, eyes, **kw)
            times[name].append(time.perf_counter() - t)
    return _rows(f"sweep, {views} views", views, {BASE: times["512"], AUTO: times["auto"]}, 1)


BASE, AUTO = "512² item buffer", "auto (converged, errors)"


def _rows(stage: str, views: int, times: dict[str, list[float]], digits: int) -> list[list]:
    """The table rows of one stage: each run's median seconds, per view, and as a ratio to
    the first run's."""
    med = {name: float(np.median(t)) for name, t in times.items()}
    base = next(iter(med.values()))
    return [
        [stage, name, f"{t:.{digits}f}", f"{1000 * t / views:.0f}", f"{t / base:.2f}"]
        for name, t in med.items()
    ]


def rescore_rows(mesh: vpq_jax.Mesh, repeats: int) -> list[list]:
    auto, base = [], []
    for _ in range(repeats):
        fresh(mesh)
        res = vpq_jax.best_view(mesh)
        auto.append(res.timings["rescore"])
        fresh(mesh)
        t = time.perf_counter()
        for e in res.candidate_eyes:
            vpq_jax.view_measures(mesh, vpq_jax.exact_view(mesh, e, resolution=512), errors=False)
        base.append(time.perf_counter() - t)
    n = len(res.candidate_eyes)
    return _rows(f"best_view re-score, {n} views", n, {BASE: base, AUTO: auto}, 2)


def _cli_seconds(src: Path, mesh: str, views: int) -> float:
    """Wall seconds of ``vpq sphere`` run from the code at ``src`` in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(src))
    code = "import sys; from vpq_jax._cli._main import main; sys.exit(main())"
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-c", code, "sphere", mesh, "--views", str(views), "--quiet"]
        t = time.perf_counter()
        subprocess.run([*cmd, "--out", out], env=env, check=True, capture_output=True, cwd=out)
        return time.perf_counter() - t


def cli_rows(mesh: str, views: int, repeats: int, baseline: Path) -> list[list]:
    runs = {
        "baseline revision (512², its default)": baseline,
        "this checkout, auto (converged, errors)": Path(__file__).resolve().parents[1],
    }
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeats):
        for name, src in runs.items():
            times[name].append(_cli_seconds(src, mesh, views))
    return _rows(f"vpq sphere --views {views}", views, times, 1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=str(SHARED_MESHES / "lucy.obj"))
    ap.add_argument("--views", type=int, default=642)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-rescore", action="store_true")
    ap.add_argument("--baseline-src", type=Path, help="checkout of the baseline revision")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    mesh = vpq_jax.load_mesh(args.mesh)
    rows = []
    if not args.skip_rescore:
        rows += rescore_rows(mesh, args.repeats)
    if not args.skip_sweep:
        rows += sweep_rows(mesh, args.views, args.repeats)
    if args.baseline_src is not None:
        path = str(Path(args.mesh).resolve())
        rows += cli_rows(path, args.views, args.repeats, args.baseline_src)
    print(f"{mesh.name} ({mesh.num_faces} faces), medians of {args.repeats}")
    print(markdown_table(["stage", "exact pass", "seconds", "ms/view", "ratio"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
