"""Helpers shared by the notebooks: finding meshes, viewpoint-sphere pictures, error bands,
shaded renders from an item buffer, and saving the README's figures.

Plotting only: every number the notebooks show comes from the public API
(``import vpq_jax as vq``). The sphere pictures follow Sbert et al. 2005 (Fig. 2): the
unit sphere of view directions drawn orthographically from +z (left disk) and from -z
(right disk), both with +y up, so every point of a disk is a view direction.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

# Two disks of radius 1 in one axes: the front (+z) one centred at x = -GAP, the back one
# at x = +GAP.
GAP = 1.12
_NEIGHBOURS = 6


# --- files -------------------------------------------------------------------------------


def repo_root(start: str | os.PathLike[str] | None = None) -> Path:
    """The nearest folder at or above ``start`` (default: the working directory) that holds
    ``pyproject.toml``; the working directory itself if there is none."""
    here = Path.cwd() if start is None else Path(start)
    for d in (here.resolve(), *here.resolve().parents):
        if (d / "pyproject.toml").is_file():
            return d
    return here.resolve()


def shared_meshes() -> Path | None:
    """The real meshes: ``$VPQ_SHARED_MESHES`` if set, else ``../shared/meshes`` next to the
    repository; None if that folder does not exist."""
    env = os.environ.get("VPQ_SHARED_MESHES")
    d = Path(env) if env else repo_root().parent / "shared" / "meshes"
    return d if d.is_dir() else None


def find_mesh(*names: str) -> Path | None:
    """The first of ``names`` found in `shared_meshes`, or None."""
    d = shared_meshes()
    for name in names:
        if d is not None and (d / name).is_file():
            return d / name
    return None


def save_figure(fig, name: str, dpi: int = 90) -> None:
    """Save ``fig`` as ``docs/img/<name>.png`` when ``$VPQ_NOTEBOOK_SAVE_FIGURES`` is set
    (how the README's pictures are made; see ``docs/make_figures.py``)."""
    if not os.environ.get("VPQ_NOTEBOOK_SAVE_FIGURES"):
        return
    out = repo_root() / "docs" / "img"
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / f"{name}.png", dpi=dpi, bbox_inches="tight")


# --- viewpoint spheres -------------------------------------------------------------------


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def interpolate(directions, values, queries, k: int = _NEIGHBOURS) -> np.ndarray:
    """Values at unit ``queries`` from the ``k`` nearest sample ``directions``, weighted by
    a spherical Gaussian of half the mean sample spacing."""
    from scipy.spatial import cKDTree

    d = unit(directions)
    v = np.asarray(values, dtype=np.float64)
    k = min(k, len(d))
    sigma = 0.5 * np.sqrt(4 * np.pi / len(d))
    chord, idx = cKDTree(d).query(queries, k=k)
    chord, idx = chord.reshape(len(queries), k), idx.reshape(len(queries), k)
    logw = -0.5 * chord**2 / sigma**2  # (cos - 1) / sigma^2
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    return (w * v[idx]).sum(axis=1) / w.sum(axis=1)


def _hemisphere(pixels: int, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Directions of an orthographic picture of the sphere seen from ``sign * z`` (+y up;
    from -z the picture's right is -x) and the inside-disk mask."""
    u = (np.arange(pixels) + 0.5) / pixels * 2.0 - 1.0
    x, y = np.meshgrid(u, -u)
    inside = x * x + y * y <= 1.0
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, None))
    return np.stack([sign * x, y, sign * z], axis=-1), inside


def sphere_map(
    ax,
    directions,
    values,
    *,
    cmap="viridis",
    vmin=None,
    vmax=None,
    title: str | None = None,
    pixels: int = 161,
    labels: bool = True,
):
    """Draw ``values`` at ``directions`` over the viewpoint sphere on ``ax`` (two disks:
    seen from +z on the left, from -z on the right); return the image for a colour bar."""
    import matplotlib.pyplot as plt

    v = np.asarray(values, dtype=np.float64)
    vmin = float(np.nanmin(v)) if vmin is None else vmin
    vmax = float(np.nanmax(v)) if vmax is None else vmax
    cm = plt.get_cmap(cmap).with_extremes(bad=(0, 0, 0, 0))
    t = np.linspace(0, 2 * np.pi, 200)
    im = None
    names = ("from +z (+x right)", "from −z (+x left)")
    for centre, sign, name in zip((-GAP, GAP), (1.0, -1.0), names, strict=True):
        q, inside = _hemisphere(pixels, sign)
        img = np.full(inside.shape, np.nan)
        img[inside] = interpolate(directions, v, q[inside])
        extent = (centre - 1, centre + 1, -1, 1)
        im = ax.imshow(img, cmap=cm, vmin=vmin, vmax=vmax, extent=extent)
        ax.plot(centre + np.cos(t), np.sin(t), color="black", lw=0.8)
        if labels:
            ax.text(centre, -1.16, name, ha="center", va="top", fontsize=8)
            ax.text(centre, 1.04, "+y", ha="center", va="bottom", fontsize=7, color="0.3")
    ax.set_xlim(-GAP - 1.15, GAP + 1.15)
    ax.set_ylim(-1.32, 1.18)
    ax.set_aspect("equal")
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize=10)
    return im


def sphere_xy(directions) -> tuple[np.ndarray, np.ndarray]:
    """Picture coordinates (x, y) of unit ``directions`` in a `sphere_map`."""
    d = unit(np.atleast_2d(directions))
    front = d[:, 2] >= 0
    x = np.where(front, -GAP + d[:, 0], GAP - d[:, 0])
    return x, d[:, 1]


def sphere_line(ax, directions, **style) -> None:
    """A polyline of unit ``directions`` on a `sphere_map`, broken where it passes from one
    hemisphere (disk) to the other."""
    d = unit(np.atleast_2d(directions))
    x, y = sphere_xy(d)
    front = d[:, 2] >= 0
    jump = np.flatnonzero(front[1:] != front[:-1]) + 1
    for xs, ys in zip(np.split(x, jump), np.split(y, jump), strict=True):
        ax.plot(xs, ys, **style)


def sphere_points(ax, directions, **style):
    """Scatter unit ``directions`` on a `sphere_map`."""
    x, y = sphere_xy(directions)
    return ax.scatter(x, y, **{"zorder": 5, **style})


def sphere_label(ax, direction, text: str, **style) -> None:
    """A numbered badge at ``direction`` on a `sphere_map`."""
    x, y = sphere_xy(direction)
    box = dict(boxstyle="circle,pad=0.15", fc="black", ec="white", lw=0.6)
    ax.annotate(
        text,
        (x[0], y[0]),
        ha="center",
        va="center",
        fontsize=8,
        color="white",
        fontweight="bold",
        zorder=7,
        bbox=box,
        **style,
    )


# --- error bands -------------------------------------------------------------------------


def error_band(ax, x, values, measure: str, **style):
    """Shade ``values[measure]`` ± ``values[measure + "_error"]`` over ``x`` on ``ax``, for a
    dict of per-view exact values that carries error estimates (`vq.exact_sweep`'s,
    `CameraPath.exact`); nothing where it has none (the heuristic). Returns the band or
    None."""
    err = values.get(f"{measure}_error")
    if err is None:
        return None
    v, e = np.asarray(values[measure], np.float64), np.asarray(err, np.float64)
    return ax.fill_between(x, v - e, v + e, **{"alpha": 0.3, "lw": 0, **style})


# --- renders -----------------------------------------------------------------------------


def shade(mesh, view, *, colour=(0.96, 0.82, 0.62), face_rgb=None, edges: str = "crease", lit=True):
    """An RGB picture of an `ExactView` from its item buffer: two-sided Lambert under a
    light above and left of the camera, plus some ambient light, on white.

    face_rgb: optional (F, 3) colours per face (e.g. a measure painted on the faces),
        instead of the single ``colour``.
    edges: "crease" (outline and edges where the normal turns by > 40 degrees), "all"
        (every face boundary: shows the triangulation) or "none".
    lit: False paints the colours flat (for values painted on the faces).
    """
    ids = view.item_buffer
    hit = ids >= 0
    face = np.where(hit, ids, 0)
    n = mesh.face_normals[face]
    cam = view.camera
    to_light = unit(-cam.forward + 0.5 * cam.up - 0.35 * cam.right)
    light = 0.25 + 0.75 * np.abs(n @ to_light) if lit else np.ones(ids.shape)
    base = np.asarray(colour, float)[None, None] if face_rgb is None else face_rgb[face]
    rgb = np.where(hit[..., None], light[..., None] * base, 1.0)
    if edges != "none":
        line = np.zeros(ids.shape, bool)
        for a, b in (
            ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
            ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
        ):
            differ = ids[a] != ids[b]
            if edges == "crease":
                cos = np.abs(np.einsum("ijk,ijk->ij", n[a], n[b]))
                differ &= (ids[a] < 0) | (ids[b] < 0) | (cos < np.cos(np.radians(40)))
            line[a] |= differ & hit[a]
            line[b] |= differ & hit[b]
        rgb[line] = (0.15, 0.12, 0.1)
    return np.clip(rgb, 0.0, 1.0)
