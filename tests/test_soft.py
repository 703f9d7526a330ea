"""The soft model (work in progress, issue 7): checked against an independent numpy float64
implementation of the same formula, and against the exact pass where there is no occlusion."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle

import vpq_jax as vq
from vpq_jax._soft._model import SoftModel
from vpq_jax._soft._solid_angle import atan2


@pytest.fixture(scope="module")
def sphere_mesh():
    return vq.load_mesh(trimesh.creation.icosphere(2))  # convex, closed, 320 faces


@pytest.fixture(scope="module")
def scene_mesh():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    plate = trimesh.creation.box((3.0, 0.1, 3.0))
    plate.apply_translation([0.0, -0.6, 0.0])
    return vq.load_mesh(trimesh.util.concatenate([box, plate]))  # occlusion


def numpy_soft(model: SoftModel, mesh: vq.Mesh, eye: np.ndarray) -> np.ndarray:
    """The soft formula of `_soft`'s docstring, written again in numpy float64."""
    e = (eye - mesh.center) / mesh.radius
    tri = (mesh.triangles - mesh.center) / mesh.radius
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    c = tri.mean(axis=1)
    side = np.einsum("ij,ij->i", n, e - c)
    omega = np.sign(side) * triangle_solid_angle(e, tri)
    d2 = ((e - c) ** 2).sum(1)
    delta = model.width * np.linalg.norm(n, axis=1) / (2 * d2)
    t = np.abs(omega) / np.where(delta > 0, delta, 1)
    mag = np.where(np.abs(omega) < delta, delta * t * t * (2 - t), np.abs(omega))
    u = e / np.linalg.norm(e)
    dirs = np.asarray(model.sample_dirs, np.float64)
    sims = dirs @ u
    order = np.argsort(-sims)[: model.k + 1]
    kern = np.exp(model.kappa * (sims[order] - 1))
    w = kern[:-1] - kern[-1]
    w = w / w.sum()
    inv = np.asarray(model.inverse)
    front = (w[:, None] * np.asarray(model.front_masks)[order[:-1]][:, inv]).sum(0) / 255.0
    if model.closed:
        vis = np.where(omega < 0, 0.0, front)
    else:
        rear = (w[:, None] * np.asarray(model.back_masks)[order[:-1]][:, inv]).sum(0) / 255.0
        vis = np.where(omega < 0, rear, front)
    return mag * vis


def test_fast_atan2_matches_numpy():
    # reference: numpy's float64 arctan2; the polynomial is good to ~2e-7 relative
    rng = np.random.default_rng(1)
    y = (rng.normal(size=20000) * np.exp(3 * rng.normal(size=20000))).astype(np.float32)
    x = rng.normal(size=20000).astype(np.float32)
    got = np.asarray(jax.jit(atan2)(jnp.asarray(y), jnp.asarray(x)))
    ref = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert np.max(np.abs(got - ref)) < 1e-6


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_face_table_rows_are_those_of_numpy(scene_mesh, dtype):
    """`FaceTable.build` (a numba pass) against its definition in numpy float64, rounded
    to ``dtype``: bit for bit in float32, to an ulp in float64 (numpy's einsum adds the
    three products of N . v0 in another order); with a degenerate face, and the faces in
    a given order."""
    from vpq_jax._soft._solid_angle import FaceTable

    tm = trimesh.util.concatenate([scene_mesh.to_trimesh(), trimesh.Trimesh(
        [[0, 0, 0], [1, 1, 1], [2, 2, 2]], [[0, 1, 2]])])  # fmt: skip
    with pytest.warns(vq.DegenerateFacesWarning):
        mesh = vq.load_mesh(tm)
    idx = np.arange(mesh.num_faces)[::-1]
    table = FaceTable.build(mesh, dtype, idx)
    t = (mesh.vertices[mesh.faces[idx]] - mesh.center) / mesh.radius
    v0, v1, v2 = t[:, 0], t[:, 1], t[:, 2]
    n = np.cross(v1 - v0, v2 - v0)
    n[mesh.degenerate[idx]] = 0.0
    half = 0.5 * np.linalg.norm(n, axis=1)
    c = t.mean(axis=1)
    want = {
        "v": t.reshape(-1, 9).T,
        "n": n.T,
        "inv_nn": np.where(half > 0, 1.0 / np.where(half > 0, half, 1.0), 0.0),
        "d": np.einsum("ij,ij->i", n, v0),
        "sq": np.stack([(v0 * v0).sum(1), (v1 * v1).sum(1), (v2 * v2).sum(1)]),
        "dots": np.stack([(v0 * v1).sum(1), (v0 * v2).sum(1), (v1 * v2).sum(1)]),
        "c": c.T,
        "csq": (c * c).sum(1),
    }
    assert mesh.degenerate[idx].any() and table.inv_nn.dtype == dtype
    for name, ref in want.items():
        got = np.asarray(getattr(table, name))
        if dtype == np.float32:
            np.testing.assert_array_equal(got, ref.astype(np.float32), err_msg=name)
        else:
            np.testing.assert_allclose(got, ref, rtol=4e-16, atol=1e-300, err_msg=name)


def test_face_extents_are_those_of_numpy(scene_mesh):
    """`face_extents` (a numba pass; it splits faces between the exact and the point
    form) against its numpy definition, bit for bit."""
    from vpq_jax._soft._solid_angle import face_extents

    m = scene_mesh
    want = np.linalg.norm(m.triangles - m.centroids[:, None, :], axis=2).max(axis=1)
    np.testing.assert_array_equal(face_extents(m), want / m.radius)


@pytest.mark.parametrize("name", ["sphere_mesh", "scene_mesh"])
def test_jitted_vmapped_batch_matches_numpy_float64(name, request):
    mesh = request.getfixturevalue(name)
    model = SoftModel.build(mesh, samples=162, points=4000)
    eyes = vq.viewpoints(mesh, vq.sphere_points(64), 2.5)
    fn = jax.jit(jax.vmap(lambda m, e: m.solid_angles(e), in_axes=(None, 0)))
    got = np.asarray(fn(model, jnp.asarray(eyes, jnp.float32)))
    assert got.dtype == np.float32
    ref = np.stack([numpy_soft(model, mesh, e) for e in eyes])
    scale = ref.max()
    assert np.max(np.abs(got - ref)) < 2e-5 * scale


def test_soft_equals_exact_without_occlusion(sphere_mesh):
    # a convex closed mesh hides nothing but its back faces: soft = unoccluded front-face
    # solid angles, which the exact pass converges to (tests/test_exact.py)
    model = SoftModel.build(sphere_mesh, samples=162, points=2000, width=0.0)
    for eye in vq.viewpoints(sphere_mesh, vq.sphere_points(4)):
        soft = np.asarray(model.solid_angles(jnp.asarray(eye, jnp.float32)))
        exact = vq.exact_view(sphere_mesh, eye, resolution=1024).solid_angles
        assert np.abs(soft - exact).sum() / exact.sum() < 1e-3
        s = model.measures(jnp.asarray(eye, jnp.float32))
        assert abs(float(s["entropy"]) - float(vq.entropy(exact))) < 1e-3
        kl_exact = float(vq.kl(exact, sphere_mesh.face_areas))
        assert abs(float(s["kl"]) - kl_exact) < 1e-3


def test_gradients_finite_including_edge_on_views(scene_mesh):
    model = SoftModel.build(scene_mesh, samples=162, points=4000)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(200, 3))
    # add eyes in the planes of the boxes' faces: faces exactly edge-on
    dirs[:6] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]]
    eyes = jnp.asarray(vq.viewpoints(scene_mesh, dirs), jnp.float32)
    names = ("kl", "entropy", "entropy_background", "heuristic")

    def grads(e):  # each measure's own gradient, in one jitted program
        return [jax.grad(lambda x, n=n: model.measure(x, n))(e) for n in names]

    for name, g in zip(names, jax.jit(jax.vmap(grads))(eyes), strict=True):
        assert np.all(np.isfinite(np.asarray(g))), name


def test_sweep_matches_single_views(scene_mesh):
    model = SoftModel.build(scene_mesh, samples=162, points=4000)
    eyes = jnp.asarray(vq.viewpoints(scene_mesh, vq.sphere_points(40)), jnp.float32)
    sweep = model.sweep(eyes, batch_size=16)
    one = [float(model.measure(e, "kl")) for e in eyes[:5]]
    assert np.allclose(np.asarray(sweep["kl"])[:5], one, rtol=1e-5)


def _meshes_for_gradients():
    # convex closed, non-convex open with occlusion, non-convex closed (self-occlusion)
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=24, minor_sections=12)
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    plate = trimesh.creation.box((3.0, 0.1, 3.0))
    plate.apply_translation([0.0, -0.6, 0.0])
    return {
        "icosphere": trimesh.creation.icosphere(2),
        "box_plate": trimesh.util.concatenate([box, plate]),
        "torus": torus,
    }


@pytest.mark.parametrize("name", ["icosphere", "box_plate", "torus"])
def test_gradients_match_float64_finite_differences(name):
    # reference: central differences of the same soft function in float64 (optimistix
    # tests/helpers.py style); the soft function is C^1 away from measure-zero kinks (a
    # change in the k nearest sample views), which 50 random eyes do not hit.
    mesh = vq.load_mesh(_meshes_for_gradients()[name])
    model = SoftModel.build(mesh, samples=162, points=4000, dtype=jnp.float64)
    rng = np.random.default_rng(7)
    dirs = rng.normal(size=(50, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    eyes = jnp.asarray(mesh.center + (2.0 + 2.0 * rng.random((50, 1))) * mesh.radius * dirs)
    for measure in ("kl", "entropy"):
        f = jax.jit(lambda e, m=measure: model.measure(e, m))
        grads = np.asarray(jax.jit(jax.vmap(jax.grad(f)))(eyes))
        h = 1e-6 * mesh.radius
        steps = np.eye(3) * h
        fd = np.stack(
            [
                (np.asarray(jax.vmap(f)(eyes + s)) - np.asarray(jax.vmap(f)(eyes - s))) / (2 * h)
                for s in steps
            ],
            axis=1,
        )
        err = np.linalg.norm(grads - fd, axis=1) / np.linalg.norm(fd, axis=1)
        assert np.all(err < 1e-3), (measure, np.sort(err)[-3:])


def test_no_nan_or_inf_over_10000_views():
    # random eyes at random distances, plus eyes in the planes of the boxes' faces
    mesh = vq.load_mesh(_meshes_for_gradients()["box_plate"])
    model = SoftModel.build(mesh, samples=162, points=4000)
    rng = np.random.default_rng(11)
    dirs = rng.normal(size=(10000, 3))
    dirs[:300:3, 0] = 0.0  # x = 0: faces with normal x edge-on
    dirs[1:300:3, 1] = 0.0
    dirs[2:300:3, 2] = 0.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dist = (1.05 + 5.0 * rng.random((10000, 1))) * mesh.radius
    eyes = jnp.asarray(mesh.center + dist * dirs, jnp.float32)

    @jax.jit
    def values_and_grads(es):
        def one(e):
            def obj(x):
                m = model.measures(x)
                return m["kl"] - m["entropy"] - m["entropy_background"] + m["heuristic"]

            return jax.value_and_grad(obj)(e)

        return jax.lax.map(one, es, batch_size=250)

    v, g = values_and_grads(eyes)
    assert np.all(np.isfinite(np.asarray(v)))
    assert np.all(np.isfinite(np.asarray(g)))


def test_invariant_to_translation_and_scale(scene_mesh):
    # the model works in the bounding sphere's frame: moving and scaling mesh and eyes
    # together changes nothing but float32 rounding
    t = np.diag([250.0, 250.0, 250.0, 1.0])
    t[:3, 3] = [1e4, -3e3, 42.0]
    moved = scene_mesh.transformed(t)
    a = SoftModel.build(scene_mesh, samples=162, points=4000)
    b = SoftModel.build(moved, samples=162, points=4000)
    eyes = vq.viewpoints(scene_mesh, vq.sphere_points(32))
    eyes_moved = eyes @ t[:3, :3].T + t[:3, 3]
    sa = a.sweep(jnp.asarray(eyes, jnp.float32))
    sb = b.sweep(jnp.asarray(eyes_moved, jnp.float32))
    for k in sa:
        assert np.allclose(np.asarray(sa[k]), np.asarray(sb[k]), rtol=1e-4, atol=1e-5), k


def test_exact_visibility_refinement_matches_the_exact_pass():
    # With the visible fractions ray-cast at the eye itself (no interpolation) the soft
    # solid angles of an occluded scene follow the exact item buffer, up to the model's
    # a_i = Omega_i * (visible area fraction) for partly hidden faces, an error that shrinks
    # with face size: so the scene is subdivided (1536 faces). Measured: L1 error 0.2-3.7 %
    # per view with the refinement, 1.9-7.3 % with the interpolated masks; |dH| <= 2.4e-3.
    from vpq_jax._soft._model import exact_visibility

    box = trimesh.creation.box((1.0, 1.0, 1.0)).subdivide().subdivide().subdivide()
    plate = trimesh.creation.box((3.0, 0.1, 3.0)).subdivide().subdivide().subdivide()
    plate.apply_translation([0.0, -0.6, 0.0])
    mesh = vq.load_mesh(trimesh.util.concatenate([box, plate]))
    model = SoftModel.build(mesh, samples=162, points=40000)
    for eye in vq.viewpoints(mesh, vq.sphere_points(5)):
        e32 = jnp.asarray(eye, jnp.float32)
        vis = jnp.asarray(exact_visibility(mesh, eye, points=40000), jnp.float32)
        refined = np.asarray(model.solid_angles(e32, vis))
        interp = np.asarray(model.solid_angles(e32))
        exact = vq.exact_view(mesh, eye, resolution=1024).solid_angles
        err = np.abs(refined - exact).sum() / exact.sum()
        assert err < 5e-2
        assert err < np.abs(interp - exact).sum() / exact.sum()
        assert abs(float(vq.entropy(refined)) - float(vq.entropy(exact))) < 5e-3
