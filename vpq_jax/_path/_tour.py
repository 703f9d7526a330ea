"""Tours on the viewpoint sphere: a short visiting order of a few views and the
great-circle path through them, sampled at an even speed.

The order is nearest neighbour from the first view, improved by 2-opt (reversing a stretch
of the tour while that shortens it), with great-circle (angular) distances. The path then
runs along the great circle arc between consecutive views; the number of frames given to
each arc is proportional to its length (largest remainders), so every view is a frame and
the camera moves at a near constant speed.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from .._errors import VPQError


def unit(v: Float[np.ndarray, "*batch 3"]) -> Float[np.ndarray, "*batch 3"]:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angles(a: Float[np.ndarray, "n 3"], b: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, "n m"]:
    """Angles (radians) between unit directions, by atan2 (exact near 0 and pi)."""
    cross = np.linalg.norm(np.cross(a[:, None], b[None]), axis=-1)
    return np.arctan2(cross, a @ b.T)


def _length(order: list[int], dist: np.ndarray, closed: bool) -> float:
    legs = [dist[i, j] for i, j in zip(order[:-1], order[1:], strict=True)]
    if closed and len(order) > 2:
        legs.append(dist[order[-1], order[0]])
    return float(np.sum(legs))


def tour_order(dirs: Float[np.ndarray, "n 3"], closed: bool = True) -> Int[np.ndarray, " n"]:
    """A short order of visiting the unit directions ``dirs``, starting at ``dirs[0]``:
    nearest neighbour, then 2-opt until no reversal shortens the tour (closed: a loop back
    to the start; open: a path that may end anywhere)."""
    d = unit(dirs)
    n = len(d)
    dist = angles(d, d)
    order = [0]
    left = set(range(1, n))
    while left:
        last = order[-1]
        nxt = min(left, key=lambda j: (dist[last, j], j))
        order.append(nxt)
        left.remove(nxt)
    best = _length(order, dist, closed)
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                cand = order[:i] + order[i : j + 1][::-1] + order[j + 1 :]
                length = _length(cand, dist, closed)
                if length < best - 1e-12:
                    order, best, improved = cand, length, True
    return np.array(order, dtype=int)


def slerp(
    a: Float[np.ndarray, "3"], b: Float[np.ndarray, "3"], t: Float[np.ndarray, " k"]
) -> Float[np.ndarray, "k 3"]:
    """Points at fractions ``t`` of the great-circle arc from unit ``a`` to unit ``b``
    (for antipodal a, b: through a fixed perpendicular direction)."""
    omega = float(angles(a[None], b[None])[0, 0])
    if omega < 1e-9:
        return np.repeat(a[None], len(t), axis=0)
    if np.pi - omega < 1e-6:  # any great circle joins antipodes: pick one
        axis = np.eye(3)[np.argmin(np.abs(a))]
        perp = unit(axis - (axis @ a) * a)
        ang = np.pi * np.asarray(t)[:, None]
        return np.cos(ang) * a + np.sin(ang) * perp
    t = np.asarray(t)[:, None]
    return (np.sin((1 - t) * omega) * a + np.sin(t * omega) * b) / np.sin(omega)


def frame_counts(lengths: Float[np.ndarray, " legs"], frames: int) -> Int[np.ndarray, " legs"]:
    """Frames per leg (each >= 1), proportional to ``lengths``, summing to ``frames``."""
    legs = len(lengths)
    if frames < legs:
        raise VPQError(f"frames ({frames}) must be at least the number of legs ({legs})")
    total = float(np.sum(lengths))
    share = np.full(legs, frames / legs) if total <= 0 else np.asarray(lengths) / total * frames
    counts = np.maximum(np.floor(share).astype(int), 1)
    while counts.sum() > frames:  # the minimum of 1 took too many: take from legs above 1
        counts[np.argmax(np.where(counts > 1, counts - share, -np.inf))] -= 1
    rest = share - counts
    for i in np.argsort(-rest, kind="stable")[: frames - counts.sum()]:
        counts[i] += 1
    return counts


def great_circle_path(
    dirs: Float[np.ndarray, "k 3"],
    frames: int,
    closed: bool = True,
    distances: Float[np.ndarray, " k"] | None = None,
) -> tuple[Float[np.ndarray, "frames 3"], Float[np.ndarray, " frames"], Int[np.ndarray, " k"]]:
    """``frames`` points along the great-circle arcs through unit ``dirs`` in the given
    order (closed: back to the first; open: ending at the last).

    Returns (directions, distances, keys): unit directions, distances interpolated
    linearly along each arc from ``distances`` (ones if None), and the frame index of
    each of ``dirs`` (every one of them is a frame)."""
    d = unit(dirs)
    k = len(d)
    r = np.ones(k) if distances is None else np.asarray(distances, dtype=np.float64)
    if k == 1:
        raise VPQError("a path needs at least 2 distinct views or keyframes")
    ends = list(range(1, k)) + ([0] if closed else [])
    starts = list(range(len(ends)))
    lengths = np.array(
        [angles(d[i][None], d[j][None])[0, 0] for i, j in zip(starts, ends, strict=True)]
    )
    # open paths end exactly on the last view: it takes one frame of its own
    counts = frame_counts(lengths, frames - (0 if closed else 1))
    out, dist, keys = [], [], []
    for i, j, c in zip(starts, ends, counts, strict=True):
        keys.append(sum(len(o) for o in out))
        t = np.arange(c) / c
        out.append(slerp(d[i], d[j], t))
        dist.append(r[i] + (r[j] - r[i]) * t)
    if not closed:
        keys.append(sum(len(o) for o in out))
        out.append(d[-1][None])
        dist.append(r[-1:])
    return np.concatenate(out), np.concatenate(dist), np.array(keys, dtype=int)
