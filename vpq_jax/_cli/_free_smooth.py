"""``vpq smooth`` of free-space poses: `vpq_jax.smooth_path` of (T, 6) rows of eye and
direction inside a scene; path.json, path.png (the plan, before and after), quality.png
(the exact measure per frame) and an animation of the frames."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

from . import _common
from ._common import Stages, finish, staged, with_error, write_json


def free_path_job(args: argparse.Namespace, rows: np.ndarray) -> int:
    import vpq_jax

    from ._path import change, video_kind

    if args.distance is not None:
        raise ValueError("--distance is for paths around an object, not poses in a scene")
    video = video_kind(args.video)
    mesh = _common.load(args.mesh)
    t0 = time.perf_counter()
    bar = Stages(f"{mesh.name}: smooth", ["build", "optimise", "check", "exact"], not args.quiet)
    try:
        res = vpq_jax.smooth_path(
            mesh, rows, closed=args.closed, measure=args.measure, clearance=args.clearance,
            max_steps=args.max_steps, exact_initial=True, resolution=args.resolution,
            progress=bar,
        )  # fmt: skip
    finally:
        bar.close()
    names = ["path.json", "path.png", "quality.png"]
    with staged(args.out) as tmp:
        _pictures(mesh, res, tmp, video, args)
        record: dict[str, Any] = {"mesh": mesh.name, "faces": mesh.num_faces, **res.to_dict()}
        write_json(tmp, "path.json", record)
    if video is not None:
        names.append(f"path.{video}")
    if not args.json:
        m, r = res.measure, record
        mean = {k: "-" if x is None else with_error(x[m].mean(), None)
                for k, x in (("before", res.initial_exact), ("after", res.exact))}  # fmt: skip
        print(
            f"{res.frames} poses ({res.status}, {res.iterations} steps): "
            f"{r['repaired']} repaired, {r['pulled_back']} pulled back; mean exact {m} "
            f"{mean['before']} -> {mean['after']}; bending "
            f"of eyes {change(_bend(res.input_eyes, res), r['bending_eyes'])}, of directions "
            f"{change(_bend(res.initial_directions, res), r['bending_directions'])}; nearest "
            f"surface {res.gaps.min():.4g} (clearance {res.clearance:.4g}); "
            f"{r['blocked_segments']} segments through geometry"
        )
    finish(args, record, names, t0)
    return 0


def _bend(x: np.ndarray, res) -> float:
    from .._path._free_path import bending

    return bending(x, res.closed)


def _pictures(mesh, res, tmp: str, video: str | None, args) -> None:
    from .._plot._plan import plot_free_path, plot_free_quality

    title = f"{mesh.name}: smoothed walkthrough, {res.frames} frames"
    plot_free_path(res, mesh.vertices, mesh.faces, os.path.join(tmp, "path.png"), title)
    plot_free_quality(res, os.path.join(tmp, "quality.png"), f"{title}: exact {res.measure}")
    if video is not None:
        from .._path._exact import render_poses
        from .._plot._path import save_animation
        from .._progress import Progress

        bar = Progress(res.frames, f"{mesh.name}: rendering", enabled=not args.quiet)
        frames = render_poses(mesh, res.poses, args.video_size, progress=bar)
        bar.close()
        save_animation(frames, os.path.join(tmp, f"path.{video}"), args.fps)
