"""Does `best_view` beat brute force, judged by converged values? (issue 15's acceptance.)

For each mesh: `best_view(mesh)` (KL, the defaults) and its converged exact KL at the
returned eye (``exact_value`` +- ``exact_error``); a 642-view 512^2 item-buffer sweep (what
existing tools do), its top ``--top`` views by that biased KL, each re-scored converged
(``exact_view`` with the default ``resolution="auto"``). The check: best_view's value is
at most the best re-scored value plus that value's error estimate.

Run: ``python bench/best_view_converged.py [--meshes lucy.obj,armadillo.obj,...] [--top 20]``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

import vpq_jax  # noqa: E402
from vpq_jax._exact._sweep import ranking  # noqa: E402


def mesh_row(path: Path, views: int, top: int) -> list:
    mesh = vpq_jax.load_mesh(path)
    res = vpq_jax.best_view(mesh, measure="kl")
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(views))
    sweep = vpq_jax.exact_sweep(mesh, eyes, resolution=512, errors=False)
    order = ranking(sweep["kl"], False, sweep["visible_faces"] == 0)[:top]
    rescored = [vpq_jax.view_measures(mesh, vpq_jax.exact_view(mesh, eyes[i])) for i in order]
    vals = np.array([r["kl"] for r in rescored])
    errs = np.array([r["kl_error"] for r in rescored])
    k = int(np.argmin(vals))
    ok = res.exact_value <= vals[k] + errs[k]
    return [
        mesh.name, mesh.num_faces, f"{res.exact_value:.5f} ± {res.exact_error:.5f}",
        f"{sweep['kl'][order[0]]:.5f}", f"{vals[k]:.5f} ± {errs[k]:.5f}",
        f"{100 * (res.exact_value / vals[k] - 1):+.2f} %", "yes" if ok else "NO",
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default="lucy.obj,armadillo.obj,igea_from_tristrips.ply")
    ap.add_argument("--dir", default=str(SHARED_MESHES))
    ap.add_argument("--views", type=int, default=642)
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rows = [mesh_row(Path(args.dir) / m, args.views, args.top) for m in args.meshes.split(",")]
    headers = [
        "mesh",
        "faces",
        "best_view (converged KL)",
        "sweep best (512², biased)",
        f"best of sweep's top {args.top}, converged",
        "best_view vs it",
        "<= it + error",
    ]
    print(markdown_table(headers, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
