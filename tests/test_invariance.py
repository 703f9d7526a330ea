"""Measures are invariant to rotating, uniformly scaling and translating mesh and eyes together.

Reference: solid angles (hence p_i), area ratios (hence q_i) and pixel counts are
similarity invariants, so every measure must agree up to the pass's float32 rounding.
"""

import jax
import numpy as np
import pytest
import trimesh

import vpq_jax as vq


def _similarity(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a proper rotation
    m = np.eye(4)
    m[:3, :3] = 37.5 * q
    m[:3, 3] = rng.normal(size=3) * 1e3
    return m


def _scene() -> trimesh.Trimesh:
    # non-convex with occlusion: a box in front of a torus-like ring
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    ring = trimesh.creation.torus(1.5, 0.3)
    ring.apply_translation([0.5, 0.0, -1.0])
    return trimesh.util.concatenate([box, ring])


@pytest.mark.parametrize("seed", [0, 1])
def test_similarity_invariance(seed):
    mesh = vq.load_mesh(_scene())
    t = _similarity(seed)
    moved = mesh.transformed(t)
    # the bounding sphere moves with the mesh
    assert np.allclose(moved.center, t[:3, :3] @ mesh.center + t[:3, 3])
    assert np.isclose(moved.radius, 37.5 * mesh.radius)
    dirs = vq.sphere_points(6)
    eyes = vq.viewpoints(mesh, dirs)
    up = np.array([0.0, 1.0, 0.0])
    for eye in eyes:
        a = vq.exact_view(mesh, eye, resolution=128, up=up)
        b = vq.exact_view(moved, t[:3, :3] @ eye + t[:3, 3], resolution=128, up=t[:3, :3] @ up)
        # the item buffers agree except for a few pixels exactly on edges
        assert (a.item_buffer == b.item_buffer).mean() > 0.999
        ma, mb = vq.view_measures(mesh, a), vq.view_measures(moved, b)
        for k in ("entropy", "entropy_background", "kl", "heuristic"):
            assert np.isclose(ma[k], mb[k], rtol=1e-3, atol=1e-5), (k, ma[k], mb[k])


def test_sphere_views_follow_the_mesh():
    # viewpoints() builds eyes from the bounding sphere: translating and scaling the mesh
    # moves them with it (directions are fixed, so rotation is covered above)
    mesh = vq.load_mesh(_scene())
    t = np.diag([5.0, 5.0, 5.0, 1.0])
    t[:3, 3] = [100.0, -20.0, 3.0]
    moved = mesh.transformed(t)
    dirs = vq.sphere_points(8)
    a = vq.exact_sweep(mesh, vq.viewpoints(mesh, dirs), resolution=96)
    b = vq.exact_sweep(moved, vq.viewpoints(moved, dirs), resolution=96)
    for k in ("entropy", "entropy_background", "kl", "heuristic"):
        assert np.allclose(a[k], b[k], rtol=1e-3, atol=1e-5), k


# ---------------------------------------------------------------- every scale and position
#
# Everything is computed in the bounding-sphere frame (float64 on the host), so the same
# mesh seen from the same relative eye gives the same item buffer and measures at any
# scale s and offset o that leave the mesh the same mesh (|o| <= s: the coordinates keep
# all but a bit or two of their digits), and a clear MeshError where the radius leaves
# [1e-140, 1e140] (its face areas, ~ s^2, would not be float64 numbers).
# Before the fix: KL -1.76 instead of 0.73 at s = 1e-25 (areas underflowed float32) and an
# OverflowError traceback from radius**2 at s >= 1e175.

EXPONENTS = range(-300, 301, 25)
RADII = (1e-140, 1e140)  # the bounding radii vpq_jax accepts (README, Conventions)
MEASURES = ("entropy", "entropy_background", "kl", "heuristic")


@pytest.fixture(scope="module")
def unit_case():
    tm = _scene()
    mesh = vq.load_mesh(tm)
    eye = mesh.center + 3 * mesh.radius * np.array([0.48, 0.6, 0.64])
    with jax.enable_x64(False):
        view = vq.exact_view(mesh, eye, resolution=64)
        return tm, eye, view, vq.view_measures(mesh, view)


@pytest.mark.parametrize("k", EXPONENTS)
def test_same_values_at_every_scale_and_offset(unit_case, k):
    tm, eye, ref_view, ref = unit_case
    s = 10.0**k
    offsets = [0.0] + [10.0**j for j in EXPONENTS if j <= k]  # |o| <= s
    direction = np.array([1.0, -0.5, 0.25])
    for o in offsets:
        shift = o * direction
        v = tm.vertices * s + shift
        if not RADII[0] <= 2 * s <= RADII[1]:  # the scene's radius is ~2
            with pytest.raises(vq.MeshError, match=r"mesh size out of range: its bounding rad"):
                vq.load_mesh((v, tm.faces))
            continue
        mesh = vq.load_mesh((v, tm.faces))
        with jax.enable_x64(False):  # as the CLI computes (the tests' default is float64)
            view = vq.exact_view(mesh, eye * s + shift, resolution=64)
            m = vq.view_measures(mesh, view)
        for name in MEASURES:
            assert abs(m[name] - ref[name]) <= 1e-5, (k, o, name, m[name], ref[name])
        assert m["visible_faces"] == ref["visible_faces"]
        assert (view.item_buffer == ref_view.item_buffer).mean() > 0.999, (k, o)
        # solid angles are dimensionless: unchanged by the scale; areas scale as s^2
        np.testing.assert_allclose(view.solid_angles, ref_view.solid_angles, rtol=1e-3, atol=1e-7)
        np.testing.assert_allclose(mesh.face_areas, s * s * tm.area_faces, rtol=1e-9)
        np.testing.assert_allclose(mesh.area_fractions, tm.area_faces / tm.area, rtol=1e-9)


def _small_scene() -> trimesh.Trimesh:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    ring = trimesh.creation.torus(1.5, 0.3, major_sections=12, minor_sections=6)
    ring.apply_translation([0.5, 0.0, -1.0])
    return trimesh.util.concatenate([box, ring])


@pytest.fixture(scope="module")
def soft_unit():
    tm = _small_scene()
    mesh = vq.load_mesh(tm)
    eyes = mesh.center + 3 * mesh.radius * np.array([[0.48, 0.6, 0.64], [-0.6, 0.0, 0.8]])
    model = vq.SoftModel.build(mesh, samples=64, points=512)
    return tm, eyes, {k: np.asarray(v) for k, v in model.sweep(eyes).items()}


@pytest.mark.parametrize(
    ("s", "o"), [(1e-30, 0.0), (1e-12, 1e-12), (1e12, 3e13), (1e30, 0.0), (1.0, 1e3)]
)
def test_soft_model_at_every_float32_scale(soft_unit, s, o):
    # The soft model (float32) is built in the bounding-sphere frame; its world eyes are
    # float32, so offsets cost ~6e-8 |o| / s radii of eye precision (1e3: ~1e-6 in the
    # measures). Before the fix a closed mesh smaller than ~1e-8 was "open" (trimesh merges
    # vertices closer than an absolute 1e-8) and got a different model.
    tm, eyes, ref = soft_unit
    mesh = vq.load_mesh((tm.vertices * s + o, tm.faces))
    model = vq.SoftModel.build(mesh, samples=64, points=512)
    assert model.closed
    out = model.sweep(eyes * s + o)
    for k, v in ref.items():
        np.testing.assert_allclose(np.asarray(out[k]), v, atol=1e-5, err_msg=k)


@pytest.mark.parametrize("s", [1e-31, 1e31, 1e100])
def test_soft_model_refuses_what_float32_cannot_hold(s):
    # a radius of 1e-45 gave entropy errors of 0.15 silently; 1e38 overflowed
    tm = _small_scene()
    mesh = vq.load_mesh((tm.vertices * s, tm.faces))
    with pytest.raises(vq.MeshError, match=r"the soft model computes in float32, which cannot"):
        vq.SoftModel.build(mesh, samples=64, points=512)
