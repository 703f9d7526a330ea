"""Camera paths: tours, the objective's terms, up vectors, camera_path and smooth_path.

Reference values: closed forms for the tour and the terms (a great circle's bending energy
is 1, its speed variation 0); the sphere's symmetry for the optimised loop (every view of
a sphere is alike, so with the smoothness weighted up the best loop is a great circle:
planar, through the centre, at even speed); the exact pass for the path's quality.
"""

import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._path import _terms as pt
from vpq_jax._path._orient import up_vectors
from vpq_jax._path._tour import angles, frame_counts, great_circle_path, tour_order, unit


def _circle(n, phase=0.0, tilt=0.0):
    a = phase + 2 * np.pi * np.arange(n) / n
    d = np.stack([np.cos(a), np.sin(a), np.zeros(n)], 1)
    c, s = np.cos(tilt), np.sin(tilt)
    return d @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T


def test_tour_order_recovers_the_circle():
    # 8 directions on a great circle, shuffled: the shortest closed tour goes round the
    # circle, length exactly 2 pi
    rng = np.random.default_rng(1)
    d = _circle(8, tilt=0.4)
    perm = np.r_[0, rng.permutation(np.arange(1, 8))]
    order = tour_order(d[perm], closed=True)
    loop = d[perm][order]
    steps = [angles(loop[i][None], loop[(i + 1) % 8][None])[0, 0] for i in range(8)]
    np.testing.assert_allclose(np.sum(steps), 2 * np.pi, atol=1e-9)
    assert order[0] == 0 and sorted(order) == list(range(8))


def test_great_circle_path_is_even_and_hits_every_view():
    d = _circle(4, tilt=0.3)
    dirs, dist, keys = great_circle_path(d, 40, closed=True)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1, atol=1e-12)
    step = angles(dirs, np.roll(dirs, -1, 0)).diagonal()
    np.testing.assert_allclose(step, 2 * np.pi / 40, atol=1e-9)  # even, round the circle
    np.testing.assert_allclose(dirs[keys], d, atol=1e-12)
    np.testing.assert_array_equal(keys, [0, 10, 20, 30])
    np.testing.assert_allclose(dist, 1.0)
    # open: ends exactly on the last view
    dirs, _, keys = great_circle_path(d, 31, closed=False)
    np.testing.assert_allclose(dirs[-1], d[-1], atol=1e-12)
    assert keys[-1] == 30 and len(dirs) == 31


def test_frame_counts_sum_and_proportion():
    c = frame_counts(np.array([1.0, 2.0, 1.0]), 40)
    assert c.sum() == 40 and list(c) == [10, 20, 10]
    assert frame_counts(np.array([0.0, 5.0]), 3).min() >= 1


def test_terms_closed_forms():
    for n in (60, 200):
        u = _circle(n, tilt=0.7)
        # discrete second difference of a circle: 2 (1 - cos(2 pi / n)) towards the centre
        expected = n**4 * (2 * (1 - np.cos(2 * np.pi / n))) ** 2 / (2 * np.pi) ** 4
        np.testing.assert_allclose(float(pt.smoothness(u, True)), expected, rtol=1e-5)
        assert abs(expected - 1.0) < 0.01 * (60 / n) ** 2  # -> 1 (the continuum value)
        assert float(pt.speed_variation(u, True)) < 1e-10
    # a small circle of radius r has bending energy r^2
    r = 0.3
    small = r * _circle(400) + np.array([0, 0, np.sqrt(1 - r * r)])
    np.testing.assert_allclose(float(pt.smoothness(small, True)), r * r, rtol=1e-3)
    # a great circle never comes back; going there and back does
    u = _circle(60)
    assert float(pt.returns(u, True, gap=6, reach=0.35)) == 0.0
    back = np.concatenate([u[:30], u[:30][::-1]])
    assert float(pt.returns(back, True, gap=6, reach=0.35)) > 1.0


def test_up_vectors_are_continuous_around_a_polar_loop():
    # a loop over both poles: naive "up = +y" flips twice; the transported up never does
    a = 2 * np.pi * np.arange(90) / 90
    eyes = 3 * np.stack([np.zeros(90), np.sin(a), np.cos(a)], 1)
    up = up_vectors(eyes, np.zeros((90, 3)), closed=True)
    fwd = unit(-eyes)
    np.testing.assert_allclose(np.einsum("ij,ij->i", up, fwd), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(up, axis=1), 1, atol=1e-12)
    turn = np.einsum("ij,ij->i", up, np.roll(up, -1, 0))  # includes last -> first
    assert turn.min() > np.cos(np.radians(10))


@pytest.fixture(scope="module")
def sphere():
    return vq.load_mesh(trimesh.creation.icosphere(subdivisions=3), name="sphere")


def _loop_shape(mesh, eyes):
    u = (eyes - mesh.center) / (3 * mesh.radius)
    sv = np.linalg.svd(u - u.mean(0), compute_uv=False)
    step = np.linalg.norm(np.roll(u, -1, 0) - u, axis=1)
    return sv, np.linalg.norm(u.mean(0)), step.std() / step.mean()


def test_sphere_loop_becomes_an_even_great_circle(sphere):
    rng = np.random.default_rng(0)
    a = np.sort(rng.uniform(0, 2 * np.pi, 5))
    d = unit(np.stack([np.cos(a), np.sin(a), 0.5 * rng.standard_normal(5)], 1))
    eyes = sphere.center + 3 * sphere.radius * d
    path = vq.camera_path(sphere, views=eyes, frames=48, exact=False, weights={"smooth": 1.0})
    sv0, _, _ = _loop_shape(sphere, path.initial_eyes)
    sv, off, cv = _loop_shape(sphere, path.eyes)
    assert path.status == "successful"
    assert sv0[2] > 0.5  # the start is far from planar ...
    assert sv[2] < 0.05 * sv[0]  # ... the end is planar
    assert off < 0.01  # through the centre: a great circle, not a small one
    assert cv < 0.01  # at even speed
    np.testing.assert_allclose(path.terms["smooth"], 1.0, atol=0.02)  # bending of a great circle
    d = np.linalg.norm(path.eyes - sphere.center, axis=1) / sphere.radius
    np.testing.assert_allclose(d, 3.0, rtol=1e-5)  # on the viewpoint sphere


@pytest.fixture(scope="module")
def boxes():
    return _boxes()


def test_keyframes_are_honoured_and_frames_stay_in_the_shell(boxes):
    c, r = boxes.center, boxes.radius
    kf = c + r * np.array([[2.0, 0.0, 0.0], [0.0, 1.6, 0.0], [0.0, 0.0, -1.8]])
    # the default max_steps, a static argument: the box paths share compiled optimisers
    path = vq.camera_path(boxes, keyframes=kf, frames=40, distance=(1.5, 2.2), exact=False)
    np.testing.assert_array_equal(path.eyes[path.key_frames], kf)  # exactly, in order
    assert list(path.key_frames) == sorted(path.key_frames)
    assert path.fixed.sum() == 3
    d = np.linalg.norm(path.eyes - c, axis=1) / r
    assert d.min() >= 1.5 - 1e-5 and d.max() <= 2.2 + 1e-5  # never inside the sphere
    moved = np.linalg.norm(path.eyes - path.initial_eyes, axis=1)
    assert moved[~path.fixed].max() > 1e-3 * r  # the other frames were optimised


def test_path_improves_what_it_optimises(boxes):
    # the soft objective went down, and the exact pass (an independent computation) agrees
    # that the frames got better and see no less of the scene. (Here the tour through 4
    # views is already as smooth as a great circle, and the path rightly trades some of
    # that for quality and coverage: bench/path.py measures the smoothing on real meshes.
    # Views given as eyes: the CLI test covers the selection of views.)
    views = boxes.center + 3 * boxes.radius * unit(
        np.array([[1, 0, 0.2], [0, 1, -0.3], [-1, 0, 0.4], [0, -1, 0.0]])
    )
    path = vq.camera_path(
        boxes, views=views, frames=40, exact_initial=True, resolution=128, errors=False
    )
    w = path.weights

    def total(t):
        return sum(getattr(w, k) * t[k] for k in pt.TERMS if k != "anchor")

    assert total(path.terms) < total(path.initial_terms)
    step = np.linalg.norm(np.roll(path.eyes, -1, 0) - path.eyes, axis=1)
    assert step.max() <= 3 * np.median(step)
    assert path.exact["kl"].mean() < path.initial_exact["kl"].mean()
    assert path.coverage[-1] >= path.initial_exact["coverage"][-1] - 0.01
    assert np.all(np.diff(path.coverage) >= 0) and 0 < path.coverage[-1] <= 1
    assert path.up.shape == (40, 3) and np.all(np.isfinite(path.soft))


def test_smooth_path_removes_noise(boxes):
    c, r = boxes.center, boxes.radius
    rng = np.random.default_rng(3)
    clean = c + 3 * r * _circle(40, tilt=0.5)
    noisy = clean + 0.05 * 3 * r * rng.standard_normal(clean.shape)  # 5 % of the radius
    path = vq.smooth_path(
        boxes, noisy, closed=True, exact_initial=True, resolution=128, errors=False
    )
    r0 = pt.mean_squared_second_difference(noisy, True)
    r1 = pt.mean_squared_second_difference(path.eyes, True)
    assert r0 / r1 > 10
    assert path.exact["kl"].mean() <= 1.02 * path.initial_exact["kl"].mean()


def test_exact_frames_are_converged_with_error_bars(boxes):
    """By default each frame's exact values are converged, with their error estimates,
    the same as `exact_view` and `view_measures` give at that frame's eye and up vector;
    coverage counts a face seen once any part of it is visible in a frame."""
    from vpq_jax._path._exact import exact_frames

    views = boxes.center + 3 * boxes.radius * unit(
        np.array([[1, 0, 0.2], [0, 1, -0.3], [-1, 0, 0.4], [0, -1, 0.0]])
    )
    path = vq.camera_path(boxes, views=views, frames=40)
    for k in ("kl", "entropy", "entropy_background"):
        err = path.exact[f"{k}_error"]
        assert err.shape == (40,) and np.all(np.isfinite(err)) and np.all(err > 0), k
    view = vq.exact_view(boxes, path.eyes[3], up=path.up[3])
    assert view.converged
    m = vq.view_measures(boxes, view)
    for k in ("kl", "kl_error", "entropy", "heuristic"):
        assert path.exact[k][3] == pytest.approx(m[k], rel=1e-6), k
    area = np.where(boxes.degenerate, 0.0, boxes.face_areas)
    seen = np.zeros(boxes.num_faces, bool)
    for i in range(2):
        seen |= vq.exact_view(boxes, path.eyes[i], up=path.up[i]).solid_angles > 0
    assert path.coverage[1] == pytest.approx(area[seen].sum() / area.sum())
    # a given resolution, without errors: the item buffer's values alone
    pinned = exact_frames(boxes, path.eyes[:2], path.up[:2], resolution=64, errors=False)
    assert not any(k.endswith("_error") for k in pinned)
    view = vq.exact_view(boxes, path.eyes[1], resolution=64, up=path.up[1])
    assert pinned["kl"][1] == pytest.approx(vq.view_measures(boxes, view, errors=False)["kl"])


def _boxes(scale=1.0, shift=(0.0, 0.0, 0.0)):
    a = trimesh.creation.box((1.0, 1.0, 1.0))
    b = trimesh.creation.box((0.6, 0.6, 1.6))
    b.apply_translation((1.3, 0.2, 0.3))
    m = trimesh.util.concatenate([a, b])
    m.apply_scale(scale)
    m.apply_translation(shift)
    return vq.load_mesh(m)


def test_path_is_invariant_to_translation_and_scale():
    # the same scene 7x larger and moved: the same path, in bounding radii from the centre
    # (converged runs: on a flat landscape such as the sphere's, float32 rounding of the
    # world coordinates could steer an unfinished run elsewhere)
    a_, b_ = _boxes(), _boxes(7.0, (5.0, -2.0, 3.0))
    d = unit(
        np.stack(
            [
                np.cos(2 * np.pi * np.arange(3) / 3),
                np.sin(2 * np.pi * np.arange(3) / 3),
                np.full(3, 0.3),
            ],
            1,
        )
    )
    kw = dict(frames=40, exact=False, max_steps=300)  # shapes shared with the tests above
    pa = vq.camera_path(a_, keyframes=a_.center + 3 * a_.radius * d, **kw)
    pb = vq.camera_path(b_, keyframes=b_.center + 3 * b_.radius * d, **kw)
    assert pa.status == pb.status == "successful"
    # the objective's terms agree to the solver's tolerance (PATH_RTOL = 1e-4; "anchor",
    # the distance from the start path, has no weight in camera_path)...
    for name, value in pa.terms.items():
        if name != "anchor":
            assert pb.terms[name] == pytest.approx(value, rel=1e-3, abs=1e-6), name
    # ...and the paths to what that leaves free: the soft model itself is invariant to
    # ~1e-6 (tests/test_invariance.py), but along the objective's flat directions BFGS
    # stops where float32 rounding leads it (measured on an AMD EPYC: 3.0e-3 under
    # float64 paths, 1.8e-4 under float32; 2e-3 held on the machine before)
    ua = (pa.eyes - a_.center) / a_.radius
    ub = (pb.eyes - b_.center) / b_.radius
    np.testing.assert_allclose(ua, ub, atol=5e-3)


def test_bad_arguments(sphere):
    c, r = sphere.center, sphere.radius
    with pytest.raises(vq.VPQError, match="frames must be an integer >= 3"):
        vq.camera_path(sphere, frames=2)
    inside = c + r * np.array([[0.5, 0, 0], [3, 0, 0]])
    with pytest.raises(vq.CameraError, match=r"keyframes\[0\].*inside the bounding sphere"):
        vq.camera_path(sphere, keyframes=inside)
    kf = c + 3 * r * _circle(3)
    with pytest.raises(vq.VPQError, match="must exceed the number of keyframes"):
        vq.camera_path(sphere, keyframes=kf, frames=3)
    with pytest.raises(vq.VPQError, match="not both"):
        vq.camera_path(sphere, views=kf, keyframes=kf)
    with pytest.raises(vq.VPQError, match="unknown path measure"):
        vq.camera_path(sphere, measure="heuristic")
    with pytest.raises(vq.VPQError, match="smooth must be >= 0"):
        vq.camera_path(sphere, weights={"smooth": -1})
    with pytest.raises(vq.VPQError, match="unknown weights"):
        vq.camera_path(sphere, weights={"smoothness": 1})
    with pytest.raises(vq.VPQError, match="outside the distance range"):
        vq.camera_path(sphere, keyframes=kf, distance=(1.5, 2.0))
    with pytest.raises(vq.VPQError, match="at least 3 frames"):
        vq.smooth_path(sphere, kf[:2])
    with pytest.raises(vq.VPQError, match=r"resolution must be 'auto' or an integer >= 8"):
        vq.camera_path(sphere, keyframes=kf, resolution=4)
