"""`best_view` in a region (issue 18): is its exact value at least as good as the best of
many random valid exact poses in that region, and does every returned eye keep the
clearance?

On the built-in town, region: the streets' air (x and z over the whole town, y from 0.3
to 12 m). One `FreeModel` is built (timed) and shared by the searches of every measure.
The competitors are ``--poses`` random valid poses (fov 60, eyes uniform in the region,
kept where they are in free space at the clearance; seeded), scored by the converged exact
pass, in two families: directions uniform on the sphere, and directions of a walker (the
vertical component a third, as `bench/interior_exact.random_poses`). Per measure: the
search's exact value and error estimate, the best random pose's of each family, and the
margin (positive: the search is better) as a percentage of the random poses' range; the
returned eye's exact distance to the nearest surface against the clearance.

Run: ``python bench/free_best_view.py [--poses 2000] [--crown 2]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table  # noqa: E402

import vpq_jax as vq  # noqa: E402
from vpq_jax._geometry._town import BLOCK, BLOCKS, STREET  # noqa: E402
from vpq_jax._soft._free import FreeModel  # noqa: E402

MEASURES = (("kl", False), ("entropy", True), ("entropy_background", True))


def random_valid_poses(
    mesh: vq.Mesh, region: tuple, n: int, clearance: float, walker: bool, seed: int
) -> list:
    rng = np.random.default_rng(seed)
    poses: list = []
    while len(poses) < n:
        eyes = rng.uniform(region[0], region[1], size=(256, 3))
        for e in eyes[vq.free_space(mesh, eyes).clear(clearance)]:
            d = rng.standard_normal(3)
            if walker:
                d[1] *= 0.3
            poses.append(vq.Pose(e, d, fov=60.0))
    return poses[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=2000)
    ap.add_argument("--crown", type=int, default=2)
    opts = ap.parse_args()
    from vpq_jax._geometry._town import town

    mesh = vq.load_mesh(town(crown=opts.crown), name=f"town (crown {opts.crown})")
    half = 0.5 * (BLOCKS * BLOCK + (BLOCKS + 1) * STREET)
    region = (np.array([-half, 0.3, -half]), np.array([half, 12.0, half]))
    clearance = 0.005 * mesh.radius
    t0 = time.perf_counter()
    model = FreeModel.build(mesh, region=region, clearance=clearance)
    build = time.perf_counter() - t0
    families = {}
    t0 = time.perf_counter()
    for walker in (False, True):
        poses = random_valid_poses(mesh, region, opts.poses, clearance, walker, seed=11 + walker)
        families["walker" if walker else "uniform"] = [
            vq.view_measures(mesh, vq.exact_view(mesh, p)) for p in poses
        ]
    t_random = time.perf_counter() - t0
    rows = []
    for name, maximise in MEASURES:
        t0 = time.perf_counter()
        r = vq.best_view(mesh, name, region=region, clearance=clearance, model=model)
        secs = time.perf_counter() - t0
        gap = float(vq.free_space(mesh, r.pose.eye[None]).distance[0])
        row = [name, f"{r.exact_value:.4f} ± {r.exact_error:.1e}"]
        for fam in ("uniform", "walker"):
            v = np.array([m[name] for m in families[fam] if m["visible_faces"] > 0])
            best = v.max() if maximise else v.min()
            margin = (r.exact_value - best) if maximise else (best - r.exact_value)
            row += [f"{best:.4f}", f"{100 * margin / (v.max() - v.min()):+.2f}"]
        row += [f"{gap / clearance:.2f}", f"{secs:.1f}"]
        rows.append(row)
    print(
        f"{mesh.name}: {mesh.num_faces} faces; model build {build:.1f} s "
        f"({model.probes.shape[0]} probes); {2 * opts.poses} random exact poses "
        f"{t_random:.1f} s; clearance {clearance:.3g}\n"
    )
    head = ["measure", "search (exact ± error)", "best uniform", "margin % of range",
            "best walker", "margin % of range", "eye gap / clearance", "search s"]  # fmt: skip
    print(markdown_table(head, rows))


if __name__ == "__main__":
    main()
