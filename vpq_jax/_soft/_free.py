"""The soft model for cameras in free space (`vq.Pose`): each face's visible solid angle
within the frame, as a differentiable JAX function of the eye and the viewing direction.

    a_i(e, w) = sum over the pieces k of face i of |Omega_k(e)| W_k(e, w) V_k(e)

- **Pieces.** Each face is cut by midpoint subdivision until its longest edge is at most
  `PIECE_EDGE` bounding radii (`pieces`), so that a piece is small against the scene's
  spaces: the window and the visibility are per piece.
- **Omega_k**: the piece's analytic solid angle (`_solid_angle.signed_solid_angles`, Van
  Oosterom & Strackee, smoothed at its silhouette as the object model is).
- **W_k**: a smooth frustum window: the piece's centroid, seen from the eye in the camera's
  frame (x right, y up, z along w), is weighted by smooth steps (C^1, `_smoothstep`) of
  width `WINDOW` (radians) across each side of the square image, |x| <= z tan(fov / 2)
  and |y| <= z tan(fov / 2), so a piece fades out over a small angle as it leaves the
  field of view.
- **V_k**: visibility from **probes**, points in free space (`probe_points`: stratified in
  a region, outside every solid, at least the clearance from surfaces), each holding
  whether the piece's centroid sees it (one Embree occlusion ray per probe and piece).
  V_k(e) interpolates the `NEIGHBOURS` probes nearest to the eye with weights
  exp(-d_j^2 / s^2) - exp(-1) (s: the distance to the (k+1)-th), which fall to 0 as a
  probe leaves the neighbourhood: V is continuous in the eye's position and its gradient
  exists everywhere in free space (with kinks where the neighbourhood changes). A piece
  that no probe sees has V = 0 everywhere in the region, and is left out of the model
  (two thirds of the town's pieces, for the streets' air).

The background is the frame's solid angle 4 asin(sin^2(fov / 2)) less the faces', as in
the exact pass (`vpq_jax._exact._view`), and the measures are the registry's formulas.
Everything is in the bounding-sphere frame, so results do not depend on scale or position.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, UInt8

from .._errors import CameraError
from .._exact._clearance import clearance_of
from .._exact._raycast import default_threads
from .._exact._view import free_space, renderer
from .._geometry._camera import frustum_solid_angle
from .._geometry._mesh import Mesh
from .._measures._formulas import entropy, kl
from .._measures._registry import SOLID_ANGLE_MEASURES
from ._occlusion import LEVELS, OFFSET
from ._solid_angle import FaceTable, signed_solid_angles, smooth_abs
from ._solid_angle_numba import ROWS, face_rows

PIECE_EDGE = 1.0 / 24  # longest edge of a piece, bounding radii
WINDOW = float(np.radians(2.0))  # the frustum window's step width (float: weak type)
NEIGHBOURS = 8  # probes interpolated at an eye
EDGE_ON = 0.02  # |Omega| is smoothed within this of edge-on, in cos(theta) (`SoftModel`'s)
DEFAULT_PROBES = 3072


def pieces(
    mesh: Mesh, edge: float = PIECE_EDGE
) -> tuple[Float[np.ndarray, "k 3 3"], Int[np.ndarray, " k"]]:
    """The faces cut by midpoint subdivision (into 4) until every piece's longest edge is
    at most ``edge`` bounding radii, in mesh units, and each piece's face."""
    tri = mesh.triangles[~mesh.degenerate]
    owner = np.flatnonzero(~mesh.degenerate)
    done_t, done_o = [], []
    limit = edge * mesh.radius
    while len(tri):
        longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        ok = longest <= limit
        done_t.append(tri[ok])
        done_o.append(owner[ok])
        t, o = tri[~ok], owner[~ok]
        m = 0.5 * (t + np.roll(t, -1, axis=1))  # midpoints of edges 01, 12, 20
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        m01, m12, m20 = m[:, 0], m[:, 1], m[:, 2]
        tri = np.concatenate(
            [
                np.stack(x, axis=1)
                for x in ((a, m01, m20), (m01, b, m12), (m20, m12, c), (m01, m12, m20))
            ]
        )
        owner = np.tile(o, 4)
    return np.concatenate(done_t), np.concatenate(done_o)


def piece_table(mesh: Mesh, tri: Float[np.ndarray, "k 3 3"], dtype) -> FaceTable:
    """The `FaceTable` rows of the pieces ``tri`` (mesh units) in ``mesh``'s
    bounding-sphere frame (`_solid_angle_numba.face_rows`)."""
    k = len(tri)
    out = np.empty((sum(n for _, n in ROWS), k), np.dtype(dtype))
    verts = tri.reshape(-1, 3)
    faces = np.arange(3 * k).reshape(k, 3)
    face_rows(verts, faces, np.arange(k), np.zeros(k, bool), mesh.center, float(mesh.radius), out)
    return FaceTable.of_rows(out, dtype)


def check_region(region: object) -> tuple[Float[np.ndarray, "3"], Float[np.ndarray, "3"]]:
    """``region`` = (lo, hi) as two float arrays (3,) with lo < hi on every axis;
    `CameraError` naming the problem otherwise."""
    try:
        lo, hi = (np.asarray(v, dtype=np.float64) for v in region)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise CameraError(f"a region is two points (lo, hi), got {region!r}") from None
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo) & np.isfinite(hi)):
        raise CameraError(f"a region is two finite points (lo, hi) of shape (3,), got {lo}, {hi}")
    if not np.all(lo < hi):
        raise CameraError(
            f"a region needs lo < hi on every axis, got {lo.tolist()} and {hi.tolist()}"
        )
    return lo, hi


def probe_points(
    mesh: Mesh, lo: np.ndarray, hi: np.ndarray, count: int, clearance: float, seed: int = 0
) -> Float[np.ndarray, "p 3"]:
    """``count`` points in free space in the box [lo, hi] (mesh units): stratified in a
    grid of about ``count`` cells over the box's free part (a point per cell, jittered,
    seeded), kept where they are outside every solid and at least ``clearance`` from every
    surface. `CameraError` if the box holds no free space."""
    rng = np.random.default_rng(seed)
    lo, hi = check_region((lo, hi))
    trial = rng.uniform(lo, hi, size=(max(4 * count, 256), 3))
    free = free_space(mesh, trial).clear(clearance)
    if not free.any():
        raise CameraError(
            f"the region {lo.tolist()} .. {hi.tolist()} holds no free space: every one of "
            f"{len(trial)} points tried is inside a solid or within {clearance:.4g} of a surface"
        )
    share = free.mean()
    cells = max(1, int(round((count / share) ** (1 / 3))))
    ext = (hi - lo) / cells
    grid = np.stack(np.meshgrid(*(np.arange(cells),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = lo + (grid + rng.uniform(0.1, 0.9, size=grid.shape)) * ext
    return pts[free_space(mesh, pts).clear(clearance)]


def probe_visibility(
    mesh: Mesh, probes: Float[np.ndarray, "p 3"], centroids: Float[np.ndarray, "k 3"]
) -> UInt8[np.ndarray, "p k"]:
    """Whether each piece's centroid sees each probe: an Embree occlusion ray from the
    centroid (moved `_occlusion.OFFSET` towards the probe) to the probe, in the
    bounding-sphere frame; `_occlusion.LEVELS` where it does, else 0. The probes are cast
    in `_raycast.default_threads` threads (Embree releases the GIL: 1.9x on 2 cores)."""
    scene = renderer(mesh).scene
    c = mesh.local(centroids)
    local = mesh.local(probes)
    out = np.empty((len(probes), len(c)), np.uint8)

    def cast(rows: np.ndarray) -> None:
        for j in rows:
            d = local[j] - c
            dist = np.linalg.norm(d, axis=1)
            d /= dist[:, None]
            hit = scene.run(
                (c + OFFSET * d).astype(np.float32), d.astype(np.float32),
                dists=(dist - OFFSET).astype(np.float32), query="OCCLUDED",
            )  # fmt: skip
            out[j] = np.where(np.asarray(hit) < 0, LEVELS, 0)

    threads = default_threads()
    parts = np.array_split(np.arange(len(probes)), max(1, 4 * threads))
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(cast, parts))
    return out


def _smoothstep(t: Array) -> Array:
    """0 below 0, 1 above 1, 3t^2 - 2t^3 between: C^1 with compact support, so a piece
    more than a step's width outside the frame weighs exactly nothing (a logistic's tails,
    summed over every piece behind the eye, made a frame of sky look like a spread of
    faces)."""
    t = jnp.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


class FreeModel(eqx.Module):
    """The soft model of a mesh for free-space poses (module docstring). Build with
    `FreeModel.build`; query `solid_angles` and `measures` with an eye (3,) and a
    direction (3,) in world coordinates, and a fov in degrees."""

    table: FaceTable  # the pieces' rows, bounding-sphere frame
    owner: Int[Array, " k"]
    probes: Float[Array, "p 3"]  # bounding-sphere frame
    vis: UInt8[Array, "p k"]
    q: Float[Array, " faces"]  # area fractions
    center: Float[Array, "3"]
    radius: float = eqx.field(static=True)
    num_faces: int = eqx.field(static=True)

    @staticmethod
    def build(
        mesh: Mesh,
        region: tuple | None = None,
        probes: int = DEFAULT_PROBES,
        clearance: float | None = None,
        dtype=jnp.float32,
        piece: float = PIECE_EDGE,
    ) -> FreeModel:
        """The model of ``mesh`` with ``probes`` probes in ``region`` = (lo, hi) (mesh
        units; the mesh's bounding box by default) at ``clearance`` (default 0.5 % of the
        bounding radius), the faces cut into pieces of at most ``piece`` bounding radii."""
        lo, hi = (
            (mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)) if region is None else region
        )
        pts = probe_points(mesh, lo, hi, probes, clearance_of(mesh, clearance))
        tri, owner = pieces(mesh, piece)
        vis = probe_visibility(mesh, pts, tri.mean(axis=1))
        seen = vis.max(axis=0) > 0  # a piece no probe sees has V = 0 all over the region
        tri, owner, vis = tri[seen], owner[seen], vis[:, seen]
        return FreeModel(
            piece_table(mesh, tri, dtype), jnp.asarray(owner), jnp.asarray(mesh.local(pts), dtype),
            jnp.asarray(vis), jnp.asarray(mesh.area_fractions, dtype),
            jnp.asarray(mesh.center, dtype), float(mesh.radius), mesh.num_faces,
        )  # fmt: skip

    def local(self, eye: Float[Array, "3"]) -> Float[Array, "3"]:
        return (eye - self.center) / self.radius

    def visibility(self, e: Float[Array, "3"]) -> Float[Array, " k"]:
        """V_k at the eye ``e`` (bounding-sphere frame), from its nearest probes."""
        d2 = ((self.probes - e) ** 2).sum(axis=1)
        neg, idx = jax.lax.top_k(-d2, NEIGHBOURS + 1)
        d2k = -neg
        s2 = jnp.maximum(d2k[-1], 1e-12)
        w = jnp.exp(-d2k[:-1] / s2) - float(np.exp(-1.0))
        m = self.vis[idx[:-1]].astype(w.dtype) / LEVELS
        return (w @ m) / jnp.maximum(w.sum(), 1e-30)

    def window(
        self, e: Float[Array, "3"], direction: Float[Array, "3"], fov: float
    ) -> Float[Array, " k"]:
        """W_k: the smooth frustum window of each piece's centroid."""
        w = direction / jnp.linalg.norm(direction)
        hint = jnp.where(
            jnp.abs(w[1]) < 0.999, jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, 0.0, 1.0])
        )
        right = jnp.cross(w, hint.astype(w.dtype))
        right = right / jnp.linalg.norm(right)
        up = jnp.cross(right, w)
        r = self.table.c - e[:, None]  # (3, k)
        x, y, z = right @ r, up @ r, w @ r
        dist = jnp.sqrt(x * x + y * y + z * z)
        h = jnp.tan(jnp.radians(fov) / 2)
        scale = 1.0 / (WINDOW * dist * (1.0 + h * h))  # the steps' width: WINDOW radians
        out = jnp.ones_like(z)
        for margin in (z * h - x, z * h + x, z * h - y, z * h + y):
            out = out * _smoothstep(0.5 + 0.5 * margin * scale)
        return out

    def seen(self, e: Float[Array, "3"]) -> Float[Array, " k"]:
        """|Omega_k| V_k at the eye ``e`` (bounding-sphere frame): what does not depend on
        the direction."""
        omega, inv = signed_solid_angles(self.table, e, "exact")
        return smooth_abs(omega, inv * (1.0 / EDGE_ON)) * self.visibility(e)

    def solid_angles(
        self, eye: Float[Array, "3"], direction: Float[Array, "3"], fov: float = 60.0
    ) -> Float[Array, " faces"]:
        """a_i: the faces' soft visible solid angles within the frame."""
        e = self.local(eye)
        a = self.seen(e) * self.window(e, direction, fov)
        return jax.ops.segment_sum(a, self.owner, self.num_faces)

    def of_solid_angles(self, a: Float[Array, " faces"], fov: float) -> dict[str, Array]:
        """The measures of the faces' solid angles ``a`` in a frame of ``fov`` degrees."""
        bg = jnp.maximum(frustum_solid_angle(fov, jnp) - a.sum(), 0.0)
        values = (entropy(a), entropy(a, bg), kl(a, self.q))
        return dict(zip(SOLID_ANGLE_MEASURES, values, strict=True))

    def measures(
        self, eye: Float[Array, "3"], direction: Float[Array, "3"], fov: float = 60.0
    ) -> dict[str, Array]:
        """Soft entropy, entropy with background (the frame's sky) and KL of a pose."""
        return self.of_solid_angles(self.solid_angles(eye, direction, fov), fov)

    def grid(
        self, eyes: Float[Array, "e 3"], directions: Float[Array, "d 3"], fov: float = 60.0
    ) -> dict[str, Float[Array, "e d"]]:
        """The measures of every eye with every direction: `seen` once per eye (the
        solid angles and visibility, most of a pose's cost), then a window per
        direction."""

        return jax.lax.map(
            lambda eye: jax.vmap(lambda a: self.of_solid_angles(a, fov))(
                self._grid_row(eye, directions, fov)
            ),
            eyes,
        )

    def _grid_row(self, eye, directions, fov) -> Float[Array, "d faces"]:
        e = self.local(eye)
        base = self.seen(e)
        return jax.vmap(
            lambda d: jax.ops.segment_sum(base * self.window(e, d, fov), self.owner, self.num_faces)
        )(directions)

    def grid_solid_angles(
        self, eyes: Float[Array, "e 3"], directions: Float[Array, "d 3"], fov: float = 60.0
    ) -> Float[Array, "e d faces"]:
        """`solid_angles` of every eye with every direction (as `grid`)."""
        return jax.lax.map(lambda eye: self._grid_row(eye, directions, fov), eyes)


@eqx.filter_jit
def pose_measures(
    model: FreeModel, eyes: Float[Array, "n 3"], directions: Float[Array, "n 3"], fov
) -> dict[str, Float[Array, " n"]]:
    """`FreeModel.measures` of many poses (world eyes, directions; ``fov`` one number of
    degrees or one per pose), compiled once per model and batch shape (the model is an
    argument, not a constant of the program)."""
    fovs = jnp.broadcast_to(jnp.asarray(fov, eyes.dtype), eyes.shape[:1])
    return jax.vmap(model.measures)(eyes, directions, fovs)
