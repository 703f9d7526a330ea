"""Benchmark of the exact pass: seconds per view of `vpq_jax.exact_view`.

For each mesh (12 to ~270k faces) and resolution, one warm-up view and then ``--repeats``
timed views from different eyes of the default viewpoint sphere
(``vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(repeats + 1))``). A timed view is the
whole ``exact_view`` call: camera, Embree ray cast (``ExactRenderer.cast``), per-face solid
angles and pixel counts. Reported per mesh and resolution:

* load s: ``vpq_jax.load_mesh`` (file read and validation, or generation + validation);
* build s: Embree scene build, i.e. ``ExactRenderer(mesh)`` plus the BVH commit that embreex
  defers to the first ray query (forced here with a one-ray query);
* s/view: median seconds of one ``exact_view`` call;
* cast s / rest s: medians of the time inside ``ExactRenderer.cast`` and of the remainder;
* rays/s (M): R^2 / cast time (median over views), millions of primary rays per second.

``--sweep`` / ``--sweep-only`` time the equivalent of ``vpq sphere lucy.obj --views 642
--resolution 256`` through the API (``exact_sweep``), load included.

Run: ``python bench/exact.py [--quick] [--repeats N] [--resolutions 256,512] [--meshes DIR]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    SHARED_MESHES,
    MeshSpec,
    Stopwatch,
    fmt_s,
    markdown_table,
    median,
    mesh_specs,
    timed,
)

_t_import = time.perf_counter()
import vpq_jax  # noqa: E402
from vpq_jax._exact import _view as _exact  # noqa: E402

IMPORT_S = time.perf_counter() - _t_import


def _commit(rend: Any) -> None:
    """Force embreex's deferred BVH build (it commits the scene on the first query)."""
    scene = getattr(rend, "_scene", None)
    if scene is not None:
        scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))


def build_renderer(mesh: vpq_jax.Mesh) -> tuple[Any, float]:
    """The cached renderer of ``mesh`` (the one `exact_view` uses), and its build seconds."""
    t = time.perf_counter()
    rend = _exact.renderer(mesh)
    _commit(rend)
    return rend, time.perf_counter() - t


def bench_views(mesh: vpq_jax.Mesh, rend: Any, resolution: int, repeats: int) -> dict[str, float]:
    """Median seconds per `exact_view`, split into cast and rest, over ``repeats`` eyes."""
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(repeats + 1))
    cast = Stopwatch()
    rend.cast = cast.wrap(type(rend).cast.__get__(rend))  # instance attribute: timed cast
    try:
        vpq_jax.exact_view(mesh, eyes[0], resolution=resolution)  # warm-up
        cast.reset()
        total: list[float] = []
        for eye in eyes[1:]:
            _, dt = timed(vpq_jax.exact_view, mesh, eye, resolution=resolution)
            total.append(dt)
    finally:
        del rend.cast
    casts = cast.times
    rest = [t - c for t, c in zip(total, casts, strict=True)]
    rays = resolution * resolution
    return {
        "view": median(total),
        "cast": median(casts),
        "rest": median(rest),
        "mrays": median([rays / c for c in casts]) / 1e6,
    }


def sweep(path: Path, views: int, resolution: int) -> None:
    """Time the equivalent of ``vpq sphere PATH --views V --resolution R`` through the API:
    load, Embree scene, and `exact_sweep` over the default viewpoint sphere."""
    t0 = time.perf_counter()
    mesh = vpq_jax.load_mesh(path)
    t_load = time.perf_counter() - t0
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(views))
    t1 = time.perf_counter()
    vpq_jax.exact_sweep(mesh, eyes, resolution=resolution)
    t_sweep = time.perf_counter() - t1
    print(
        f"\nsweep {path.name}: {views} views at {resolution}^2: load {t_load:.2f} s, "
        f"exact_sweep {t_sweep:.2f} s ({t_sweep / views * 1e3:.1f} ms/view), "
        f"total {time.perf_counter() - t0:.2f} s"
    )


def _process_warmup(resolutions: list[int]) -> None:
    """A few views of a generated box at every resolution before anything is timed: the
    first large numpy allocations of a process are slower (page faults until glibc's
    mmap threshold adapts), which would otherwise land on the first mesh's numbers."""
    import trimesh

    box = vpq_jax.load_mesh(trimesh.creation.box(), name="warmup-box")
    for eye in vpq_jax.viewpoints(box, vpq_jax.sphere_points(3)):
        for res in resolutions:
            vpq_jax.exact_view(box, eye, resolution=res)


# --- main --------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--meshes",
        type=Path,
        default=None,
        help=f"directory of the real meshes (default {SHARED_MESHES})",
    )
    ap.add_argument("--repeats", type=int, default=5, help="timed views per cell (default 5)")
    ap.add_argument("--resolutions", default="256,512", help="comma list (default 256,512)")
    ap.add_argument("--quick", action="store_true", help="only the three smallest meshes")
    ap.add_argument(
        "--sweep", action="store_true", help="also time exact_sweep of --sweep-mesh (load included)"
    )
    ap.add_argument("--sweep-only", action="store_true", help="only the --sweep timing")
    ap.add_argument(
        "--sweep-mesh",
        type=Path,
        default=None,
        help="mesh of --sweep (default lucy.obj of the meshes directory)",
    )
    ap.add_argument("--sweep-views", type=int, default=642)
    ap.add_argument("--sweep-resolution", type=int, default=256)
    ap.add_argument("-q", "--silent", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    resolutions = [int(r) for r in args.resolutions.split(",") if r.strip()]

    if args.sweep or args.sweep_only:
        sp = args.sweep_mesh or (args.meshes or SHARED_MESHES) / "lucy.obj"
        if not sp.is_file():
            print(f"sweep skipped: {sp} not found", file=sys.stderr)
        elif args.sweep_only:
            sweep(sp, args.sweep_views, args.sweep_resolution)
            return 0
    if args.sweep_only:
        return 1

    specs: list[MeshSpec] = mesh_specs(args.meshes, quick=args.quick)
    src = specs[0].source
    where = src if src == "trimesh.creation" else str(Path(src).parent)
    print(
        f"# exact_view benchmark (meshes: {where})\n\n"
        f"vpq_jax {vpq_jax.__version__}, numpy {np.__version__}, {args.repeats} timed views "
        "per cell after 1 warm-up; medians.\n"
    )
    _process_warmup(resolutions)
    rows: list[list[str]] = []
    for spec in specs:
        if not args.silent:
            print(f"[{spec.name}]", file=sys.stderr, flush=True)
        mesh, t_load = timed(spec.load)
        rend, t_build = build_renderer(mesh)
        for res in resolutions:
            r = bench_views(mesh, rend, res, args.repeats)
            rows.append(
                [
                    spec.name,
                    str(mesh.num_faces),
                    fmt_s(t_load),
                    fmt_s(t_build),
                    str(res),
                    fmt_s(r["view"]),
                    fmt_s(r["cast"]),
                    fmt_s(r["rest"]),
                    f"{r['mrays']:.2f}",
                ]
            )
            if not args.silent:
                print("  " + " | ".join(rows[-1][4:]), file=sys.stderr, flush=True)
        del mesh, rend
    print(
        markdown_table(
            [
                "mesh",
                "faces",
                "load s",
                "build s",
                "res",
                "s/view median",
                "cast s",
                "rest s",
                "rays/s (M)",
            ],
            rows,
        )
    )
    print(
        "\nbuild s = ExactRenderer() + embreex's deferred BVH commit; cast s = inside "
        "ExactRenderer.cast; rest s = s/view - cast (camera, solid angles, bincounts); "
        "rays/s = R^2 / cast."
    )
    if args.sweep:
        sp = args.sweep_mesh or (args.meshes or SHARED_MESHES) / "lucy.obj"
        if sp.is_file():
            sweep(sp, args.sweep_views, args.sweep_resolution)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
