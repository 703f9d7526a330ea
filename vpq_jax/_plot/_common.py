"""What the pictures of `_plot` share: the viewpoint sphere as two opposite hemispheres,
the measures' colour maps and units, and matplotlib without a display.

The hemispheres are orthographic pictures of the unit sphere of view directions seen
from +z ("front") and from -z ("back"), each with +y up (Sbert et al. 2005, Fig. 2 c-d).
Every pixel of a disk is a direction; its colour interpolates the measure at the nearest
sample directions with von Mises (spherical Gaussian) weights.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from .._measures._registry import PIXEL_MEASURES

DISK_PIXELS = 321
NEIGHBOURS = 6


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def import_in_background() -> None:
    """Import `pyplot` (and the artists the pictures use) in a daemon thread, so that a
    command which draws at its end finds them loaded (about 0.5 s of imports, done while
    the foreground waits for XLA or Embree). A foreground import of them meanwhile waits
    for this one (Python's per-module import locks)."""
    import threading

    def load() -> None:
        pyplot()
        import matplotlib.lines  # noqa: F401

    threading.Thread(target=load, name="vpq-pyplot", daemon=True).start()


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` (..., 3) as float64 unit vectors."""
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def measure_unit(measure: str) -> str:
    """The unit of a measure, for colour-bar labels: "unitless" for those counted on
    pixels (the heuristic, fractions of faces and of the image), else "nats" (natural
    logarithms throughout)."""
    return "unitless" if measure in PIXEL_MEASURES else "nats"


def hemisphere_directions(pixels: int, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Directions (pixels, pixels, 3) of an orthographic picture of the unit sphere seen
    from ``sign * z`` with +y up (NaN outside the disk), and the inside-disk mask.

    From +z the picture's right is +x; from -z it is -x (the camera is turned round)."""
    u = (np.arange(pixels) + 0.5) / pixels * 2.0 - 1.0
    x, y = np.meshgrid(u, -u)  # row 0 at the top: y = +1
    r2 = x * x + y * y
    inside = r2 <= 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    d = np.stack([sign * x, y, sign * z], axis=-1)
    d[~inside] = np.nan
    return d, inside


def interpolate(
    directions: Float[np.ndarray, "n 3"],
    values: Float[np.ndarray, " n"],
    queries: Float[np.ndarray, "m 3"],
    k: int = NEIGHBOURS,
) -> Float[np.ndarray, " m"]:
    """Values at unit ``queries`` from the ``k`` nearest samples, von Mises weighted with a
    width of half the mean sample spacing sqrt(4 pi / n)."""
    from scipy.spatial import cKDTree

    n = len(directions)
    k = min(k, n)
    sigma = 0.5 * np.sqrt(4 * np.pi / n)
    chord, idx = cKDTree(directions).query(queries, k=k)
    chord, idx = chord.reshape(len(queries), k), idx.reshape(len(queries), k)
    cos = 1.0 - 0.5 * chord**2
    logw = (cos - 1.0) / sigma**2
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    return (w * values[idx]).sum(axis=1) / w.sum(axis=1)


def prepare(directions, values) -> tuple[np.ndarray, np.ndarray]:
    """Validated float64 (n, 3) unit directions and (n,) values, non-finite samples and
    zero directions left out."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(d) != len(v):
        raise ValueError(f"directions has {len(d)} rows but values has {len(v)}")
    ok = np.isfinite(v) & np.all(np.isfinite(d), axis=1) & (np.linalg.norm(d, axis=1) > 0)
    if not ok.any():
        raise ValueError("no finite values to plot")
    d, v = d[ok], v[ok]
    return d / np.linalg.norm(d, axis=1, keepdims=True), v


def measure_cmap(plt, maximise: bool):
    """viridis running so that better is brighter; NaN (outside the disks) transparent."""
    return plt.get_cmap("viridis" if maximise else "viridis_r").with_extremes(bad=(0, 0, 0, 0))


def limits(v: np.ndarray) -> tuple[float, float]:
    """Colour limits: the range of ``v``, one unit wide about its value if it has one."""
    vmin, vmax = float(v.min()), float(v.max())
    if vmax <= vmin:
        vmin, vmax = vmin - 0.5, vmax + 0.5
    return vmin, vmax


def draw_hemispheres(axes, d, v, *, cmap, vmin, vmax, marks, prefix: str = ""):
    """Draw the front (+z) and back (-z) hemispheres of ``v`` on two axes, with ``marks``
    ((3,) direction, scatter style, label) on the hemisphere each belongs to; return the
    last image (for a colour bar)."""
    im = None
    for ax, sign, name in zip(axes, (1.0, -1.0), ("front (+z)", "back (-z)"), strict=True):
        q, inside = hemisphere_directions(DISK_PIXELS, sign)
        img = np.full(inside.shape, np.nan)
        img[inside] = interpolate(d, v, q[inside])
        im = ax.imshow(img, cmap=cmap, vmin=vmin, vmax=vmax, extent=(-1, 1, -1, 1))
        decorate(ax, sign, prefix + name)
        for vec, style, label in marks:
            mark(ax, sign, vec, label=label, **style)
    return im


def decorate(ax, sign: float, name: str) -> None:
    """Rim, faint graticule (elevations 30 and 60 degrees, azimuths every 45) and axes."""
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="black", lw=1.0)
    for elev in (30, 60):
        r = np.cos(np.radians(elev))
        ax.plot(r * np.cos(t), r * np.sin(t), color="white", lw=0.5, alpha=0.5)
    for az in np.radians(np.arange(0, 180, 45)):
        ax.plot([-np.cos(az), np.cos(az)], [-np.sin(az), np.sin(az)], "w-", lw=0.5, alpha=0.5)
    ax.annotate("+x", xy=(sign * 1.0, 0), xytext=(sign * 1.12, 0), ha="center", va="center")
    ax.annotate("+y", xy=(0, 1.0), xytext=(0, 1.1), ha="center", va="center")
    ax.set_title(name)
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-1.2, 1.2)
    ax.set_aspect("equal")
    ax.axis("off")


def mark(ax, sign: float, vec: np.ndarray, *, label: str, **style) -> None:
    """Mark a direction on the hemisphere it belongs to (z >= 0 front, z < 0 back)."""
    n = np.linalg.norm(vec)
    if not n > 0:
        return
    x, y, z = vec / n
    if (z >= 0) == (sign > 0):
        ax.scatter([sign * x], [y], zorder=5, label=label, **{"linewidths": 1.0, **style})


def draw_path(ax, sign: float, dirs: np.ndarray, **style) -> None:
    """A polyline of unit directions on the hemisphere seen from ``sign * z`` (the parts
    on the other hemisphere are left out)."""
    on = (dirs[:, 2] >= 0) == (sign > 0)
    x = np.where(on, sign * dirs[:, 0], np.nan)
    y = np.where(on, dirs[:, 1], np.nan)
    ax.plot(x, y, **style)
