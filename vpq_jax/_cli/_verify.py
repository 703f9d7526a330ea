"""``vpq verify``: the soft (differentiable) model against the exact pass over a viewpoint
sphere; a table, verify.png and verify.json."""

from __future__ import annotations

import argparse
import os
import sys

from .._json import dumps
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
    resolution_text,
    staged,
    write_json,
)


def add(sub) -> None:
    p = add_command(
        sub,
        "verify",
        help="soft model vs exact pass over a viewpoint sphere: table, picture, JSON",
        description="Compare the soft (differentiable) model with the exact pass: per-view "
        "relative errors, Spearman rank correlation and the regret of the soft best view.",
    )
    p.add_argument("--views", type=int, default=642, help="viewpoints compared (default 642)")
    add_resolution(p)
    p.add_argument(
        "--samples",
        type=int,
        default=None,
        help="soft model sample views (default: SoftModel.build's)",
    )
    p.add_argument("--kind", choices=("fibonacci", "icosphere"), default="fibonacci")
    p.add_argument("--measure", choices=VIEW_MEASURES, default="kl", help="pictured (default kl)")
    add_distance(p)
    p.add_argument("--out", default="vpq-verify", metavar="DIR", help="default vpq-verify")
    p.add_argument("--json", action="store_true", help="print the JSON record to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Soft vs exact; print the table, write verify.png and verify.json into ``args.out``."""
    check_out(args.out)
    for opt in ("views", "resolution", "samples"):
        value = getattr(args, opt)
        if isinstance(value, int) and value < 1:  # (--resolution may be "auto")
            raise ValueError(f"--{opt} must be a positive integer, got {value}")
    mesh = _common.load(args.mesh)
    from .._plot._sphere import plot_verify

    report = _verify(mesh, args)
    check_some_view_sees(report.exact["visible_faces"])
    record = report.to_dict()
    with staged(args.out) as tmp:
        plot_verify(report, os.path.join(tmp, "verify.png"), measure=args.measure)
        write_json(tmp, "verify.json", record)
    if args.json:
        print(dumps(record))
        return 0
    t = report.timings
    exact = resolution_text(report.resolution, image_side(report.resolution))
    print(
        f"{report.mesh}: {report.faces} faces, {report.views} views ({report.kind}), exact "
        f"{exact}, soft model {report.samples} samples"
    )
    print(report.table())
    print(
        f"soft: build {t['build_s']:.2f} s, first sweep {t['soft_first_call_s']:.2f} s (jit), "
        f"sweep {t['soft_sweep_s']:.3f} s ({t['soft_ms_per_view']:.3g} ms/view); exact: "
        f"{t['exact_sweep_s']:.2f} s ({t['exact_ms_per_view']:.3g} ms/view); "
        f"speedup per view {t['speedup_per_view']:.0f}x"
    )
    print_written(args.out, ("verify.png", "verify.json"))
    return 0


def _verify(mesh, args: argparse.Namespace):
    """`vpq_jax.verify` with a line on stderr first and a bar for the exact views."""
    import vpq_jax

    options = {} if args.samples is None else {"samples": args.samples}
    vpq_jax.SoftModel.check(mesh, **options)  # what the build would refuse, before the line
    if not args.quiet:
        samples = "default" if args.samples is None else args.samples
        print(
            f"{mesh.name}: building and sweeping the soft model ({samples} sample views)",
            file=sys.stderr,
        )
    bar = _LazyProgress(f"{mesh.name}: exact views", enabled=not args.quiet)
    try:
        return vpq_jax.verify(
            mesh,
            views=args.views,
            kind=args.kind,
            resolution=args.resolution,
            distance=args.distance,
            progress=bar,
            **options,
        )
    finally:
        bar.close()


class _LazyProgress:
    """A `Progress` bar that starts its clock at the first call (``progress(0, total)``), so
    that the time spent before the exact sweep does not skew its ETA."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled, self.bar = label, enabled, None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from .._progress import Progress

            self.bar = Progress(total, self.label, enabled=self.enabled)
        self.bar(done, total)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
