"""Tests of viewpoint sampling (`sphere_points`, `viewpoints`) and of the pinhole camera
(`make_camera`, `fitted_fov`, `pixel_solid_angles`, `pixel_directions`), plus the camera
errors that `exact_view` raises.

The camera conventions checked here are derived from `vpq_jax/_camera.py`:
``right = normalize(forward x up_hint)`` and ``up = right x forward``, hence
``right x up = right x (right x forward) = -forward``: the frame (right, up, -forward) is
right-handed (OpenGL's camera looking down -z), so det[right, up, forward] = -1. Pixel
(row i, col j) has its centre at x = j + 1/2 - R/2 (along right), y = R/2 - (i + 1/2) (along
up), at focal distance f = (R/2) / tan(fov/2) along forward.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import vpq_jax
from vpq_jax import CameraError
from vpq_jax._geometry._camera import fitted_fov, pixel_directions, pixel_solid_angles

ICOSPHERE_COUNTS = [12, 42, 162, 642, 2562]
# adjacent icosahedron vertices, e.g. (0, 1, phi) and (0, -1, phi): cos = phi/(1 + phi^2)
# = 1/sqrt(5), so the angle is arccos(1/sqrt(5)) = arctan(2) = 63.43 degrees
ICOSAHEDRON_EDGE_ANGLE = np.arctan(2.0)
CUBE_R = np.sqrt(3.0) / 2.0  # radius of the unit cube's minimum enclosing sphere


@pytest.fixture(scope="module")
def cube() -> vpq_jax.Mesh:
    # unit cube: center 0, radius sqrt(3)/2
    return vpq_jax.load_mesh(trimesh.creation.box())


@pytest.fixture(scope="module")
def moved_box() -> vpq_jax.Mesh:
    # a 2 x 4 x 6 box centred at (1, -2, 3): radius |(1, 2, 3)| = sqrt(14)
    box = trimesh.creation.box(extents=[2.0, 4.0, 6.0])
    box.apply_translation([1.0, -2.0, 3.0])
    return vpq_jax.load_mesh(box)


def _angles(points: np.ndarray) -> np.ndarray:
    """Angles (radians) from each unit point to its nearest other point."""
    d, _ = cKDTree(points).query(points, k=2)
    return 2.0 * np.arcsin(d[:, 1] / 2.0)  # chord -> angle on the unit sphere


# --------------------------------------------------------------------------- sphere_points


@pytest.mark.parametrize("n", [1, 2, 7, 100, 1001])
def test_fibonacci_shape_and_unit_norm(n):
    p = vpq_jax.sphere_points(n)
    assert p.shape == (n, 3) and p.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-14)
    np.testing.assert_array_equal(p, vpq_jax.sphere_points(n, kind="fibonacci"))


@pytest.mark.parametrize("n", [2, 3, 10, 57, 200, 1000, 4096])
def test_fibonacci_mean_direction(n):
    p = vpq_jax.sphere_points(n)
    # z_i = 1 - (2i + 1)/n is antisymmetric (z_{n-1-i} = -z_i): the z sum is 0 exactly
    assert abs(p[:, 2].sum()) < 1e-12 * n
    # x, y: golden-angle rotations cancel; measured n * |mean| <= 0.63 for 2 <= n <= 3000
    # (the worst is n = 2), so |mean| < 1/n is a safe bound
    assert np.linalg.norm(p.mean(axis=0)) < 1.0 / n


@pytest.mark.parametrize("n", [10, 100, 1000, 5000])
def test_fibonacci_nearly_uniform(n):
    p = vpq_jax.sphere_points(n)
    # no two points close together: the Fibonacci lattice's minimum spacing is ~3.09/sqrt(n)
    # (measured 3.092..3.23 for 10 <= n <= 3000); a clustered set fails this
    assert _angles(p).min() > 3.0 / np.sqrt(n)
    # Archimedes: the area of a zone is proportional to its height, and the z_i are equally
    # spaced, so each of 10 equal-height zones holds n/10 points (+-1)
    counts, _ = np.histogram(p[:, 2], bins=np.linspace(-1.0, 1.0, 11))
    assert np.all(np.abs(counts - n / 10) <= 1)
    # and the longitudes are balanced: each hemisphere x > 0 / x < 0 holds about n/2
    assert abs(int((p[:, 0] > 0).sum()) - n / 2) <= 0.02 * n + 1


def test_numpy_integer_n_is_accepted():
    np.testing.assert_array_equal(vpq_jax.sphere_points(np.int64(12)), vpq_jax.sphere_points(12))


@pytest.mark.parametrize("n", ICOSPHERE_COUNTS)
def test_icosphere_counts(n):
    p = vpq_jax.sphere_points(n, kind="icosphere")
    assert p.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-14)
    assert len(np.unique(p.round(12), axis=0)) == n  # distinct points
    # the icosphere is centrally symmetric (v -> -v), so the mean is 0
    np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=1e-12)


def test_icosphere_12_is_the_icosahedron():
    p = vpq_jax.sphere_points(12, kind="icosphere")
    ang = np.sort(np.arccos(np.clip(p @ p.T, -1.0, 1.0)), axis=1)
    # each vertex: itself, 5 neighbours at arctan(2), 5 at pi - arctan(2), its antipode
    np.testing.assert_allclose(ang[:, 0], 0.0, atol=1e-7)
    np.testing.assert_allclose(ang[:, 1:6], ICOSAHEDRON_EDGE_ANGLE, atol=1e-12)
    np.testing.assert_allclose(ang[:, 6:11], np.pi - ICOSAHEDRON_EDGE_ANGLE, atol=1e-12)
    np.testing.assert_allclose(ang[:, 11], np.pi, atol=1e-7)
    assert np.degrees(ICOSAHEDRON_EDGE_ANGLE) == pytest.approx(63.43, abs=0.005)


@pytest.mark.parametrize("n", [0, -1, 2.5, True, False, "12", None, 12.0])
def test_sphere_points_bad_n(n):
    with pytest.raises(ValueError, match="n must be a positive integer"):
        vpq_jax.sphere_points(n)


def test_icosphere_bad_count_lists_valid_counts():
    with pytest.raises(
        ValueError, match=r"no 100-point version; use one of \[12, 42, 162, 642, 2562, 10242\]"
    ):
        vpq_jax.sphere_points(100, kind="icosphere")


def test_unknown_kind():
    with pytest.raises(ValueError, match="unknown sphere point kind 'grid'"):
        vpq_jax.sphere_points(10, kind="grid")


# --------------------------------------------------------------------------- viewpoints


@pytest.mark.parametrize("factor", [1.5, 3.0, 10.0, 1000.0])
def test_viewpoints_distance_and_direction(moved_box, factor):
    d = vpq_jax.sphere_points(50)
    eyes = vpq_jax.viewpoints(moved_box, 5.0 * d, factor)  # directions are normalised
    rel = eyes - moved_box.center
    # definition: eye = center + factor * radius * direction
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), factor * moved_box.radius, rtol=1e-14)
    np.testing.assert_allclose(rel / np.linalg.norm(rel, axis=1, keepdims=True), d, atol=1e-14)
    assert moved_box.radius == pytest.approx(np.sqrt(14.0), rel=1e-9)


def test_viewpoints_default_factor_is_3(cube):
    assert vpq_jax.DEFAULT_DISTANCE_FACTOR == 3.0
    d = vpq_jax.sphere_points(8)
    np.testing.assert_array_equal(vpq_jax.viewpoints(cube, d), vpq_jax.viewpoints(cube, d, 3.0))
    np.testing.assert_allclose(
        np.linalg.norm(vpq_jax.viewpoints(cube, d) - cube.center, axis=1),
        3.0 * np.sqrt(3.0) / 2.0,
        rtol=1e-14,
    )


@pytest.mark.parametrize("factor", [1.0, 1.0 + 1e-12, 0.5, 0.0, -3.0, np.nan, np.inf])
def test_viewpoints_factor_must_exceed_1(cube, factor):
    with pytest.raises(CameraError, match="distance_factor must be > 1"):
        vpq_jax.viewpoints(cube, [[1.0, 0.0, 0.0]], factor)


@pytest.mark.parametrize(
    "directions",
    [
        [[0.0, 0.0, 0.0]],
        [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        [[np.nan, 0.0, 1.0]],
        [[np.inf, 0.0, 0.0]],
    ],
    ids=["zero", "one-zero-of-two", "nan", "inf"],
)
def test_viewpoints_bad_direction(cube, directions):
    with pytest.raises(ValueError, match="directions must be finite and non-zero"):
        vpq_jax.viewpoints(cube, directions)


def test_viewpoints_rejects_wrong_direction_shape(cube):
    with pytest.raises(ValueError, match="shape"):
        vpq_jax.viewpoints(cube, np.ones((3, 4)))


# --------------------------------------------------------------------------- fitted fov


@pytest.mark.parametrize("factor", [1.01, 1.5, 3.0, 10.0, 1000.0])
def test_fitted_fov_closed_form(moved_box, factor):
    eyes = vpq_jax.viewpoints(moved_box, vpq_jax.sphere_points(20), factor)
    # the cone from the eye tangent to a sphere of radius r at distance d has half-angle
    # asin(r / d); the eyes are at d = factor * r
    expected = np.degrees(2.0 * np.arcsin(1.0 / factor))
    for eye in eyes:
        fov = fitted_fov(moved_box, eye, moved_box.center)
        # fov is 2 asin(r/d) up to rounding: atan2 makes the target offset exactly 0
        assert fov == pytest.approx(expected, abs=1e-12)
        cam = vpq_jax.make_camera(moved_box, eye, resolution=8)
        assert cam.fov == fov


def test_fitted_fov_is_exact_for_target_center(cube):
    eyes = vpq_jax.viewpoints(cube, vpq_jax.sphere_points(50))
    expected = np.degrees(2.0 * np.arcsin(1.0 / 3.0))
    fovs = np.array([fitted_fov(cube, e, cube.center) for e in eyes])
    np.testing.assert_allclose(fovs, expected, rtol=1e-13)


def test_fitted_fov_off_centre_target(cube):
    # looking at a target offset by angle t from the centre, the image must hold the cone
    # of half-angle asin(r/d) around the centre direction: half fov = t + asin(r/d)
    eye = np.array([0.0, 0.0, 5.0])
    t = np.radians(10.0)
    target = eye + np.array([np.sin(t), 0.0, -np.cos(t)])
    expected = np.degrees(2.0 * (t + np.arcsin(CUBE_R / 5.0)))
    assert fitted_fov(cube, eye, target) == pytest.approx(expected, rel=1e-10)


def test_fitted_fov_too_wide(cube):
    # target 90 degrees off the centre direction: the fov would exceed 180 degrees
    with pytest.raises(CameraError, match="cannot be fitted in the image"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], target=[100.0, 0.0, 5.0])


# --------------------------------------------------------------------------- make_camera errors


@pytest.mark.parametrize(
    "eye",
    [
        [0.0, 0.0, 0.0],  # the centre
        [0.0, 0.3, 0.0],  # inside
        [CUBE_R, 0.0, 0.0],  # exactly on the sphere: the fitted fov would be 180 degrees
        [0.0, 0.0, -CUBE_R * (1.0 + 1e-12)],  # within tol.eye_margin of it
    ],
    ids=["centre", "inside", "on-sphere", "within-margin"],
)
def test_eye_inside_bounding_sphere(cube, eye):
    with pytest.raises(CameraError, match="inside the bounding sphere"):
        vpq_jax.make_camera(cube, eye)


def test_eye_just_outside_is_accepted(cube):
    cam = vpq_jax.make_camera(cube, [CUBE_R * (1.0 + 1e-6), 0.0, 0.0], resolution=4, fov=90.0)
    np.testing.assert_allclose(cam.forward, [-1.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("eye", [[np.nan, 0.0, 5.0], [0.0, np.inf, 5.0]], ids=["nan", "inf"])
def test_eye_not_finite(cube, eye):
    with pytest.raises(CameraError, match="eye must be finite"):
        vpq_jax.make_camera(cube, eye)


@pytest.mark.parametrize("eye", [[0.0, 5.0], [[0.0, 0.0, 5.0]], [0.0, 0.0, 5.0, 1.0], 5.0])
def test_eye_wrong_shape(cube, eye):
    with pytest.raises(CameraError, match=r"eye must have shape \(3,\)"):
        vpq_jax.make_camera(cube, eye)


@pytest.mark.parametrize("fov", [0.0, -10.0, 179.0, 180.0, 200.0, np.nan, np.inf])
def test_fov_out_of_range(cube, fov):
    with pytest.raises(CameraError, match=r"fov must be in \(0, 179\) degrees"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], fov=fov)


@pytest.mark.parametrize("resolution", [0, -1, 16385])
def test_resolution_out_of_range(cube, resolution):
    with pytest.raises(CameraError, match="resolution must be between 1 and 16384"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], resolution=resolution)


@pytest.mark.parametrize("resolution", [2.5, 64.0, True, "64", None])
def test_resolution_not_int(cube, resolution):
    with pytest.raises(CameraError, match="resolution must be an integer"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], resolution=resolution)


@pytest.mark.parametrize("up", [[0.0, 1.0, 0.0], [0.0, -3.0, 0.0], [0.0, 1.0, 1e-9]])
def test_up_parallel_to_forward(cube, up):
    # the eye is on +y looking down -y
    with pytest.raises(CameraError, match="up is parallel to the viewing direction"):
        vpq_jax.make_camera(cube, [0.0, 5.0, 0.0], up=up)


@pytest.mark.parametrize("up", [[0.0, 1.0], [np.nan, 1.0, 0.0]], ids=["shape", "nan"])
def test_up_invalid(cube, up):
    with pytest.raises(CameraError, match=r"up must be a finite non-zero vector of shape \(3,\)"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], up=up)


@pytest.mark.parametrize("target", [[0.0, 0.0, np.nan], [0.0, 0.0], [[0.0, 0.0, 0.0]]])
def test_target_invalid(cube, target):
    with pytest.raises(CameraError, match=r"target must be a finite point of shape \(3,\)"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], target=target)


def test_target_at_eye(cube):
    with pytest.raises(CameraError, match="target coincides with the eye"):
        vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], target=[0.0, 0.0, 5.0])


# --------------------------------------------------------------------------- basis


def test_basis_orthonormal_and_handedness(moved_box):
    eyes = vpq_jax.viewpoints(moved_box, vpq_jax.sphere_points(40), 2.0)
    for eye in eyes:
        cam = vpq_jax.make_camera(moved_box, eye, resolution=4)
        b = np.stack([cam.right, cam.up, cam.forward])
        np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-12)
        # convention derived in the module docstring: right x up = -forward
        np.testing.assert_allclose(np.cross(cam.right, cam.up), -cam.forward, atol=1e-12)
        assert np.linalg.det(b) == pytest.approx(-1.0, abs=1e-12)
        fwd = (moved_box.center - eye) / np.linalg.norm(moved_box.center - eye)
        np.testing.assert_allclose(cam.forward, fwd, atol=1e-14)
        # default up hint +y (fallback +z): the camera up leans towards it
        hint = np.array([0.0, 1.0, 0.0])
        if np.linalg.norm(np.cross(fwd, hint)) <= 1e-6:
            hint = np.array([0.0, 0.0, 1.0])
        assert cam.up @ hint > 0


def test_basis_default_up_and_fallback(cube):
    # from +z looking at the origin with up +y: right = (-z) x y = +x, up = x x (-z) = +y
    cam = vpq_jax.make_camera(cube, [0.0, 0.0, 5.0])
    np.testing.assert_allclose(cam.right, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cam.up, [0.0, 1.0, 0.0], atol=1e-15)
    # from +y (forward = -y) +y is parallel, so up falls back to +z:
    # right = (-y) x z = -x, up = (-x) x (-y) = +z
    cam = vpq_jax.make_camera(cube, [0.0, 5.0, 0.0])
    np.testing.assert_allclose(cam.right, [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cam.up, [0.0, 0.0, 1.0], atol=1e-15)
    # an explicit up is honoured: up = +x from +z gives right = (-z) x x = -y
    cam = vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], up=[2.0, 0.0, 0.0])
    np.testing.assert_allclose(cam.up, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(cam.right, [0.0, -1.0, 0.0], atol=1e-15)


# --------------------------------------------------------------------------- pixels


def _pyramid_solid_angle(fov_deg: float) -> float:
    """Solid angle of a square pyramid with half-angle a at the apex (side to axis):
    Omega = 4 arcsin(sin(a)^2), the rectangular-pyramid formula 4 arcsin(sin(a) sin(b))
    (Wikipedia "Solid angle", section Pyramid) with a = b = fov/2."""
    a = np.radians(fov_deg) / 2.0
    return 4.0 * np.arcsin(np.sin(a) ** 2)


def _rectangle_solid_angle(x0, x1, y0, y1, f):
    """Exact solid angle of the rectangle [x0, x1] x [y0, y1] in the plane at distance f,
    by inclusion-exclusion of F(x, y) = atan(x y / (f sqrt(x^2 + y^2 + f^2))), the solid
    angle of the rectangle [0, x] x [0, y] (the right-rectangular-pyramid formula)."""

    def corner(x, y):
        return np.arctan(x * y / (f * np.sqrt(x * x + y * y + f * f)))

    return corner(x1, y1) - corner(x0, y1) - corner(x1, y0) + corner(x0, y0)


def test_pyramid_closed_form_sanity():
    # the 6 faces of a cube seen from its centre: a 90 degree pyramid is 4 pi / 6
    assert _pyramid_solid_angle(90.0) == pytest.approx(4 * np.pi / 6, rel=1e-15)
    # and the closed form agrees with the rectangle formula for the whole image
    f = 1.0 / np.tan(np.radians(35.0))
    assert _rectangle_solid_angle(-1, 1, -1, 1, f) == pytest.approx(
        _pyramid_solid_angle(70.0), rel=1e-14
    )


@pytest.mark.parametrize("fov", [10.0, 60.0, 90.0, 120.0])
def test_pixel_solid_angles_sum_to_pyramid(cube, fov):
    exact = _pyramid_solid_angle(fov)
    errors = []
    for res in (32, 64, 128):
        cam = vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], resolution=res, fov=fov)
        omega = pixel_solid_angles(cam)
        assert omega.shape == (res, res)
        errors.append(omega.sum() - exact)
    # midpoint rule: error O(1/R^2), so halving the pixel size divides it by 4
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 4.0, rtol=0.02)
    assert abs(errors[-1]) < 2e-5 * exact


@pytest.mark.parametrize(("res", "fov"), [(16, 90.0), (33, 120.0), (64, 30.0)])
def test_pixel_solid_angles_per_pixel(cube, res, fov):
    cam = vpq_jax.make_camera(cube, [0.0, 0.0, 5.0], resolution=res, fov=fov)
    f = cam.focal
    assert f == pytest.approx(0.5 * res / np.tan(np.radians(fov) / 2), rel=1e-15)
    edges = np.arange(res + 1) - res / 2
    x0, y0 = np.meshgrid(edges[:-1], edges[:-1])
    exact = _rectangle_solid_angle(x0, x0 + 1, y0, y0 + 1, f)
    omega = pixel_solid_angles(cam)
    # the midpoint rule on a unit pixel has relative error (1/24)(g_xx + g_yy)/g, which is
    # -1/(4 f^2) at the image centre for g = f / (x^2 + y^2 + f^2)^(3/2) and smaller
    # elsewhere; the image is symmetric under flips and transposition
    assert np.max(np.abs(omega / exact - 1.0)) < 0.3 / f**2
    np.testing.assert_allclose(omega, omega[::-1, :], rtol=1e-15)
    np.testing.assert_allclose(omega, omega[:, ::-1], rtol=1e-15)
    np.testing.assert_allclose(omega, omega.T, rtol=1e-15)


@pytest.mark.parametrize("res", [1, 4, 7, 64])
def test_pixel_directions(moved_box, res):
    eye = moved_box.center + np.array([3.0, 10.0, -4.0])
    cam = vpq_jax.make_camera(moved_box, eye, resolution=res, fov=50.0)
    d = pixel_directions(cam)
    assert d.shape == (res, res, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    # components in the camera frame
    x, y, z = d @ cam.right, d @ cam.up, d @ cam.forward
    f = cam.focal
    half = (res - 1) / 2  # offset of the outermost pixel centres, in pixels
    # corner (row 0, col 0) is top-left: -right, +up, at the angle atan(sqrt(2) half / f)
    assert x[0, 0] <= 1e-15 and y[0, 0] >= -1e-15  # (res 1: on the axis, rounding either way)
    np.testing.assert_allclose(np.arccos(z[0, 0]), np.arctan(np.sqrt(2.0) * half / f), atol=1e-7)
    # ray through pixel centre (x, y) is (x, y, f) normalised
    np.testing.assert_allclose(x[0, -1] / z[0, -1], half / f, atol=1e-14)
    np.testing.assert_allclose(y[0, -1] / z[0, -1], half / f, atol=1e-14)
    # every ray lies inside the image pyramid of half-angle fov/2
    assert np.all(np.abs(x / z) <= np.tan(np.radians(25.0)) + 1e-14)
    # pixel solid angle = cos^3(theta) / f^2 for the ray through the pixel centre
    np.testing.assert_allclose(pixel_solid_angles(cam), z**3 / f**2, rtol=1e-12)
    c = res // 2
    if res % 2:
        # odd: the central pixel's ray is the optical axis
        np.testing.assert_allclose(d[c, c], cam.forward, atol=1e-15)
    else:
        # even: the axis passes between 4 pixels, whose rays are at (+-1/2, +-1/2, f)
        four = d[c - 1 : c + 1, c - 1 : c + 1].reshape(4, 3)
        mean = four.sum(axis=0)
        np.testing.assert_allclose(mean / np.linalg.norm(mean), cam.forward, atol=1e-14)
        np.testing.assert_allclose(
            np.arccos(four @ cam.forward), np.arctan(np.sqrt(0.5) / f), atol=1e-7
        )


# --------------------------------------------------------------------------- exact_view


def test_exact_view_eye_inside(cube):
    with pytest.raises(CameraError, match="inside the bounding sphere"):
        vpq_jax.exact_view(cube, [0.0, 0.0, 0.5], resolution=8)


def test_exact_view_missing_the_object(cube):
    eye = [0.0, 0.0, 5.0]
    # looking at (3, 0, 0): 31 degrees off the centre; the sphere subtends
    # asin(0.866 / 5) = 10 degrees, so a 2 degree fov around that axis sees nothing
    # a legitimate, empty view: no pixel, the empty-view values (README, Conventions)
    view = vpq_jax.exact_view(cube, eye, resolution=16, fov=2.0, target=[3.0, 0.0, 0.0])
    assert not view.pixel_counts.any() and not view.solid_angles.any()
    assert np.all(view.item_buffer == -1) and view.background == 4 * np.pi
    values = vpq_jax.view_measures(cube, view)
    assert values == {
        "entropy": 0.0,
        "entropy_background": 0.0,
        "kl": np.inf,
        "heuristic": 0.0,
        "visible_faces": 0,
        # the converged view is empty too: exactly, with no error
        "entropy_error": 0.0,
        "entropy_background_error": 0.0,
        "kl_error": 0.0,
    }
    # control: the same fov at the centre sees the cube's front face
    view = vpq_jax.exact_view(cube, eye, resolution=16, fov=2.0)
    assert view.pixel_counts.sum() == 16 * 16
