"""``vpq best-view``: coarse soft sweep, multi-start optimistix search on the soft model,
exact re-scoring of the best candidates; best.png, sphere.png and result.json."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from .._measures._registry import SEARCH_MEASURES
from ._common import (
    Search,
    Stages,
    add_clearance,
    add_command,
    add_distance,
    add_outputs,
    parse_region,
    search_job,
    with_error,
    write_json,
)


def add(sub) -> None:
    p = add_command(
        sub,
        "best-view",
        help="best viewpoint by multi-start gradient search, re-scored exactly",
        description="Best viewpoint: coarse soft sweep, multi-start optimistix search on "
        "the soft model, exact re-scoring of the best candidates.",
    )
    p.add_argument("--measure", choices=SEARCH_MEASURES, default="kl", help="default kl")
    p.add_argument("--starts", type=int, default=16, help="multi-start count (default 16)")
    add_distance(p)
    p.add_argument(
        "--region", default=None, metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
        help="a camera inside the scene: eye and direction searched in this box (mesh units; "
        "--region=-5,0,-5,5,3,5 when it starts with a minus)",
    )  # fmt: skip
    add_clearance(p, "with --region")
    p.add_argument("--fov", type=float, default=None, help="with --region: fov in degrees (60)")
    add_outputs(p, "vpq-best")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return search_job(args, [BEST_VIEW])


def check(args: argparse.Namespace) -> None:
    if args.starts < 1:
        raise ValueError(f"starts must be an integer >= 1, got {args.starts}")
    region = getattr(args, "region", None)
    if isinstance(region, str):
        args.region = parse_region(region)
    elif region is None and (getattr(args, "clearance", None) is not None
                             or getattr(args, "fov", None) is not None):  # fmt: skip
        raise ValueError("--clearance and --fov are for a camera inside the scene: give --region")


def files(args: argparse.Namespace) -> tuple[str, ...]:
    """best.png and result.json, with sphere.png (around an object) or plan.png (a
    camera in a region)."""
    second = "plan.png" if getattr(args, "region", None) is not None else "sphere.png"
    return ("best.png", second, "result.json")


def best_view(mesh, args: argparse.Namespace, model, tmp: str, shared: dict) -> dict[str, Any]:
    """Best view of ``mesh``; writes best.png, sphere.png and result.json into ``tmp``."""
    import vpq_jax

    from .._exact._render import save_image, shade
    from .._plot._common import import_in_background
    from .._plot._views import plot_search

    names = ["build"] * (model is None) + ["starts", "optimise", "rescore"]
    stages = Stages(f"{mesh.name}: best view", names, not args.quiet)

    def progress(stage: str) -> None:
        # the build's casting threads are done with both cores: the imports the pictures
        # need overlap with the search and the re-score (the pictures stage of a cold
        # lucy best view: 0.90-1.25 s -> 0.66-0.72 s, the stages before it ~0.2 s slower)
        if stage == "starts":
            import_in_background()
        stages(stage)

    region = getattr(args, "region", None)
    where = {} if region is None else {"region": region, "clearance": args.clearance,
                                       "fov": args.fov}  # fmt: skip
    try:
        res = vpq_jax.best_view(
            mesh,
            args.measure,
            starts=args.starts,
            distance=args.distance if region is None else None,
            model=model,
            resolution=args.resolution,
            progress=progress,
            **where,
        )
    finally:
        stages.close()
    t0 = time.perf_counter()
    save_image(os.path.join(tmp, "best.png"), shade(mesh, res.view))
    title = f"{mesh.name}: best view search ({res.measure})"
    if region is None:
        plot_search(res, mesh.center, os.path.join(tmp, "sphere.png"), title)
    else:
        from .._plot._plan import plot_region_search

        plot_region_search(res, mesh.vertices, mesh.faces, os.path.join(tmp, "plan.png"), title)
    record = {"mesh": mesh.name, "faces": mesh.num_faces, **res.to_dict()}
    record["timings"] = {**res.timings, **shared, "pictures": time.perf_counter() - t0}
    write_json(tmp, "result.json", record)
    if args.json:  # stdout is the JSON document alone
        return record
    d = ", ".join(f"{x:+.3f}" for x in res.direction)
    if res.pose is not None:
        e = ", ".join(f"{x:.4g}" for x in res.pose.eye)
        d = "eye (" + e + "), looking (" + ", ".join(f"{x:+.3f}" for x in res.pose.direction)
    else:
        d = "direction (" + d
    ok = sum(s == "successful" for s in res.statuses)
    print(
        f"best view ({res.measure}): exact {with_error(res.exact_value, res.exact_error)}, "
        f"soft {res.value + 0.0:.6g}, "
        f"{d}); {ok}/{len(res.statuses)} starts converged, {res.seconds:.1f} s"
    )
    return record


BEST_VIEW = Search("best_view", check, best_view, files)
