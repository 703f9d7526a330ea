"""The exact pass: the per-face visible solid angles of a view, converged by default, and an
item buffer by Embree ray casting.

``resolution="auto"`` (the default): the solid angles and the background are converged
values (`vpq_jax._exact._converged`: each face's analytic solid angle times its visible fraction,
within a stated error), and the item buffer, the pixel counts and so the heuristic come
from an image of ``image_resolution`` (512) pixels a side. An integer resolution: every
per-face value comes from that item buffer, as below, and the measures' error estimates
compare it with the converged values.

Each pixel centre casts one ray; the nearest hit (no back-face culling) gives the face
index, -1 for background. A pixel adds its own solid angle f / (x^2 + y^2 + f^2)^(3/2) to
the face it sees, so the per-face sums converge to the faces' visible solid angles as the
resolution grows (not merely to pixel counts).

Rays are cast in the frame centred on the bounding sphere and scaled by its radius, from
where they reach it, in tiles, and hits that graze an edge are re-decided in float64
(`vpq_jax._exact._raycast`): a far eye keeps float32 precision at the surface, results do not
depend on the mesh's scale or position, and memory is the item buffer (int32 per pixel)
plus a few MB whatever the resolution. The Embree scene is built once per mesh and cached
(weakly) on the `Mesh`.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterator

import numpy as np
from jaxtyping import Float, Int

from .._errors import AUTO, CameraError, VPQError, check_resolution
from .._geometry._camera import Camera, frustum_solid_angle, make_camera, pose_camera
from .._geometry._mesh import Mesh
from .._geometry._pose import Pose, as_poses
from .._geometry._sorting import unique_ints
from .._memory import require, with_margin
from .._progress import reporter
from .._state import PerObject
from . import _converged, _raycast
from ._clearance import FreeSpace, check_free, clearance_of, free_space_of

FOUR_PI = 4.0 * np.pi
IMAGE_RESOLUTION = 512  # the image under resolution="auto" (the heuristic is on pixels)


@dataclasses.dataclass(frozen=True, eq=False)
class ExactView:
    """One view through the exact pass.

    Attributes:
        solid_angles: (F,) visible solid angle of each face (steradians): converged values
            when ``converged``, else the item buffer's pixel sums.
        pixel_counts: (F,) number of pixels showing each face in the item buffer.
        background: a_0, the paper's background term: 4 pi - sum(solid_angles) for an
            eye outside the bounding sphere; for a `Pose`, what the frame's pixels that see
            nothing subtend (its frustum's solid angle less the faces').
        item_buffer: (R, R) face index per pixel (row 0 at the top), -1 for background.
        fov: full vertical field of view used (degrees).
        resolution: R, the item buffer's side (under ``"auto"`` the image's, 512 unless
            given).
        camera: the camera (eye, target, basis) of the item buffer.
        converged: True when ``solid_angles`` are the converged values.
        step: (F,) for a converged view, the change of each face's value from the next
            coarser subdivision (the basis of its error estimate); None otherwise.
    """

    solid_angles: Float[np.ndarray, " faces"]
    pixel_counts: Int[np.ndarray, " faces"]
    background: float
    item_buffer: Int[np.ndarray, "rows cols"]
    fov: float
    resolution: int
    camera: Camera
    converged: bool = False
    step: Float[np.ndarray, " faces"] | None = None
    reference: Callable[[], ExactView] | None = dataclasses.field(default=None, repr=False)

    def converged_view(self) -> ExactView:
        """This view with converged solid angles (itself when it is one; for an item
        buffer of a fixed resolution, computed on first call and kept)."""
        if self.converged:
            return self
        cached = self.__dict__.get("_converged")
        if cached is None:
            if self.reference is None:
                raise ValueError("this view has no converged counterpart")
            cached = self.reference()
            object.__setattr__(self, "_converged", cached)
        return cached

    @property
    def eye(self) -> np.ndarray:
        return self.camera.eye

    @property
    def visible(self) -> np.ndarray:
        """(F,) the faces this view sees: a visible solid angle > 0 (converged) or a pixel."""
        return self.solid_angles > 0 if self.converged else self.pixel_counts > 0

    @property
    def num_pixels(self) -> int:
        return self.resolution * self.resolution


class ExactRenderer:
    """An Embree scene of one mesh, reused for every view of it."""

    def __init__(self, mesh: Mesh, threads: int | None = None):
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.mesh = mesh
        self.threads = _raycast.default_threads() if threads is None else int(threads)
        self._scene = rtcore_scene.EmbreeScene()
        local = mesh.local(mesh.vertices)
        TriangleMesh(self._scene, local.astype(np.float32), mesh.faces.astype(np.int32))
        used = local[unique_ints(mesh.faces, len(local))[0]]
        low, high = used.min(axis=0) - 1e-6, used.max(axis=0) + 1e-6  # float32 rounding
        # the corners of the mesh's bounding box: only rays through its image are cast
        self._corners = np.array(list(itertools.product(*zip(low, high, strict=True))))
        # the first run commits the scene: do it here, not in racing threads
        self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
        self._faces: _raycast.Faces | None = None
        self._geometry: _converged.Geometry | None = None
        self._copies: tuple | None = None
        self._merged: tuple[np.ndarray, np.ndarray] | None = None
        self._tri: np.ndarray | None = None
        self._rep: np.ndarray | None = None
        self._altitude: np.ndarray | None = None

    @property
    def scene(self):
        """The committed Embree scene of the mesh in its bounding-sphere frame (`Mesh.local`),
        shared with the occlusion masks of the soft model (`vpq_jax._soft._occlusion`)."""
        return self._scene

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh's vertices merged by position (`_raycast.merge_vertices`, found once for
        the grazing hits, the converged pass and the faces' copies)."""
        if self._merged is None:
            self._merged = _raycast.merge_vertices(self.mesh)
        return self._merged

    def triangles(self) -> Float[np.ndarray, "faces 3 3"]:
        """The float64 triangles by the merged vertices, in the bounding-sphere frame (the
        same numbers as ``mesh.local(mesh.triangles)``; one array for the grazing hits and
        the converged pass)."""
        if self._tri is None:
            corner, vpos = self.merged()
            self._tri = vpos[corner]
        return self._tri

    def first_copies(self) -> Int[np.ndarray, " faces"]:
        """Each face's first copy (`_raycast.first_copies` of the merged corners; found
        once, for the faces' copies and the converged pass)."""
        if self._rep is None:
            self._rep = _raycast.first_copies(self.merged()[0])
        return self._rep

    def altitude(self) -> Float[np.ndarray, "faces 3"]:
        """The faces' altitudes in float32 (`_raycast.altitudes`: the float64 ones of
        `faces`, rounded), with which hits are screened for grazing (found once)."""
        if self._altitude is None:
            self._altitude = self.faces().altitude.astype(np.float32)
        return self._altitude

    def faces(self) -> _raycast.Faces:
        """The float64 triangles that grazing hits are re-decided with (built once)."""
        if self._faces is None:
            self._faces = _raycast.Faces(self.merged(), self.triangles())
        return self._faces

    def geometry(self) -> _converged.Geometry:
        """The float64 triangles and edges of the converged pass (built once)."""
        if self._geometry is None:
            self._geometry = _converged.build_geometry(
                self.mesh, self._scene, self.merged(), self.triangles(), self.first_copies(),
                self.threads,
            )  # fmt: skip
        return self._geometry

    def converged(
        self, camera: Camera, image: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    ) -> _converged.Converged:
        """Converged visible solid angles from ``camera`` (`vpq_jax._exact._converged`), helped
        by the per-face pixel sums and counts of its item buffer and the buffer itself, if
        given."""
        return _converged.converged_angles(
            self._scene, self.geometry(), self.mesh, camera, self.threads, image
        )

    def copies(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """For a mesh with faces modelled more than once (`_raycast.first_copies`): each
        face's first copy and the planes (N, N . v0, bounding-sphere frame) of the faces;
        None for one without (found once)."""
        if self._copies is None:
            rep = self.first_copies()
            if (rep == np.arange(len(rep))).all():
                self._copies = ()
            else:
                self._copies = (rep, *_raycast.planes(self.triangles()))
        return self._copies or None

    def cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Item buffer of one camera, and per face the solid angle of its pixels and their
        count (`vpq_jax._exact._raycast.cast`); of a face's copies, the one the eye sees takes
        them all (`_raycast.facing_copy`: rays meet coinciding copies as rounding
        decides)."""
        rays = _raycast.Rays.of(self.mesh, camera)
        out = _raycast.cast(
            self._scene, self.faces, rays, self.altitude(), self.threads, self._corners
        )
        copies = self.copies()
        if copies is None:
            return out
        rep, normal, offset = copies
        choice = _raycast.facing_copy(rep, normal @ self.mesh.local(camera.eye) - offset)
        return _raycast.to_facing(*out, choice)

    def view(self, camera: Camera, converged: bool = False, total: float = FOUR_PI) -> ExactView:
        """The view from ``camera``: its item buffer, with the converged solid angles if
        ``converged``, else the pixel sums (whose converged counterpart is computed when
        asked for). The background is ``total`` (4 pi, or a pose's frustum) less what the
        faces take."""
        ids, sa, counts = self.cast(camera)  # none at all is a legitimate (empty) view:
        # all zeros, a_0 = 4 pi
        step = None
        if converged:
            res = self.converged(camera, (sa, counts, ids))
            sa, step = res.solid_angles, res.step
        return ExactView(
            solid_angles=sa,
            pixel_counts=counts,
            # a converged pose's faces may overshoot its frustum by their error (pieces
            # along the image's border count by their centroid): a_0 is never negative
            background=float(max(total - sa.sum(), 0.0)),
            item_buffer=ids,
            fov=camera.fov,
            resolution=camera.resolution,
            camera=camera,
            converged=converged,
            step=step,
            reference=None if converged else (lambda: self.view(camera, True, total)),
        )


# One renderer per live mesh, dropped with it (`vpq_jax._state.PerObject`).
_RENDERERS: PerObject[Mesh, ExactRenderer] = PerObject()


def renderer(mesh: Mesh) -> ExactRenderer:
    """The cached Embree scene of ``mesh`` (built on first use)."""
    return _RENDERERS.get(mesh, ExactRenderer)


# -- memory ----------------------------------------------------------------------------

# The exact pass's peak (`vpq_jax._memory` for how estimates are made and checked): the
# int32 item buffer (4 B per pixel) and, for the pixels that hit, their solid angles
# gathered for the per-face sums (4 B more per pixel at most: the image full of mesh); per
# casting thread, one tile of at most `_raycast.TILE_RAYS` rays (float32 origins and
# directions, Embree's hit record, the pixels' solid angles and the grazing screen: 44 B
# per ray); per face, on the mesh's first view, the float64 tables of the grazing
# re-decision (vertices, edges, altitudes and the faces around each vertex: 290 B per
# face, measured 285 by tracemalloc on icospheres of 82k and 328k faces); 6 MiB for the
# Embree scene and small arrays.
EXACT_PIXEL_BYTES = 8
EXACT_TILE_RAY_BYTES = 44
EXACT_FACE_BYTES = 290
EXACT_FIXED_BYTES = 6 * 2**20


def exact_view_bytes(resolution: int, faces: int = 0, threads: int | None = None) -> int:
    """Peak bytes of the first exact view of a mesh of ``faces`` faces at ``resolution`` x
    ``resolution`` pixels, cast on ``threads`` threads (`_raycast.default_threads`)."""
    pixels = int(resolution) ** 2
    threads = _raycast.default_threads() if threads is None else max(1, int(threads))
    tiles = threads * min(pixels, _raycast.TILE_RAYS) * EXACT_TILE_RAY_BYTES
    per_face = EXACT_FACE_BYTES * int(faces)
    return with_margin(EXACT_PIXEL_BYTES * pixels + tiles + per_face + EXACT_FIXED_BYTES)


def require_exact_view(resolution: int, faces: int = 0) -> None:
    """`MemoryLimitError` if an exact view of ``resolution`` pixels a side will not fit."""
    require(
        exact_view_bytes(resolution, faces),
        f"an exact view of {resolution}x{resolution} pixels",
    )


def parse_resolution(
    resolution: int | str, image_resolution: int = IMAGE_RESOLUTION
) -> tuple[int, bool]:
    """The item buffer's side and whether the solid angles are converged, from a
    ``resolution`` of ``"auto"`` or a number of pixels (`CameraError` otherwise; the
    number's range is `make_camera`'s)."""
    if isinstance(resolution, str):
        try:
            check_resolution("resolution", resolution, 1)
        except VPQError as exc:
            raise CameraError(str(exc)) from None
        return image_resolution, True
    return resolution, False


def exact_view(
    mesh: Mesh,
    eye: Float[np.ndarray, "3"],
    *,
    resolution: int | str = AUTO,
    image_resolution: int = IMAGE_RESOLUTION,
    fov: float | None = None,
    target: Float[np.ndarray, "3"] | None = None,
    up: Float[np.ndarray, "3"] | None = None,
    clearance: float | None = None,
) -> ExactView:
    """Exact view of ``mesh`` from ``eye``: converged visible solid angles and an item
    buffer.

    Args:
        mesh: from `load_mesh`.
        eye: (3,) camera position, outside the bounding sphere, looking at ``target``; or
            a `Pose` (an eye anywhere in free space, its direction, fov and up), which
            gives the whole camera: then ``fov``, ``target`` and ``up`` are not given.
        resolution: ``"auto"`` (converged solid angles, README "The exact pass") or the
            side in pixels of the item buffer that gives every per-face value.
        image_resolution: the item buffer's side under ``"auto"`` (pixel counts, the
            heuristic, pictures).
        fov: full vertical field of view in degrees; ``None`` fits the bounding sphere
            exactly (``2 asin(radius / |eye - center|)`` when looking at the centre).
        target: point looked at; the bounding sphere's centre by default.
        up: camera up hint; +y (or +z when looking along y) by default. Only the image's
            orientation depends on it.
        clearance: for a `Pose`, the least distance (mesh units) from its eye to any
            surface; `_clearance.DEFAULT_CLEARANCE` of the bounding radius by default.

    A view in which no pixel sees the mesh (a flat mesh seen edge-on, a narrow fov aimed
    past it) is returned with zero solid angles and pixel counts: its measures are the
    empty-view values (README, Conventions).

    Raises:
        CameraError: eye inside the bounding sphere, bad fov, resolution or target; a
            pose's eye inside closed geometry or closer than ``clearance`` to a surface.
    """
    cams, converged, totals = view_cameras(
        mesh, [eye], resolution, image_resolution, fov, target, up, clearance
    )
    return renderer(mesh).view(cams[0], converged, totals[0])


def exact_views(
    mesh: Mesh,
    eyes: Float[np.ndarray, "views 3"],
    *,
    resolution: int | str = AUTO,
    image_resolution: int = IMAGE_RESOLUTION,
    fov: float | None = None,
    target: Float[np.ndarray, "3"] | None = None,
    up: Float[np.ndarray, "3"] | None = None,
    progress: bool | Callable | None = None,
    clearance: float | None = None,
) -> Iterator[ExactView]:
    """Exact views for a batch of eyes (or a sequence of `Pose`), one at a time (a
    generator: memory stays per view).

    The Embree scene is built once for the whole batch. ``progress``
    (`vpq_jax._progress.reporter`) gets ``("exact", 0, 0)`` when the first view is asked
    for and ``("exact", done, total)`` after each view. Arguments as in `exact_view`.
    """
    report = reporter(progress)
    e = eyes if _poses(eyes) else np.asarray(eyes, dtype=np.float64).reshape(-1, 3)
    cams, converged, totals = view_cameras(
        mesh, e, resolution, image_resolution, fov, target, up, clearance
    )
    rend = renderer(mesh)  # validated and built before the first view is asked for

    def run() -> Iterator[ExactView]:
        report("exact", 0, 0)  # the stage starts (a (done, total) callback is not called)
        for i, cam in enumerate(cams):
            yield rend.view(cam, converged, totals[i])
            report("exact", i + 1, len(cams))

    return run()


def _poses(eyes: object) -> bool:
    """Whether ``eyes`` is a `Pose` or a non-empty sequence of them."""
    if isinstance(eyes, Pose):
        return True
    return isinstance(eyes, (list, tuple)) and bool(eyes) and isinstance(eyes[0], Pose)


def view_cameras(
    mesh: Mesh,
    eyes: Float[np.ndarray, "views 3"] | list,
    resolution: int | str,
    image_resolution: int,
    fov: float | None,
    target: Float[np.ndarray, "3"] | None,
    up: Float[np.ndarray, "3"] | None,
    clearance: float | None = None,
) -> tuple[list[Camera], bool, list[float]]:
    """The validated cameras of `exact_view` and `exact_views` (`make_camera` of each eye,
    or `pose_camera` of each `Pose` whose eye is in free space, at the item buffer's side
    of `parse_resolution`), whether the views are converged, each view's total solid
    angle (4 pi, or a pose's frustum: the background is what the faces leave of it), and
    `MemoryLimitError` before anything is cast if a view will not fit."""
    side, converged = parse_resolution(resolution, image_resolution)
    if _poses(eyes):
        cams = pose_cameras(mesh, as_poses(eyes), side, (fov, target, up), clearance)
        totals = [frustum_solid_angle(c.fov) for c in cams]
    else:
        if any(isinstance(x, Pose) for x in eyes):
            raise CameraError("give either eyes or poses, not a mixture")
        cams = [make_camera(mesh, x, resolution=side, fov=fov, target=target, up=up) for x in eyes]
        totals = [FOUR_PI] * len(cams)
    if cams:  # every camera has the same resolution
        require_exact_view(cams[0].resolution, mesh.num_faces)
    return cams, converged, totals


def pose_cameras(
    mesh: Mesh, poses: list[Pose], side: int, extra: tuple, clearance: float | None
) -> list[Camera]:
    """The cameras of ``poses`` (``side`` pixels a side), after checking that no camera
    argument of the eye form (``extra``: fov, target, up) is given and that every eye is
    in free space with ``clearance`` (`_clearance`)."""
    given = [n for n, v in zip(("fov", "target", "up"), extra, strict=True) if v is not None]
    if given:
        raise CameraError(f"a Pose carries its own camera: do not give {', '.join(given)} with it")
    c = clearance_of(mesh, clearance)
    eyes = np.stack([p.eye for p in poses])
    check_free(free_space(mesh, eyes), eyes, c)
    return [pose_camera(p, side) for p in poses]


def free_space(mesh: Mesh, points: Float[np.ndarray, "n 3"]) -> FreeSpace:
    """Of each point (mesh units): the distance to the nearest surface, that face, and the
    winding number of the mesh's closed surfaces about it (`_clearance`: a point is in
    free space when it is outside every solid and at least the clearance from surfaces)."""
    rend = renderer(mesh)
    geo = rend.geometry()
    return free_space_of(mesh, rend.triangles(), geo.sealed, points, geo.sealed_parts())


def segments_blocked(
    mesh: Mesh, a: Float[np.ndarray, "n 3"], b: Float[np.ndarray, "n 3"]
) -> np.ndarray:
    """(n,) bool: whether the segment from ``a[i]`` to ``b[i]`` (mesh units) passes
    through a surface: one Embree occlusion ray each, in the bounding-sphere frame, over
    the whole segment (a segment of length 0 is never blocked)."""
    a = mesh.local(np.asarray(a, np.float64).reshape(-1, 3))
    d = mesh.local(np.asarray(b, np.float64).reshape(-1, 3)) - a
    dist = np.linalg.norm(d, axis=1)
    some = dist > 0
    out = np.zeros(len(a), bool)
    if some.any():
        u = d[some] / dist[some, None]
        hit = renderer(mesh).scene.run(
            a[some].astype(np.float32), u.astype(np.float32),
            dists=dist[some].astype(np.float32), query="OCCLUDED",
        )  # fmt: skip
        out[some] = np.asarray(hit) >= 0
    return out
