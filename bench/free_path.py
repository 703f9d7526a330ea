"""Smoothing a noisy walkthrough of the town (issue 18): `smooth_path` of free-space poses.

The input is `vpq_jax._geometry._town.walkthrough` (80 frames around the central block
at eye height, jitter 0.3 street widths per axis and 20 degrees of direction; seed 0): a
closed loop. ``smooth_path`` builds its own model (the path's box) and is timed as a
whole and per stage; the figures:
- bending energy (sum over frames of |x[t+1] - 2 x[t] + x[t-1]|^2) of the eyes (m^2) and of
  the unit directions, input and smoothed, and their ratio;
- the frames the input had that break a rule (inside a solid or nearer than the
  clearance) and how many `smooth_path` repaired; the smoothed frames' least exact
  distance to a surface over the clearance; segments through geometry (Embree, exact);
- mean exact entropy (converged) per frame: the input's valid frames, and the smoothed
  path's (the issue's bar: not lower by more than 2 %);
- the model's build time, pieces, probes, and the process's peak resident memory.

Run: ``python bench/free_path.py [--frames 80] [--seed 0] [--crown 2]``
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table  # noqa: E402

import vpq_jax as vq  # noqa: E402
from vpq_jax._exact._view import segments_blocked  # noqa: E402
from vpq_jax._geometry._town import town, walkthrough  # noqa: E402
from vpq_jax._path._free_path import bending  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--crown", type=int, default=2, help="5: the ~250k-face town")
    opts = ap.parse_args()
    mesh = vq.load_mesh(town(crown=opts.crown), name=f"town (crown {opts.crown})")
    vq.free_space(mesh, mesh.center[None])  # the Embree scene and the kernels, untimed
    noisy = walkthrough(opts.frames, seed=opts.seed)
    c = 0.005 * mesh.radius
    t0 = time.perf_counter()
    r = vq.smooth_path(mesh, noisy, closed=True, clearance=c)
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    fs = vq.free_space(mesh, noisy[:, :3])
    valid = fs.clear(c)
    before = [
        vq.view_measures(mesh, vq.exact_view(mesh, vq.Pose(row[:3], row[3:])))["entropy"]
        for row in noisy[valid]
    ]
    after = r.exact["entropy"]
    blocked = segments_blocked(mesh, r.eyes, np.roll(r.eyes, -1, axis=0))
    t = r.timings
    smooth = wall - t.get("build", 0.0)
    be0, be1 = bending(noisy[:, :3], True), bending(r.eyes, True)
    bd0, bd1 = bending(noisy[:, 3:], True), bending(r.directions, True)
    print(
        f"{mesh.name}: {mesh.num_faces} faces; {opts.frames} frames (seed {opts.seed}); "
        f"clearance {c:.3g} m\n"
    )
    rows = [
        ["bending energy of eyes, m^2", f"{be0:.1f}", f"{be1:.1f}", f"{be0 / be1:.1f}x lower"],
        ["bending energy of directions", f"{bd0:.2f}", f"{bd1:.3f}", f"{bd0 / bd1:.1f}x lower"],
        ["mean exact entropy (input: valid frames)", f"{np.mean(before):.4f}",
         f"{after.mean():.4f}", f"{100 * (after.mean() / np.mean(before) - 1):+.1f} %"],
        ["frames breaking a rule / repaired", f"{int((~valid).sum())}",
         f"{int(r.repaired.sum())}", ""],
        ["least distance to a surface / clearance", f"{fs.distance.min() / c:.2f}",
         f"{r.gaps.min() / c:.2f}", ""],
        ["segments through geometry", "", f"{int(blocked.sum())}", ""],
        ["frames pulled back after the optimisation", "", f"{int(r.pulled_back.sum())}", ""],
    ]  # fmt: skip
    print(markdown_table(["figure", "input", "smoothed", "change"], rows))
    stages = ", ".join(f"{k} {v:.1f}" for k, v in t.items())
    print(
        f"\nsmooth_path: {wall:.1f} s in all, {smooth:.1f} s besides the model's build "
        f"({stages} s); {r.iterations} steps ({r.status}); peak RSS {rss:.2f} GB"
    )


if __name__ == "__main__":
    main()
