"""What the converged exact pass costs, against the biased 512^2 item buffer it replaces,
in the same process (issue 15's cost bounds).

* sweep: the equivalent of ``vpq sphere MESH --views 642`` through the API: ``exact_sweep``
  over 642 Fibonacci eyes at 3 radii, at ``resolution=512`` without error estimates (the
  old default) and at the default ``"auto"`` with them. Each is run ``--repeats`` times,
  alternating; medians. The bound: auto <= 2.5 x 512^2.
* rescore: the re-scoring stage of ``best_view`` (its ``timings["rescore"]``: the exact
  values of its candidates, converged, with errors; the first exact view of the mesh,
  which builds the Embree scene and the converged pass's geometry, included) against the
  same number of 512^2 views with ``view_measures(errors=False)``, scene included, in a
  fresh renderer. The bound: <= 2 s on lucy.

Run: ``python bench/exact_cost.py [--mesh lucy.obj] [--views 642] [--repeats 1]
[--skip-sweep] [--skip-rescore]``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

import vpq_jax  # noqa: E402
from vpq_jax import _exact  # noqa: E402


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
    t512, tauto = float(np.median(times["512"])), float(np.median(times["auto"]))
    stage = f"sweep, {views} views"
    return [
        [stage, "512² item buffer", f"{t512:.1f}", f"{1000 * t512 / views:.0f}", "1.00"],
        [stage, "auto (converged, errors)", f"{tauto:.1f}",
         f"{1000 * tauto / views:.0f}", f"{tauto / t512:.2f}"],
    ]  # fmt: skip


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
    ta, tb = float(np.median(auto)), float(np.median(base))
    stage = f"best_view re-score, {n} views"
    return [
        [stage, "512² item buffer", f"{tb:.2f}", f"{1000 * tb / n:.0f}", "1.00"],
        [stage, "auto (converged, errors)", f"{ta:.2f}",
         f"{1000 * ta / n:.0f}", f"{ta / tb:.2f}"],
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", default=str(SHARED_MESHES / "lucy.obj"))
    ap.add_argument("--views", type=int, default=642)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--skip-rescore", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    mesh = vpq_jax.load_mesh(args.mesh)
    rows = []
    if not args.skip_rescore:
        rows += rescore_rows(mesh, args.repeats)
    if not args.skip_sweep:
        rows += sweep_rows(mesh, args.views, args.repeats)
    print(f"{mesh.name} ({mesh.num_faces} faces), medians of {args.repeats}")
    print(markdown_table(["stage", "exact pass", "seconds", "ms/view", "ratio"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
