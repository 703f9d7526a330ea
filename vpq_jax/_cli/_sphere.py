"""``vpq sphere``: exact measures at every sample of a viewpoint sphere; sphere.png,
best.png, worst.png and sphere.json."""

from __future__ import annotations

import argparse
import os
from typing import Any

from .._measures._registry import VIEW_MEASURES
from . import _common
from ._common import (
    add_command,
    add_distance,
    add_resolution,
    check_out,
    check_some_view_sees,
    image_side,
    print_written,
    staged,
    with_error,
    write_json,
)

FILES = ("sphere.png", "best.png", "worst.png", "sphere.json")


def add(sub) -> None:
    p = add_command(
        sub,
        "sphere",
        help="every view of a viewpoint sphere: picture, best/worst renders, JSON",
        description="Exact measures at every sample of a viewpoint sphere.",
    )
    p.add_argument("--views", type=int, default=642, help="sample count (default 642)")
    add_resolution(p)
    p.add_argument(
        "--out", default="vpq-out", metavar="DIR", help="output directory (default vpq-out)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--kind", choices=("fibonacci", "icosphere"), default="fibonacci")
    p.add_argument("--measure", choices=VIEW_MEASURES, default="kl", help="default kl")
    add_distance(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Sweep, pick best/worst, render, then write sphere.png, best.png, worst.png and
    sphere.json into ``args.out``."""
    check_out(args.out)
    mesh = _common.load(args.mesh)
    import vpq_jax

    from .._errors import check_resolution
    from .._exact._sweep import best_index, worst_index

    if args.views < 1:
        raise ValueError(f"--views must be a positive integer, got {args.views}")
    check_resolution("--resolution", args.resolution, 1)
    dirs = vpq_jax.sphere_points(args.views, args.kind)
    eyes = vpq_jax.viewpoints(mesh, dirs, args.distance)
    sweep = _sweep(mesh, eyes, args)
    values = sweep[args.measure] + 0.0  # + 0.0: no -0.0 in what is printed
    maximise = vpq_jax.MAXIMISE[args.measure]
    empty = sweep["visible_faces"] == 0  # empty-view values, ranked worst
    check_some_view_sees(sweep["visible_faces"])
    best, worst = best_index(values, maximise, empty), worst_index(values, maximise, empty)
    views = {  # pictures: the item buffer (the image's under "auto")
        name: vpq_jax.exact_view(mesh, eyes[i], resolution=image_side(args.resolution))
        for name, i in (("best", best), ("worst", worst))
    }
    record = {
        "mesh": mesh.name,
        "faces": mesh.num_faces,
        "degenerate_faces": int(mesh.degenerate.sum()),
        "center": mesh.center.tolist(),
        "radius": mesh.radius,
        "distance_factor": args.distance,
        "distance": args.distance * mesh.radius,
        "resolution": args.resolution,
        "image_resolution": views["best"].resolution,  # the heuristic's and the pictures'
        "fov": views["best"].fov,  # fitted to the bounding sphere, the same for every view
        "kind": args.kind,
        "views": len(eyes),
        "measure": args.measure,
        "maximise": maximise,
        "best_index": best,
        "worst_index": worst,
        "empty_views": int(empty.sum()),
        "directions": dirs.tolist(),
        "eyes": eyes.tolist(),
        "measures": {k: v.tolist() for k, v in sweep.items()},
    }
    _write(mesh, args, dirs, values, views, record)
    errors = sweep.get(f"{args.measure}_error")  # none for the heuristic
    for name, i in (("best", best), ("worst", worst)):
        d = ", ".join(f"{x:+.3f}" for x in dirs[i])
        value = with_error(values[i], None if errors is None else errors[i])
        print(f"{name:<5} {args.measure} = {value} at view {i}, direction ({d})")
    print_written(args.out, FILES)
    return 0


def _sweep(mesh: Any, eyes: Any, args: argparse.Namespace) -> dict[str, Any]:
    import vpq_jax

    from .._progress import Progress

    bar = Progress(len(eyes), f"{mesh.name}: views", enabled=not args.quiet)
    try:
        return vpq_jax.exact_sweep(mesh, eyes, resolution=args.resolution, progress=bar)
    finally:
        bar.close()


def _write(mesh, args, dirs, values, views, record) -> None:
    """Render the best and worst views, then write the four files together."""
    from .._exact._render import save_image, shade
    from .._plot._sphere import plot_sphere

    renders = {name: shade(mesh, view) for name, view in views.items()}
    title = f"{mesh.name}: {args.measure} over {len(dirs)} viewpoints ({args.kind})"
    with staged(args.out) as tmp:
        plot_sphere(
            dirs,
            values,
            label=args.measure,
            path=os.path.join(tmp, "sphere.png"),
            maximise=record["maximise"],
            title=title,
        )
        for name, rgb in renders.items():
            save_image(os.path.join(tmp, f"{name}.png"), rgb)
        write_json(tmp, "sphere.json", record)
