"""Tests of `vpq_jax.load_mesh` and the `Mesh` record.

Reference values come from the geometry of the axis-aligned unit cube
`trimesh.creation.box()` (vertices at (+-1/2, +-1/2, +-1/2), 12 triangles):
- each triangle is half of a unit square, so its area is 1/2 and the total is 6;
- its minimum enclosing sphere is centred at the origin with radius |(1/2, 1/2, 1/2)| =
  sqrt(3)/2 (the cube is symmetric under x -> -x etc. and the minimum enclosing sphere is
  unique, so its centre is the origin; the corners are the farthest points);
- a triangle's centroid is the mean of three corners of one square face: one coordinate
  is +-1/2 (the face's plane) and the other two are +-1/6 (means of three values +-1/2 not
  all equal); the outward normal is the unit axis of that +-1/2 coordinate.
"""

from __future__ import annotations

import re
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

import vpq_jax
from vpq_jax import DegenerateFacesWarning, MeshError
from vpq_jax._constants import tol
from vpq_jax._geometry._mesh import bounding_sphere

SHARED_MESHES = Path(__file__).resolve().parents[2] / "shared" / "meshes"
needs_shared = pytest.mark.skipif(
    not SHARED_MESHES.is_dir(), reason=f"shared meshes not found at {SHARED_MESHES}"
)

CUBE_RADIUS = np.sqrt(3.0) / 2.0  # half the space diagonal of the unit cube


def _box() -> trimesh.Trimesh:
    return trimesh.creation.box()


def _soup(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """The mesh as a triangle soup: 3 own vertices per face (36 for the cube)."""
    v = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].reshape(-1, 3)
    return v, np.arange(len(v)).reshape(-1, 3)


def _check_unit_cube(mesh: vpq_jax.Mesh) -> None:
    """Every property of the unit cube listed in the module docstring."""
    assert mesh.num_faces == 12
    np.testing.assert_allclose(mesh.face_areas, 0.5, rtol=1e-12)
    assert mesh.total_area == pytest.approx(6.0, rel=1e-12)
    np.testing.assert_allclose(np.linalg.norm(mesh.face_normals, axis=1), 1.0, rtol=1e-12)
    outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.centroids - mesh.center)
    assert np.all(outward > 0)
    c = np.abs(mesh.centroids)
    on_plane = np.isclose(c, 0.5, atol=1e-12)
    assert np.all(on_plane.sum(axis=1) == 1)
    np.testing.assert_allclose(c[~on_plane], 1.0 / 6.0, atol=1e-12)
    # outward normal = sign of the +-1/2 coordinate times its axis
    np.testing.assert_allclose(mesh.face_normals, 2.0 * mesh.centroids * on_plane, atol=1e-12)
    np.testing.assert_allclose(mesh.center, 0.0, atol=1e-9)
    assert mesh.radius == pytest.approx(CUBE_RADIUS, rel=1e-9)
    assert not mesh.degenerate.any()


# --------------------------------------------------------------------------- sources


@pytest.mark.parametrize("ext", ["stl", "obj", "ply"])
def test_load_box_file(tmp_path, ext):
    box = _box()
    path = tmp_path / f"box.{ext}"
    box.export(path)
    mesh = vpq_jax.load_mesh(path)
    _check_unit_cube(mesh)
    assert mesh.name == f"box.{ext}"
    # faces keep the writer's order: triangle k of the file is triangle k of the box
    # (STL stores a soup, OBJ/PLY store the shared vertices; both keep face order)
    np.testing.assert_allclose(mesh.triangles, box.triangles, atol=1e-6)
    np.testing.assert_allclose(mesh.centroids, box.triangles.mean(axis=1), atol=1e-6)
    if ext == "stl":
        assert len(mesh.vertices) == 36  # a soup, not merged (process=False)
    else:
        np.testing.assert_array_equal(mesh.faces, box.faces)


def test_load_str_path_and_name_override(tmp_path):
    path = tmp_path / "cube.obj"
    _box().export(path)
    mesh = vpq_jax.load_mesh(str(path), name="my cube")
    assert mesh.name == "my cube"
    assert mesh.num_faces == 12


def test_load_trimesh_keeps_arrays_and_order():
    box = _box()
    mesh = vpq_jax.load_mesh(box)
    _check_unit_cube(mesh)
    np.testing.assert_array_equal(mesh.faces, box.faces)
    np.testing.assert_array_equal(mesh.vertices, box.vertices)
    assert mesh.faces.dtype == np.int64 and mesh.vertices.dtype == np.float64
    assert mesh.name == "mesh"


def test_load_pair_keeps_arrays_and_order():
    box = _box()
    # a permutation of the faces must come back permuted the same way, nothing reordered
    order = np.random.default_rng(0).permutation(12)
    faces = box.faces[order].tolist()
    mesh = vpq_jax.load_mesh((box.vertices.tolist(), faces), name="pair")
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_allclose(mesh.triangles, box.triangles[order], atol=0)
    _check_unit_cube(mesh)
    assert mesh.name == "pair"


def test_load_mesh_passes_a_mesh_through():
    mesh = vpq_jax.load_mesh(_box())
    assert vpq_jax.load_mesh(mesh) is mesh


def test_triangle_soup_is_not_merged(tmp_path):
    # process=False semantics: 36 duplicated vertices stay 36, faces stay arange(36)
    v, f = _soup(_box())
    for source in (
        (v, f),
        trimesh.Trimesh(v, f, process=False),
    ):
        mesh = vpq_jax.load_mesh(source)
        assert len(mesh.vertices) == 36
        np.testing.assert_array_equal(mesh.faces, f)
        _check_unit_cube(mesh)
    path = tmp_path / "soup.ply"
    trimesh.Trimesh(v, f, process=False).export(path)
    mesh = vpq_jax.load_mesh(path)
    assert len(mesh.vertices) == 36
    np.testing.assert_array_equal(mesh.faces, f)


def _two_box_scene() -> tuple[trimesh.Scene, list[np.ndarray]]:
    """Two unit cubes: one moved to x = +2, one turned 90 degrees about x and moved to
    x = -2. Returns the scene and the two 4x4 transforms."""
    ta = trimesh.transformations.translation_matrix([2.0, 0.0, 0.0])
    tb = trimesh.transformations.translation_matrix([-2.0, 0.0, 0.0]) @ (
        trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0])
    )
    scene = trimesh.Scene()
    scene.add_geometry(_box(), node_name="a", geom_name="a", transform=ta)
    scene.add_geometry(_box(), node_name="b", geom_name="b", transform=tb)
    return scene, [ta, tb]


def _check_two_box_scene(mesh: vpq_jax.Mesh, transforms: list[np.ndarray]) -> None:
    box = _box()
    assert mesh.num_faces == 24
    # two unit cubes: 2 * 6
    assert mesh.total_area == pytest.approx(12.0, rel=1e-9)
    # corners (+-2 +- 1/2, +-1/2, +-1/2): symmetric under each axis flip, so the unique
    # minimum enclosing sphere is centred at 0 with radius |(5/2, 1/2, 1/2)| = sqrt(6.75)
    np.testing.assert_allclose(mesh.center, 0.0, atol=1e-6)
    assert mesh.radius == pytest.approx(np.sqrt(6.75), rel=1e-6)
    # transforms applied, each part in the box's own face order (whichever part is first)
    x = mesh.centroids[:, 0]
    for t, part in zip(transforms, (x > 0, x < 0), strict=True):
        assert part.sum() == 12
        expected = box.triangles @ t[:3, :3].T + t[:3, 3]
        np.testing.assert_allclose(mesh.triangles[part], expected, atol=1e-6)
    outward_a = np.einsum("ij,ij->i", mesh.face_normals[x > 0], mesh.centroids[x > 0] - [2, 0, 0])
    assert np.all(outward_a > 0)


def test_load_scene_object_flattens_with_transforms():
    scene, transforms = _two_box_scene()
    mesh = vpq_jax.load_mesh(scene)
    _check_two_box_scene(mesh, transforms)
    # face order: geometries concatenated in the order trimesh flattens them (`dump`)
    flat = trimesh.util.concatenate(scene.dump())
    np.testing.assert_array_equal(mesh.faces, flat.faces)
    np.testing.assert_allclose(mesh.vertices, flat.vertices, atol=0)


def test_load_scene_glb_path(tmp_path):
    scene, transforms = _two_box_scene()
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = vpq_jax.load_mesh(path)
    assert mesh.name == "two.glb"
    _check_two_box_scene(mesh, transforms)


# --------------------------------------------------------------------------- errors


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="mesh file not found"):
        vpq_jax.load_mesh(tmp_path / "nope.stl")


def test_directory_path(tmp_path):
    with pytest.raises(MeshError, match="mesh path is a directory"):
        vpq_jax.load_mesh(tmp_path)


@pytest.mark.parametrize("ext", ["stl", "obj"])
def test_garbage_bytes(tmp_path, ext):
    # 300 random bytes: not a binary STL (the triangle count in bytes 80..84 does not
    # match the length) and not UTF-8 text. trimesh then tries charset detection; without
    # charset_normalizer that is an ImportError (wrapped as "cannot read"), with it the
    # text decodes to no geometry (-> "zero faces"). Either way it must be a MeshError.
    path = tmp_path / f"garbage.{ext}"
    path.write_bytes(np.random.default_rng(1).bytes(300))
    with pytest.raises(MeshError, match=r"cannot read mesh file|has zero faces"):
        vpq_jax.load_mesh(path)


def test_garbage_that_reads_as_empty_mesh(tmp_path):
    # 84 zero bytes are a valid binary STL header announcing 0 triangles: trimesh reads it
    # silently as an empty mesh, which must still fail on zero faces
    path = tmp_path / "empty.stl"
    path.write_bytes(b"\0" * 84)
    with pytest.raises(MeshError, match="zero faces"):
        vpq_jax.load_mesh(path)


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("words.obj", "this is not a mesh\n", "zero faces"),  # text with no geometry
        ("mesh.foo", "1 2 3\n", "cannot read mesh file.*not supported"),  # unknown extension
        (  # an OBJ face index past the vertices, told as the file writes it (1-based)
            "bad.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n",
            r"cannot read mesh file .*bad.obj: the face on line 4 refers to vertex 99, but "
            r"the file has 3 vertices \(OBJ indices start at 1\)",
        ),
        (  # a relative (negative) index before the first vertex, in v/vt/vn form
            "neg.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 -7/1\n",
            r"the face on line 5 refers to vertex -7, but the file has 3 vertices",
        ),
    ],
)
def test_bad_text_file(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(MeshError, match=match):
        vpq_jax.load_mesh(path)


def test_binary_stl_with_nan_vertex(tmp_path):
    # a well-formed binary STL (80-byte header, count 1, normal, 3 vertices, attribute)
    # whose third vertex has a NaN coordinate
    tri = np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], dtype="<f4")
    data = b"\0" * 80 + struct.pack("<I", 1) + np.zeros(3, "<f4").tobytes() + tri.tobytes()
    path = tmp_path / "nan.stl"
    path.write_bytes(data + b"\0\0")
    with pytest.raises(MeshError, match="NaN or inf"):
        vpq_jax.load_mesh(path)


def test_point_cloud_file(tmp_path):
    path = tmp_path / "x.ply"
    trimesh.PointCloud(np.random.default_rng(2).normal(size=(50, 3))).export(path)
    with pytest.raises(MeshError, match=r"point cloud \(50 points, no faces\)"):
        vpq_jax.load_mesh(path)


def test_point_cloud_object():
    cloud = trimesh.PointCloud(np.random.default_rng(3).normal(size=(20, 3)))
    with pytest.raises(MeshError, match=r"point cloud \(20 points, no faces\)"):
        vpq_jax.load_mesh(cloud)


def test_empty_scene():
    with pytest.raises(MeshError, match="zero faces"):
        vpq_jax.load_mesh(trimesh.Scene())


def _bad_vertices(value: float) -> np.ndarray:
    v = np.array(_box().vertices)
    v[3, 1] = value
    return v


_BOX = _box()
_F = np.array(_BOX.faces)
_V = np.array(_BOX.vertices)


def _faces_with(row: int, col: int, value: int) -> np.ndarray:
    f = _F.copy()
    f[row, col] = value
    return f


@pytest.mark.parametrize(
    ("vertices", "faces", "match"),
    [
        pytest.param(
            _V,
            np.zeros((0, 3), int),
            r"zero faces \(a point cloud: 8 vertices\)",
            id="vertices-only",
        ),
        pytest.param(_V, [], "zero faces", id="empty-face-list"),
        pytest.param(np.zeros((0, 3)), np.zeros((0, 3), int), r"zero faces \(empty", id="empty"),
        pytest.param(
            _bad_vertices(np.nan), _F, "vertices contain NaN or inf .*index 3", id="nan-vertex"
        ),
        pytest.param(_bad_vertices(np.inf), _F, "vertices contain NaN or inf", id="inf-vertex"),
        pytest.param(
            _bad_vertices(-np.inf), _F, "vertices contain NaN or inf", id="neg-inf-vertex"
        ),
        pytest.param(
            _V,
            _faces_with(5, 1, 8),
            r"face indices out of range: face 5 .* 8 vertices",
            id="index-too-large",
        ),
        pytest.param(
            _V,
            _faces_with(2, 0, -1),
            r"face indices out of range: face 2 is \[-1",
            id="index-negative",
        ),
        pytest.param(
            _V,
            np.array([[0, 1, 2, 3], [4, 5, 6, 7]]),
            r"faces must have shape \(F, 3\) \(triangles\), got \(2, 4\)",
            id="quads",
        ),
        pytest.param(_V, np.array([0, 1, 2]), r"faces must have shape \(F, 3\)", id="faces-1d"),
        pytest.param(_V, _F + 0.5, "face indices must be integers", id="float-non-integer"),
        pytest.param(
            _V, np.where(_F == 0, np.nan, _F), "face indices must be integers", id="float-nan-index"
        ),
        pytest.param(
            _V[:, :2],
            _F,
            r"vertices must have shape \(V, 3\), got \(8, 2\)",
            id="vertices-2-columns",
        ),
        pytest.param(
            _V.ravel(), _F, r"vertices must have shape \(V, 3\), got \(24,\)", id="vertices-flat"
        ),
        pytest.param([["a", "b", "c"]] * 8, _F, "vertices are not numeric", id="vertices-str"),
        pytest.param(
            np.full((8, 3), 0.25), _F, "zero extent: all its vertices coincide", id="coincident"
        ),
        # four points on the x axis: every triangle collinear (zero area), extent 3
        pytest.param(
            np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]),
            np.array([[0, 1, 2], [1, 2, 3], [0, 0, 3]]),
            r"all 3 faces are degenerate \(zero area\)",
            id="all-degenerate",
        ),
    ],
)
def test_invalid_arrays(vertices, faces, match):
    with pytest.raises(MeshError, match=match):
        vpq_jax.load_mesh((vertices, faces))


def test_integer_valued_float_indices_are_accepted():
    mesh = vpq_jax.load_mesh((_V, _F.astype(np.float64)))
    np.testing.assert_array_equal(mesh.faces, _F)
    assert mesh.faces.dtype == np.int64


@pytest.mark.parametrize(
    "source",
    [42, {"vertices": _V, "faces": _F}, (_V, _F, None), None, b"box.obj"],
    ids=["int", "dict", "3-tuple", "none", "bytes"],
)
def test_unsupported_object_type(source):
    with pytest.raises(MeshError, match=r"cannot read a mesh from an object of type \w+"):
        vpq_jax.load_mesh(source)


# --------------------------------------------------------------------------- degenerate


def _box_with_degenerate() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cube plus 3 zero-area faces at positions 0, 7 and 14 of 15.

    Vertex 8 is the midpoint of the edge from vertex 0 (-1/2,-1/2,-1/2) to vertex 1
    (-1/2,-1/2,1/2), so (0, 8, 1) is collinear; (0, 0, 1) repeats a vertex; (2, 2, 2) is a
    point. Returns vertices, faces and the positions of the degenerate faces.
    """
    v = np.vstack([_V, (_V[0] + _V[1]) / 2])
    bad = [[0, 0, 1], [0, 8, 1], [2, 2, 2]]
    where = np.array([0, 7, 14])
    faces = list(_F)
    for pos, face in zip(where, bad, strict=True):
        faces.insert(pos, np.array(face))
    return v, np.array(faces), where


def test_degenerate_faces_warn_once_and_are_kept():
    v, f, where = _box_with_degenerate()
    with pytest.warns(DegenerateFacesWarning, match=r"\b3 of 15 faces are degenerate") as rec:
        mesh = vpq_jax.load_mesh((v, f))
    assert len(rec) == 1  # exactly one warning, of any kind
    assert mesh.num_faces == 15
    np.testing.assert_array_equal(mesh.faces, f)
    expected_mask = np.zeros(15, bool)
    expected_mask[where] = True
    np.testing.assert_array_equal(mesh.degenerate, expected_mask)
    assert np.all(mesh.face_areas[where] == 0.0)
    assert np.all(mesh.face_normals[where] == 0.0)
    # the 12 cube faces are those of the plain cube, in order
    plain = vpq_jax.load_mesh((_V, _F))
    np.testing.assert_array_equal(mesh.face_areas[~expected_mask], plain.face_areas)
    np.testing.assert_array_equal(mesh.face_normals[~expected_mask], plain.face_normals)
    np.testing.assert_array_equal(mesh.centroids[~expected_mask], plain.centroids)
    assert mesh.total_area == pytest.approx(6.0, rel=1e-12)
    # vertex 8 lies inside the cube, so the bounding sphere is the cube's
    assert mesh.radius == pytest.approx(CUBE_RADIUS, rel=1e-9)


def test_degenerate_threshold_is_relative_to_size():
    # tol.degenerate_area is relative to radius^2: a cube shrunk by 1e-9 has faces of area
    # 5e-19, far below 1e-14 in absolute terms but 2/3 of radius^2 = 7.5e-19
    tiny = vpq_jax.load_mesh((_V * 1e-9, _F))
    assert not tiny.degenerate.any()
    assert tiny.total_area == pytest.approx(6e-18, rel=1e-9)
    # a face whose area is 1e-3 of the threshold is degenerate
    eps = 1e-3 * tol.degenerate_area * CUBE_RADIUS**2
    v = np.vstack([_V, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2 * eps, 0.0]]])
    f = np.vstack([_F, [[8, 9, 10]]])
    with pytest.warns(DegenerateFacesWarning, match=r"\b1 of 13 faces"):
        mesh = vpq_jax.load_mesh((v, f))
    assert mesh.degenerate.tolist() == [False] * 12 + [True]


def test_nan_in_unused_vertex_is_allowed():
    # only vertices referenced by faces are validated; an unused NaN/inf vertex is kept
    # (indices unchanged) and ignored by the bounding sphere
    for bad in (np.nan, np.inf):
        v = np.vstack([_V, [bad, 0.0, 0.0]])
        mesh = vpq_jax.load_mesh((v, _F))
        assert len(mesh.vertices) == 9
        assert not np.isfinite(mesh.vertices[8, 0])
        _check_unit_cube(mesh)


def test_far_unused_vertex_does_not_grow_the_sphere():
    # the sphere encloses the face vertices only (docstring of Mesh.radius)
    v = np.vstack([_V, [100.0, 0.0, 0.0]])
    mesh = vpq_jax.load_mesh((v, _F))
    assert mesh.radius == pytest.approx(CUBE_RADIUS, rel=1e-9)


def test_bounding_sphere_is_minimal_for_a_tetrahedron():
    # regular tetrahedron (alternate cube corners): its circumcentre 0 lies inside it, so
    # the minimum enclosing sphere is the circumsphere, radius |(1, 1, 1)| = sqrt(3)
    # (Ritter's approximate sphere gives 2.13 here)
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    mesh = vpq_jax.load_mesh((v, f))
    np.testing.assert_allclose(mesh.center, 0.0, atol=1e-9)
    assert mesh.radius == pytest.approx(np.sqrt(3.0), rel=1e-9)
    # each face is equilateral with side 2 sqrt(2): area (sqrt(3)/4) * 8 = 2 sqrt(3)
    np.testing.assert_allclose(mesh.face_areas, 2.0 * np.sqrt(3.0), rtol=1e-12)
    outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.centroids - mesh.center)
    assert np.all(outward > 0)


def test_bounding_sphere_is_minimal_for_a_flat_mesh():
    # an equilateral triangle of side 1 split into 4: the minimum enclosing sphere is the
    # circumcircle, centre the centroid, radius 1/sqrt(3)
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    mids = (tri + np.roll(tri, -1, axis=0)) / 2
    v = np.vstack([tri, mids])
    f = np.array([[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]])
    mesh = vpq_jax.load_mesh((v, f))
    assert mesh.radius == pytest.approx(1.0 / np.sqrt(3.0), rel=1e-9)
    np.testing.assert_allclose(mesh.center, tri.mean(axis=0), atol=1e-9)


# --------------------------------------------------------------------------- Mesh


def test_transformed_similarity():
    s = 2.5
    shift = np.array([1.0, -2.0, 3.0])
    m = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 3.0])
    m[:3, :3] *= s
    m[:3, 3] = shift
    mesh = vpq_jax.load_mesh(_box())
    out = mesh.transformed(m)
    # areas scale by s^2, lengths (the radius) by s; the centre is mapped by the transform
    np.testing.assert_allclose(out.face_areas, s**2 * mesh.face_areas, rtol=1e-12)
    assert out.total_area == pytest.approx(6.0 * s**2, rel=1e-12)
    assert out.radius == pytest.approx(s * CUBE_RADIUS, rel=1e-9)
    np.testing.assert_allclose(out.center, m[:3, :3] @ mesh.center + shift, atol=1e-9)
    # normals rotate with the mesh (the scale drops out of unit vectors)
    rot = m[:3, :3] / s
    np.testing.assert_allclose(out.face_normals, mesh.face_normals @ rot.T, atol=1e-12)
    np.testing.assert_array_equal(out.faces, mesh.faces)
    assert out.name == mesh.name


def test_transformed_keeps_degenerate_faces_without_warning():
    v, f, where = _box_with_degenerate()
    with pytest.warns(DegenerateFacesWarning):
        mesh = vpq_jax.load_mesh((v, f))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = mesh.transformed(np.diag([3.0, 3.0, 3.0, 1.0]))
    np.testing.assert_array_equal(out.degenerate, mesh.degenerate)
    assert np.all(out.face_areas[where] == 0.0)


@pytest.mark.parametrize(
    "field",
    ["vertices", "faces", "face_areas", "face_normals", "centroids", "center", "degenerate"],
)
def test_mesh_arrays_are_read_only(field):
    mesh = vpq_jax.load_mesh(_box())
    arr = getattr(mesh, field)
    with pytest.raises(ValueError, match="read-only"):
        arr[0] = arr[0]


def test_mesh_record_is_frozen():
    import dataclasses

    mesh = vpq_jax.load_mesh(_box())
    with pytest.raises(dataclasses.FrozenInstanceError, match="radius"):
        mesh.radius = 1.0  # type: ignore[misc]


def test_load_does_not_freeze_the_callers_array():
    v = np.array(_V)
    vpq_jax.load_mesh((v, _F))
    assert v.flags.writeable  # the caller's array must stay the caller's


def test_load_does_not_alias_trimesh_vertices():
    box = _box()
    mesh = vpq_jax.load_mesh(box)
    box.vertices[0] = [10.0, 10.0, 10.0]
    # the Mesh (areas computed from the old vertex) must not change under it
    np.testing.assert_array_equal(mesh.vertices[0], [-0.5, -0.5, -0.5])


def test_degenerate_warning_points_at_the_caller():
    v, f, _ = _box_with_degenerate()
    with pytest.warns(DegenerateFacesWarning) as rec:
        vpq_jax.load_mesh((v, f))
    assert rec[0].filename == __file__


# --------------------------------------------------------------------------- shared meshes


@pytest.mark.shared
@needs_shared
@pytest.mark.parametrize(
    ("name", "faces"),
    # F column of shared/meshes/MANIFEST.md
    [("lucy.obj", 99970), ("testscene_flat.ply", 1096), ("scenes/TestScene.gltf", 1096)],
)
def test_shared_meshes_face_counts(name, faces):
    path = SHARED_MESHES / name
    if not path.is_file():
        pytest.skip(f"{path} not present")
    mesh = vpq_jax.load_mesh(path)
    assert mesh.num_faces == faces
    assert not mesh.degenerate.any()
    assert np.all(np.isfinite(mesh.face_areas)) and mesh.total_area > 0


@pytest.mark.shared
@needs_shared
def test_shared_scene_matches_its_flat_export():
    # MANIFEST: testscene_flat.ply is TestScene.gltf with its node transforms applied
    gltf = SHARED_MESHES / "scenes" / "TestScene.gltf"
    flat = SHARED_MESHES / "testscene_flat.ply"
    if not (gltf.is_file() and flat.is_file()):
        pytest.skip("TestScene files not present")
    a, b = vpq_jax.load_mesh(gltf), vpq_jax.load_mesh(flat)
    assert a.total_area == pytest.approx(b.total_area, rel=1e-5)
    assert a.radius == pytest.approx(b.radius, rel=1e-5)
    np.testing.assert_allclose(a.center, b.center, atol=1e-5 * a.radius)


@pytest.mark.shared
@needs_shared
def test_shared_wallhole_degenerate_faces():
    path = SHARED_MESHES / "wallhole.obj"
    if not path.is_file():
        pytest.skip(f"{path} not present")
    # MANIFEST: F = 66, degenerate = 11
    with pytest.warns(DegenerateFacesWarning, match=r"\b11 of 66 faces are degenerate") as rec:
        mesh = vpq_jax.load_mesh(path)
    assert len(rec) == 1
    assert int(mesh.degenerate.sum()) == 11
    # independent count: trimesh's own face areas, exactly zero for those faces
    areas = trimesh.load(path, process=False).area_faces
    np.testing.assert_array_equal(mesh.degenerate, areas <= tol.degenerate_area * mesh.radius**2)
    np.testing.assert_array_equal(mesh.degenerate, areas == 0.0)


# --------------------------------------------------------------------------- scale limits


@pytest.mark.parametrize("scale", [1e141, 1e155, 1e200, 1e300, 1e-141, 1e-200, 1e-300])
def test_radius_out_of_range(scale):
    # Issue 14: coordinates of 1e155 and more crashed with an OverflowError from
    # radius**2; tiny meshes had every face called degenerate. The radius must lie in
    # [1e-140, 1e140] (face areas ~ radius^2 must be float64 numbers).
    radius = CUBE_RADIUS * scale
    expected = re.escape(f"bounding radius is {radius:.3g}, and vpq_jax works with radii from")
    with pytest.raises(MeshError, match=expected):
        vpq_jax.load_mesh((_V * scale, _F))


def test_coordinates_near_the_float64_limit():
    # the bounding sphere of points spread over [-1.7e308, 1.7e308] (differences overflow
    # float64) is computed without overflow warnings, and its radius is out of range
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(MeshError, match=r"bounding radius is inf"):
            vpq_jax.load_mesh((_V * 2 * 1.7e308, _F))
        center, radius = bounding_sphere(np.array([[-1.5e308, 0, 0], [1.5e308, 0, 0]]))
    assert radius == pytest.approx(1.5e308, rel=1e-12) and center[0] == 0.0


@pytest.mark.parametrize("scale", [1e-140 / CUBE_RADIUS, 1e140 / CUBE_RADIUS])
def test_the_unit_cube_at_the_range_ends(scale):
    # at both ends of the range every property is the unit cube's, scaled
    mesh = vpq_jax.load_mesh((_V * scale, _F))
    np.testing.assert_allclose(mesh.face_areas, 0.5 * scale**2, rtol=1e-12)
    np.testing.assert_allclose(mesh.area_fractions, 1.0 / 12.0, rtol=1e-12)
    unit = vpq_jax.load_mesh((_V, _F))
    np.testing.assert_allclose(mesh.centroids / scale, unit.centroids, atol=1e-12)
    assert mesh.radius == pytest.approx(CUBE_RADIUS * scale, rel=1e-9)


# --------------------------------------------------------------------------- through the CLI


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        (  # issue 14: reported index 98
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n",
            r"oob\.obj: the face on line 4 refers to vertex 99, but the file has 3 vertices",
        ),
        (  # issue 14: an OverflowError traceback (exit 1)
            "v 1e155 0 0\nv 0 1e155 0\nv 0 0 1e155\nf 1 2 3\n",
            r"mesh size out of range: its bounding radius is .*e\+154",
        ),
        ("v 1e-300 0 0\nv 0 1e-300 0\nv 0 0 1e-300\nf 1 2 3\n", r"mesh size out of range"),
    ],
)
def test_cli_reports_bad_meshes_in_one_line(tmp_path, capsys, text, pattern):
    from vpq_jax._cli._main import main

    path = tmp_path / "oob.obj"
    path.write_text(text)
    assert main(["measure", str(path), "--eye", "3,0,0"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), captured.err
    assert re.search(pattern, lines[0]), lines[0]
    assert captured.out == ""


def test_face_frames_are_numpys_bit_for_bit() -> None:
    """`_mesh._face_frames` (a numba pass) against np.cross, np.linalg.norm and np.mean on
    the (faces, 3, 3) triangles, the definition it replaces: the same bits (the mesh's
    normals, areas and centroids follow from them), with a degenerate face and an unused
    vertex at NaN."""
    from vpq_jax._geometry._mesh import _face_frames

    rng = np.random.default_rng(11)
    local = rng.normal(size=(50, 3)) * np.exp(rng.normal(size=(50, 1)))
    local[49] = np.nan  # unused
    faces = rng.integers(0, 49, size=(300, 3))
    faces[0] = [3, 3, 7]
    cross, norm, mean = _face_frames(local, faces)
    tri = local[faces]
    want = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    np.testing.assert_array_equal(cross, want)
    np.testing.assert_array_equal(norm, np.linalg.norm(want, axis=1))
    np.testing.assert_array_equal(mean, tri.mean(axis=1))
    assert norm[0] == 0.0


def test_farthest_point_pass_is_numpys_argmax_of_norms():
    """`_mesh_numba.farthest` (the bounding sphere's pass) against np.argmax and max of
    np.linalg.norm(x - c, axis=1), bit for bit, with a tie (the first one wins)."""
    from vpq_jax._geometry._mesh_numba import farthest

    rng = np.random.default_rng(7)
    x = rng.normal(size=(5000, 3)) * np.array([1.0, 3.0, 0.1])
    x[1234] *= 100.0 / np.linalg.norm(x[1234])
    x[4000] = -x[1234]  # the same distance from 0 as row 1234
    for c in (np.zeros(3), np.array([0.3, -1.1, 0.05])):
        d = np.linalg.norm(x - c, axis=1)
        i, dist = farthest(x, c)
        assert i == int(np.argmax(d)) and dist == d.max()
    assert farthest(x, np.zeros(3))[0] == 1234
