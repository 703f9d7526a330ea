"""Free-space poses: `vq.Pose`, the free-space checks (clearance, inside closed geometry)
and the exact pass from a pose inside a scene (issue 18)."""

import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._geometry._camera import frustum_solid_angle, pixel_solid_angles, pose_camera
from vpq_jax._geometry._town import STREET, street_centre, town, walkthrough


@pytest.fixture(scope="module")
def small_town() -> vq.Mesh:
    return vq.load_mesh(town(blocks=1))


# -- the pose itself ---------------------------------------------------------------------


def test_pose_normalises_and_round_trips():
    p = vq.Pose([1.0, 2.0, 3.0], [0.0, 0.0, -5.0])
    assert np.allclose(p.direction, [0, 0, -1]) and p.fov == 60.0 and p.up is None
    assert np.allclose(p.array, [1, 2, 3, 0, 0, -1])
    q = vq.Pose.looking_at([0, 0, 0], [3, 4, 0], fov=40)
    assert np.allclose(q.direction, [0.6, 0.8, 0]) and q.fov == 40.0
    assert q.to_dict() == {"eye": [0.0, 0.0, 0.0], "direction": [0.6, 0.8, 0.0],
                           "fov": 40.0, "up": None}  # fmt: skip


@pytest.mark.parametrize(
    "args, message",
    [
        (([0, 0, 0], [0, 0, 0]), "direction has zero length"),
        (([0, 0, np.nan], [0, 0, 1]), "eye must be finite"),
        (([0, 0], [0, 0, 1]), r"eye must have shape \(3,\)"),
        (([0, 0, 0], [0, 0, 1], 0.0), r"fov must be in \(0, 179\)"),
        (([0, 0, 0], [0, 0, 1], 60.0, [0, 0, 2]), "parallel to the direction"),
        (([0, 0, 0], [0, 0, 1], 60.0, [0, 0, 0]), "up has zero length"),
    ],
)
def test_bad_poses_say_what_is_wrong(args, message):
    with pytest.raises(vq.CameraError, match=message):
        vq.Pose(*args)
    with pytest.raises(vq.CameraError, match="target coincides with the eye"):
        vq.Pose.looking_at([1, 1, 1], [1, 1, 1])


def test_pose_camera_is_right_handed_and_square():
    cam = pose_camera(vq.Pose([0, 0, 0], [1, 1, 0], fov=50), resolution=16)
    assert np.isclose(np.dot(cam.forward, [1, 1, 0]), np.sqrt(2))
    assert np.allclose(np.cross(cam.right, cam.up), -cam.forward)
    assert cam.fov == 50.0 and cam.resolution == 16


@pytest.mark.parametrize("fov", [20.0, 60.0, 120.0])
def test_frustum_solid_angle_is_the_sum_of_its_pixels(fov):
    # closed form 4 asin(sin^2(fov/2)) against the pixels' solid angles f/(x^2+y^2+f^2)^1.5
    # summed over a 2048^2 image (a midpoint rule: error O(1/R^2))
    cam = pose_camera(vq.Pose([0, 0, 0], [0, 0, 1], fov=fov), resolution=2048)
    assert np.isclose(pixel_solid_angles(cam).sum(), frustum_solid_angle(fov), rtol=1e-6)


# -- free space ----------------------------------------------------------------------------


def _boxes() -> vq.Mesh:
    a = trimesh.creation.box(extents=[2, 2, 2])
    b = trimesh.creation.box(
        extents=[1, 1, 1], transform=trimesh.transformations.translation_matrix([4, 0, 0])
    )
    return vq.load_mesh(trimesh.util.concatenate([a, b]))


def test_free_space_distance_and_winding_against_closed_forms():
    mesh = _boxes()
    pts = np.array(
        [[0, 0, 0], [0.5, 0.2, -0.1], [2.5, 0, 0], [2, 2, 0], [4, 0, 0], [10, 0, 0]], float
    )
    fs = vq.free_space(mesh, pts)
    # the cube [-1, 1]^3 and the cube [3.5, 4.5] x [-0.5, 0.5]^2
    assert np.allclose(fs.distance, [1.0, 0.5, 1.0, np.sqrt(2), 0.5, 5.5])
    assert np.allclose(fs.winding, [1, 1, 0, 0, 1, 0], atol=1e-9)
    assert fs.inside.tolist() == [True, True, False, False, True, False]


def test_free_space_against_trimesh_on_the_town(small_town):
    # independent: trimesh.proximity's closest points, and ray-parity containment of each
    # closed part (trimesh's `contains`) combined with `any`
    tm = trimesh.Trimesh(small_town.vertices, small_town.faces, process=False)
    rng = np.random.default_rng(3)
    half = 0.5 * 40.0
    pts = rng.uniform([-half, -0.5, -half], [half, 12.0, half], size=(300, 3))
    fs = vq.free_space(small_town, pts)
    _, dist, _ = trimesh.proximity.closest_point(tm, pts)
    assert np.allclose(fs.distance, dist, rtol=1e-9, atol=1e-9)
    parts = tm.split(only_watertight=True)
    inside = np.zeros(len(pts), bool)
    for part in parts:
        inside |= part.contains(pts)
    assert (fs.inside == inside).all()
    assert 0 < inside.sum() < len(pts)


def test_a_pose_in_a_building_or_too_near_a_wall_is_an_error(small_town):
    lo = street_centre(0, blocks=1) + 0.5 * STREET  # the block's low x and z
    inside = vq.Pose([lo + 3.0, 2.0, lo + 3.0], [1, 0, 0])
    with pytest.raises(vq.CameraError, match="is inside closed geometry"):
        vq.exact_view(small_town, inside, resolution=16)
    near = vq.Pose([lo - 0.1, 2.0, lo + 3.0], [1, 0, 0])  # 0.1 m before a wall, facing it
    with pytest.raises(
        vq.CameraError,
        match=r"is 0\.1 from the nearest surface .* closer than the clearance 0\.5 by 0\.4",
    ):
        vq.exact_view(small_town, near, resolution=16, clearance=0.5)
    view = vq.exact_view(small_town, near, resolution=16, clearance=0.05)
    assert view.pixel_counts.sum() == 256  # a wall fills the frame
    with pytest.raises(vq.CameraError, match="do not give fov"):
        vq.exact_view(small_town, near, resolution=16, fov=30.0)


# -- the exact pass from a pose --------------------------------------------------------------


def _random_poses(mesh: vq.Mesh, n: int, seed: int) -> list:
    """``n`` poses with eyes uniform over the small town's streets and low air, in free
    space with the default clearance, and directions uniform on the sphere."""
    rng = np.random.default_rng(seed)
    half = 20.0
    out = []
    while len(out) < n:
        eyes = rng.uniform([-half, 0.3, -half], [half, 10.0, half], size=(4 * n, 3))
        fs = vq.free_space(mesh, eyes)
        ok = ~fs.inside & (fs.distance >= 0.005 * mesh.radius)
        d = rng.standard_normal((4 * n, 3))
        for e, v in zip(eyes[ok], d[ok], strict=True):
            if abs(v[1]) < 0.99 * np.linalg.norm(v):  # away from the up hint's poles
                out.append(vq.Pose(e, v, fov=float(rng.uniform(40, 90))))
    return out[:n]


def _reference_rays(pose: vq.Pose, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre rays of the README's camera convention, written out here: focal
    length (R/2)/tan(fov/2), right = w x (0, 1, 0), up = right x w, row 0 at the top."""
    w = pose.direction
    r = np.cross(w, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, w)
    f = 0.5 * side / np.tan(np.radians(pose.fov) / 2)
    c = np.arange(side) + 0.5 - side / 2
    d = c[None, :, None] * r - c[:, None, None] * u + f * w
    d = d.reshape(-1, 3)
    return np.broadcast_to(pose.eye, d.shape), d / np.linalg.norm(d, axis=1, keepdims=True)


def _edge_distance(tri: np.ndarray, org: np.ndarray, d: np.ndarray) -> float:
    """Least distance, over the triangle's three edges, between the ray and the edge,
    divided by the distance from the eye (a ray that grazes an edge gives ~0)."""
    best = np.inf
    for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
        s = np.linspace(0.0, 1.0, 2001)[:, None]
        p = a + s * (b - a) - org
        t = np.maximum(p @ d, 0.0)
        gap = np.linalg.norm(p - t[:, None] * d, axis=1) / np.maximum(
            np.linalg.norm(p, axis=1), 1e-12
        )
        best = min(best, float(gap.min()))
    return best


def test_item_buffer_from_interior_poses_matches_trimesh_numpy_rays(small_town):
    # independent computation: trimesh's pure-numpy ray/triangle intersector (not Embree)
    tm = trimesh.Trimesh(small_town.vertices, small_town.faces, process=False)
    ref = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    side = 32
    poses = _random_poses(small_town, 200, seed=0)
    differ, total, off_edge = 0, 0, []
    for pose in poses:
        ours = vq.exact_view(small_town, pose, resolution=side).item_buffer.reshape(-1)
        org, d = _reference_rays(pose, side)
        theirs = ref.intersects_first(org, d)
        bad = np.flatnonzero(ours != theirs)
        differ += len(bad)
        total += len(ours)
        for k in bad:
            faces = [f for f in (ours[k], theirs[k]) if f >= 0]
            gap = min(_edge_distance(tm.triangles[f], org[k], d[k]) for f in faces)
            if gap > 1e-4:
                off_edge.append((pose.eye.tolist(), k, ours[k], theirs[k], gap))
    assert differ <= 0.005 * total, differ / total
    assert not off_edge, off_edge[:5]


def test_background_of_a_pose_is_its_frustum_less_the_faces(small_town):
    # looking up from the street: the sky takes most of the frame; a_0 + sum(a_i) must be
    # the frustum's solid angle (closed form), not 4 pi
    pose = vq.Pose([street_centre(0, 1), 1.7, 0.0], [0.2, 1.0, 0.1], fov=60)
    for res in (64, "auto"):
        v = vq.exact_view(small_town, pose, resolution=res)
        assert np.isclose(v.background + v.solid_angles.sum(), frustum_solid_angle(60.0))
        assert 0.2 * frustum_solid_angle(60.0) < v.background < frustum_solid_angle(60.0)


def test_walkthrough_is_a_loop_at_eye_height():
    w = walkthrough(80)
    assert w.shape == (80, 6) and np.allclose(np.linalg.norm(w[:, 3:], axis=1), 1)
    assert np.allclose(w[:, 1], 1.7)
    assert np.allclose(w, walkthrough(80))  # seeded


def test_town_is_closed_parts_without_degenerate_faces():
    from vpq_jax._exact._view import renderer

    mesh = vq.load_mesh(vq.demo_mesh("town"))
    assert 3000 < mesh.num_faces < 10000 and not mesh.degenerate.any()
    # every part is a closed surface with outward normals (+1 per face), so "inside
    # closed geometry" is defined everywhere in the town
    assert (renderer(mesh).geometry().sealed == 1).all()
    again = vq.demo_mesh("town")
    assert np.array_equal(again.vertices, mesh.vertices)  # deterministic
    # the recorded walkthrough starts in free space, and its jitter takes some frames
    # within the default clearance of a surface or into a parked car (for smoothing)
    w = walkthrough(80)
    fs = vq.free_space(mesh, w[:, :3])
    bad = fs.inside | (fs.distance < 0.005 * mesh.radius)
    assert not bad[0] and 0 < bad.sum() < 40


def test_cli_measures_a_pose_and_rejects_a_bad_one(capsys):
    import json

    from vpq_jax._cli import main

    x = street_centre(1)  # the street between the first and second columns of blocks
    argv = ["measure", "demo:town", "--eye", f"{x},1.7,0", "--direction", "0,0,2", "--json"]
    assert main([*argv, "--resolution", "64"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["direction"] == [0.0, 0.0, 1.0] and rec["fov"] == 60.0
    # the view down a street sees buildings, ground and sky: entropy with the sky term is
    # above the one without only if a_0 > 0 (ln of the total's share)
    assert rec["visible_faces"] > 10 and rec["entropy_background"] > 0
    assert main(["measure", "demo:town", "--eye", f"{x},1.7,0", "--direction", "0,0,0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "direction has zero length" in err[0], err
    inside = street_centre(1) + 0.5 * STREET + 5.0  # in the central block's first building
    assert (
        main(["measure", "demo:town", "--eye", f"{inside},2,{inside}", "--direction", "1,0,0"]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is inside closed geometry" in err[0], err
    assert main(["measure", "demo:town", "--eye", "0,2,0", "--clearance", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "give --direction too" in err[0], err


def _room() -> vq.Mesh:
    """A cube of side 2 without its floor (the two faces at y = -1): an open room, whose
    inside is free space. (A closed box is a solid, whatever its normals: an eye inside any
    closed surface is an error, `_clearance`.)"""
    box = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
    walls = box.faces[~np.isclose(box.triangles_center[:, 1], -1.0)]
    return vq.load_mesh(trimesh.Trimesh(box.vertices, walls, process=False))


def test_converged_view_inside_a_room_fills_its_frame_exactly():
    room = _room()
    closed = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
    closed.invert()  # normals inwards: still a closed surface about the eye
    with pytest.raises(vq.CameraError, match="inside closed geometry"):
        vq.exact_view(vq.load_mesh(closed), vq.Pose([0, 0, 0], [0, 0, 1]))
    # facing a wall from the centre with fov 60 (< 90, the wall's angular size): the frame
    # lies on that wall, whose diagonal halves it, so p = (1/2, 1/2): H = ln 2, and with
    # q_i = 1/10, KL = ln 5; the frame is covered, so a_0 = 0 and the two faces share the
    # frustum's closed-form solid angle
    view = vq.exact_view(room, vq.Pose([0, 0, 0], [0, 0, 1], fov=60.0))
    m = vq.view_measures(room, view)
    assert view.converged and m["visible_faces"] == 2
    assert np.isclose(view.solid_angles.sum(), frustum_solid_angle(60.0), rtol=1e-9)
    assert view.background == 0.0
    assert np.isclose(m["entropy"], np.log(2), atol=1e-6)
    assert np.isclose(m["kl"], np.log(5), atol=1e-6)
    # an oblique frame across three walls (its lowest rays, 8.6 degrees down, meet a wall
    # before the floor's opening): faces clipped to the frustum, none occluded,
    # so the converged sum is the frustum's to rounding; the 4096^2 item buffer agrees
    # (its pixel sums converge as 1/R^2)
    pose = vq.Pose([0.2, -0.1, 0.3], [1.0, 0.6, 0.4], fov=75.0)
    view = vq.exact_view(room, pose)
    assert np.isclose(view.solid_angles.sum(), frustum_solid_angle(75.0), rtol=1e-9)
    assert view.step is not None and np.abs(view.step).max() < 1e-12
    fine = vq.exact_view(room, pose, resolution=4096)
    assert np.allclose(view.solid_angles, fine.solid_angles, atol=2e-6)
