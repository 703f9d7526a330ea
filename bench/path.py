"""Camera paths on real meshes: the acceptance table of the path issue.

For each mesh (default: lucy.obj, armadillo.obj, testscene_flat.ply from ../shared/meshes):

1. ``select_views`` picks 6 views; ``camera_path`` (120 frames, closed, default weights)
   starts from the great-circle tour through them and optimises it. Both the tour and the
   path are re-scored exactly (512^2 item buffers): mean exact KL per frame, mean squared
   second difference of the eyes, longest step over the median step, and the fraction of
   the surface area seen by the whole path against that seen by the 6 views.
2. ``smooth_path`` on the tour with Gaussian noise of sigma = 5 % of the viewpoint sphere's
   radius added to every eye (seed 0): the mean squared second difference of the noisy
   input over that of the result, and the change of the mean exact KL per frame.

Run it alone on a quiet machine: ``python bench/path.py`` (about 10 minutes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from _common import SHARED_MESHES, markdown_table

MESHES = ("lucy.obj", "armadillo.obj", "testscene_flat.ply")
FRAMES = 120
VIEWS = 6
NOISE = 0.05  # of the viewpoint sphere's radius (3 bounding radii), per coordinate


def run_mesh(path: Path, frames: int) -> list:
    import vpq_jax as vq
    from vpq_jax._exact._view import exact_view
    from vpq_jax._path._exact import seen_fraction
    from vpq_jax._path._terms import mean_squared_second_difference as msd
    from vpq_jax._search._best_view import build_model

    mesh = vq.load_mesh(path)
    t0 = time.perf_counter()
    model = build_model(mesh)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    sel = vq.select_views(mesh, n=VIEWS, model=model)
    t_select = time.perf_counter() - t0
    seen_sel = seen_fraction(mesh, np.stack([exact_view(mesh, e).pixel_counts for e in sel.eyes]))

    t0 = time.perf_counter()
    p = vq.camera_path(mesh, views=sel, frames=frames, model=model, exact_initial=True)
    t_path = time.perf_counter() - t0
    kl0, kl1 = p.initial_exact["kl"].mean(), p.exact["kl"].mean()
    r0, r1 = msd(p.initial_eyes, True), msd(p.eyes, True)
    step = np.linalg.norm(np.roll(p.eyes, -1, 0) - p.eyes, axis=1)
    long_step = step.max() / np.median(step)
    seen = p.coverage[-1]

    rng = np.random.default_rng(0)
    sigma = NOISE * 3.0 * mesh.radius
    noisy = p.initial_eyes + sigma * rng.standard_normal(p.initial_eyes.shape)
    t0 = time.perf_counter()
    s = vq.smooth_path(mesh, noisy, closed=True, model=model, exact_initial=True)
    t_smooth = time.perf_counter() - t0
    n0, n1 = msd(noisy, True), msd(s.eyes, True)
    skl0, skl1 = s.initial_exact["kl"].mean(), s.exact["kl"].mean()
    change = 100 * (skl1 - skl0) / skl0
    return [
        path.name,
        mesh.num_faces,
        f"{p.status} {p.iterations}",
        f"{kl0:.4f}",
        f"{kl1:.4f}",
        "yes" if kl1 < kl0 else "NO",
        f"{r0 / r1:.1f}",
        "yes" if r0 / r1 >= 5 else "NO",
        f"{long_step:.2f}",
        "yes" if long_step <= 3 else "NO",
        f"{100 * seen_sel:.2f}",
        f"{100 * seen:.2f}",
        "yes" if seen >= seen_sel else "NO",
        f"{s.status} {s.iterations}",
        f"{n0 / n1:.1f}",
        "yes" if n0 / n1 >= 10 else "NO",
        f"{skl0:.4f}",
        f"{skl1:.4f}",
        f"{change:+.2f}",
        "yes" if change <= 2 else "NO",
        f"{t_build:.1f}",
        f"{t_select:.1f}",
        f"{t_path:.1f}",
        f"{t_smooth:.1f}",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=str(SHARED_MESHES))
    ap.add_argument("--only", nargs="*", help="mesh file names (default: the issue's three)")
    ap.add_argument("--frames", type=int, default=FRAMES)
    a = ap.parse_args()
    d = Path(a.meshes)
    names = a.only or MESHES
    missing = [n for n in names if not (d / n).is_file()]
    if missing:
        sys.exit(f"path bench: meshes not found in {d}: {', '.join(missing)}")
    import jax

    print(f"jax {jax.__version__}, devices {jax.devices()}; {a.frames} frames, {VIEWS} views")
    rows = [run_mesh(d / n, a.frames) for n in names]
    headers = [
        "mesh",
        "faces",
        "path status steps",
        "tour KL",
        "path KL",
        "lower",
        "tour/path msd2",
        ">= 5",
        "max/median step",
        "<= 3",
        "seen by views %",
        "seen by path %",
        ">=",
        "smooth status steps",
        "noisy/smoothed msd2",
        ">= 10",
        "noisy KL",
        "smoothed KL",
        "KL change %",
        "<= 2 %",
        "build s",
        "select s",
        "path s",
        "smooth s",
    ]
    print(markdown_table(headers, rows))


if __name__ == "__main__":
    main()
