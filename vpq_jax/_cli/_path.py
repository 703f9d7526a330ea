"""``vpq path``: an exploration path through the selected views (or given keyframes),
optimised for view quality, coverage, smoothness, even speed and no quick returns; and
the job it shares with ``vpq smooth`` (`_smooth`): path.json, path.png, quality.png and
an animation."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from typing import Any

import numpy as np

from .._measures._registry import PATH_MEASURES
from . import _common
from ._common import (
    Stages,
    add_command,
    add_distance,
    add_outputs,
    check_out,
    finish,
    soft_model,
    staged,
    with_error,
    write_json,
)

VIDEO = ("auto", "gif", "mp4", "none")


def add(sub) -> None:
    p = add_command(
        sub,
        "path",
        help="camera path through the selected views, optimised by gradient",
        description="Exploration path: a great-circle tour through the views of `vpq "
        "select` (or --keyframes), optimised for view quality, coverage, smoothness, even "
        "speed and no quick returns.",
    )
    p.add_argument("--frames", type=int, default=120, help="number of frames (default 120)")
    p.add_argument("--views", type=int, default=6, help="views to select and visit (6)")
    p.add_argument(
        "--keyframes",
        default=None,
        metavar="FILE",
        help="eyes to pass through in order, instead of --views (JSON list or x y z rows)",
    )
    p.add_argument("--open", action="store_true", help="an open path (default: a loop)")
    add_path_options(p, "vpq-path")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check(args)
    keyframes = None if args.keyframes is None else read_eyes(args.keyframes)
    return path_job(args, keyframes=keyframes, eyes=None)


def add_path_options(p, out: str) -> None:
    """The options ``vpq path`` and ``vpq smooth`` share."""
    p.add_argument(
        "--measure", choices=PATH_MEASURES, default=None,
        help="default kl (entropy for free-space poses)",
    )  # fmt: skip
    add_distance(p, None, "eye distance / radius (default 3, or the keyframes' / input's)")
    p.add_argument("--max-steps", type=int, default=300, help="solver steps (default 300)")
    p.add_argument(
        "--video",
        choices=VIDEO,
        default="auto",
        help="animation: mp4 if ffmpeg is on PATH, else gif (auto); or none",
    )
    p.add_argument("--video-size", type=int, default=256, help="animation frame side (256)")
    p.add_argument("--fps", type=float, default=20.0, help="animation frames per second")
    add_outputs(p, out)


def read_eyes(path: str) -> np.ndarray:
    """Eyes (T, 3) from a path.json (its "eyes"), a JSON list of [x, y, z], or a text file
    of x y z rows (spaces or commas)."""
    return read_path(path, poses=False)


def _json_rows(data) -> np.ndarray:
    """Rows of a JSON path: {"eyes": [...], "directions": [...]} (a path.json), a list of
    {"eye": ..., "direction": ...} (`Pose.to_dict`), or a list of rows."""
    if isinstance(data, dict):
        if "eyes" not in data:
            raise TypeError("a JSON object needs an 'eyes' entry")
        eyes = np.asarray(data["eyes"], dtype=np.float64)
        if data.get("directions") is None:
            return eyes
        return np.hstack([eyes, np.asarray(data["directions"], dtype=np.float64)])
    if isinstance(data, list) and data and all(isinstance(d, dict) for d in data):
        return np.asarray([list(d["eye"]) + list(d["direction"]) for d in data], np.float64)
    return np.asarray(data, dtype=np.float64)


def read_path(path: str, poses: bool = True) -> np.ndarray:
    """Eyes (T, 3), or with ``poses`` free-space poses (T, 6) of eye and direction, from
    JSON (a path.json, a list of rows, a list of poses) or text rows of x y z (dx dy dz),
    spaces or commas."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not UTF-8 text (JSON or rows of x y z numbers)") from None
    if not text.strip():
        raise ValueError(f"{path} is empty: it must hold eyes (JSON or rows of x y z numbers)")
    widths = (3, 6) if poses else (3,)
    what = "[x, y, z] or [x, y, z, dx, dy, dz]" if poses else "[x, y, z]"
    try:
        eyes = _json_rows(json.loads(text))
        if not poses and eyes.ndim == 2 and eyes.shape[1] == 6:
            eyes = eyes[:, :3]  # keyframes from a free path's JSON: its eyes
    except json.JSONDecodeError:
        eyes = _rows(path, text)
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: eyes must be a list of {what}: {exc}") from None
    if eyes.size == 0:
        raise ValueError(f"{path} holds no eyes")
    if eyes.ndim != 2 or eyes.shape[1] not in widths:
        shapes = " or ".join(f"(T, {w})" for w in widths)
        raise ValueError(f"{path}: eyes must have shape {shapes}, got {eyes.shape}")
    if not np.all(np.isfinite(eyes)):
        raise ValueError(f"{path}: eyes contain NaN or inf")
    return eyes


def _rows(path: str, text: str) -> np.ndarray:
    """Rows of numbers (spaces or commas; # comments) from ``text``, the contents of
    ``path``; an empty array if there are none."""
    import io
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
        try:
            return np.loadtxt(io.StringIO(text), delimiter="," if "," in text else None, ndmin=2)
        except ValueError as exc:
            raise ValueError(f"{path} is neither JSON nor rows of x y z numbers") from exc


def video_kind(choice: str) -> str | None:
    if choice == "none":
        return None
    if choice == "mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("--video mp4 needs ffmpeg on PATH (use --video gif)")
    if choice == "auto":
        return "mp4" if shutil.which("ffmpeg") else "gif"
    return choice


def check(args: argparse.Namespace) -> None:
    """Validate the arguments of ``vpq path`` or ``vpq smooth`` before anything slow."""
    from .._errors import check_resolution

    check_out(args.out)
    check_resolution("--resolution", args.resolution, 8)
    for name, v, low in (("--max-steps", args.max_steps, 1), ("--video-size", args.video_size, 8)):
        if v < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {v}")
    if not (np.isfinite(args.fps) and args.fps > 0):
        raise ValueError(f"--fps must be a positive number, got {args.fps}")
    if getattr(args, "frames", 3) < 3:
        raise ValueError(f"--frames must be an integer >= 3, got {args.frames}")
    if getattr(args, "views", 2) < 2:
        raise ValueError(f"--views must be an integer >= 2, got {args.views}")
    if hasattr(args, "views"):
        from .._search._select import MAX_N

        if args.views > MAX_N:
            raise ValueError(f"--views must be at most {MAX_N} (as vpq select), got {args.views}")
    if args.distance is not None:
        from .._search._best_view import distance_bounds

        distance_bounds(args.distance)


def path_job(args: argparse.Namespace, *, keyframes, eyes) -> int:
    """A camera path (``eyes`` None: through ``keyframes``, or the views selected) or the
    smoothing of ``eyes``; its pictures, record and report."""
    video = video_kind(args.video)
    mesh = _common.load(args.mesh)
    t0 = time.perf_counter()
    smooth = eyes is not None
    dist = _distance(mesh, args.distance, eyes if smooth else keyframes)
    model = soft_model(mesh, max(dist, 1.0 + 1e-3), args.quiet)
    res = _optimise(mesh, model, args, keyframes=keyframes, eyes=eyes)
    names = ["path.json", "path.png", "quality.png"]
    with staged(args.out) as tmp:
        _pictures(mesh, model, res, tmp, video, args)
        record: dict[str, Any] = {"mesh": mesh.name, "faces": mesh.num_faces, **res.to_dict()}
        write_json(tmp, "path.json", record)
    if video is not None:
        names.append(f"path.{video}")
    if not args.json:
        _report(res, smooth)
    finish(args, record, names, t0)
    return 0


def _distance(mesh, distance: float | None, given: np.ndarray | None) -> float:
    """The soft model's distance: ``--distance``, else the middle of the shell the given
    eyes will be optimised in, else 3."""
    if distance is not None:
        return float(distance)
    if given is not None:
        d = np.linalg.norm(given - mesh.center, axis=1) / mesh.radius
        return 0.5 * float(d.min() + d.max())
    return 3.0


def _optimise(mesh, model, args: argparse.Namespace, *, keyframes, eyes):
    """`vpq_jax.smooth_path` of ``eyes``, or `vpq_jax.camera_path`, with a bar of stages."""
    import vpq_jax

    smooth = eyes is not None
    stages = ([] if smooth or keyframes is not None else ["select"]) + ["normalise", "optimise"]
    bar = Stages(
        f"{mesh.name}: {'smooth' if smooth else 'path'}", stages + ["exact"], not args.quiet
    )
    common = dict(
        measure="kl" if args.measure is None else args.measure,
        distance=args.distance,
        max_steps=args.max_steps,
        model=model,
        exact_initial=True,
        resolution=args.resolution,
        progress=bar,
    )
    try:
        if smooth:
            return vpq_jax.smooth_path(mesh, eyes, closed=args.closed, **common)
        return vpq_jax.camera_path(
            mesh,
            views=None if keyframes is not None else args.views,
            keyframes=keyframes,
            frames=args.frames,
            closed=not args.open,
            **common,
        )
    finally:
        bar.close()


def _pictures(mesh, model, res, tmp: str, video: str | None, args) -> None:
    import jax.numpy as jnp

    from .._geometry._viewpoints import sphere_points
    from .._path._exact import render_frames
    from .._plot._path import plot_path, plot_quality, save_animation

    what = "smoothed path" if res.key_frames.size == 0 else "camera path"
    dist = float(np.median(np.linalg.norm(res.eyes - mesh.center, axis=1)) / mesh.radius)
    sphere = mesh.center + dist * mesh.radius * sphere_points(642)
    vals = np.asarray(
        model.sweep(jnp.asarray(sphere, model.center.dtype), names=(res.measure,))[res.measure]
    )
    title = f"{mesh.name}: {what}, {res.frames} frames"
    plot_path(res, mesh.center, sphere, vals, os.path.join(tmp, "path.png"), title)
    plot_quality(res, os.path.join(tmp, "quality.png"), f"{title}: quality and coverage")
    if video is not None:
        from .._progress import Progress

        bar = Progress(res.frames, f"{mesh.name}: rendering", enabled=not args.quiet)
        frames = render_frames(mesh, res.eyes, res.up, args.video_size, progress=bar)
        bar.close()
        save_animation(frames, os.path.join(tmp, f"path.{video}"), args.fps)


def _report(res, smooth: bool) -> None:
    from .._path._terms import mean_squared_second_difference as msd

    m = res.measure

    def mean(exact) -> str:  # the mean's error is at most the mean of the frames' errors
        error = exact.get(f"{m}_error")
        return with_error(exact[m].mean(), None if error is None else error.mean())

    r0, r1 = msd(res.initial_eyes, res.closed), msd(res.eyes, res.closed)
    kind = "input" if smooth else "initial tour"
    print(
        f"{res.frames} frames ({res.status}, {res.iterations} steps): mean exact {m} "
        f"{mean(res.initial_exact)} ({kind}) -> {mean(res.exact)}; mean squared second difference "
        f"{r0:.4g} -> {r1:.4g} ({change(r0, r1)}); surface seen "
        f"{100 * res.initial_exact['coverage'][-1]:.1f}% -> {100 * res.coverage[-1]:.1f}%"
    )


def change(before: float, after: float) -> str:
    """How a non-negative quantity changed, in words: "3.2x lower", "1.5x higher",
    "unchanged" (also when both are 0: a stationary path), "now 0", "was 0"."""
    if before == after:
        return "unchanged"
    if after == 0:
        return "now 0"
    if before == 0:
        return "was 0"
    if before > after:
        return f"{before / after:.1f}x lower"
    return f"{after / before:.1f}x higher"
