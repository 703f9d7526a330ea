"""Searches and paths of free-space cameras (issue 18): `best_view` in a region,
`smooth_path` of poses, `camera_path` between keyframes, and what they rest on (the
distance field, segment checks, repairs) and the errors that name each broken rule."""

import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._exact._view import segments_blocked
from vpq_jax._geometry._town import town, walkthrough
from vpq_jax._path._free_path import bending, repair
from vpq_jax._soft._distance_field import DistanceField
from vpq_jax._soft._free import FreeModel

REGION = (np.array([-20.0, 0.3, -20.0]), np.array([20.0, 10.0, 20.0]))  # the small town's


@pytest.fixture(scope="module")
def small_town() -> vq.Mesh:
    return vq.load_mesh(town(blocks=1))


@pytest.fixture(scope="module")
def region_model(small_town) -> FreeModel:
    return FreeModel.build(small_town, region=REGION, probes=1024)


def _cube(centre=(0.0, 0.0, 0.0), side=2.0) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(side,) * 3, transform=trimesh.transformations.
                                translation_matrix(centre))  # fmt: skip


def _wall_scene() -> vq.Mesh:
    # a floor and a wall across the whole of it: free space left and right of the wall
    floor = trimesh.creation.box(extents=(20, 1, 10), transform=trimesh.transformations.
                                 translation_matrix((0, -0.5, 0)))  # fmt: skip
    wall = trimesh.creation.box(extents=(1, 30, 30))
    return vq.load_mesh(trimesh.util.concatenate([floor, wall]), name="wall")


def test_distance_field_of_a_cube_matches_the_closed_form():
    # the exact signed distance of an axis-aligned cube of half side 1: outside, the norm
    # of the excess over the box; inside, minus the distance to the nearest face. The
    # trilinear field is within its stated margin of it (the distance is 1-Lipschitz)
    mesh = vq.load_mesh(_cube())
    field = DistanceField.build(mesh, (-3, -3, -3), (3, 3, 3), cells=20_000, dtype=jnp.float64)
    pts = np.random.default_rng(0).uniform(-2.9, 2.9, (300, 3))
    excess = np.maximum(np.abs(pts) - 1.0, 0.0)
    inside = np.all(np.abs(pts) < 1.0, axis=1)
    exact = np.where(inside, -(1.0 - np.abs(pts).max(axis=1)), np.linalg.norm(excess, axis=1))
    got = np.array([float(field(jnp.asarray(mesh.local(p)))) for p in pts]) * mesh.radius
    assert np.abs(got - exact).max() <= field.margin * mesh.radius
    assert np.abs(got - exact).max() < 0.2  # and the margin itself is small


def test_segments_through_a_cube_are_blocked():
    # closed form: a segment crosses the cube [-1, 1]^3 iff it passes through it
    mesh = vq.load_mesh(_cube())
    a = np.array([[-3, 0, 0], [-3, 1.5, 0], [-3, 0.9, 0.9], [2, 2, 2], [-3, 0, 0]], float)
    b = np.array([[3, 0, 0], [3, 1.5, 0], [3, 0.9, 0.9], [3, 3, 3], [-1.5, 0, 0]], float)
    assert segments_blocked(mesh, a, b).tolist() == [True, False, True, False, False]


def test_free_space_splits_at_a_wall_and_routes_around_an_obstacle():
    mesh = _wall_scene()
    field = DistanceField.build(mesh, (-9, 0.3, -4.5), (9, 5, 4.5))
    labels = field.components(0.02)
    assert len(np.unique(labels[labels > 0])) == 2  # left and right of the wall
    with pytest.raises(vq.CameraError, match="does not connect"):
        field.route(mesh.local(np.array([-5.0, 2, 0])), mesh.local(np.array([5.0, 2, 0])), 0.02)
    # without the top of the region cut by the wall's height, the route goes over it
    over = DistanceField.build(mesh, (-9, 0.3, -4.5), (9, 40, 4.5))
    path = over.route(mesh.local(np.array([-5.0, 2, 0])), mesh.local(np.array([5.0, 2, 0])), 0.02)
    world = path * mesh.radius + mesh.center
    assert world[:, 1].max() > 15.0  # the wall is 15 m high: the route climbs over it


def test_errors_name_the_broken_rule(small_town):
    # (1) a pose inside geometry, (2) a direction of zero length, (3) a region with no free
    # space, (4) two keyframes that free space does not connect; and a measure that is not
    # defined for poses
    with pytest.raises(vq.CameraError, match="inside"):
        vq.exact_view(small_town, vq.Pose([-10.0, 3.0, -10.0], [1, 0, 0]))  # in a building
    with pytest.raises(vq.CameraError, match="zero length"):
        vq.Pose([16.0, 1.7, 0.0], [0, 0, 0])
    with pytest.raises(vq.CameraError, match="no free space"):
        vq.best_view(small_town, "kl", region=([-11.5, 1, -11.5], [-8.5, 3.5, -8.5]))
    with pytest.raises(vq.VPQError, match="not defined for cameras in a region"):
        vq.best_view(small_town, "heuristic", region=REGION)
    wall = _wall_scene()
    keys = [vq.Pose([-5.0, 2.0, 0.0], [1, 0, 0]), vq.Pose([5.0, 2.0, 0.0], [1, 0, 0])]
    with pytest.raises(vq.CameraError, match="does not connect the keyframes"):
        vq.camera_path(wall, region=([-9, 0.3, -4.5], [9, 5, 4.5]), keyframes=keys, frames=10)


def test_repair_moves_only_the_frames_that_break_a_rule(small_town):
    # the moved frames are exactly those that free_space finds inside a solid or too
    # close, and every moved frame is then valid, within a few clearances of where it was
    # unless it was deep inside
    c = 0.005 * small_town.radius
    eyes = walkthrough(40, seed=3, blocks=1)[:, :3]
    eyes[5] = [-10.0, 1.7, -10.0]  # inside a building of the block
    fs = vq.free_space(small_town, eyes)
    bad = fs.inside | (fs.distance < c)
    fixed, moved = repair(small_town, eyes, c)
    assert moved.tolist() == bad.tolist() and bad.sum() >= 1
    after = vq.free_space(small_town, fixed)
    assert not after.inside.any() and after.distance.min() >= c
    assert np.array_equal(fixed[~moved], eyes[~moved])


def test_best_view_in_a_region_beats_random_valid_poses(small_town, region_model):
    # the check at test size: the search's exact KL is at least as good as the
    # best of 150 random valid exact poses in the region (fov 60, directions uniform), and
    # its eye keeps the clearance (checked here independently with free_space)
    c = 0.005 * small_town.radius
    r = vq.best_view(small_town, "kl", region=REGION, clearance=c, model=region_model, starts=4)
    rng = np.random.default_rng(2)
    eyes = rng.uniform(REGION[0], REGION[1], size=(600, 3))
    fs = vq.free_space(small_town, eyes)
    eyes = eyes[~fs.inside & (fs.distance >= c)][:150]
    vals = [vq.view_measures(small_town, vq.exact_view(small_town, vq.Pose(e, d)))
            for e, d in zip(eyes, rng.standard_normal((len(eyes), 3)), strict=True)]  # fmt: skip
    best = min(v["kl"] for v in vals if v["visible_faces"] > 0)
    assert r.exact_value <= best + r.exact_error
    gap = vq.free_space(small_town, r.pose.eye[None])
    assert not gap.inside[0] and gap.distance[0] >= c
    assert np.all((r.pose.eye >= REGION[0]) & (r.pose.eye <= REGION[1]))
    assert r.to_dict()["pose"]["fov"] == 60.0


NOISY = walkthrough(40, seed=1, blocks=1)  # jitter 0.3 street widths and 20 degrees


@pytest.fixture(scope="module")
def smoothed(small_town, region_model) -> vq.FreePath:
    # 60 steps with every term, after the shape's: the suite's time
    c = 0.005 * small_town.radius
    return vq.smooth_path(small_town, NOISY, closed=True, clearance=c, model=region_model,
                          max_steps=60)  # fmt: skip


def test_smooth_path_of_a_noisy_walkthrough(small_town, smoothed):
    # the smoothed path's bending energy of eyes and of directions is at least 10x lower,
    # every frame keeps the clearance and no segment passes through geometry (checked here
    # independently), the repaired frames are counted, and the mean exact entropy does not
    # fall by more than 2 %
    c = 0.005 * small_town.radius
    r, noisy = smoothed, NOISY
    assert isinstance(r, vq.FreePath) and r.eyes.shape == (40, 3)
    assert bending(r.eyes, True) * 10 <= bending(noisy[:, :3], True)
    assert bending(r.directions, True) * 10 <= bending(noisy[:, 3:], True)
    fs = vq.free_space(small_town, r.eyes)
    assert not fs.inside.any() and fs.distance.min() >= c
    assert not segments_blocked(small_town, r.eyes, np.roll(r.eyes, -1, axis=0)).any()
    bad = vq.free_space(small_town, noisy[:, :3])
    assert r.repaired.sum() == np.count_nonzero(bad.inside | (bad.distance < c))
    valid = ~(bad.inside | (bad.distance < c))
    noisy_entropy = np.mean([
        vq.view_measures(small_town, vq.exact_view(small_town, vq.Pose(row[:3], row[3:])))[
            "entropy"]
        for row in noisy[valid]
    ])  # fmt: skip
    assert r.exact["entropy"].mean() >= 0.98 * noisy_entropy
    assert r.to_dict()["repaired"] == int(r.repaired.sum())


def test_camera_path_between_keyframes_in_a_region(small_town, region_model):
    # two keyframes on opposite streets of the block: the path holds them exactly, keeps
    # the clearance at every frame and passes through no geometry
    c = 0.005 * small_town.radius
    keys = [vq.Pose([-16.0, 1.7, -16.0], [1, 0, 0]), vq.Pose([16.0, 1.7, 16.0], [-1, 0, 0])]
    r = vq.camera_path(small_town, region=REGION, keyframes=keys, frames=24, clearance=c,
                       exact=False, model=region_model, max_steps=40)  # fmt: skip
    hit = [int(np.flatnonzero(np.all(np.isclose(r.eyes, k.eye), axis=1))[0]) for k in keys]
    assert hit[0] == 0 and hit[1] == 23 and r.fixed[[0, 23]].all()
    assert np.allclose(r.directions[0], keys[0].direction)
    fs = vq.free_space(small_town, r.eyes)
    assert not fs.inside.any() and fs.distance.min() >= c
    assert not segments_blocked(small_town, r.eyes[:-1], r.eyes[1:]).any()


def test_select_views_in_a_region(small_town, region_model):
    # three interior poses by the mixture KL: each is valid, the exact mixture curve is the
    # mixture KL of their exact views (recomputed here), and three frames together are
    # closer to the area distribution than the first alone
    c = 0.005 * small_town.radius
    sel = vq.select_views(small_town, 3, region=REGION, clearance=c, model=region_model)
    assert len(sel.poses) == 3 and sel.to_dict()["poses"][0]["fov"] == 60.0
    eyes = np.stack([p.eye for p in sel.poses])
    fs = vq.free_space(small_town, eyes)
    assert not fs.inside.any() and fs.distance.min() >= c
    sa = np.stack([vq.exact_view(small_town, p).solid_angles for p in sel.poses])
    again = [float(vq.mixture_kl(sa[: k + 1], small_town.area_fractions)) for k in range(3)]
    np.testing.assert_allclose(sel.exact_kl_curve, again, rtol=1e-9)
    assert sel.exact_kl_curve[-1] < sel.exact_kl_curve[0]


def test_verify_reports_poses(small_town, region_model):
    # verify over 40 random valid poses of the region: the free-space model ranks them as
    # the exact pass does (rho well above chance for KL and the entropy with background),
    # and the report keeps the poses and reads back from its JSON
    rep = vq.verify(small_town, region=REGION, views=40, model=region_model)
    assert rep.kind == "poses" and rep.eyes.shape == (40, 3) and rep.views == 40
    assert set(rep.stats) == {"entropy", "entropy_background", "kl"}
    assert rep.stats["kl"]["rho"] > 0.8 and rep.stats["entropy_background"]["rho"] > 0.8
    back = vq.VerifyReport.from_dict(rep.to_dict())
    np.testing.assert_allclose(back.eyes, rep.eyes)
    with pytest.raises(ValueError, match="object-centred"):
        rep.plot("never.png")


def test_cli_region_errors_are_one_line(capsys):
    from vpq_jax._cli._main import main

    assert main(["best-view", "demo:mug", "--region", "1,2,3", "--quiet"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--region must be six finite numbers" in err[0]
    assert main(["best-view", "demo:mug", "--clearance", "0.1", "--quiet"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "give --region" in err[0]


def _corridor() -> trimesh.Trimesh:
    # a floor and two walls (shorter than the floor, so that no corner is shared: a corner
    # shared makes both surfaces non-manifold, and then neither encloses anything)
    place = trimesh.transformations.translation_matrix
    parts = [trimesh.creation.box(extents=(30, 1, 10), transform=place((0, -0.5, 0)))]
    parts += [trimesh.creation.box(extents=(28, 4, 1), transform=place((0, 2, z)))
              for z in (-4.5, 4.5)]  # fmt: skip
    return trimesh.util.concatenate(parts)


def test_cli_smooths_rows_of_poses(small_town, smoothed, tmp_path, monkeypatch):
    # `vpq smooth SCENE PATH` with rows of x y z dx dy dz: the rows read are the file's,
    # and the files and the record are the smoothed path's (the smoothing itself is the
    # test above: its result stands in for a second run of it here)
    import json

    from vpq_jax._cli._main import main

    scene = tmp_path / "town.obj"
    town(blocks=1).export(scene)
    src = tmp_path / "walk.txt"
    np.savetxt(src, NOISY)
    got = {}

    def smooth(mesh, rows, **kwargs):
        got.update(kwargs, rows=np.asarray(rows))
        return smoothed

    monkeypatch.setattr(vq, "smooth_path", smooth)
    out = tmp_path / "out"
    argv = ["smooth", str(scene), str(src), "--closed", "--clearance", "0.2", "--resolution",
            "64", "--video", "gif", "--video-size", "32", "--quiet", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    np.testing.assert_allclose(got["rows"], NOISY, rtol=1e-15)
    assert got["closed"] and got["clearance"] == 0.2 and got["measure"] is None
    names = sorted(p.name for p in out.iterdir())
    assert names == ["path.gif", "path.json", "path.png", "quality.png"]
    rec = json.loads((out / "path.json").read_text())
    np.testing.assert_allclose(rec["eyes"], smoothed.eyes)
    np.testing.assert_allclose(rec["directions"], smoothed.directions)
    assert rec["repaired"] == int(smoothed.repaired.sum()) and rec["blocked_segments"] == 0


def test_repair_keeps_a_frame_on_its_neighbours_side():
    # a frame in the middle of a corridor's wall is as near the outside as the inside: the
    # repair puts it on the corridor's side, where its neighbours see it
    mesh = vq.load_mesh(_corridor())
    c = 0.005 * mesh.radius
    x = np.linspace(-6, 6, 5)
    eyes = np.column_stack([x, np.full(5, 1.7), np.zeros(5)])
    eyes[2, 2] = 4.5  # the wall's middle plane (the wall spans z 4 .. 5)
    fixed, moved = repair(mesh, eyes, c)
    assert moved.tolist() == [False, False, True, False, False]
    assert fixed[2, 2] < 4.0
    assert not segments_blocked(mesh, fixed[:-1], fixed[1:]).any()


def test_cli_best_view_passes_the_region(monkeypatch, capsys):
    # what `vpq best-view --region` asks of best_view (the search itself is tested above):
    # the region, clearance and fov, and no object-centred distance (the CLI's default 3
    # was once passed and refused)
    from vpq_jax._cli._main import main

    seen = {}

    def fake(mesh, measure, **kwargs):
        seen.update(kwargs, measure=measure)
        raise vq.VPQError("stop here")

    monkeypatch.setattr(vq, "best_view", fake)
    argv = ["best-view", "demo:mug", "--measure", "entropy_background",
            "--region=-1,0,-1,1,2,1", "--clearance", "0.01", "--fov", "50", "--quiet"]  # fmt: skip
    assert main(argv) != 0
    assert "stop here" in capsys.readouterr().err
    assert seen["region"] == ([-1.0, 0.0, -1.0], [1.0, 2.0, 1.0])
    assert seen["clearance"] == 0.01 and seen["fov"] == 50.0 and seen["distance"] is None
    assert seen["measure"] == "entropy_background"
