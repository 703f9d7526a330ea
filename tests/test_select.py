"""select_views: the paper's invariance on the cube, stopping rules, joint refinement,
exact re-scoring, bad arguments.

Reference values (cube, 3 bounding radii): the first KL view is a corner (three faces
seen equally); its antipodal corner sees the other three, so the mixture of the two is
close to the area distribution (mixture KL near 0; exactly 0 for a far camera) and a
third view can only add noise. The exact curves are recomputed here from exact views.
Error estimates of the mixture KL: against the closed form of a convex mesh (every face seen
is wholly visible, so its solid angle is the analytic one, Van Oosterom & Strackee in
`conftest.triangle_solid_angle`).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle

import vpq_jax as vq
from vpq_jax._search import _select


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
    # converged values (the default), each with a positive error estimate; a cube's faces
    # are wholly visible or hidden, so the values are analytic and the estimates tiny
    for errors in (sel.exact_kl_curve_errors, sel.exact_errors):
        assert errors.shape == (3,) and np.all(errors > 0) and np.all(errors < 1e-4)
    assert (
        sel.exact_kl == sel.exact_kl_curve[-1]
        and sel.exact_kl_error == sel.exact_kl_curve_errors[-1]
    )
    summary = sel.summary()
    assert summary["exact_errors"] == sel.exact_errors.tolist()
    assert summary["exact_kl_curve_errors"] == sel.exact_kl_curve_errors.tolist()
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
        ({"resolution": 0}, r"resolution must be 'auto' or an integer >= 8, got 0"),
        ({"resolution": "coarse"}, r"resolution must be 'auto' or an integer >= 8"),
    ],
)
def test_bad_arguments(cubes, kwargs, match) -> None:
    mesh, model = cubes[0]
    with pytest.raises(vq.VPQError, match=match):
        vq.select_views(mesh, model=model, **kwargs)


@pytest.fixture(scope="module")
def ball():
    """A convex mesh: from outside, every face is wholly visible or wholly hidden."""
    return vq.load_mesh(trimesh.creation.icosphere(subdivisions=3), name="ball")


def _analytic_mixture(mesh, eyes) -> float:
    """Mixture KL of a convex mesh's views from the analytic solid angles of the faces
    that face each eye (the others are hidden)."""
    tri = mesh.vertices[mesh.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    rows = []
    for e in eyes:
        front = np.einsum("ij,ij->i", normal, tri[:, 0] - e) < 0
        rows.append(np.where(front, triangle_solid_angle(e, tri), 0.0))
    return float(vq.mixture_kl(np.stack(rows), mesh.face_areas))


@pytest.mark.parametrize("resolution", ["auto", 64, 256])
def test_mixture_error_covers_the_closed_form(ball, resolution) -> None:
    eyes = vq.viewpoints(ball, vq.sphere_points(3), 2.5)
    truth = _analytic_mixture(ball, eyes)
    views = [vq.exact_view(ball, e, resolution=resolution) for e in eyes]
    value = float(vq.mixture_kl(np.stack([v.solid_angles for v in views]), ball.face_areas))
    error = _select.mixture_error(ball, views, value)
    assert abs(value - truth) <= error
    if resolution == "auto":  # analytic values: the estimate is at the float floor
        assert error < 1e-5 * truth
    else:  # the item buffer's error, and not far above it (4x, the bound)
        assert error <= 4 * abs(value - truth) + 1e-4 * truth


def test_errors_off_and_at_a_given_resolution(cubes) -> None:
    """errors=False: NaN estimates (no converged views computed); an item buffer's
    estimates cover its distance from the converged curve."""
    mesh, model = cubes[1]
    kw = dict(model=model, candidates=42)
    off = vq.select_views(mesh, 2, resolution=32, errors=False, **kw)
    assert np.isnan(off.exact_kl_curve_errors).all() and np.isnan(off.exact_errors).all()
    on = vq.select_views(mesh, 2, resolution=32, **kw)
    np.testing.assert_array_equal(on.eyes, off.eyes)  # the same selection
    views = [vq.exact_view(mesh, e) for e in on.eyes]
    sa = np.stack([v.solid_angles for v in views])
    for i in range(2):
        converged = float(vq.mixture_kl(sa[: i + 1], mesh.face_areas))
        assert abs(on.exact_kl_curve[i] - converged) <= on.exact_kl_curve_errors[i]
        single = vq.view_measures(mesh, views[i])["kl"]
        assert abs(on.exact_values[i] - single) <= on.exact_errors[i]
