"""``vpq smooth``: smooth a given camera path (a path.json, a JSON list of eyes, or x y z
rows) with the camera-path objective plus closeness to the input (the job of `_path`)."""

from __future__ import annotations

import argparse

from ._common import add_command
from ._path import add_path_options, check, path_job, read_eyes


def add(sub) -> None:
    p = add_command(
        sub,
        "smooth",
        help="smooth a given camera path while keeping its view quality",
        description="Smooth PATH (a path.json, a JSON list of eyes, or x y z rows) with the "
        "camera-path objective plus closeness to the input.",
    )
    p.add_argument("path", metavar="PATH", help="path.json, JSON list of eyes, or x y z rows")
    p.add_argument("--closed", action="store_true", help="the path is a loop")
    add_path_options(p, "vpq-smooth")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check(args)
    return path_job(args, keyframes=None, eyes=read_eyes(args.path))
