"""Free space, checked exactly: an eye is free when it lies outside every closed solid of the
mesh and at least the clearance from every surface.

- **Inside.** The generalised winding number of the mesh's closed surfaces about the
  point (`_clearance_numba.winding`, over the faces that `_converged.Geometry.sealed`
  marks, with their orientation): 1 inside a solid, 0 outside; a point counts as inside
  above 1/2. Open parts (a ground plane, a cloth) enclose nothing and do not count.
- **Clearance.** The float64 distance to the nearest triangle (`_clearance_numba.nearest`,
  every face, pruned by bounding spheres). The default clearance is `DEFAULT_CLEARANCE`
  (0.5 %) of the bounding radius.

Both work in the bounding-sphere frame (`Mesh.local`), so they do not depend on the mesh's
scale or position; distances are reported in the mesh's units.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from .._errors import CameraError
from .._geometry._mesh import Mesh

DEFAULT_CLEARANCE = 0.005  # of the bounding radius
INSIDE = 0.5  # winding number above which a point is inside a solid
PART_PAD = 1e-7  # bounding radii: a closed surface's box, padded for the winding number


@dataclasses.dataclass(frozen=True)
class FreeSpace:
    """Of each point: ``distance`` to the nearest surface (mesh units), that ``face``
    (-1 for a mesh with no face) and the ``winding`` number of the closed surfaces about it."""

    distance: Float[np.ndarray, " n"]
    face: Int[np.ndarray, " n"]
    winding: Float[np.ndarray, " n"]

    @property
    def inside(self) -> np.ndarray:
        return self.winding > INSIDE

    def clear(self, clearance: float) -> np.ndarray:
        """Whether each point is in free space: outside every solid and at least
        ``clearance`` (mesh units) from every surface (the rules `check_free` names)."""
        return ~self.inside & (self.distance >= clearance)


def free_space_of(
    mesh: Mesh,
    tri: Float[np.ndarray, "faces 3 3"],
    sealed: np.ndarray,
    points: Float[np.ndarray, "n 3"],
    parts: tuple | None = None,
) -> FreeSpace:
    """`FreeSpace` of ``points`` (mesh units) for ``mesh``, whose triangles in the
    bounding-sphere frame are ``tri`` and whose closed surfaces' faces carry ``sealed``
    (+1/-1 by orientation, 0 for the others; `_converged.Geometry.sealed`). With
    ``parts`` (`_converged.Geometry.sealed_parts`) a point's winding number sums only the
    closed surfaces whose bounding boxes (padded by `PART_PAD`) hold it: the same value
    (outside its box a closed surface's is 0), ~50x faster on the 250k-face town."""
    from ._clearance_numba import nearest, winding, winding_parts

    p = np.ascontiguousarray(mesh.local(np.asarray(points, np.float64).reshape(-1, 3)))
    centre = tri.mean(axis=1)
    reach = np.sqrt(((tri - centre[:, None]) ** 2).sum(axis=2).max(axis=1))
    dist, face = np.empty(len(p)), np.empty(len(p), np.int64)
    nearest(tri, centre, reach, p, dist, face)
    wind = np.empty(len(p))
    if parts is None:
        winding(tri, np.asarray(sealed, np.int8), p, wind)
    else:
        winding_parts(tri, np.asarray(sealed, np.int8), *parts, PART_PAD, p, wind)
    return FreeSpace(dist * mesh.radius, face, wind)


def clearance_of(mesh: Mesh, clearance: float | None) -> float:
    """The clearance in mesh units: ``clearance`` if given (a number >= 0), else
    `DEFAULT_CLEARANCE` of the bounding radius; `CameraError` for anything else."""
    if clearance is None:
        return DEFAULT_CLEARANCE * mesh.radius
    try:
        c = float(clearance)
    except (TypeError, ValueError):
        raise CameraError(f"clearance must be a distance >= 0, got {clearance!r}") from None
    if not (np.isfinite(c) and c >= 0.0):
        raise CameraError(f"clearance must be a finite distance >= 0, got {c}")
    return c


def check_free(
    space: FreeSpace, eyes: Float[np.ndarray, "n 3"], clearance: float, what: str = "eye"
) -> None:
    """`CameraError` for the first eye that is inside a solid or closer than ``clearance``
    (mesh units) to a surface, saying which rule it breaks and by how much."""
    for i in range(len(eyes)):
        name = what if len(eyes) == 1 else f"{what} {i}"
        e = np.asarray(eyes[i]).tolist()
        if space.inside[i]:
            raise CameraError(
                f"{name} {e} is inside closed geometry (winding number "
                f"{space.winding[i]:.2f}; {space.distance[i]:.4g} from the nearest surface, "
                f"face {space.face[i]}): a pose's eye must be in free space"
            )
        if space.distance[i] < clearance:
            raise CameraError(
                f"{name} {e} is {space.distance[i]:.4g} from the nearest surface (face "
                f"{space.face[i]}), closer than the clearance {clearance:.4g} by "
                f"{clearance - space.distance[i]:.4g}"
            )
