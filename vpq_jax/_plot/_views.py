"""Pictures of searches and selections: the viewpoint sphere with a search's starts, paths
and optimum; a numbered grid of views; the mixture-KL curve of a selection."""

from __future__ import annotations

import os

import numpy as np

from ._common import draw_hemispheres, draw_path, limits, measure_cmap, prepare, pyplot, unit


def plot_search(result, center: np.ndarray, path: str | os.PathLike[str], title: str) -> None:
    """The coarse soft sweep of a `BestView` over the sphere, with every start (white
    dots), its path to its end point (white lines) and the winner (red star)."""
    plt = pyplot()
    d, v = prepare(result.coarse_eyes - center, result.coarse_values)
    cmap = measure_cmap(plt, result.maximise)
    vmin, vmax = limits(v)
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.6), dpi=110)
    im = draw_hemispheres(axes, d, v, cmap=cmap, vmin=vmin, vmax=vmax, marks=[])
    starts = unit(result.start_eyes - center)
    best = unit(result.eye - center)
    for ax, sign in zip(axes, (1.0, -1.0), strict=True):
        for trace in result.trace:
            draw_path(ax, sign, unit(trace - center), color="white", lw=1.0, alpha=0.9)
        on = (starts[:, 2] >= 0) == (sign > 0)
        ax.scatter(
            sign * starts[on, 0],
            starts[on, 1],
            s=22,
            c="white",
            edgecolors="black",
            linewidths=0.6,
            zorder=5,
        )
        if (best[2] >= 0) == (sign > 0):
            ax.scatter(
                [sign * best[0]],
                [best[1]],
                marker="*",
                s=320,
                c="red",
                edgecolors="white",
                zorder=6,
            )
    bar = fig.colorbar(im, ax=axes, shrink=0.8, pad=0.03)
    bar.set_label(f"soft {result.measure} ({'higher' if result.maximise else 'lower'} is better)")
    if not result.maximise:
        bar.ax.invert_yaxis()
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], ls="none", marker="*", ms=16, mfc="red", mec="black"),
        Line2D([], [], ls="none", marker="o", ms=6, mfc="white", mec="black"),
        Line2D([], [], color="grey", lw=1.5),
    ]
    names = [
        f"best view: exact {result.measure} = {result.exact_value:.4g}"
        + (f" ± {result.exact_error:.1g}" if np.isfinite(result.exact_error) else ""),
        f"{len(starts)} starts (best of the coarse sweep)",
        "gradient search paths",
    ]
    fig.legend(
        handles, names, loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.45, -0.02)
    )
    fig.suptitle(title, fontsize=13)
    fig.savefig(os.fspath(path), bbox_inches="tight")
    plt.close(fig)


def plot_views(images: list[np.ndarray], captions: list[str], path, title: str) -> None:
    """A grid of rendered views (RGB arrays), numbered from 1, with a caption each."""
    plt = pyplot()
    n = len(images)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.6 * rows), dpi=110, squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i >= n:
            continue
        ax.imshow(images[i])
        ax.set_title(captions[i], fontsize=9)
        ax.text(
            0.04,
            0.96,
            str(i + 1),
            transform=ax.transAxes,
            va="top",
            ha="left",
            fontsize=16,
            fontweight="bold",
            color="white",
            bbox=dict(boxstyle="circle", fc="black", ec="white"),
        )
    fig.suptitle(title, fontsize=12)
    fig.tight_layout()
    fig.savefig(os.fspath(path), bbox_inches="tight")
    plt.close(fig)


def plot_kl_curve(
    curves: dict[str, np.ndarray],
    path,
    title: str,
    points: dict | None = None,
    errors: dict[str, np.ndarray] | None = None,
) -> None:
    """Mixture KL against the number of views, one line per entry of ``curves`` (with a
    band of ± ``errors[label]``, the exact values' error estimates, where given and
    finite) and one marker per entry ``label: (views, KL)`` of ``points``."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=110)
    for i, (label, c) in enumerate(curves.items()):
        x = np.arange(1, len(c) + 1)
        (line,) = ax.plot(x, c, marker="os^D"[i % 4], label=label)
        err = None if errors is None else errors.get(label)
        if err is not None and np.all(np.isfinite(err)):
            c, err = np.asarray(c, np.float64), np.asarray(err, np.float64)
            ax.fill_between(x, c - err, c + err, color=line.get_color(), alpha=0.3, lw=0)
    for label, (x, y) in (points or {}).items():
        ax.scatter([x], [y], marker="*", s=160, c="red", zorder=5, label=label)
    ax.set_xlabel("number of views")
    ax.set_ylabel("mixture KL to the area distribution (nats)")
    ax.set_xticks(np.arange(1, max(len(c) for c in curves.values()) + 1))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(os.fspath(path), bbox_inches="tight")
    plt.close(fig)
