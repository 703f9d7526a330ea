"""select_views: the paper's invariance on the cube, stopping rules, joint refinement,
exact re-scoring, bad arguments.

Reference values (cube, 3 bounding radii): the first KL view is a corner (three faces
seen equally); its antipodal corner sees the other three, so the mixture of the two is
close to the area distribution (mixture KL near 0; exactly 0 for a far camera) and a
third view can only add noise. The exact curves are recomputed here from item buffers.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vpq_jax as vq


def _nonuniform_cube() -> trimesh.Trimesh:
    """The unit cube with one face (its two triangles) split into 32 triangles."""
    box = trimesh.creation.box()
    top = np.flatnonzero(box.face_normals[:, 2] > 0.5)
    v, f = box.vertices, box.faces
    for _ in range(2):
        v, f = trimesh.remesh.subdivide(v, f, face_index=top)
        n = trimesh.Trimesh(v, f, process=False).face_normals
        c = trimesh.Trimesh(v, f, process=False).triangles_center
        top = np.flatnonzero((n[:, 2] > 0.5) & (c[:, 2] > 0.49))
    return trimesh.Trimesh(v, f, process=False)


@pytest.fixture(scope="module")
def cubes():
    uniform = vq.load_mesh(trimesh.creation.box(), name="uniform")
    nonuniform = vq.load_mesh(_nonuniform_cube(), name="nonuniform")
    assert nonuniform.num_faces == 10 + 32
    return [(m, vq.SoftModel.build(m)) for m in (uniform, nonuniform)]


def _corner(d: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.abs(d).sum() / np.sqrt(3), -1, 1))))


def test_cube_selection_invariant_to_discretisation(cubes) -> None:
    """Sbert et al. 2005: KL selection does not depend on how the cube is triangulated.
    Both cubes: a corner, then the opposite corner, then the threshold stops."""
    sels = [vq.select_views(m, threshold=0.01, model=s, candidates=642) for m, s in cubes]
    for sel in sels:
        assert len(sel.eyes) == 2 and sel.stop == "threshold"
        assert _corner(sel.directions[0]) < 3.0 and _corner(sel.directions[1]) < 3.0
        assert sel.directions[0] @ sel.directions[1] < -0.99  # antipodal
        assert sel.exact_kl_curve[1] < 0.05 * sel.exact_kl_curve[0]
    # the same curve, to 1 % of the first view's KL (the two-view mixture KL, ~0.02 at 3
    # radii, depends on exactly where refinement puts the corners)
    scale = 0.01 * sels[0].exact_kl_curve[0]
    np.testing.assert_allclose(sels[0].exact_kl_curve, sels[1].exact_kl_curve, atol=scale)
    np.testing.assert_allclose(sels[0].kl_curve, sels[1].kl_curve, atol=scale)


def test_curves_recomputed_exactly(cubes) -> None:
    mesh, model = cubes[0]
    sel = vq.select_views(mesh, 3, model=model, candidates=642)
    assert sel.stop == "n" and len(sel.eyes) == 3 and len(sel.kl_curve) == 3
    sa = np.stack([vq.exact_view(mesh, e).solid_angles for e in sel.eyes])
    for i in range(3):
        ref = float(vq.mixture_kl(sa[: i + 1], mesh.face_areas))
        assert sel.exact_kl_curve[i] == pytest.approx(ref, rel=1e-5, abs=1e-7)
        assert sel.exact_values[i] == pytest.approx(float(vq.kl(sa[i], mesh.face_areas)), rel=1e-5)
    # a third view after two antipodal corners raises the mixture KL: reported
    assert sel.kl_curve[2] > sel.kl_curve[1] and sel.increases == [2]
    # the soft curve follows the exact one
    np.testing.assert_allclose(sel.kl_curve[:2], sel.exact_kl_curve[:2], rtol=0.05, atol=5e-3)


def test_refinement_lowers_the_greedy_kl(cubes) -> None:
    """Refined views are at least as good (soft) as the best candidate alone."""
    mesh, model = cubes[1]
    coarse = vq.select_views(mesh, 2, model=model, candidates=42, refine=False)
    fine = vq.select_views(mesh, 2, model=model, candidates=42, refine=True)
    assert np.all(fine.kl_curve <= coarse.kl_curve + 1e-6)
    assert fine.kl_curve[0] < coarse.kl_curve[0] - 1e-3  # 42 candidates miss the corner


@pytest.fixture(scope="module")
def boxes():
    """Two boxes of different shapes: no symmetry, so the selected views are unique."""
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(0.6, 2.0, 0.6))
    b.apply_translation((1.2, 0.3, 0.0))
    mesh = vq.load_mesh(trimesh.util.concatenate([a, b]))
    return mesh, vq.SoftModel.build(mesh)


def test_joint_never_worse_than_greedy(boxes) -> None:
    mesh, model = boxes
    sel = vq.select_views(mesh, 3, model=model, candidates=162, joint=True)
    j = sel.joint
    assert j is not None and j["exact_after"] >= 0
    final = float(
        vq.mixture_kl(
            np.stack([vq.exact_view(mesh, e).solid_angles for e in sel.eyes]), mesh.face_areas
        )
    )
    assert final <= j["exact_before"] + 1e-9
    if j["kept"]:
        assert final == pytest.approx(j["exact_after"], rel=1e-6)
    else:
        np.testing.assert_allclose(sel.eyes, sel.greedy_eyes)


def test_invariant_to_translation_and_scale(boxes) -> None:
    mesh, model = boxes
    sel = vq.select_views(mesh, 2, model=model, candidates=642)
    moved = vq.load_mesh((mesh.vertices * 0.01 - 300.0, mesh.faces))
    other = vq.select_views(moved, 2, candidates=642, model=vq.SoftModel.build(moved))
    np.testing.assert_allclose(other.directions, sel.directions, atol=2e-2)
    np.testing.assert_allclose(other.exact_kl_curve, sel.exact_kl_curve, rtol=1e-2, atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 0}, r"n must be an integer >= 1, got 0"),
        ({"n": 2.5}, r"n must be an integer"),
        ({"threshold": -0.1}, r"threshold must be a number >= 0"),
        ({"max_views": 0}, r"max_views must be an integer >= 1"),
        ({"candidates": 1}, r"candidates must be an integer >= 2"),
        ({"distance": (2.0, 4.0)}, r"fixed distance"),
        ({"distance": 1.0}, r"distance must be > 1"),
    ],
)
def test_bad_arguments(cubes, kwargs, match) -> None:
    mesh, model = cubes[0]
    with pytest.raises(vq.VPQError, match=match):
        vq.select_views(mesh, model=model, **kwargs)
