"""Plans (top views, x right and z down the page, looking down -y) of cameras inside a
scene: a region search's poses, a free-space path before and after smoothing, and the
exact quality per frame of such a path."""

from __future__ import annotations

import os

import numpy as np
from jaxtyping import Float, Int

from ._common import measure_cmap, measure_unit, pyplot

ARROW = 0.04  # of the plan's width: the length of a direction's tick


def _floor_plan(ax, vertices: Float[np.ndarray, "v 3"], faces: Int[np.ndarray, "f 3"]) -> None:
    """The faces above the lowest tenth of the scene's height, projected on x-z, grey."""
    from matplotlib.collections import PolyCollection

    tri = vertices[faces]
    y = vertices[:, 1]
    keep = tri[:, :, 1].max(axis=1) > y.min() + 0.1 * (y.max() - y.min())
    ax.add_collection(PolyCollection(tri[keep][:, :, [0, 2]], facecolors="0.82", edgecolors="none"))
    ax.set_xlim(vertices[:, 0].min(), vertices[:, 0].max())
    ax.set_ylim(vertices[:, 2].max(), vertices[:, 2].min())  # z down the page
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("z")


def _ticks(ax, eyes: np.ndarray, dirs: np.ndarray, width: float, **style) -> None:
    d = dirs[:, [0, 2]]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(n > 1e-9, d / np.maximum(n, 1e-9), 0.0) * ARROW * width
    for e, t in zip(eyes[:, [0, 2]], d, strict=True):
        ax.plot([e[0], e[0] + t[0]], [e[1], e[1] + t[1]], **style)


def plot_region_search(result, vertices, faces, path: str | os.PathLike[str], title: str) -> None:
    """A region `best_view`: the coarse poses' eyes coloured by their soft value, each
    start's trace, the exactly scored candidates and the answer with its direction."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6.5), dpi=110)
    _floor_plan(ax, np.asarray(vertices), np.asarray(faces))
    v = np.asarray(result.coarse_values, float)
    ok = np.isfinite(v)
    sc = ax.scatter(result.coarse_eyes[ok, 0], result.coarse_eyes[ok, 2], c=v[ok], s=6,
                    cmap=measure_cmap(plt, result.maximise), alpha=0.7)  # fmt: skip
    for tr in result.trace:
        ax.plot(tr[:, 0], tr[:, 2], "-", color="k", lw=0.8)
    ax.scatter(result.candidate_eyes[:, 0], result.candidate_eyes[:, 2], marker="o",
               facecolors="none", edgecolors="k", s=40, label="scored exactly")  # fmt: skip
    pose = result.pose
    width = float(np.ptp(np.asarray(vertices)[:, 0]))
    _ticks(ax, pose.eye[None], pose.direction[None], 2.5 * width, color="red", lw=2)
    ax.scatter([pose.eye[0]], [pose.eye[2]], marker="*", s=180, color="red", zorder=5,
               label=f"best: exact {result.exact_value:.4g}")  # fmt: skip
    fig.colorbar(
        sc, ax=ax, shrink=0.8, label=f"soft {result.measure} ({measure_unit(result.measure)})"
    )
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_free_path(result, vertices, faces, path: str | os.PathLike[str], title: str) -> None:
    """A free-space path on the plan: the input (grey, repaired frames marked), the
    smoothed path (blue) and every frame's direction."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6.5), dpi=110)
    _floor_plan(ax, np.asarray(vertices), np.asarray(faces))
    width = float(np.ptp(result.eyes[:, 0])) or 1.0
    loop = [0] if result.closed else []

    def line(e, **style):
        idx = list(range(len(e))) + loop
        ax.plot(e[idx, 0], e[idx, 2], **style)

    line(result.input_eyes, color="0.45", lw=0.8, marker=".", ms=3, label="input")
    _ticks(ax, result.input_eyes, result.initial_directions, width, color="0.55", lw=0.6)
    rep = result.repaired
    if rep.any():
        ax.scatter(result.input_eyes[rep, 0], result.input_eyes[rep, 2], marker="x",
                   color="red", s=30, label=f"repaired ({int(rep.sum())})")  # fmt: skip
    line(result.eyes, color="tab:blue", lw=1.6, label="smoothed")
    _ticks(ax, result.eyes, result.directions, width, color="tab:blue", lw=1.0)
    ax.set_xlim(result.input_eyes[:, 0].min() - 0.15 * width,
                result.input_eyes[:, 0].max() + 0.15 * width)  # fmt: skip
    z = result.input_eyes[:, 2]
    ax.set_ylim(z.max() + 0.15 * width, z.min() - 0.15 * width)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def plot_free_quality(result, path: str | os.PathLike[str], title: str) -> None:
    """Exact value of the path's measure per frame, before (the start path) and after."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.2), dpi=110)
    m = result.measure
    t = np.arange(result.frames)
    if result.initial_exact is not None:
        ax.plot(t, result.initial_exact[m], color="0.5", lw=1, label="input (repaired)")
    if result.exact is not None:
        ax.plot(t, result.exact[m], color="tab:blue", lw=1.6, label="smoothed")
    ax.set_xlabel("frame")
    ax.set_ylabel(f"exact {m} ({measure_unit(m)})")
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
