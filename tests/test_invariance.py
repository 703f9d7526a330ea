"""Measures are invariant to rotating, uniformly scaling and translating mesh and eyes together.

Reference: solid angles (hence p_i), area ratios (hence q_i) and pixel counts are
similarity invariants, so every measure must agree up to the pass's float32 rounding.
"""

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
        b = vq.exact_view(
            moved, t[:3, :3] @ eye + t[:3, 3], resolution=128, up=t[:3, :3] @ up
        )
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
