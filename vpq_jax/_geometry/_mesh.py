"""Mesh input and validation: `load_mesh` and the `Mesh` record every other module reads.

Face order is the order of the source (a file read with ``process=False``, a scene's
geometries concatenated in the order trimesh flattens them, or the given ``faces`` array);
every per-face output of vpq_jax indexes `Mesh.faces` in this order. No vertex merging,
no face removal, no reordering.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import warnings
from typing import Any

import numpy as np
import trimesh
from jaxtyping import Bool, Float, Int

from .._constants import tol
from .._errors import DegenerateFacesWarning, MeshError
from .._internal import frame as internal_frame
from ._sorting import unique_ints


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """A validated triangle mesh with the per-face data the measures need (host numpy).

    Attributes:
        vertices: (V, 3) float64 positions.
        faces: (F, 3) int64 vertex indices; per-face outputs follow this order.
        face_areas: (F,) true areas A_i; exactly 0 for degenerate faces.
        face_normals: (F, 3) unit normals from the winding (right-hand rule); zero rows for
            degenerate faces (as trimesh's `face_normals`).
        centroids: (F, 3) face centroids.
        center: (3,) centre of the bounding sphere the viewpoint sphere is built around.
        radius: radius of that sphere (the minimum enclosing sphere of the face vertices).
        degenerate: (F,) True where the face has zero area.
        area_fractions: (F,) A_i / A_T, the measures' area distribution q_i (give it, not
            `face_areas`, to the float32 measures: areas ~ radius^2 may not fit float32).
        name: a label (file name, or "mesh").

    Every per-face quantity is computed in the bounding-sphere frame (coordinates centred
    on `center` and divided by `radius`, float64) and then mapped back, so none depends on
    where the mesh is or how large it is. The radius must lie in
    [`tol.min_radius`, `tol.max_radius`] = [1e-140, 1e140] (`MeshError` otherwise).
    """

    vertices: Float[np.ndarray, "verts 3"]
    faces: Int[np.ndarray, "faces 3"]
    face_areas: Float[np.ndarray, " faces"]
    face_normals: Float[np.ndarray, "faces 3"]
    centroids: Float[np.ndarray, "faces 3"]
    center: Float[np.ndarray, "3"]
    radius: float
    degenerate: Bool[np.ndarray, " faces"]
    area_fractions: Float[np.ndarray, " faces"]
    name: str = "mesh"

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def total_area(self) -> float:
        return float(self.face_areas.sum())

    @property
    def triangles(self) -> Float[np.ndarray, "faces 3 3"]:
        return self.vertices[self.faces]

    def local(self, points: Float[np.ndarray, "*n 3"]) -> Float[np.ndarray, "*n 3"]:
        """``points`` in the bounding-sphere frame, ``(p - center) / radius`` (float64)."""
        return (np.asarray(points, dtype=np.float64) - self.center) / self.radius

    def to_trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def transformed(self, matrix: Float[np.ndarray, "4 4"]) -> Mesh:
        """This mesh under a similarity transform (rotation, uniform scale, translation)."""
        m = np.asarray(matrix, dtype=np.float64)
        v = self.vertices @ m[:3, :3].T + m[:3, 3]
        return from_arrays(v, self.faces, name=self.name, warn=False)

    def __repr__(self) -> str:
        return (
            f"Mesh(name={self.name!r}, faces={self.num_faces}, vertices={len(self.vertices)}, "
            f"degenerate={int(self.degenerate.sum())}, radius={self.radius:.4g})"
        )


def load_mesh(source: Any, *, name: str | None = None) -> Mesh:
    """Load and validate a triangle mesh.

    Args:
        source: a path (any format trimesh reads; scenes are flattened with their node
            transforms), a `trimesh.Trimesh`, a `trimesh.Scene`, a `Mesh`, or a
            ``(vertices, faces)`` pair.
        name: label for reports; defaults to the file name.

    Raises:
        MeshError: missing or unreadable file, zero faces, a point cloud, NaN/inf vertices,
            faces of the wrong shape or with indices out of range.

    Warns:
        DegenerateFacesWarning: once, with the count, when zero-area faces are present; they
            are kept with zero weight so that face indices stay those of the source.
    """
    if isinstance(source, Mesh):
        return source
    if isinstance(source, (str, os.PathLike)):
        return _from_path(os.fspath(source), name)
    if isinstance(source, trimesh.Scene):
        source = _flatten_scene(source, "scene")
    if isinstance(source, trimesh.Trimesh):
        return from_arrays(source.vertices, source.faces, name=name or "mesh")
    if isinstance(source, trimesh.PointCloud):
        raise MeshError(f"input is a point cloud ({len(source.vertices)} points, no faces)")
    if isinstance(source, (tuple, list)) and len(source) == 2:
        return from_arrays(source[0], source[1], name=name or "mesh")
    raise MeshError(
        "cannot read a mesh from an object of type "
        f"{type(source).__name__}: give a path, a trimesh.Trimesh or (vertices, faces)"
    )


def _from_path(path: str, name: str | None) -> Mesh:
    if not os.path.exists(path):
        raise MeshError(f"mesh file not found: {path}")
    if os.path.isdir(path):
        raise MeshError(f"mesh path is a directory, not a file: {path}")
    try:
        loaded = trimesh.load(path, process=False)
    except ImportError as exc:
        # trimesh falls back to guessing a text encoding when a file is not UTF-8
        raise MeshError(
            f"cannot read mesh file {path}: not a valid {os.path.splitext(path)[1] or 'mesh'} "
            "file (binary data or text that is not UTF-8)"
        ) from exc
    except Exception as exc:  # trimesh raises many types for bad files
        detail = _obj_index_error(path) if isinstance(exc, IndexError) else None
        raise MeshError(f"cannot read mesh file {path}: {detail or exc}".splitlines()[0]) from exc
    label = name or os.path.basename(path)
    if isinstance(loaded, trimesh.Scene):
        loaded = _flatten_scene(loaded, path)
    if isinstance(loaded, trimesh.PointCloud):
        raise MeshError(f"{path} is a point cloud ({len(loaded.vertices)} points, no faces)")
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{path} holds no triangle mesh (read as {type(loaded).__name__})")
    return from_arrays(loaded.vertices, loaded.faces, name=label)


def _obj_index_error(path: str) -> str | None:
    """The first face of an OBJ file that refers to a vertex it does not have, told with
    the file's own 1-based (or negative, relative) index; None if there is none or the
    file is not OBJ. (trimesh reports the 0-based index it computed.)"""
    if not path.lower().endswith(".obj"):
        return None
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().splitlines()
    total = sum(1 for line in lines if line.split()[:1] == ["v"])
    seen = 0
    for number, line in enumerate(lines, start=1):
        words = line.split()
        if words[:1] == ["v"]:
            seen += 1
        elif words[:1] == ["f"]:
            for word in words[1:]:
                try:
                    k = int(word.split("/")[0])
                except ValueError:
                    continue
                if not (1 <= k <= total or (k < 0 and 1 <= seen + k + 1 <= total)):
                    return (
                        f"the face on line {number} refers to vertex {k}, but the file has "
                        f"{total} vertices (OBJ indices start at 1)"
                    )
    return None


def _flatten_scene(scene: trimesh.Scene, label: str) -> trimesh.Trimesh:
    meshes = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)]
    if not meshes:
        clouds = [g for g in scene.geometry.values() if isinstance(g, trimesh.PointCloud)]
        if clouds:
            n = sum(len(c.vertices) for c in clouds)
            raise MeshError(f"{label} is a point cloud ({n} points, no faces)")
        raise MeshError(f"{label} has zero faces (a scene with no triangle geometry)")
    return trimesh.util.concatenate(meshes)


def from_arrays(vertices: Any, faces: Any, *, name: str = "mesh", warn: bool = True) -> Mesh:
    """Validate ``(vertices, faces)`` and compute the per-face data. See `load_mesh`."""
    try:
        v = np.array(vertices, dtype=np.float64)  # a copy: never alias or freeze the caller's
    except (TypeError, ValueError) as exc:
        raise MeshError(f"vertices are not numeric: {exc}") from exc
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"vertices must have shape (V, 3), got {v.shape}")
    f_raw = np.asarray(faces)
    if f_raw.size == 0:
        what = "a point cloud" if len(v) else "empty"
        raise MeshError(f"mesh has zero faces ({what}: {len(v)} vertices)")
    if f_raw.ndim != 2 or f_raw.shape[1] != 3:
        raise MeshError(f"faces must have shape (F, 3) (triangles), got {f_raw.shape}")
    if f_raw.dtype == bool or not np.issubdtype(f_raw.dtype, np.number):
        raise MeshError(f"face indices must be integers, got dtype {f_raw.dtype}")
    if not np.issubdtype(f_raw.dtype, np.integer):
        if not np.all(np.isfinite(f_raw)) or np.any(f_raw != np.round(f_raw)):
            raise MeshError("face indices must be integers")
    f = f_raw.astype(np.int64)  # astype copies
    bad = (f < 0) | (f >= len(v))
    if bad.any():
        row = int(np.argwhere(bad)[0, 0])
        raise MeshError(
            f"face indices out of range: face {row} is {f[row].tolist()} but there are "
            f"{len(v)} vertices ({int(bad.any(axis=1).sum())} bad faces)"
        )
    used = unique_ints(f, len(v))[0]  # np.unique(f), by a table of the vertices
    finite = np.isfinite(v[used]).all(axis=1)
    if not finite.all():
        raise MeshError(
            f"vertices contain NaN or inf ({int((~finite).sum())} of the {len(used)} "
            f"vertices used by faces, first at index {int(used[~finite][0])})"
        )
    return _build(v, f, name, warn)


def _build(v: np.ndarray, f: np.ndarray, name: str, warn: bool) -> Mesh:
    used = unique_ints(f, len(v))[0]  # np.unique(f), by a table of the vertices
    center, radius = bounding_sphere(v[used])
    if not radius > 0:
        raise MeshError("mesh has zero extent: all its vertices coincide")
    if not tol.min_radius <= radius <= tol.max_radius:
        raise MeshError(
            f"mesh size out of range: its bounding radius is {radius:.3g}, and vpq_jax works "
            f"with radii from {tol.min_radius:g} to {tol.max_radius:g} (face areas, ~ radius^2, "
            "must be float64 numbers): rescale the mesh"
        )
    # every per-face quantity is computed in the bounding-sphere frame (centred, unit
    # radius), where it is O(1) whatever the mesh's scale and position
    with np.errstate(over="ignore", invalid="ignore"):  # unused vertices may be inf/NaN
        local = (v - center) / radius
    cross, norm, mean = _face_frames(local, f)
    degenerate = 0.5 * norm <= tol.degenerate_area
    unit_areas = np.where(degenerate, 0.0, 0.5 * norm)
    normals = np.where(degenerate[:, None], 0.0, cross / np.where(norm > 0, norm, 1.0)[:, None])
    n_deg = int(degenerate.sum())
    if n_deg == len(f):
        raise MeshError(f"all {n_deg} faces are degenerate (zero area)")
    if n_deg and warn:
        warnings.warn(
            f"{name}: {n_deg} of {len(f)} faces are degenerate (zero area); kept with zero "
            "weight so face indices are unchanged",
            DegenerateFacesWarning,
            stacklevel=_caller_stacklevel(),
        )
    areas = unit_areas * radius**2  # finite and normal: radius is in range
    fractions = unit_areas / unit_areas.sum()
    centroids = center + radius * mean
    for arr in (v, f, areas, fractions, normals, degenerate, center, centroids):
        arr.setflags(write=False)
    return Mesh(v, f, areas, normals, centroids, center, float(radius), degenerate, fractions, name)


def _face_frames(
    local: Float[np.ndarray, "verts 3"], faces: Int[np.ndarray, "faces 3"]
) -> tuple[Float[np.ndarray, "faces 3"], Float[np.ndarray, " faces"], Float[np.ndarray, "faces 3"]]:
    """Each face's (t1 - t0) x (t2 - t0), its length and the corners' mean, t_k its corners
    in ``local`` (`_mesh_numba.face_frames`)."""
    from ._mesh_numba import face_frames

    n = len(faces)
    cross, norm, mean = np.empty((n, 3)), np.empty(n), np.empty((n, 3))
    face_frames(np.ascontiguousarray(local), np.ascontiguousarray(faces), cross, norm, mean)
    return cross, norm, mean


def check_frame(mesh: Mesh, dtype: Any, what: str) -> None:
    """Raise `MeshError` unless ``dtype`` holds the mesh's frame: a radius whose 1e-8 is a
    normal number, and world points up to 1e8 radii from the centre. ``what`` computes in
    ``dtype`` from world coordinates (the soft model's eyes are world points)."""
    info = np.finfo(dtype)
    tiny, big = float(info.tiny), float(info.max)
    far = float(np.abs(mesh.center).max()) + 1e8 * mesh.radius
    if mesh.radius * 1e-8 < tiny or far > big:
        name = np.dtype(dtype).name
        raise MeshError(
            f"{what} computes in {name}, which cannot hold this mesh: its bounding radius is "
            f"{mesh.radius:.3g} and its centre {np.abs(mesh.center).max():.3g} from the origin "
            f"({name} needs a radius from {tiny * 1e8:.1g} to {big * 1e-8:.1g}, and the centre "
            "no farther than that from the origin): rescale the mesh or use float64"
        )


def _caller_stacklevel() -> int:
    """Stack level of the first frame outside vpq_jax, so warnings point at user code."""
    frame, level = internal_frame(1), 1
    while frame is not None and frame.f_globals.get("__name__", "").startswith("vpq_jax"):
        frame, level = frame.f_back, level + 1
    return level


def bounding_sphere(points: Float[np.ndarray, "n 3"]) -> tuple[np.ndarray, float]:
    """Minimum enclosing sphere of ``points``, exact (to rounding).

    Pivoting: keep the support set S (at most 4 points) of the current minimal ball, add the
    farthest point outside it, solve the small problem S + {p} by brute force, repeat. The
    radius grows at every step, so it ends, after a few dozen O(n) passes (`farthest`). Flat and
    collinear sets are handled by the 3- and 2-point balls. The sphere is unique and moves
    with the mesh under rotation, translation and uniform scaling, which keeps every measure
    invariant to them.
    """
    from ._mesh_numba import farthest  # one pass: np.argmax(np.linalg.norm(x - c, axis=1))

    pts = np.asarray(points, dtype=np.float64)
    # divide by a power of two first (exact), so that differences of coordinates near the
    # float64 limit cannot overflow
    exp = int(np.frexp(np.abs(pts).max())[1])
    pts = np.ldexp(pts, -exp)
    scale = float(np.abs(pts - pts[0]).max())
    if scale == 0:
        return np.ldexp(pts[0], exp), 0.0
    x = (pts - pts[0]) / scale  # well-conditioned frame for the small solves
    far = x[farthest(x, np.zeros(3))[0]]
    support = [x[0], far]
    center, radius = (x[0] + far) / 2, np.linalg.norm(far - x[0]) / 2
    for _ in range(1000):
        i, d = farthest(x, center)
        if d <= radius * (1 + 1e-12) + 1e-15:
            break
        center, radius, support = _small_ball([*support, x[i]])
    radius = float(farthest(x, center)[1])  # cover every point exactly
    with np.errstate(over="ignore"):  # a radius past the float64 range is inf: out of range
        return np.ldexp(pts[0] + center * scale, exp), float(np.ldexp(radius * scale, exp))


def _small_ball(s: list[np.ndarray]) -> tuple[np.ndarray, float, list[np.ndarray]]:
    """Minimal ball of at most 5 points, by trying the balls through 1..4 of them."""
    best: tuple[np.ndarray, float, list[np.ndarray]] | None = None
    pts = np.array(s)
    for k in range(1, min(4, len(s)) + 1):
        for idx in itertools.combinations(range(len(s)), k):
            ball = _ball_through(pts[list(idx)])
            if ball is None or (best is not None and ball[1] >= best[1]):
                continue
            c, r = ball
            if np.all(np.linalg.norm(pts - c, axis=1) <= r * (1 + 1e-10) + 1e-14):
                best = (c, r, [pts[j] for j in idx])
    assert best is not None  # the ball through the two farthest points always qualifies
    return best


def _ball_through(p: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Smallest ball with all of ``p`` (1-4 points) on its boundary; None if degenerate."""
    if len(p) == 1:
        return p[0], 0.0
    a = p[1:] - p[0]  # centre c = p0 + a^T lam with (a a^T) lam = |a|^2 / 2
    gram = a @ a.T
    rhs = 0.5 * (a * a).sum(axis=1)
    if abs(np.linalg.det(gram)) < 1e-18 * max(1.0, float(np.trace(gram))) ** len(a):
        return None
    c = p[0] + np.linalg.solve(gram, rhs) @ a
    return c, float(np.linalg.norm(p[0] - c))
