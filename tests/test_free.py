"""The soft model for free-space poses (`vpq_jax._soft._free`, issue 18): its pieces,
its gradients, and its agreement with the exact pass inside a scene."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import spearmanr

import vpq_jax as vq
from vpq_jax._geometry._town import town
from vpq_jax._soft._free import FreeModel, pieces

REGION = (np.array([-20.0, 0.3, -20.0]), np.array([20.0, 10.0, 20.0]))  # the small town's


@pytest.fixture(scope="module")
def small_town() -> vq.Mesh:
    return vq.load_mesh(town(blocks=1))


@pytest.fixture(scope="module")
def model64(small_town) -> FreeModel:
    return FreeModel.build(small_town, region=REGION, probes=256, dtype=jnp.float64)


def _poses(mesh: vq.Mesh, n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out: list = []
    while len(out) < n:
        eyes = rng.uniform(REGION[0], REGION[1], size=(4 * n, 3))
        fs = vq.free_space(mesh, eyes)
        for e in eyes[~fs.inside & (fs.distance >= 0.005 * mesh.radius)]:
            d = rng.standard_normal(3)
            d[1] *= 0.3
            out.append(vq.Pose(e, d, fov=float(rng.uniform(40, 90))))
    return out[:n]


def test_pieces_cover_each_face_exactly(small_town):
    # the pieces of each face add up to its area (midpoint subdivision, an exact partition)
    # and none is longer than the limit
    tri, owner = pieces(small_town, edge=1 / 16)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    per_face = np.bincount(owner, area, minlength=small_town.num_faces)
    assert np.allclose(per_face, small_town.face_areas, rtol=1e-9)
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    assert longest.max() <= small_town.radius / 16 * (1 + 1e-12)


def test_gradients_match_central_differences(small_town, model64):
    # float64 model, float64 central differences with step 1e-5 (position in metres,
    # direction in its own units): relative agreement 1e-3, the bar (with a floor
    # of 1e-8 for a pose where the measure is flat: a frame that one face fills has KL
    # -log q_i whatever small move is made; most cases are not flat, checked below)
    @jax.jit
    def objective(x):
        m = model64.measures(x[:3], x[3:], 60.0)
        return jnp.stack([m["kl"], m["entropy_background"]])

    jac = jax.jit(jax.jacrev(objective))

    steep = 0
    for pose in _poses(small_town, 4, seed=2):
        x = jnp.asarray(pose.array)
        h = 1e-5
        fds = np.stack(
            [(objective(x + h * e) - objective(x - h * e)) / (2 * h) for e in np.eye(6)], 1
        )
        for g, fd, name in zip(np.asarray(jac(x)), fds, ("kl", "entropy_background"), strict=True):
            assert np.all(np.isfinite(g))
            assert np.linalg.norm(g - fd) <= 1e-3 * np.linalg.norm(fd) + 1e-8, (name, g, fd)
            steep += np.linalg.norm(fd) > 1e-3
    assert steep >= 6


def test_gradients_are_finite_at_many_valid_poses(small_town, model64):
    poses = _poses(small_town, 100, seed=3)  # bench/free_soft.py checks 10,000 on the town
    x = jnp.asarray(np.stack([p.array for p in poses]))

    def value(row):
        m = model64.measures(row[:3], row[3:], 60.0)
        return m["kl"] + m["entropy_background"]

    g = jax.jit(jax.vmap(jax.grad(value)))(x)
    assert np.all(np.isfinite(np.asarray(g)))


def test_soft_ranks_poses_as_the_exact_pass_does(small_town, model64):
    # independent computation: the converged exact pass from each pose
    poses = _poses(small_town, 50, seed=4)
    f = jax.jit(jax.vmap(model64.measures))
    e = jnp.asarray(np.stack([p.eye for p in poses]))
    d = jnp.asarray(np.stack([p.direction for p in poses]))
    soft = f(e, d, jnp.asarray([p.fov for p in poses]))
    exact = [vq.view_measures(small_town, vq.exact_view(small_town, p)) for p in poses]
    for name in ("kl", "entropy_background"):
        ex = np.array([m[name] for m in exact])
        sv = np.asarray(soft[name])
        ok = np.isfinite(ex) & np.isfinite(sv)
        assert ok.sum() >= 40
        rho = spearmanr(ex[ok], sv[ok]).correlation
        assert rho >= 0.9, (name, rho)


def test_a_region_without_free_space_is_an_error(small_town):
    # a box inside the block's first building: every point is inside a solid
    with pytest.raises(vq.CameraError, match="holds no free space"):
        FreeModel.build(small_town, region=([-11.0, 1.0, -11.0], [-3.0, 4.0, -3.0]), probes=16)
    with pytest.raises(vq.CameraError, match="lo < hi on every axis"):
        FreeModel.build(small_town, region=([0.0, 1.0, 0.0], [5.0, 1.0, 5.0]), probes=16)
