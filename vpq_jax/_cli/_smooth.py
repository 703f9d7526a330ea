"""``vpq smooth``: smooth a given camera path with the camera-path objective plus
closeness to the input (the job of `_path`): eyes around an object (a path.json, a JSON
list of eyes, or x y z rows), or free-space poses inside a scene (JSON of eyes and
directions, or x y z dx dy dz rows; `_free_smooth`)."""

from __future__ import annotations

import argparse

from ._common import add_clearance, add_command
from ._free_smooth import free_path_job
from ._path import add_path_options, check, path_job, read_path


def add(sub) -> None:
    p = add_command(
        sub,
        "smooth",
        help="smooth a given camera path while keeping its view quality",
        description="Smooth PATH (a path.json, a JSON list of eyes, or x y z rows; or poses "
        "inside a scene: JSON of eyes and directions, or x y z dx dy dz rows) with the "
        "camera-path objective plus closeness to the input.",
    )
    p.add_argument("path", metavar="PATH", help="JSON or rows of x y z (dx dy dz)")
    p.add_argument("--closed", action="store_true", help="the path is a loop")
    add_clearance(p, "for poses")
    add_path_options(p, "vpq-smooth")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check(args)
    rows = read_path(args.path)
    if rows.shape[1] == 6:
        return free_path_job(args, rows)
    if args.clearance is not None:
        raise ValueError("--clearance is for poses (rows of x y z dx dy dz)")
    return path_job(args, keyframes=None, eyes=rows)
