"""Occlusion masks: which part of each face is visible from each sample viewpoint (host).

Points are sampled on the surface (area-weighted, at least one per non-degenerate face,
deterministic seed). From every sample eye, each point casts an Embree occlusion ray
towards the eye; a face's entry is the fraction of its points that see the eye: the
visibility of the face's side that looks at that eye.

The soft model interpolates a face's visibility over the k sample views nearest to the
query eye, and must use the visibility of the side the query eye sees. So the entries are
split into one mask per side (`side_masks`): in the front mask, entries of sample views
that see the face's back carry no measurement; they are filled, before the model is built,
with the face's front visibility measured at grazing (from the sample views just on the
front side of its silhouette), and likewise for the back mask. A silhouette face's front
visibility is then interpolated from front measurements only (storing 0 or 1 there
instead would bias it), and the query needs no per-face normalisation: one multiply-add
per face and sample.

For a closed, consistently outward-wound mesh the back side of every face is inside the
object and never visible: no back rays are cast and there is no back mask (``closed``).

Storage: uint8 ``round(255 * fraction)``, 1 byte per face per sample view per side.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from jaxtyping import Float, Int, UInt8

from .._geometry._mesh import Mesh

LEVELS = 255
_OFFSET = 1e-4  # ray start offset towards the eye, in bounding-sphere radii


def is_closed(mesh: Mesh) -> bool:
    """Watertight (after merging coincident vertices) with outward, consistent winding.
    Decided in the bounding-sphere frame: trimesh merges vertices closer than an absolute
    1e-8, and the volume scales as radius^3."""
    tm = trimesh.Trimesh(mesh.local(mesh.vertices), mesh.faces, process=True)
    return bool(tm.is_watertight and tm.is_winding_consistent and tm.volume > 0)


def sample_points(
    mesh: Mesh, count: int, seed: int = 0
) -> tuple[Float[np.ndarray, "points 3"], Int[np.ndarray, " points"]]:
    """``count`` (at least one per non-degenerate face) area-weighted surface points in the
    normalised frame, and the face each belongs to (sorted by face)."""
    valid = ~mesh.degenerate
    extra = max(0, int(count) - int(valid.sum()))
    # rounded so that the shares, and how ties among equal faces are broken, do not move
    # with the rounding of the mesh's scale and position
    share = np.round(mesh.area_fractions * extra, 9)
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
    tri = mesh.local(mesh.triangles[owner])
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
            (p + _OFFSET * d).astype(np.float32),
            d.astype(np.float32),
            dists=(dist - _OFFSET).astype(np.float32),
            query="OCCLUDED",
        )
        seen = np.bincount(self.owner[sel][np.asarray(hit) < 0], minlength=self.mesh.num_faces)
        frac = np.where(cast, seen / np.maximum(self.counts, 1), 0.0)
        return frac, facing

    def masks(
        self, eyes: Float[np.ndarray, "views 3"], threads: int = 2
    ) -> tuple[UInt8[np.ndarray, "views faces"], Float[np.ndarray, "views faces"]]:
        """Visible fractions (uint8 levels) and facing values n . (E - c) (float32) for
        many eyes (normalised frame), each (views, faces)."""
        vis = np.empty((len(eyes), self.mesh.num_faces), dtype=np.uint8)
        facing = np.empty((len(eyes), self.mesh.num_faces), dtype=np.float32)

        def one(j: int) -> None:
            frac, facing[j] = self.visible_fraction(eyes[j])
            vis[j] = np.rint(frac * LEVELS).astype(np.uint8)

        with ThreadPoolExecutor(max(1, threads)) as pool:
            list(pool.map(one, range(len(eyes))))
        return vis, facing


def side_masks(
    vis: UInt8[np.ndarray, "views faces"],
    facing: Float[np.ndarray, "views faces"],
    closed: bool,
    reach: float,
    chunk: int = 16384,
) -> tuple[UInt8[np.ndarray, "views faces"], UInt8[np.ndarray, "views faces"] | None]:
    """Front and back masks with the unmeasured entries filled (see the module docstring).

    ``facing`` is n_i . (E_j - c_i) (> 0: sample eye j sees face i's front). An entry of a
    side that sample eye j cannot see is given that side's mean measured visibility over
    the sample eyes near its silhouette (0 < facing < ``reach``, the distance the
    interpolation's k-neighbourhood spans): the visibility at grazing, which is what an eye
    just on the seen side of the silhouette interpolates towards. Entries far past the
    silhouette are only reached by eyes that see the other side, from which the face's
    solid angle is 0. The back mask is None for closed meshes.
    """
    out = []
    for sign in (1.0,) if closed else (1.0, -1.0):
        filled = np.empty_like(vis)
        for lo in range(0, vis.shape[1], chunk):
            sl = slice(lo, lo + chunk)
            s = sign * facing[:, sl]
            v = vis[:, sl]
            measured = s > 0
            near = measured & (s < reach)
            n_near = near.sum(axis=0)
            grazing = np.where(near, v, 0).sum(axis=0, dtype=np.int64)
            n_all = measured.sum(axis=0)
            overall = np.where(measured, v, 0).sum(axis=0, dtype=np.int64)
            fill = np.where(
                n_near > 0,
                grazing / np.maximum(n_near, 1),
                overall / np.maximum(n_all, 1),
            )
            filled[:, sl] = np.where(measured, v, np.rint(fill).astype(np.uint8)[None, :])
        out.append(filled)
    return out[0], (None if closed else out[1])
