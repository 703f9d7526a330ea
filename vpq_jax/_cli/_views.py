"""``vpq best-view``, ``vpq select`` and ``vpq demo`` (both jobs on the built-in mug)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

SEARCH_MEASURES = ("kl", "entropy", "entropy_background", "heuristic", "vmi")


def add_commands(sub, mesh_help: str) -> None:
    p = sub.add_parser(
        "best-view",
        help="best viewpoint by multi-start gradient search, re-scored exactly",
        description="Best viewpoint: coarse soft sweep, multi-start optimistix search on "
        "the soft model, exact re-scoring of the best candidates.",
    )
    p.add_argument("mesh", metavar="MESH", help=mesh_help)
    _best_options(p)
    _common(p, "vpq-best")
    p.set_defaults(func=cmd_best_view)

    p = sub.add_parser(
        "select",
        help="greedy KL selection of n views (mixture KL), re-scored exactly",
        description="n-view selection (Sbert et al. 2005, Eq. 6): greedy by mixture KL, "
        "each view refined by gradient; stops at --n views or when the KL decrease falls "
        "below --threshold.",
    )
    p.add_argument("mesh", metavar="MESH", help=mesh_help)
    _select_options(p)
    _common(p, "vpq-select")
    p.set_defaults(func=cmd_select)

    p = sub.add_parser(
        "demo",
        help="best view and view selection on the built-in mug",
        description="Build the demo mug, find its best view (KL) and select views; write "
        "every picture and JSON record into --out.",
    )
    _common(p, "vpq-demo")
    p.set_defaults(func=cmd_demo)


def _best_options(p) -> None:
    p.add_argument("--measure", choices=SEARCH_MEASURES, default="kl", help="default kl")
    p.add_argument("--starts", type=int, default=16, help="multi-start count (default 16)")
    p.add_argument("--distance-factor", type=float, default=3.0, help="eye distance / radius")


def _select_options(p) -> None:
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
    p.add_argument("--distance-factor", type=float, default=3.0, help="eye distance / radius")


def _common(p, out: str) -> None:
    from ._main import add_resolution

    add_resolution(p)
    p.add_argument("--out", default=out, metavar="DIR", help=f"output directory (default {out})")
    p.add_argument("--json", action="store_true", help="print the JSON record to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output")


class _Stages:
    """Progress over named stages on stderr: a bar of stages done with the current stage
    in its label (``--quiet`` turns it off)."""

    def __init__(self, label: str, stages: list[str], enabled: bool):
        from .._progress import Progress

        self.label, self.stages, self.enabled = label, stages, enabled
        self.bar = Progress(len(stages), label, enabled=enabled)
        self.done = -1

    def __call__(self, stage: str) -> None:
        self.done += 1
        self.bar.label = f"{self.label}: {stage}"
        self.bar(min(self.done, len(self.stages) - 1), len(self.stages))

    def close(self) -> None:
        self.bar(len(self.stages), len(self.stages))
        self.bar.close()


def _check(args, best: bool, select: bool) -> None:
    """Validate the arguments before anything slow (mesh loading, the model build)."""
    from .._errors import check_resolution
    from .._search._best_view import distance_bounds
    from .._search._select import MAX_N, check_selection
    from ._main import _check_out

    _check_out(args.out)
    check_resolution("--resolution", args.resolution, 8)
    distance_bounds(args.distance_factor)
    if best and args.starts < 1:
        raise ValueError(f"starts must be an integer >= 1, got {args.starts}")
    if select:
        if args.max_n is None:
            args.max_n = MAX_N
        check_selection(args.n, args.threshold, args.max_views, args.candidates, args.max_n)


def _model(mesh, args, quiet_label: str):
    """The soft model best_view and select_views build by default, built once for both."""
    from .._search._best_view import build_model, check_model

    check_model(mesh)  # what the build would refuse, before saying that it builds
    if not args.quiet:
        print(f"{quiet_label}: building the soft model ({mesh.num_faces} faces)", file=sys.stderr)
    return build_model(mesh, args.distance_factor)


def run_best_view(mesh, args, model, tmp: str) -> dict[str, Any]:
    """Best view of ``mesh``; writes best.png, sphere.png and result.json into ``tmp``."""
    import vpq_jax

    from .._exact._render import save_image, shade
    from .._plot._views import plot_search
    from ._main import _json_lines, with_error

    stages = _Stages(f"{mesh.name}: best view", ["starts", "optimise", "rescore"], not args.quiet)
    try:
        res = vpq_jax.best_view(
            mesh,
            args.measure,
            starts=args.starts,
            distance=args.distance_factor,
            model=model,
            resolution=args.resolution,
            progress=stages,
        )
    finally:
        stages.close()
    save_image(os.path.join(tmp, "best.png"), shade(mesh, res.view))
    plot_search(
        res,
        mesh.center,
        os.path.join(tmp, "sphere.png"),
        f"{mesh.name}: best view search ({res.measure})",
    )
    record = {"mesh": mesh.name, "faces": mesh.num_faces, **res.summary()}
    with open(os.path.join(tmp, "result.json"), "w") as fh:
        fh.write(_json_lines(record))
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


def run_select(mesh, args, model, tmp: str) -> dict[str, Any]:
    """View selection; writes views.png, kl_curve.png and selection.json into ``tmp``."""
    import vpq_jax

    from .._exact._render import shade
    from .._plot._views import plot_kl_curve, plot_views
    from .._progress import Progress
    from ._main import _json_lines, image_side, with_error

    total = args.n if args.n is not None else args.max_views
    bar = Progress(total + 1, f"{mesh.name}: selection", enabled=not args.quiet)

    def note(stage: str) -> None:
        # "view k" while choosing view k, then "exact" (and "joint")
        bar.label = f"{mesh.name}: selection, {stage}"
        done = int(stage.split()[1]) - 1 if stage.startswith("view ") else total
        bar(done, total + 1)

    try:
        sel = vpq_jax.select_views(
            mesh,
            args.n,
            threshold=args.threshold,
            max_views=args.max_views,
            candidates=args.candidates,
            max_n=args.max_n,
            joint=args.joint,
            distance=args.distance_factor,
            model=model,
            resolution=args.resolution,
            progress=note,
        )
    finally:
        bar(total + 1, total + 1)
        bar.close()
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
    record = {"mesh": mesh.name, "faces": mesh.num_faces, **sel.summary()}
    with open(os.path.join(tmp, "selection.json"), "w") as fh:
        fh.write(_json_lines(record))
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


def cmd_best_view(args: argparse.Namespace) -> int:
    return _job(args, best=True, select=False)


def cmd_select(args: argparse.Namespace) -> int:
    if args.n is None and args.threshold is None:
        args.n = 6
    return _job(args, best=False, select=True)


def cmd_demo(args: argparse.Namespace) -> int:
    args.mesh = "demo:mug"
    args.measure, args.starts, args.distance_factor = "kl", 16, 3.0
    args.n, args.threshold, args.max_views, args.candidates, args.joint = 6, None, 12, 642, True
    args.max_n = None
    return _job(args, best=True, select=True)


def _job(args, *, best: bool, select: bool) -> int:
    from .._json import dumps
    from ._main import _staged, load

    _check(args, best, select)
    mesh = load(args.mesh)
    t0 = time.perf_counter()
    model = _model(mesh, args, mesh.name)
    records = {}
    with _staged(args.out) as tmp:
        if best:
            records["best_view"] = run_best_view(mesh, args, model, tmp)
        if select:
            records["selection"] = run_select(mesh, args, model, tmp)
    names = (["best.png", "sphere.png", "result.json"] if best else []) + (
        ["views.png", "kl_curve.png", "selection.json"] if select else []
    )
    if args.json:
        print(dumps(records if best and select else next(iter(records.values()))))
    else:
        for f in names:
            print(f"wrote {os.path.join(args.out, f)}")
    if not args.quiet:
        print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0
