"""Occlusion masks: which part of each face is visible from each sample viewpoint (host).

Points are sampled on the surface (area-weighted, at least one per non-degenerate face,
deterministic seed). From every sample eye, each point casts an Embree occlusion ray
towards the eye; a face's entry is the fraction of its points that see the eye, which is
the visibility of the face's side that looks at that eye. Entries are uint8:
``BACK_BIT * back + round(LEVELS * fraction)`` where ``back`` says that the sample eye sees
the face's back (its normal points away). The interpolation (`SoftModel.visibility`) only
uses the entries of sample eyes that see the same side as the query eye: a silhouette
face's front-side visibility is not mixed with its back-side visibility.

For a closed, consistently outward-wound mesh the back side of every face is inside the
object and never visible: those entries are set to 0 without casting rays (``closed``).

Storage: 1 byte per face per sample view (`masks` is (views, faces) uint8).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from jaxtyping import Float, Int, UInt8

from ._mesh import Mesh

BACK_BIT = 128
LEVELS = 127
_OFFSET = 1e-4  # ray start offset towards the eye, in bounding-sphere radii


def is_closed(mesh: Mesh) -> bool:
    """Watertight (after merging coincident vertices) with outward, consistent winding."""
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    return bool(tm.is_watertight and tm.is_winding_consistent and tm.volume > 0)


def sample_points(
    mesh: Mesh, count: int, seed: int = 0
) -> tuple[Float[np.ndarray, "points 3"], Int[np.ndarray, " points"]]:
    """``count`` (at least one per non-degenerate face) area-weighted surface points in the
    normalised frame, and the face each belongs to (sorted by face)."""
    valid = ~mesh.degenerate
    extra = max(0, int(count) - int(valid.sum()))
    share = mesh.face_areas / mesh.face_areas.sum() * extra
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
    tri = (mesh.triangles[owner] - mesh.center) / mesh.radius
    return np.einsum("pk,pkj->pj", bary, tri), owner


class MaskBuilder:
    """Embree occlusion queries for a fixed set of surface points."""

    def __init__(self, mesh: Mesh, points: np.ndarray, owner: np.ndarray, closed: bool):
        from ._exact import renderer

        self.mesh = mesh
        self.closed = closed
        self._scene = renderer(mesh)._scene  # the same normalised-frame Embree scene
        self.points = points.astype(np.float64)
        self.owner = owner
        self.counts = np.bincount(owner, minlength=mesh.num_faces)
        self.normals = mesh.face_normals
        self.centroids = (mesh.centroids - mesh.center) / mesh.radius

    def visible_fraction(
        self, e: Float[np.ndarray, "3"]
    ) -> tuple[Float[np.ndarray, " faces"], np.ndarray]:
        """Visible fraction of the side of each face that looks at ``e`` (normalised
        frame), and whether that side is the back; 0 for faces without points."""
        back = np.einsum("ij,ij->i", self.normals, e - self.centroids) <= 0
        cast = (self.counts > 0) & ~(back & self.closed)
        sel = cast[self.owner]
        p = self.points[sel]
        d = e - p
        dist = np.linalg.norm(d, axis=1)
        d /= dist[:, None]
        hit = self._scene.run(
            (p + _OFFSET * d).astype(np.float32),
            d.astype(np.float32),
            dists=(dist - _OFFSET).astype(np.float32),
            query="OCCLUDED",
        )
        seen = np.bincount(self.owner[sel][np.asarray(hit) < 0], minlength=self.mesh.num_faces)
        frac = np.where(cast, seen / np.maximum(self.counts, 1), 0.0)
        return frac, back

    def masks(
        self, eyes: Float[np.ndarray, "views 3"], threads: int = 2
    ) -> UInt8[np.ndarray, "views faces"]:
        """Encoded masks for many eyes (normalised frame), uint8 (views, faces)."""
        out = np.empty((len(eyes), self.mesh.num_faces), dtype=np.uint8)

        def one(j: int) -> None:
            frac, back = self.visible_fraction(eyes[j])
            out[j] = BACK_BIT * back + np.rint(frac * LEVELS).astype(np.uint8)

        with ThreadPoolExecutor(max(1, threads)) as pool:
            list(pool.map(one, range(len(eyes))))
        return out
