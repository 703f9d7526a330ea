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
    add_command,
    add_distance,
    add_outputs,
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
    add_outputs(p, "vpq-best")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return search_job(args, [BEST_VIEW])


def check(args: argparse.Namespace) -> None:
    if args.starts < 1:
        raise ValueError(f"starts must be an integer >= 1, got {args.starts}")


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

    try:
        res = vpq_jax.best_view(
            mesh,
            args.measure,
            starts=args.starts,
            distance=args.distance,
            model=model,
            resolution=args.resolution,
            progress=progress,
        )
    finally:
        stages.close()
    t0 = time.perf_counter()
    save_image(os.path.join(tmp, "best.png"), shade(mesh, res.view))
    plot_search(
        res,
        mesh.center,
        os.path.join(tmp, "sphere.png"),
        f"{mesh.name}: best view search ({res.measure})",
    )
    record = {"mesh": mesh.name, "faces": mesh.num_faces, **res.to_dict()}
    record["timings"] = {**res.timings, **shared, "pictures": time.perf_counter() - t0}
    write_json(tmp, "result.json", record)
    if args.json:  # stdout is the JSON document alone
        return record
    d = ", ".join(f"{x:+.3f}" for x in res.direction)
    ok = sum(s == "successful" for s in res.statuses)
    print(
        f"best view ({res.measure}): exact {with_error(res.exact_value, res.exact_error)}, "
        f"soft {res.value + 0.0:.6g}, "
        f"direction ({d}); {ok}/{len(res.statuses)} starts converged, {res.seconds:.1f} s"
    )
    return record


BEST_VIEW = Search("best_view", check, best_view, ("best.png", "sphere.png", "result.json"))
