"""The default exact pass against converged references: its error, and the honesty of its
error estimates (issue 15's acceptance).

For every mesh of the folder and each of the ``--views`` eyes of `bench/exact_reference.py`
(Fibonacci directions at 3 radii; run that first: it caches the Richardson references
from 1024^2, 2048^2 and 4096^2 item buffers), the default ``exact_view`` (resolution="auto")
and its ``view_measures`` with error estimates. Per mesh and measure:

* worst error: the largest |v - v*| / |v*| over the views (v*: the reference);
* reference error: the largest stated error of the reference itself (|v* - v_4096|);
* covered: views where |v - v*| <= the estimate + the reference's stated error (the
  reference is not exact either; "strict" counts |v - v*| <= the estimate alone);
* ratio: the median over views of estimate / max(|v - v*|, 1e-4 |v*|) (issue 15 asks for
  at most 4);
* ms/view: median wall time of the default view (the 512^2 image and the converged pass).

Run: ``python bench/exact_accuracy.py [--views 16] [--meshes DIR] [--only a.obj,b.ply]``.
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table  # noqa: E402
from exact_reference import MEASURES, arguments, chosen_files, key, load_cache  # noqa: E402

import vpq_jax  # noqa: E402


def mesh_rows(mesh: vpq_jax.Mesh, entry: dict) -> tuple[list[list], dict]:
    """Table rows of one mesh, and its raw per-view figures."""
    eyes = np.array([v["eye"] for v in entry["views"]])
    vpq_jax.exact_view(mesh, eyes[0])  # the scene and the compiled measures, untimed
    stats = {
        m: {"err": [], "ref": [], "bar": [], "cover": 0, "strict": 0, "n": 0} for m in MEASURES
    }
    times = []
    for eye, ref in zip(eyes, entry["views"], strict=True):
        t = time.perf_counter()
        view = vpq_jax.exact_view(mesh, eye)
        times.append(time.perf_counter() - t)
        got = vpq_jax.view_measures(mesh, view)
        for m in MEASURES:
            r = ref[m]["reference"]
            if r is None:
                continue
            s, err, bar, rerr = stats[m], got[m] - r, got[f"{m}_error"], ref[m]["reference_error"]
            s["n"] += 1
            s["err"].append(err / abs(r))
            s["ref"].append(rerr / abs(r))
            s["bar"].append(bar / max(abs(err), 1e-4 * abs(r)))
            s["cover"] += abs(err) <= bar + rerr
            s["strict"] += abs(err) <= bar
    rows = []
    for m in MEASURES:
        s = stats[m]
        if not s["n"]:
            continue
        worst = max(s["err"], key=abs)
        rows.append(
            [
                mesh.name,
                mesh.num_faces,
                m,
                f"{100 * worst:+.3f} %",
                f"{100 * max(s['ref']):.3f} %",
                f"{s['cover']}/{s['n']}",
                f"{s['strict']}/{s['n']}",
                f"{np.median(s['bar']):.2f}",
                f"{1000 * np.median(times):.0f}",
            ]
        )
    return rows, stats


def main(argv: list[str] | None = None) -> int:
    args = arguments(__doc__.splitlines()[0]).parse_args(argv)
    warnings.simplefilter("ignore")
    cache = load_cache(Path(args.cache))
    files = chosen_files(args)
    rows, pooled = [], {m: {"cover": 0, "n": 0, "bar": []} for m in MEASURES}
    for f in files:
        entry = cache.get(key(f, args.views))
        if entry is None:
            print(f"{f.name}: no reference cached (run bench/exact_reference.py)", file=sys.stderr)
            continue
        r, stats = mesh_rows(vpq_jax.load_mesh(f), entry)
        rows += r
        for m in MEASURES:
            pooled[m]["cover"] += stats[m]["cover"]
            pooled[m]["n"] += stats[m]["n"]
            pooled[m]["bar"] += stats[m]["bar"]
        print(f"{f.name}: done", file=sys.stderr, flush=True)
    headers = [
        "mesh",
        "faces",
        "measure",
        "worst error",
        "reference error",
        "covered",
        "strict",
        "ratio",
        "ms/view",
    ]
    print(f"default exact pass against the reference, {args.views} views per mesh")
    print(markdown_table(headers, rows))
    for m in MEASURES:
        p = pooled[m]
        if p["n"]:
            print(
                f"{m}: covered {p['cover']}/{p['n']} ({100 * p['cover'] / p['n']:.1f} %), "
                f"median ratio {np.median(p['bar']):.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
