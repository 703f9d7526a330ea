"""Camera orientation along a path: up vectors that turn as little as possible.

The up vector of each frame is the previous one carried by the rotation that takes the
previous viewing direction to the new one about their common normal (parallel transport
along the great circle between them: a rotation-minimising frame, so the picture never
flips or spins about the view axis). Unlike a projection of the previous up onto the new
image plane, this is defined, and continuous, when the previous up vector is the new
viewing direction (a path that turns 90 degrees towards the top of the picture). On a
closed path the up vector carried once around the loop comes back turned by some angle
(the loop's holonomy); that twist is spread evenly over the frames, so the last frame
joins the first without a jump.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

_WORLD_UPS = (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))


def _project(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    p = v - (v @ f) * f
    return p / np.linalg.norm(p)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation of ``v`` about unit ``axis``."""
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1.0 - c)


def transport(v: np.ndarray, f0: np.ndarray, f1: np.ndarray) -> np.ndarray:
    """Unit ``v`` (orthogonal to unit ``f0``) carried to the plane orthogonal to unit ``f1``
    by the smallest rotation that takes f0 to f1; for f1 = -f0 (no unique such rotation),
    the half turn about ``v`` itself, which leaves it unchanged."""
    axis = np.cross(f0, f1)
    s = float(np.linalg.norm(axis))
    if s < 1e-12:  # parallel or opposite: v is already orthogonal to f1
        return _project(v, f1)
    turned = _rotate(v, axis / s, float(np.arctan2(s, f0 @ f1)))
    return _project(turned, f1)  # removes rounding drift; |turned . f1| ~ 1e-16


def up_vectors(
    eyes: Float[np.ndarray, "T 3"], targets: Float[np.ndarray, "T 3"], closed: bool
) -> Float[np.ndarray, "T 3"]:
    """Unit up vectors, orthogonal to each frame's viewing direction, continuous along the
    path (and around it when ``closed``). The first frame's is world +y (or the first of
    +z, +x not near its viewing direction) in its image plane."""
    fwd = np.asarray(targets, np.float64) - np.asarray(eyes, np.float64)
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    first = next(u for u in _WORLD_UPS if abs(u @ fwd[0]) < 0.95)
    up = np.empty_like(fwd)
    up[0] = _project(first, fwd[0])
    for t in range(1, len(fwd)):
        up[t] = transport(up[t - 1], fwd[t - 1], fwd[t])
    if closed and len(fwd) > 2:
        back = transport(up[-1], fwd[-1], fwd[0])  # carried once around, to frame 0
        twist = np.arctan2(np.cross(back, up[0]) @ fwd[0], back @ up[0])
        for t in range(1, len(fwd)):
            up[t] = _project(_rotate(up[t], fwd[t], twist * t / len(fwd)), fwd[t])
    return up
