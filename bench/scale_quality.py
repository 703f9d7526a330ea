"""Quality at scale (the scale issue): is `best_view`'s answer on a mesh of millions of faces
as good as what brute force finds?

For lucy subdivided 2 and 3 times (each face into 4: 1.6 M and 6.4 M faces, the same shape,
written once as binary PLY into ``--work``): `best_view(mesh, "kl")` with its defaults
(its converged exact KL and error estimate), then a 642-view sweep of 512^2 item buffers
(what existing tools do), its 20 best views by that sweep's KL re-scored by the converged
exact pass, and the best of those with its error estimate. The point holds if
best_view's exact KL <= that best value + its error. A one-off measurement: tens of
minutes, and ~12 GB of memory at 6.4 M faces.

Run: ``python bench/scale_quality.py [--mesh PATH] [--subdivisions 2 3] [--work DIR]
[--views 642] [--top 20]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402


def subdivided(source: Path, times: int, work: Path) -> Path:
    """``source`` with every face split into 4, ``times`` times, as binary PLY in ``work``."""
    path = work / f"{source.stem}-sub{times}.ply"
    if not path.exists():
        import trimesh

        tm = trimesh.load(source, process=False, force="mesh")
        v, f = tm.vertices, tm.faces
        for _ in range(times):
            v, f = trimesh.remesh.subdivide(v, f)
        trimesh.Trimesh(v, f, process=False).export(path, encoding="binary")
    return path


def measure(path: Path, views: int, top: int) -> dict:
    import vpq_jax as vq

    mesh = vq.load_mesh(path)
    t0 = time.perf_counter()
    found = vq.best_view(mesh, "kl")
    t1 = time.perf_counter()
    eyes = vq.viewpoints(mesh, vq.sphere_points(views))
    coarse = vq.exact_sweep(mesh, eyes, resolution=512, errors=False)
    t2 = time.perf_counter()
    best = np.argsort(coarse["kl"], kind="stable")[:top]
    fine = vq.exact_sweep(mesh, eyes[best], resolution="auto")
    t3 = time.perf_counter()
    i = int(np.argmin(fine["kl"]))
    ref, ref_err = float(fine["kl"][i]), float(fine["kl_error"][i])
    return {
        "faces": mesh.num_faces,
        "best_view KL": f"{found.exact_value:.5f}",
        "± error": f"{found.exact_error:.5f}",
        "best_view s": f"{t1 - t0:.1f}",
        f"top-{top} of sweep, best KL": f"{ref:.5f}",
        "± its error": f"{ref_err:.5f}",
        "512^2 sweep s": f"{t2 - t1:.1f}",
        "re-score s": f"{t3 - t2:.1f}",
        "margin": f"{ref + ref_err - found.exact_value:+.5f}",
        "holds": "yes" if found.exact_value <= ref + ref_err else "no",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=Path, default=SHARED_MESHES / "lucy.obj")
    ap.add_argument("--subdivisions", type=int, nargs="+", default=[2, 3])
    ap.add_argument("--work", type=Path, default=None, help="folder for the PLY files")
    ap.add_argument("--views", type=int, default=642)
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args()
    if not args.mesh.exists():
        sys.exit(f"scale_quality: no mesh at {args.mesh}")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = []
        for s in args.subdivisions:
            row = measure(subdivided(args.mesh, s, work), args.views, args.top)
            rows.append({"mesh": f"{args.mesh.stem} x4^{s}", **row})
            print(f"[{rows[-1]['mesh']}] done", flush=True)
    print(markdown_table(list(rows[0]), [list(r.values()) for r in rows]))


if __name__ == "__main__":
    main()
