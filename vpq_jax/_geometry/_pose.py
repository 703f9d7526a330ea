"""Camera poses in free space: an eye anywhere, a viewing direction, a field of view and an
up hint.

A `Pose` is what a walkthrough records and what a camera inside a scene is: unlike the
object-centred viewpoints (`_viewpoints`: an eye outside the bounding sphere looking at
its centre, with the fov fitted to it) it says nothing about the mesh. Whether its eye
lies in free space (outside every closed solid, at least the clearance from every surface)
is checked against the mesh by `vpq_jax._exact._clearance`. Its image is a square
`Camera` of the pose's fov (`_camera.pose_camera`). As an array, a pose is 6 numbers: eye
(3) and unit direction (3); fov and up are shared by the poses of a path.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from .._errors import CameraError

DEFAULT_FOV = 60.0  # degrees, full vertical (= horizontal) angle of a pose's square image


def _point(name: str, value: object) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CameraError(f"{name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,):
        raise CameraError(f"{name} must have shape (3,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise CameraError(f"{name} must be finite, got {v.tolist()}")
    return v


def _direction(name: str, value: object) -> np.ndarray:
    d = _point(name, value)
    n = float(np.linalg.norm(d))
    if n == 0.0 or not np.isfinite(n):
        raise CameraError(f"{name} has zero length: a pose needs a viewing direction")
    return d / n


def check_fov(fov: object) -> float:
    """``fov`` as a float in (0, 179) degrees; `CameraError` otherwise."""
    try:
        f = float(fov)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise CameraError(f"fov must be a number of degrees, got {fov!r}") from None
    if not 0.0 < f < 179.0:
        raise CameraError(f"fov must be in (0, 179) degrees, got {f}")
    return f


@dataclasses.dataclass(frozen=True, eq=False)
class Pose:
    """A camera in free space: ``eye`` (3,), unit viewing ``direction`` (3,) (given of any
    length but zero), ``fov`` the full vertical angle in degrees (default 60; the image is
    square), ``up`` a hint for the image's up (None: +y, or +z when looking along y).

    Raises:
        CameraError: an eye or direction that is not 3 finite numbers, a direction of zero
            length, a fov outside (0, 179), an up of zero length or along the direction.
    """

    eye: Float[np.ndarray, "3"]
    direction: Float[np.ndarray, "3"]
    fov: float = DEFAULT_FOV
    up: Float[np.ndarray, "3"] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "eye", _point("eye", self.eye))
        d = _direction("direction", self.direction)
        object.__setattr__(self, "direction", d)
        object.__setattr__(self, "fov", check_fov(self.fov))
        if self.up is not None:
            u = _direction("up", self.up)
            if np.linalg.norm(np.cross(d, u)) <= 1e-6:
                raise CameraError(f"up {u.tolist()} is parallel to the direction {d.tolist()}")
            object.__setattr__(self, "up", u)

    @classmethod
    def looking_at(
        cls, eye: Float[np.ndarray, "3"], target: Float[np.ndarray, "3"], **kwargs
    ) -> Pose:
        """The pose at ``eye`` looking at ``target`` (`CameraError` if they coincide)."""
        e, t = _point("eye", eye), _point("target", target)
        if np.array_equal(e, t):
            raise CameraError("target coincides with the eye: a pose needs a viewing direction")
        return cls(e, t - e, **kwargs)

    @property
    def array(self) -> Float[np.ndarray, "6"]:
        """Eye and direction, the pose's row in a (T, 6) path."""
        return np.concatenate([self.eye, self.direction])

    def to_dict(self) -> dict:
        """JSON-ready: eye, direction, fov and up (None when not given)."""
        up = None if self.up is None else self.up.tolist()
        return {"eye": self.eye.tolist(), "direction": self.direction.tolist(),
                "fov": self.fov, "up": up}  # fmt: skip


def as_poses(poses: object, fov: float = DEFAULT_FOV, up: object = None) -> list[Pose]:
    """A list of `Pose` from a sequence of poses or a (T, 6) array of eyes and directions
    (whose poses get ``fov`` and ``up``); `CameraError` naming the bad row otherwise."""
    if isinstance(poses, Pose):
        return [poses]
    if isinstance(poses, (list, tuple)) and poses and all(isinstance(p, Pose) for p in poses):
        return list(poses)
    try:
        rows = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        raise CameraError(
            "poses must be Pose objects or a (T, 6) array of eyes and directions"
        ) from None
    if rows.ndim == 1 and rows.shape == (6,):
        rows = rows[None]
    if rows.ndim != 2 or rows.shape[1] != 6 or len(rows) == 0:
        raise CameraError(
            f"poses must be a (T, 6) array of eyes and directions, got shape {rows.shape}"
        )
    out = []
    for i, row in enumerate(rows):
        try:
            out.append(Pose(row[:3], row[3:], fov=fov, up=up))
        except CameraError as exc:
            raise CameraError(f"pose {i}: {exc}") from None
    return out
