"""The exact pass from poses inside a scene: the converged default against Richardson
references, and the honesty of its error estimates (issue 18).

Random poses in the built-in town (eyes uniform over the town up to 12 m, kept where they
are in free space with the default clearance; directions with a third of the vertical
spread; fov uniform in 40-90 degrees; seed 1). For each pose that sees something: the
default ``exact_view`` (converged) with its error estimates, and the reference
v* = v_4096 + (v_4096 - v_2048) / 3 from two item buffers (pixel sums converge as
1/R^2 away from contours). Per measure (KL, and entropy with the sky as background):

* worst error: the largest |v - v*| (nats), and the largest |v - v*| / |v*| (an entropy
  near 0, a frame that one wall fills, makes the relative error large: both are shown);
* covered: poses where |v - v*| <= the estimate + |v* - v_4096| (the reference's own);
* ms/view: the median wall time of the default view.

Run: ``python bench/interior_exact.py [--poses 40]``.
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

MEASURES = (("kl", "KL"), ("entropy_background", "entropy with background"))


def random_poses(mesh: vq.Mesh, n: int, seed: int = 1) -> list:
    half = 0.5 * (BLOCKS * BLOCK + (BLOCKS + 1) * STREET)
    rng = np.random.default_rng(seed)
    poses: list = []
    while len(poses) < n:
        eyes = rng.uniform([-half, 0.3, -half], [half, 12.0, half], size=(50, 3))
        fs = vq.free_space(mesh, eyes)
        for e in eyes[~fs.inside & (fs.distance > 0.005 * mesh.radius)]:
            d = rng.standard_normal(3)
            d[1] *= 0.3
            poses.append(vq.Pose(e, d, fov=float(rng.uniform(40, 90))))
    return poses[:n]


def reference(mesh: vq.Mesh, pose: vq.Pose) -> dict[str, tuple[float, float]]:
    """Per measure: the Richardson reference and its own error |v* - v_4096|."""
    vals = {}
    for res in (2048, 4096):
        v = vq.exact_view(mesh, pose, resolution=res)
        vals[res] = vq.view_measures(mesh, v, errors=False)
    out = {}
    for name, _ in MEASURES:
        a2, a4 = vals[2048][name], vals[4096][name]
        ref = a4 + (a4 - a2) / 3
        out[name] = (ref, abs(ref - a4))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=40)
    opts = ap.parse_args()
    mesh = vq.load_mesh(vq.demo_mesh("town"))
    poses = random_poses(mesh, opts.poses)
    vq.view_measures(mesh, vq.exact_view(mesh, poses[0]))  # scene and programs, untimed
    worst = {n: 0.0 for n, _ in MEASURES}
    worst_abs = {n: 0.0 for n, _ in MEASURES}
    covered = {n: 0 for n, _ in MEASURES}
    times, seen = [], 0
    for pose in poses:
        t0 = time.perf_counter()
        view = vq.exact_view(mesh, pose)
        times.append(time.perf_counter() - t0)
        m = vq.view_measures(mesh, view)
        if not np.isfinite(m["kl"]):
            continue  # a frame that sees nothing has no distribution
        seen += 1
        for name, (ref, own) in reference(mesh, pose).items():
            err = abs(m[name] - ref)
            worst[name] = max(worst[name], err / max(abs(ref), 1e-12))
            worst_abs[name] = max(worst_abs[name], err)
            covered[name] += err <= m[f"{name}_error"] + own
    rows = [
        [
            label,
            f"{worst_abs[n]:.2e}",
            f"{100 * worst[n]:.3f} %",
            f"{covered[n]}/{seen}",
            f"{1e3 * np.median(times):.0f}",
        ]  # fmt: skip
        for n, label in MEASURES
    ]
    print(f"town: {mesh.num_faces} faces, {len(poses)} poses, {seen} see something\n")
    heads = ["measure", "worst error", "worst relative", "covered", "ms/view"]
    print(markdown_table(heads, rows))


if __name__ == "__main__":
    main()
