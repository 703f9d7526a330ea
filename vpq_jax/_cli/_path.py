"""``vpq path`` (an exploration path through the selected views) and ``vpq smooth`` (smooth
a given path): path.json, path.png, quality.png and an animation."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from typing import Any

import numpy as np

VIDEO = ("auto", "gif", "mp4", "none")


def add_commands(sub, mesh_help: str) -> None:
    p = sub.add_parser(
        "path",
        help="camera path through the selected views, optimised by gradient",
        description="Exploration path: a great-circle tour through the views of `vpq "
        "select` (or --keyframes), optimised for view quality, coverage, smoothness, even "
        "speed and no quick returns.",
    )
    p.add_argument("mesh", metavar="MESH", help=mesh_help)
    p.add_argument("--frames", type=int, default=120, help="number of frames (default 120)")
    p.add_argument("--views", type=int, default=6, help="views to select and visit (6)")
    p.add_argument(
        "--keyframes",
        default=None,
        metavar="FILE",
        help="eyes to pass through in order, instead of --views (JSON list or x y z rows)",
    )
    p.add_argument("--open", action="store_true", help="an open path (default: a loop)")
    _options(p, "vpq-path")
    p.set_defaults(func=cmd_path)

    p = sub.add_parser(
        "smooth",
        help="smooth a given camera path while keeping its view quality",
        description="Smooth PATH (a path.json, a JSON list of eyes, or x y z rows) with the "
        "camera-path objective plus closeness to the input.",
    )
    p.add_argument("mesh", metavar="MESH", help=mesh_help)
    p.add_argument("path", metavar="PATH", help="path.json, JSON list of eyes, or x y z rows")
    p.add_argument("--closed", action="store_true", help="the path is a loop")
    _options(p, "vpq-smooth")
    p.set_defaults(func=cmd_smooth)


def _options(p, out: str) -> None:
    from ._main import add_resolution

    p.add_argument("--measure", choices=("kl", "entropy"), default="kl", help="default kl")
    p.add_argument(
        "--distance-factor",
        type=float,
        default=None,
        help="eye distance / radius (default 3, or the keyframes' / input's)",
    )
    p.add_argument("--max-steps", type=int, default=300, help="solver steps (default 300)")
    p.add_argument(
        "--video",
        choices=VIDEO,
        default="auto",
        help="animation: mp4 if ffmpeg is on PATH, else gif (auto); or none",
    )
    p.add_argument("--video-size", type=int, default=256, help="animation frame side (256)")
    p.add_argument("--fps", type=float, default=20.0, help="animation frames per second")
    add_resolution(p)
    p.add_argument("--out", default=out, metavar="DIR", help=f"output directory (default {out})")
    p.add_argument("--json", action="store_true", help="print the JSON record to stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def read_eyes(path: str) -> np.ndarray:
    """Eyes (T, 3) from a path.json (its "eyes"), a JSON list of [x, y, z], or a text file
    of x y z rows (spaces or commas)."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not UTF-8 text (JSON or rows of x y z numbers)") from None
    if not text.strip():
        raise ValueError(f"{path} is empty: it must hold eyes (JSON or rows of x y z numbers)")
    try:
        data = json.loads(text)
        if isinstance(data, dict):
            if "eyes" not in data:
                raise TypeError("a JSON object needs an 'eyes' entry")
            data = data["eyes"]
        eyes = np.asarray(data, dtype=np.float64)
    except json.JSONDecodeError:
        eyes = _rows(path, text)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: eyes must be a list of [x, y, z]: {exc}") from None
    if eyes.size == 0:
        raise ValueError(f"{path} holds no eyes")
    if eyes.ndim != 2 or eyes.shape[1] != 3:
        raise ValueError(f"{path}: eyes must have shape (T, 3), got {eyes.shape}")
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


def _video(choice: str) -> str | None:
    if choice == "none":
        return None
    if choice == "mp4" and shutil.which("ffmpeg") is None:
        raise ValueError("--video mp4 needs ffmpeg on PATH (use --video gif)")
    if choice == "auto":
        return "mp4" if shutil.which("ffmpeg") else "gif"
    return choice


def _check(args) -> None:
    from .._errors import check_resolution
    from ._main import _check_out

    _check_out(args.out)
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
    if args.distance_factor is not None:
        from .._search._best_view import distance_bounds

        distance_bounds(args.distance_factor)


def cmd_path(args: argparse.Namespace) -> int:
    _check(args)
    keyframes = None if args.keyframes is None else read_eyes(args.keyframes)
    return _job(args, keyframes=keyframes, eyes=None)


def cmd_smooth(args: argparse.Namespace) -> int:
    _check(args)
    return _job(args, keyframes=None, eyes=read_eyes(args.path))


def _job(args, *, keyframes, eyes) -> int:
    import vpq_jax

    from .._json import dumps
    from .._search._best_view import build_model, check_model
    from ._main import _json_lines, _staged, load
    from ._views import _Stages

    video = _video(args.video)
    mesh = load(args.mesh)
    t0 = time.perf_counter()
    smooth = eyes is not None
    given = eyes if smooth else keyframes
    if args.distance_factor is not None:
        dist = float(args.distance_factor)
    elif given is not None:  # the middle of the shell the path will be optimised in
        d = np.linalg.norm(given - mesh.center, axis=1) / mesh.radius
        dist = 0.5 * float(d.min() + d.max())
    else:
        dist = 3.0
    check_model(mesh)  # what the build would refuse, before saying that it builds
    if not args.quiet:
        print(f"{mesh.name}: building the soft model ({mesh.num_faces} faces)", file=sys.stderr)
    model = build_model(mesh, max(dist, 1.0 + 1e-3))
    stages = ([] if smooth or keyframes is not None else ["select"]) + ["normalise", "optimise"]
    bar = _Stages(
        f"{mesh.name}: {'smooth' if smooth else 'path'}", stages + ["exact"], not args.quiet
    )
    common = dict(
        measure=args.measure,
        distance=args.distance_factor,
        max_steps=args.max_steps,
        model=model,
        exact_initial=True,
        resolution=args.resolution,
        progress=bar,
    )
    try:
        if smooth:
            res = vpq_jax.smooth_path(mesh, eyes, closed=args.closed, **common)
        else:
            res = vpq_jax.camera_path(
                mesh,
                views=None if keyframes is not None else args.views,
                keyframes=keyframes,
                frames=args.frames,
                closed=not args.open,
                **common,
            )
    finally:
        bar.close()
    names = ["path.json", "path.png", "quality.png"]
    with _staged(args.out) as tmp:
        _pictures(mesh, model, res, tmp, video, args)
        record: dict[str, Any] = {"mesh": mesh.name, "faces": mesh.num_faces, **res.summary()}
        with open(os.path.join(tmp, "path.json"), "w") as fh:
            fh.write(_json_lines(record))
    if video is not None:
        names.append(f"path.{video}")
    if args.json:  # stdout is the JSON document alone
        print(dumps(record))
    else:
        _report(res, smooth)
        for f in names:
            print(f"wrote {os.path.join(args.out, f)}")
    if not args.quiet:
        print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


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
    from ._main import with_error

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
