"""``vpq select``: n-view selection (Sbert et al. 2005, Eq. 6), greedy by mixture KL, each
view refined by gradient, re-scored exactly; views.png, kl_curve.png and selection.json."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from ._common import (
    Search,
    add_command,
    add_distance,
    add_outputs,
    image_side,
    search_job,
    with_error,
    write_json,
)


def add(sub) -> None:
    p = add_command(
        sub,
        "select",
        help="greedy KL selection of n views (mixture KL), re-scored exactly",
        description="n-view selection (Sbert et al. 2005, Eq. 6): greedy by mixture KL, "
        "each view refined by gradient; stops at --n views or when the KL decrease falls "
        "below --threshold.",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--n", type=int, default=None, help="number of views")
    g.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="stop when the mixture KL falls by less than this (nats)",
    )
    p.add_argument("--max-views", type=int, default=12, help="cap in threshold mode")
    p.add_argument("--max-n", type=int, default=None, help="most views allowed (default 64)")
    p.add_argument("--candidates", type=int, default=2562, help="candidate views (2562)")
    p.add_argument("--joint", action="store_true", help="then optimise all views together")
    add_distance(p)
    add_outputs(p, "vpq-select")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.n is None and args.threshold is None:
        args.n = 6
    return search_job(args, [SELECT])


def check(args: argparse.Namespace) -> None:
    from .._search._select import MAX_N, check_selection

    if args.max_n is None:
        args.max_n = MAX_N
    check_selection(args.n, args.threshold, args.max_views, args.candidates, args.max_n)


def select(mesh, args: argparse.Namespace, model, tmp: str, shared: dict) -> dict[str, Any]:
    """View selection; writes views.png, kl_curve.png and selection.json into ``tmp``."""
    sel = _select(mesh, args, model)
    t0 = time.perf_counter()
    _pictures(mesh, args, sel, tmp)
    record = {"mesh": mesh.name, "faces": mesh.num_faces, **sel.to_dict()}
    record["timings"] = {**record["timings"], **shared, "pictures": time.perf_counter() - t0}
    write_json(tmp, "selection.json", record)
    if args.json:  # stdout is the JSON document alone
        return record
    curve = ", ".join(
        with_error(x, e) for x, e in zip(sel.exact_kl_curve, sel.exact_kl_curve_errors, strict=True)
    )
    print(f"selected {len(sel.eyes)} views (stop: {sel.stop}); exact mixture KL {curve}")
    if sel.joint is not None:
        j = sel.joint
        print(
            f"joint optimisation: exact mixture KL {j['exact_before']:.4f} -> "
            f"{j['exact_after']:.4f} ({'kept' if j['kept'] else 'not kept: no lower'})"
        )
    if sel.increases:
        print(
            f"note: the mixture KL rose when view(s) {[i + 1 for i in sel.increases]} "
            "were added (the paper notes this can happen)"
        )
    return record


def _select(mesh, args: argparse.Namespace, model):
    """`vpq_jax.select_views` with a bar: "build" (when it builds its model), "view k"
    while choosing view k, then "exact" (and "joint")."""
    import vpq_jax

    from .._progress import Progress

    total = args.n if args.n is not None else args.max_views
    bar = Progress(total + 1, f"{mesh.name}: selection", enabled=not args.quiet)

    def note(stage: str) -> None:
        bar.label = f"{mesh.name}: selection, {stage}"
        if stage == "build":  # the search builds its model (a job of one search)
            done = 0
        else:
            done = int(stage.split()[1]) - 1 if stage.startswith("view ") else total
        bar(done, total + 1)

    try:
        return vpq_jax.select_views(
            mesh,
            args.n,
            threshold=args.threshold,
            max_views=args.max_views,
            candidates=args.candidates,
            max_n=args.max_n,
            joint=args.joint,
            distance=args.distance,
            model=model,
            resolution=args.resolution,
            progress=note,
        )
    finally:
        bar(total + 1, total + 1)
        bar.close()


def _pictures(mesh, args: argparse.Namespace, sel, tmp: str) -> None:
    """views.png (each view with its KL) and kl_curve.png (soft and exact mixture KL)."""
    import vpq_jax

    from .._exact._render import shade
    from .._plot._views import plot_kl_curve, plot_views

    side = image_side(args.resolution)  # pictures: the item buffer (the image's under "auto")
    images = [shade(mesh, vpq_jax.exact_view(mesh, e, resolution=side)) for e in sel.eyes]
    captions = [
        f"KL of this view {v:.3f} ± {e:.1g}"
        for v, e in zip(sel.exact_values, sel.exact_errors, strict=True)
    ]
    joint = sel.joint is not None and sel.joint["kept"]
    plot_views(
        images,
        captions,
        os.path.join(tmp, "views.png"),
        f"{mesh.name}: {len(sel.eyes)} views selected by mixture KL"
        + (" (then optimised jointly)" if joint else "")
        + f", exact mixture KL {sel.exact_kl:.3f}",
    )
    exact = "converged" if args.resolution == "auto" else f"{side}x{side} item buffer"
    curves = {"soft (search)": sel.kl_curve, f"exact ({exact})": sel.exact_kl_curve}
    points = {"joint optimisation (exact)": (len(sel.eyes), sel.exact_kl)} if joint else {}
    plot_kl_curve(
        curves,
        os.path.join(tmp, "kl_curve.png"),
        f"{mesh.name}: mixture KL of the greedy selection",
        points=points,
    )


SELECT = Search("selection", check, select, ("views.png", "kl_curve.png", "selection.json"))
