"""The exact item-buffer pass against closed forms from geometry."""

import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle
from scipy.stats import spearmanr

import vpq_jax as vq


@pytest.fixture(scope="module")
def cube():
    return vq.load_mesh(trimesh.creation.box())


def test_far_cube_along_diagonal(cube):
    # Far along (1,1,1) three faces (6 equal triangles) project to equal areas and the
    # other 6 triangles are hidden: p_i = 1/6 -> H = ln 6; q_i = 1/12 -> KL = ln 2.
    eye = cube.center + 1000.0 * np.ones(3) / np.sqrt(3)
    view = vq.exact_view(cube, eye, resolution=1024)
    m = vq.view_measures(cube, view)
    assert abs(m["entropy"] - np.log(6)) < 1e-4
    assert abs(m["kl"] - np.log(2)) < 1e-4
    assert m["visible_faces"] == 6


def test_cube_on_an_axis(cube):
    # From an axis only the facing square (2 mirror-image triangles) is visible:
    # H = ln 2, KL = ln(1/2 / (1/12)) = ln 6.
    for eye in ([0.0, 0.0, 5.0], [-3.0, 0.0, 0.0]):
        view = vq.exact_view(cube, np.array(eye), resolution=512)
        m = vq.view_measures(cube, view)
        assert abs(m["entropy"] - np.log(2)) < 1e-4
        assert abs(m["kl"] - np.log(6)) < 1e-4
        assert m["visible_faces"] == 2


def test_background_and_pixel_bookkeeping(cube):
    eye = cube.center + 3 * cube.radius * np.array([0.48, 0.6, 0.64])
    view = vq.exact_view(cube, eye, resolution=128)
    # a_0 = 4 pi - sum a_i (the paper's background term)
    assert np.isclose(view.background, 4 * np.pi - view.solid_angles.sum())
    # every non-background pixel counts for exactly one face
    assert view.pixel_counts.sum() == (view.item_buffer >= 0).sum()
    assert view.item_buffer.shape == (128, 128)
    # fov=None fits the bounding sphere: 2 asin(r/d) with d = 3 r
    assert np.isclose(view.fov, np.degrees(2 * np.arcsin(1 / 3)))


def _front_solid_angles(mesh, eye):
    ref = triangle_solid_angle(eye, mesh.triangles)
    front = np.einsum("ij,ij->i", mesh.face_normals, eye - mesh.centroids) > 0
    return np.where(front, ref, 0.0)


@pytest.mark.parametrize("subdivisions", [1])
def test_converges_to_analytic_triangle_solid_angles(subdivisions):
    # On a convex mesh every front face is wholly visible, so its visible solid angle is the
    # analytic triangle solid angle (Van Oosterom-Strackee). Pixel-centre quadrature errs
    # only along edges: O(1/R) at worst; the fitted rate must be at least that.
    mesh = vq.load_mesh(trimesh.creation.icosphere(subdivisions))
    d = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    eye = mesh.center + 3 * mesh.radius * d
    ref = _front_solid_angles(mesh, eye)
    res = np.array([64, 128, 256, 512, 1024])
    err = []
    for r in res:
        sa = vq.exact_view(mesh, eye, resolution=int(r)).solid_angles
        err.append(np.abs(sa - ref).sum() / ref.sum())
    slope = np.polyfit(np.log(res), np.log(err), 1)[0]
    assert slope < -1.0, (slope, err)
    assert err[-1] < 5e-4, err


def test_no_back_face_culling(cube):
    # the same cube with every face's winding reversed (normals inward) must give the same
    # item buffer: visibility is the nearest hit, whatever the orientation
    flipped = vq.load_mesh((cube.vertices, cube.faces[:, ::-1]))
    eye = cube.center + 3 * cube.radius * np.array([0.48, 0.6, 0.64])
    a = vq.exact_view(cube, eye, resolution=96).item_buffer
    b = vq.exact_view(flipped, eye, resolution=96).item_buffer
    assert (a == b).mean() > 0.999


def test_nearest_hit_wins():
    # a small square in front of a big one, seen head-on: the small one's pixels show it,
    # the big one shows around it; solid angles follow the closed form of a square.
    def square(half, z, base):
        v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
        return v, np.array([[0, 1, 2], [0, 2, 3]]) + base

    v1, f1 = square(0.25, 0.5, 0)
    v2, f2 = square(1.0, 0.0, 4)
    mesh = vq.load_mesh((np.vstack([v1, v2]), np.vstack([f1, f2])))
    eye = np.array([0.0, 0.0, 10.0])
    # image rows tilted against the squares' edges: grid-aligned edges would alias
    up = np.array([np.sin(0.3), np.cos(0.3), 0.0])
    view = vq.exact_view(mesh, eye, resolution=512, up=up)
    # closed form: solid angle of a centred square of half-side h at distance D is
    # 4 asin(h^2 / (h^2 + D^2))
    small = 4 * np.arcsin(0.25**2 / (0.25**2 + 9.5**2))
    big = 4 * np.arcsin(1.0 / (1.0 + 10.0**2))
    occluded = 4 * np.arcsin(0.25**2 / (0.25**2 + 9.5**2))  # the small square's shadow
    assert np.isclose(view.solid_angles[:2].sum(), small, rtol=2e-3)
    assert np.isclose(view.solid_angles[2:].sum(), big - occluded, rtol=2e-3)


def test_batch_equals_single_views(cube):
    eyes = vq.viewpoints(cube, vq.sphere_points(5))
    batch = list(vq.exact_views(cube, eyes, resolution=64))
    for eye, b in zip(eyes, batch, strict=True):
        s = vq.exact_view(cube, eye, resolution=64)
        assert np.array_equal(s.item_buffer, b.item_buffer)
    sweep = vq.exact_sweep(cube, eyes, resolution=64)
    assert np.allclose(sweep["kl"], [vq.view_measures(cube, b)["kl"] for b in batch])


def split_cube(splits: tuple[int, ...]) -> trimesh.Trimesh:
    """Unit cube whose k-th face is an n x n grid of squares, 2 triangles each."""
    verts, faces = [], []
    for k, n in enumerate(splits):
        axis, sign = divmod(k, 2)
        s = 1.0 if sign == 0 else -1.0
        u, w = [i for i in range(3) if i != axis]
        g = np.linspace(-0.5, 0.5, n + 1)
        for i in range(n):
            for j in range(n):
                quad = []
                for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                    p = np.zeros(3)
                    p[axis], p[u], p[w] = 0.5 * s, g[a], g[b]
                    quad.append(p)
                base = len(verts)
                verts.extend(quad)
                tri = [[0, 1, 2], [0, 2, 3]]
                # outward normal: (p1-p0) x (p2-p0) = e_u x e_w, whose sign depends on axis
                e = np.cross(np.eye(3)[u], np.eye(3)[w])[axis] * s
                faces.extend(
                    [
                        [base + t[0], base + t[c], base + t[3 - c]]
                        for t in tri
                        for c in ((1,) if e > 0 else (2,))
                    ]
                )
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)


def test_split_cube_is_a_cube():
    m = split_cube((4, 1, 1, 1, 1, 1))
    assert len(m.faces) == 32 + 10
    assert np.isclose(m.area, 6.0)
    assert np.isclose(m.volume, 1.0)  # positive: outward winding


def test_discretisation_claim_of_the_paper():
    # Sbert et al. 2005, Figs. 2-3: KL does not care how finely a region is triangulated,
    # entropy and the heuristic do. Same cube, 2 triangles per face vs one face in 32,
    # over the 162 icosphere views. An independent item buffer gave rho_KL ~ 0.99,
    # rho_H ~ 0.57, rho_heuristic ~ 0.64 (issue 2).
    uniform = vq.load_mesh(split_cube((1,) * 6))
    split = vq.load_mesh(split_cube((4, 1, 1, 1, 1, 1)))
    eyes = vq.viewpoints(uniform, vq.sphere_points(162, "icosphere"))
    a = vq.exact_sweep(uniform, eyes, resolution=128, errors=False)  # values only
    b = vq.exact_sweep(split, eyes, resolution=128, errors=False)
    rho = {k: spearmanr(a[k], b[k])[0] for k in ("kl", "entropy", "heuristic")}
    assert rho["kl"] >= 0.98, rho
    assert rho["entropy"] < 0.8, rho
    assert rho["heuristic"] < 0.8, rho


def _perspective_area(points, eye, forward):
    """Area, on the image plane at unit distance, of the convex polygon ``points`` (in
    order) projected from ``eye`` (shoelace formula in any basis orthogonal to forward)."""
    a = np.cross(forward, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(a, forward)
    rel = points - eye
    depth = rel @ forward
    x, y = rel @ a / depth, rel @ b / depth
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_closed_box_shows_no_back_face_at_8192():
    # Issue 14: from (3, 2, 1) at 8192^2 four back faces of the closed box got 9 pixels
    # (visible_faces 10, heuristic 1.346): Embree's float32 intersection gave rays that
    # miss or clip the box by < 1e-6 along its silhouette to the back face behind the
    # edge. Closed forms: three sides (6 triangles of 12) are visible; the heuristic is
    # 6/12 plus the image fraction the box covers, the perspective area of its three
    # visible squares over (2 tan(fov/2))^2; p_i come from the triangles' analytic solid
    # angles (Van Oosterom-Strackee, conftest). Memory: the item buffer (int32, 256 MB)
    # plus tiles, not the ~2 GB of per-pixel rays, directions and solid angles before.
    import tracemalloc

    box = trimesh.creation.box()
    mesh = vq.load_mesh(box)
    eye = np.array([3.0, 2.0, 1.0])
    tracemalloc.start()
    try:
        view = vq.exact_view(mesh, eye, resolution=8192)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    buffer = 8192 * 8192 * 4
    assert peak < buffer + 64e6, peak / 1e6
    front = np.einsum("ij,ij->i", mesh.face_normals, eye - mesh.centroids) > 0
    assert front.sum() == 6
    assert np.all(view.pixel_counts[~front] == 0), view.pixel_counts
    m = vq.view_measures(mesh, view)
    assert m["visible_faces"] == 6
    forward = -eye / np.linalg.norm(eye)
    squares = []  # the three visible sides, corners in order
    for axis in range(3):
        u, w = [i for i in range(3) if i != axis]
        quad = np.zeros((4, 3))
        quad[:, axis] = 0.5
        quad[:, u] = [-0.5, 0.5, 0.5, -0.5]
        quad[:, w] = [-0.5, -0.5, 0.5, 0.5]
        squares.append(quad)
    covered = sum(_perspective_area(q, eye, forward) for q in squares)
    half = np.arcsin(mesh.radius / np.linalg.norm(eye))
    fraction = covered / (2 * np.tan(half)) ** 2
    assert abs(m["heuristic"] - (0.5 + fraction)) < 2e-4, (m["heuristic"], 0.5 + fraction)
    sa = triangle_solid_angle(eye, mesh.triangles) * front
    p = sa / sa.sum()
    q = mesh.face_areas / mesh.face_areas.sum()
    h = -np.sum(p[front] * np.log(p[front]))
    kl = np.sum(p[front] * np.log(p[front] / q[front]))
    assert abs(m["entropy"] - h) < 1e-4 and abs(m["kl"] - kl) < 1e-4, (m, h, kl)


def test_tiles_and_redecided_pixels_keep_the_books(cube):
    # solid angles and counts are summed tile by tile and corrected where a grazing hit
    # is re-decided: they must equal the sums over the final item buffer
    from vpq_jax._geometry._camera import pixel_solid_angles

    view = vq.exact_view(cube, np.array([3.0, 2.0, 1.0]), resolution=1500)
    ids = view.item_buffer
    hit = ids >= 0
    omega = pixel_solid_angles(view.camera)
    np.testing.assert_array_equal(view.pixel_counts, np.bincount(ids[hit], minlength=12))
    np.testing.assert_allclose(
        view.solid_angles, np.bincount(ids[hit], weights=omega[hit], minlength=12), rtol=1e-12
    )


@pytest.mark.parametrize("distance", [1e3, 1e6, 1e9, 0.99e12])
def test_far_eyes_up_to_the_limit(cube, distance):
    # From far along (1, 1, 1) the view is a parallel projection: p_i = 1/6 on the six
    # visible triangles, H = ln 6, KL = ln 2. The rays start where they reach the bounding
    # sphere, computed without the cancellation of eye + t * direction (in float32 the
    # old start was off by ~|eye| * 6e-8 radii: 0.06 radii at 1e6).
    import jax

    eye = cube.center + distance * cube.radius * np.ones(3) / np.sqrt(3)
    with jax.enable_x64(False):
        view = vq.exact_view(cube, eye, resolution=256)
        m = vq.view_measures(cube, view)
    assert m["visible_faces"] == 6
    assert abs(m["entropy"] - np.log(6)) < 1e-3 and abs(m["kl"] - np.log(2)) < 1e-3, m
    # solid angles are those of the far cube: its projected area over distance^2
    area = np.sqrt(3.0)  # the unit cube's shadow along a space diagonal
    assert np.isclose(view.solid_angles.sum(), area / (distance * cube.radius) ** 2, rtol=1e-2)


@pytest.mark.parametrize(
    "eye", [[1e13, 0.0, 0.0], [1e19, 0.0, 0.0], [1e308, 0.0, 0.0], [1e308, -1e308, 1e308]]
)
def test_eyes_beyond_the_limit_are_refused(cube, eye):
    # Issue 14: --eye 1e19,0,0 gave entropy 0 and KL 0, --eye 1e308,0,0 blamed a fov of 0.0
    with pytest.raises(vq.CameraError, match=r"bounding radii from the centre, farther than"):
        vq.exact_view(cube, np.array(eye))
    with pytest.raises(vq.CameraError, match=r"distance_factor must be at most 1e\+12"):
        vq.viewpoints(cube, vq.sphere_points(4), distance_factor=1e13)


@pytest.mark.parametrize(
    ("eye", "pattern"),
    [
        ("1e19,0,0", r"eye \[1e\+19, 0\.0, 0\.0\] is 1\.15e\+19 bounding radii from the centre"),
        ("1e308,0,0", r"eye \[1e\+308, 0\.0, 0\.0\] is more than 1e308 bounding radii"),
        ("1e308,-1e308,1e308", r"is more than 1e308 bounding radii from the centre, farther"),
        ("1e13,0,0", r"is 1\.15e\+13 bounding radii from the centre, farther than the 1e\+12"),
    ],
)
def test_cli_far_eye_is_one_line_error(tmp_path, capsys, eye, pattern):
    # Issue 14: --eye 1e19,0,0 printed entropy 0 and KL 0 (exit 0); --eye 1e308,0,0 said
    # "fov must be in (0, 179) degrees, got 0.0" after two overflow warnings
    import re

    from vpq_jax._cli._main import main

    path = tmp_path / "box.obj"
    trimesh.creation.box().export(path)
    assert main(["measure", str(path), "--eye", eye]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), captured.err
    assert re.search(pattern, lines[0]), lines[0]
    assert captured.out == ""


def test_cli_far_eye_within_the_limit(tmp_path, capsys):
    # 1e11 radii along (1, 1, 1): a parallel projection, p_i = 1/6 on six triangles,
    # H = ln 6, KL = ln 2 (12 equal areas); before the fix the float32 ray starts were off
    # by ~0.06 radii already at 1e6 radii (one face seen)
    import json

    from vpq_jax._cli._main import main

    path = tmp_path / "box.obj"
    trimesh.creation.box().export(path)
    assert main(["measure", str(path), "--eye", "5e10,5e10,5e10", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["entropy"] == pytest.approx(np.log(6), abs=1e-3)
    assert res["kl"] == pytest.approx(np.log(2), abs=1e-3)
    assert res["visible_faces"] == 6


def _scene_with_occlusion() -> trimesh.Trimesh:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    ring = trimesh.creation.torus(1.5, 0.3, major_sections=16, minor_sections=8)
    ring.apply_translation([0.5, 0.0, -1.0])
    return trimesh.util.concatenate([box, ring])


def _first_hits(eye: np.ndarray, rays: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Brute-force float64 ray casting (Moeller-Trumbore against every triangle): the
    nearest face hit by each ray from ``eye``, -1 for none. Written here, independent of
    vpq_jax, as a reference."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    s = eye - v0  # (F, 3)
    q = np.cross(s, e1)  # (F, 3)
    p = np.cross(rays[:, None, :], e2[None])  # (R, F, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.einsum("fk,rfk->rf", e1, p)
        b1 = np.einsum("fk,rfk->rf", s, p) * inv
        b2 = np.einsum("rk,fk->rf", rays, q) * inv
        t = np.einsum("fk,fk->f", e2, q)[None] * inv
    hit = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t > 0) & np.isfinite(t)
    t = np.where(hit, t, np.inf)
    return np.where(hit.any(axis=1), t.argmin(axis=1), -1)


@pytest.mark.parametrize(
    ("distance", "turn", "fov", "resolution"),
    [
        (3.0, 0.0, None, 48),  # the default camera
        (3.0, 75.0, 170.0, 48),  # the sphere at the image's side: rows cast whole
        (6.0, 80.0, 175.0, 64),  # the same from farther: a flat quadratic per row
        (1.0 + 1e-6, 0.0, 150.0, 48),  # an eye on the sphere: rays start at the eye
        (1e9, 0.0, None, 48),  # a far eye
        (3.0, 0.0, None, 3),
        (3.0, 10.0, 60.0, 2),
    ],
)
def test_item_buffer_equals_an_independent_float64_caster(distance, turn, fov, resolution):
    # the same pixel centres (`pixel_directions`) cast from the eye itself in float64 by
    # `_first_hits`; pixels whose ray passes within rounding of an edge may differ
    from vpq_jax._geometry._camera import pixel_directions

    tm = _scene_with_occlusion()
    mesh = vq.load_mesh(tm)
    d = np.array([0.48, 0.6, 0.64])
    eye = mesh.center + distance * mesh.radius * d
    # a target turned away from the centre by `turn` degrees to the right
    cam = vq.make_camera(mesh, eye, fov=90.0)  # for its basis
    a = np.radians(turn)
    look = -d * np.cos(a) + cam.right * np.sin(a)
    target = eye + distance * mesh.radius * look  # as far as the centre
    view = vq.exact_view(mesh, eye, resolution=resolution, fov=fov, target=target, up=cam.up)
    rays = pixel_directions(view.camera).reshape(-1, 3)
    ref = _first_hits(eye, rays, mesh.triangles)
    ours = view.item_buffer.reshape(-1)
    assert (ref >= 0).any(), "the camera should see the mesh"
    assert np.mean(ours == ref) >= (1.0 if resolution < 8 else 0.998), np.mean(ours == ref)


def test_altitudes_are_twice_the_area_over_the_opposite_edge():
    """`_raycast.altitudes` (a numba kernel on the merged vertices) against the definition
    in numpy on the triangles, bit for bit (the grazing screen compares with it), with
    degenerate triangles (a repeated corner, collinear corners) at 0; and a right
    triangle's altitudes in closed form."""
    from vpq_jax._exact import _raycast

    rng = np.random.default_rng(5)
    vpos = rng.normal(size=(60, 3))
    vpos[7] = vpos[3] + 0.5 * (vpos[5] - vpos[3])  # collinear with 3 and 5
    corner = rng.integers(0, 60, size=(400, 3))
    corner[:3] = [[1, 1, 2], [4, 4, 4], [3, 5, 7]]
    tri = vpos[corner]
    opposite = np.linalg.norm(np.roll(tri, -2, axis=1) - np.roll(tri, -1, axis=1), axis=2)
    twice = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        want = np.nan_to_num(twice[:, None] / opposite, posinf=0.0)
    got = _raycast.altitudes(corner, vpos)
    np.testing.assert_array_equal(got, want)
    assert (got[:2] == 0).all() and np.abs(got[2]).max() < 1e-12
    right = _raycast.altitudes(np.array([[0, 1, 2]]), np.array([[0, 0, 0], [3, 0, 0], [0, 4, 0.0]]))
    np.testing.assert_allclose(right[0], [12 / 5, 3, 4], rtol=1e-15)  # 3-4-5
