"""``vpq demo``: `vpq best-view` and `vpq select` on the built-in mug, into one folder."""

from __future__ import annotations

import argparse

from ._best_view import BEST_VIEW
from ._common import add_command, add_outputs, search_job
from ._select import SELECT


def add(sub) -> None:
    p = add_command(
        sub,
        "demo",
        help="best view and view selection on the built-in mug",
        description="Build the demo mug, find its best view (KL) and select views; write "
        "every picture and JSON record into --out.",
        mesh=False,
    )
    add_outputs(p, "vpq-demo")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    args.mesh = "demo:mug"
    args.measure, args.starts, args.distance = "kl", 16, 3.0
    args.n, args.threshold, args.max_views, args.candidates, args.joint = 6, None, 12, 642, True
    args.max_n = None
    return search_job(args, [BEST_VIEW, SELECT])
