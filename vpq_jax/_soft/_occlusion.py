"""Occlusion masks: which part of each face is visible from each sample viewpoint (host).

Each face has points (`_masks.mask_points`: area-weighted surface points on the larger
faces, deterministic seed; on the small faces of a fine mesh a cover of their corners,
shared with their neighbours). From every sample eye, each point casts an Embree occlusion
ray towards the eye; a face's entry is the fraction of its points that see the eye: the
visibility of the face's side that looks at that eye.

The soft model interpolates a face's visibility over the k sample views nearest to the
query eye, and must use the visibility of the side the query eye sees. So the entries are
split into one mask per side: in the front mask, entries of sample views
that see the face's back carry no measurement; they are filled, before the model is built,
with the face's front visibility measured at grazing (from the sample views just on the
front side of its silhouette), and likewise for the back mask. A silhouette face's front
visibility is then interpolated from front measurements only (storing 0 or 1 there
instead would bias it), and the query needs no per-face normalisation: one multiply-add
per face and sample.

For a closed, consistently outward-wound mesh the back side of every face is inside the
object and never visible: no back rays are cast and there is no back mask (``closed``).

Storage: uint8 ``round(255 * fraction)``, 1 byte per face per sample view per side.
`_masks` builds the masks (coarse to fine, with fewer rays, filled in place); this
module holds the surface points, the closedness test and the rays of one eye
(`MaskBuilder`, for `exact_visibility`).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from .._geometry._mesh import Mesh
from .._geometry._mesh_numba import edges_pair_up
from .._geometry._sorting import unique_rows

LEVELS = 255
OFFSET = 1e-4  # ray start offset towards the eye, in bounding-sphere radii


def is_closed(mesh: Mesh) -> bool:
    """Watertight with outward, consistent winding, after merging coincident vertices:
    every directed edge of a face (between two distinct merged corners) appears exactly
    once and its reverse exactly once (each edge joins two faces that wind it oppositely;
    `_mesh_numba.edges_pair_up`, in linear time),
    no face has two equal corners, and the enclosed volume is positive. Vertices are
    merged as trimesh merges them, rounded to 1e-8 in the bounding-sphere frame (the
    volume scales as radius^3); trimesh's own test took 11 s on 5.24 M faces."""
    if mesh.num_faces == 0:
        return False
    key = np.round(mesh.local(mesh.vertices) * 1e8).astype(np.int64)
    _, merged = unique_rows(key)
    c = merged.reshape(-1)[mesh.faces]
    if not edges_pair_up(c, int(c.max()) + 1):
        return False
    tri = mesh.local(mesh.triangles)
    return bool(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) > 0)


def sample_points(
    mesh: Mesh, count: int, seed: int = 0, faces: np.ndarray | None = None
) -> tuple[Float[np.ndarray, "points 3"], Int[np.ndarray, " points"]]:
    """``count`` (at least one per non-degenerate face of ``faces``, a boolean mask: all
    faces by default) area-weighted surface points in the normalised frame, and the face
    each belongs to (sorted by face)."""
    valid = ~mesh.degenerate if faces is None else ~mesh.degenerate & faces
    extra = max(0, int(count) - int(valid.sum()))
    frac = mesh.area_fractions
    if faces is not None:  # the selected faces' share of their own area
        frac = np.where(valid, frac, 0.0)
        frac = frac / max(frac.sum(), np.finfo(float).tiny)
    # rounded so that the shares, and how ties among equal faces are broken, do not move
    # with the rounding of the mesh's scale and position
    share = np.round(frac * extra, 9)
    per_face = valid.astype(np.int64) + np.floor(share).astype(np.int64)
    # largest remainders get the leftover points (deterministic)
    left = extra - int(np.floor(share).sum())
    if left > 0:
        per_face[np.argsort(-(share - np.floor(share)), kind="stable")[:left]] += 1
    owner = np.repeat(np.arange(mesh.num_faces), per_face)
    rng = np.random.default_rng(seed)
    r1, r2 = rng.random(len(owner)), rng.random(len(owner))
    s = np.sqrt(r1)
    bary = np.stack([1 - s, s * (1 - r2), s * r2], axis=1)
    tri = mesh.local(mesh.vertices[mesh.faces[owner]])  # triangles[owner], of those alone
    return np.einsum("pk,pkj->pj", bary, tri), owner


class MaskBuilder:
    """Embree occlusion queries for a fixed set of surface points."""

    def __init__(self, mesh: Mesh, points: np.ndarray, owner: np.ndarray, closed: bool):
        from .._exact._view import renderer

        self.mesh = mesh
        self.closed = closed
        self._scene = renderer(mesh).scene  # the same normalised-frame Embree scene
        self.points = points.astype(np.float64)
        self.owner = owner
        self.counts = np.bincount(owner, minlength=mesh.num_faces)
        self.normals = mesh.face_normals
        self.centroids = mesh.local(mesh.centroids)

    def visible_fraction(
        self, e: Float[np.ndarray, "3"]
    ) -> tuple[Float[np.ndarray, " faces"], np.ndarray]:
        """Visible fraction of the side of each face that looks at ``e`` (normalised
        frame; 0 for faces without points), and n . (e - c): > 0 where that is the front."""
        facing = np.einsum("ij,ij->i", self.normals, e - self.centroids)
        back = facing <= 0
        cast = (self.counts > 0) & ~(back & self.closed)
        sel = cast[self.owner]
        p = self.points[sel]
        d = e - p
        dist = np.linalg.norm(d, axis=1)
        d /= dist[:, None]
        hit = self._scene.run(
            (p + OFFSET * d).astype(np.float32),
            d.astype(np.float32),
            dists=(dist - OFFSET).astype(np.float32),
            query="OCCLUDED",
        )
        seen = np.bincount(self.owner[sel][np.asarray(hit) < 0], minlength=self.mesh.num_faces)
        frac = np.where(cast, seen / np.maximum(self.counts, 1), 0.0)
        return frac, facing
