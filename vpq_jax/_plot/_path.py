"""Pictures of camera paths: the path on the viewpoint sphere, the quality and coverage
curves, and the animation rendered from the frames."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np

from .._measures._registry import MAXIMISE
from ._common import draw_hemispheres, draw_path, limits, measure_cmap, prepare, pyplot, unit


def plot_path(
    path, center: np.ndarray, sphere_eyes: np.ndarray, sphere_values: np.ndarray, out, title: str
) -> None:
    """The soft measure over the viewpoint sphere (background), the initial tour (dashed
    white), the optimised path with each frame coloured by its exact (else soft) measure,
    and the views or keyframes it started through (numbered)."""
    plt = pyplot()
    maximise = MAXIMISE[path.measure]
    d, v = prepare(sphere_eyes - center, sphere_values)
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.8), dpi=110)
    im = draw_hemispheres(
        axes,
        d,
        v,
        cmap=measure_cmap(plt, maximise),
        vmin=limits(v)[0],
        vmax=limits(v)[1],
        marks=[],
        prefix="",
    )
    dirs = unit(path.eyes - center)
    init = unit(path.initial_eyes - center)
    quality = path.exact[path.measure] if path.exact is not None else path.soft
    # frames that see nothing (KL +inf) get the colour map's "bad" colour, not the scale
    quality = np.asarray(quality, np.float64)
    finite = np.isfinite(quality)
    quality = np.where(finite, quality, np.nan)
    loop = np.r_[np.arange(len(dirs)), 0] if path.closed else np.arange(len(dirs))
    qmin, qmax = limits(quality[finite]) if finite.any() else (0.0, 1.0)
    style = dict(cmap=plt.get_cmap("plasma" if maximise else "plasma_r"), vmin=qmin, vmax=qmax)
    sc = None
    for ax, sign in zip(axes, (1.0, -1.0), strict=True):
        sc = _draw_frames(ax, sign, dirs, init, loop, quality, path.key_frames, style)
    _path_legend(fig, axes, im, sc, path, maximise)
    fig.suptitle(title, fontsize=12)
    fig.savefig(os.fspath(out), bbox_inches="tight")
    plt.close(fig)


def _draw_frames(ax, sign: float, dirs, init, loop, quality, key_frames, style: dict):
    """On the hemisphere seen from ``sign * z``: the initial tour and the path through the
    frames ``loop``, each frame a dot coloured by ``quality`` (``style``: colour map and
    limits), the views it started through numbered, and the first frame a square. Returns
    the dots (for a colour bar)."""
    draw_path(ax, sign, init[loop], color="white", lw=1.2, ls="--", alpha=0.9)
    draw_path(ax, sign, dirs[loop], color="black", lw=2.2)
    on = (dirs[:, 2] >= 0) == (sign > 0)
    sc = ax.scatter(
        sign * dirs[on, 0],
        dirs[on, 1],
        c=np.asarray(quality)[on],
        s=16,
        edgecolors="black",
        linewidths=0.3,
        zorder=5,
        **style,
    )
    for i, k in enumerate(key_frames):
        if (init[k, 2] >= 0) == (sign > 0):
            ax.annotate(
                str(i + 1),
                (sign * init[k, 0], init[k, 1]),
                color="white",
                fontsize=9,
                fontweight="bold",
                ha="center",
                va="center",
                zorder=6,
                bbox=dict(boxstyle="circle,pad=0.15", fc="black", ec="white", lw=0.6),
            )
    if on[0]:
        ax.scatter(
            [sign * dirs[0, 0]], [dirs[0, 1]], marker="s", s=60, c="lime", edgecolors="black",
            zorder=7,
        )  # fmt: skip
    return sc


def _path_legend(fig, axes, im, sc, path, maximise: bool) -> None:
    """`plot_path`'s colour bars (the sphere's measure, the frames' quality) and legend."""
    from matplotlib.lines import Line2D

    better = "higher" if maximise else "lower"
    bar = fig.colorbar(im, ax=axes, shrink=0.75, pad=0.02, location="left")
    bar.set_label(f"soft {path.measure} over the sphere ({better} is better)")
    kind = "exact" if path.exact is not None else "soft"
    bar2 = fig.colorbar(sc, ax=axes, shrink=0.75, pad=0.02)
    bar2.set_label(f"{kind} {path.measure} of each frame")
    if not maximise:
        bar.ax.invert_yaxis()
        bar2.ax.invert_yaxis()
    handles = [
        Line2D([], [], color="black", lw=2.2),
        Line2D([], [], color="grey", lw=1.2, ls="--"),
        Line2D([], [], ls="none", marker="s", mfc="lime", mec="black"),
    ]
    labels = ["optimised path (frames coloured by quality)", "initial tour", "first frame"]
    fig.legend(
        handles, labels, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, -0.03)
    )


def plot_quality(path, out, title: str) -> None:
    """The measure per frame (exact, and the initial path's when known, each with the band
    of its error estimates where it carries them) and the cumulative fraction of the
    surface seen, against the frame index."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.0), dpi=110)
    t = np.arange(path.frames)
    if path.exact is not None:
        ax.plot(t, path.exact[path.measure], color="C0", lw=1.8, label=f"exact {path.measure}")
        _error_band(ax, t, path.exact, path.measure, color="C0")
    ax.plot(t, path.soft, color="C0", lw=1.0, ls=":", label=f"soft {path.measure}")
    if path.initial_exact is not None:
        ax.plot(
            t,
            path.initial_exact[path.measure],
            color="C7",
            lw=1.2,
            ls="--",
            label=f"initial tour, exact {path.measure}",
        )
        _error_band(ax, t, path.initial_exact, path.measure, color="C7")
    better = "higher" if MAXIMISE[path.measure] else "lower"
    ax.set_xlabel("frame")
    ax.set_ylabel(f"{path.measure} ({better} is better)")
    ax.grid(alpha=0.3)
    lines, labels = ax.get_legend_handles_labels()
    if path.coverage is not None:
        ax2 = ax.twinx()
        ax2.plot(t, 100 * path.coverage, color="C3", lw=1.8, label="surface seen so far (exact)")
        if path.initial_exact is not None:
            ax2.plot(
                t,
                100 * path.initial_exact["coverage"],
                color="C3",
                lw=1.0,
                ls="--",
                label="surface seen, initial tour",
            )
        ax2.set_ylabel("surface area seen (%)", color="C3")
        ax2.set_ylim(0, 100)
        l2, lab2 = ax2.get_legend_handles_labels()
        lines, labels = lines + l2, labels + lab2
    ax.set_title(title)
    fig.tight_layout()
    fig.legend(
        lines,
        labels,
        loc="upper center",
        ncol=3,
        fontsize=8,
        frameon=False,
        bbox_to_anchor=(0.5, 0.0),
    )
    fig.savefig(os.fspath(out), bbox_inches="tight")
    plt.close(fig)


def _error_band(ax, t, values: dict, measure: str, **style) -> None:
    """Shade ``values[measure]`` ± ``values[measure + "_error"]`` (the exact values' error
    estimates), if ``values`` has them; non-finite frames are left out."""
    err = values.get(f"{measure}_error")
    if err is None:
        return
    v, e = np.asarray(values[measure], np.float64), np.asarray(err, np.float64)
    ok = np.isfinite(v) & np.isfinite(e)
    lo, hi = np.where(ok, v - e, np.nan), np.where(ok, v + e, np.nan)
    ax.fill_between(t, lo, hi, alpha=0.3, lw=0, **style)


def save_animation(images: np.ndarray, out: str, fps: float = 20.0) -> str:
    """Write frames (T, R, R, 3) uint8 as ``out``: an MP4 (H.264) through ffmpeg when
    ``out`` ends in .mp4 (ffmpeg must be on PATH), otherwise a looping GIF (Pillow).
    Returns the path written."""
    frames = np.asarray(images, np.uint8)
    if out.endswith(".mp4"):
        ffmpeg = shutil.which("ffmpeg")
        if ffmpeg is None:
            raise RuntimeError("writing .mp4 needs ffmpeg on PATH; write a .gif instead")
        h, w = frames.shape[1:3]
        cmd = [
            ffmpeg,
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{w}x{h}",
            "-r",
            str(fps),
            "-i",
            "-",
            "-pix_fmt",
            "yuv420p",
            "-vcodec",
            "libx264",
            out,
        ]
        subprocess.run(cmd, input=frames.tobytes(), check=True)
        return out
    from PIL import Image

    pics = [Image.fromarray(f) for f in frames]
    pics[0].save(
        out, save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0, optimize=True
    )
    return out
