"""best_view: known optima of tiny meshes, multi-start, invariance, solvers, bad arguments.

Reference values:
- cube (2 triangles per face), far camera: a corner view sees three faces at equal
  projected areas, so p = 1/6 on six triangles of q = 1/12: KL = log 2, the minimum
  (KL >= -log(visible area fraction) = log 2), and H = log 6, the maximum (six triangles
  at most are visible).
- sphere (unit radius, eye at distance D): a surface element at polar angle theta from
  the sub-eye point subtends dOmega = (D cos(theta) - 1) / r^3 dA, r^2 = D^2 + 1 -
  2 D cos(theta), over the cap cos(theta) > 1/D; q = 1 / (4 pi). `_sphere_kl` integrates
  KL(D) by quadrature (the same from every direction; log 4 - 1/2 as D -> infinity). It
  falls with D (a nearer eye sees a smaller cap).
- two boxes in a row, and the heuristic: the best of an exhaustive exact sweep (an
  independent computation: the item buffer at every sample view).
"""

from __future__ import annotations

import numpy as np
import optimistix as optx
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._search import _best_view, _minimise

FAR = 20.0  # bounding radii: perspective effects ~1/FAR^2


@pytest.fixture(scope="module")
def cube():
    mesh = vq.load_mesh(trimesh.creation.box())
    return mesh, vq.SoftModel.build(mesh)


@pytest.fixture(scope="module")
def two_boxes():
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b.apply_translation((1.6, 0.0, 0.0))
    mesh = vq.load_mesh(trimesh.util.concatenate([a, b]), name="two_boxes")
    return mesh, vq.SoftModel.build(mesh)


def _sphere_kl(d: float) -> float:
    """KL of a unit sphere seen from distance ``d`` (see the module docstring)."""
    from scipy.integrate import quad

    def w(mu):
        return (d * mu - 1.0) / (d * d + 1.0 - 2.0 * d * mu) ** 1.5

    z = 2.0 * np.pi * quad(w, 1.0 / d, 1.0)[0]
    return quad(
        lambda mu: 2 * np.pi * w(mu) / z * np.log(4 * np.pi * w(mu) / z), 1.0 / d, 1.0, limit=200
    )[0]


def _corner_angle(direction: np.ndarray) -> float:
    """Degrees between ``direction`` and the nearest cube corner direction."""
    cos = np.abs(direction).sum() / np.sqrt(3.0)
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@pytest.mark.parametrize(("measure", "reference"), [("kl", np.log(2.0)), ("entropy", np.log(6.0))])
def test_cube_far_camera_optimum(cube, measure, reference) -> None:
    mesh, model = cube
    res = vq.best_view(mesh, measure, model=model, distance=FAR)
    assert _corner_angle(res.direction) < 2.0
    assert res.exact_value == pytest.approx(reference, rel=5e-3)
    assert res.value == pytest.approx(reference, rel=2e-2)  # the soft model there
    assert res.distance == pytest.approx(FAR)
    np.testing.assert_allclose(np.linalg.norm(res.eye - mesh.center), FAR * mesh.radius, rtol=1e-6)


def test_sphere_kl_and_free_distance() -> None:
    mesh = vq.load_mesh(trimesh.creation.icosphere(subdivisions=3))
    model = vq.SoftModel.build(mesh)
    assert _sphere_kl(1e4) == pytest.approx(np.log(4.0) - 0.5, rel=1e-3)  # far limit
    fixed = vq.best_view(mesh, "kl", model=model, starts=4)
    assert fixed.exact_value == pytest.approx(_sphere_kl(3.0), rel=5e-3)
    free = vq.best_view(mesh, "kl", model=model, distance=(1.5, 6.0), starts=4)
    assert 5.5 < free.distance <= 6.0 + 1e-6  # KL falls with distance: the far bound
    assert free.exact_value == pytest.approx(_sphere_kl(free.distance), rel=5e-3)
    assert free.exact_value < fixed.exact_value - 0.1


def test_edge_on_local_minimum_needs_multistart(cube) -> None:
    """From an edge-on view of the cube a single BFGS run stops there, reporting success;
    the multi-start search reaches a corner (KL about log 2 against log 3 edge-on)."""
    mesh, model = cube
    names, coef = _best_view._program("kl", 1.0)
    edge = np.array([[1.0, 1.0, 0.0]]) / np.sqrt(2.0)
    y0 = _minimise.initial(edge.astype(np.float32), False)
    bounds = np.array([3.0, 3.0], np.float32)
    traces, ends, _ = _best_view._search(
        model, y0, bounds, coef.astype(np.float32), _minimise.default_solver(), names, 100
    )
    end = np.asarray(ends[0], np.float64) - mesh.center
    assert _minimise.status_names(traces.result) == ["successful"]
    assert _corner_angle(end / np.linalg.norm(end)) > 30.0  # stuck edge-on
    res = vq.best_view(mesh, "kl", model=model)
    assert _corner_angle(res.direction) < 3.0
    edge_kl = vq.view_measures(mesh, vq.exact_view(mesh, mesh.center + 3 * mesh.radius * edge[0]))
    assert res.exact_value < edge_kl["kl"] - 0.3


def test_result_records_the_search(two_boxes) -> None:
    mesh, model = two_boxes
    res = vq.best_view(mesh, "kl", model=model, starts=6)
    assert len(res.statuses) == 6 and res.trace.shape[0] == 6
    np.testing.assert_allclose(res.trace[:, 0], res.start_eyes, atol=1e-4 * mesh.radius)
    np.testing.assert_allclose(res.trace[:, -1], res.final_eyes, atol=1e-4 * mesh.radius)
    steps = res.iterations
    assert np.all(steps >= 1) and np.all(steps <= 100)
    # rows after the last step repeat the end point
    i = int(np.argmin(steps))
    np.testing.assert_allclose(
        res.trace[i, steps[i] :],
        res.trace[i, -1][None].repeat(res.trace.shape[1] - steps[i], axis=0),
        atol=1e-6 * mesh.radius,
    )
    # the winner is `choose`'s among the exactly scored candidates, and its record is that
    # view's: converged values (the default) with their error estimates
    args = (res.candidate_values, res.candidate_errors, res.candidate_soft_values, False)
    i = _best_view.choose(*args)
    np.testing.assert_array_equal(res.eye, res.candidate_eyes[i])
    assert res.exact_value == res.candidate_values[i]
    best = int(np.argmin(res.candidate_values))  # within the error bars of the best value
    gap = res.exact_value - res.candidate_values[best]
    assert gap <= res.exact_error + res.candidate_errors[best]
    again = vq.view_measures(mesh, vq.exact_view(mesh, res.eye))
    assert res.view.converged
    assert res.exact_value == pytest.approx(again["kl"], rel=1e-6)
    assert res.exact_error == pytest.approx(again["kl_error"], rel=1e-6)
    assert res.exact["entropy"] == pytest.approx(again["entropy"], rel=1e-6)
    assert np.all(np.isfinite(res.candidate_errors)) and np.all(res.candidate_errors > 0)
    assert res.summary()["exact_error"] == res.exact_error


def test_two_boxes_beat_the_exact_sweep(two_boxes) -> None:
    """The multi-start search is at least as good as the best of 642 exact sample views
    (within 0.5 % of the range), and does not look along the row of boxes."""
    mesh, model = two_boxes
    eyes = vq.viewpoints(mesh, vq.sphere_points(642))
    sweep = vq.exact_sweep(mesh, eyes, resolution=256, errors=False)  # values only
    for measure in ("kl", "entropy"):
        res = vq.best_view(mesh, measure, model=model, resolution=256)
        v = sweep[measure]
        best = v.max() if vq.MAXIMISE[measure] else v.min()
        gap = (best - res.exact_value) if vq.MAXIMISE[measure] else (res.exact_value - best)
        assert gap <= 5e-3 * (v.max() - v.min()), measure
    assert abs(res.direction[0]) < 0.9


def test_heuristic_and_vmi(two_boxes) -> None:
    mesh, model = two_boxes
    eyes = vq.viewpoints(mesh, vq.sphere_points(162))
    # the heuristic counts pixels: score at the resolution the soft surrogate imitates
    # (512). A face counts from its first pixel, so a sweep view can glimpse a 13th face
    # through the gap with a few pixels (seen at 256, and at 512 on some CPUs: Embree's
    # edge rules differ between its ISA kernels), a step of 1/24 that no smooth surrogate
    # sees. Reference: the sweep's best with a face counted from 16 pixels (never more than
    # the plain measure, which best_view's exact value is).
    views = vq.exact_views(mesh, eyes, resolution=512)
    counts = np.stack([v.pixel_counts for v in views])
    v = np.asarray(vq.heuristic(np.where(counts >= 16, counts, 0), 512**2))
    h = vq.best_view(mesh, "heuristic", model=model, resolution=512)
    assert h.exact_value >= v.max() - 0.02 * (v.max() - v.min())
    assert h.exact_value == pytest.approx(h.exact["heuristic"])
    assert h.exact_error == 0.0  # defined on its image's pixels
    m = vq.best_view(mesh, "vmi", model=model, resolution=256)
    # exact VMI: the view's KL to p(z) of the 162 icosphere reference views
    ref_eyes = vq.viewpoints(mesh, vq.sphere_points(162, "icosphere"))
    sa = np.stack([v.solid_angles for v in vq.exact_views(mesh, ref_eyes, resolution=256)])
    view = vq.exact_view(mesh, m.eye, resolution=256)
    p_z = sa.sum(0) / sa.sum()
    assert m.exact_value == pytest.approx(float(vq.kl(view.solid_angles, p_z)), rel=1e-5)
    # its estimate: a 256^2 item buffer's distance from the converged view's KL to the
    # same p(z), plus that one's own estimate (so at least that distance)
    conv = vq.exact_view(mesh, m.eye)
    gap = abs(m.exact_value - float(vq.kl(conv.solid_angles, p_z)))
    assert gap <= m.exact_error < gap + 0.05 * m.exact_value
    # VMI of the reference views themselves agrees with vq.vmi on the same set
    ref_vmi = np.asarray(vq.vmi(sa))
    own = [float(vq.kl(s, p_z)) for s in sa[:5]]
    np.testing.assert_allclose(own, ref_vmi[:5], rtol=1e-4)
    assert m.exact_value <= ref_vmi.min() + 0.02 * np.ptp(ref_vmi)


@pytest.mark.parametrize(
    "solver",
    [optx.NonlinearCG(rtol=1e-3, atol=1e-6), "optax"],
    ids=["NonlinearCG", "OptaxMinimiser"],
)
def test_other_solvers(cube, solver) -> None:
    mesh, model = cube
    if solver == "optax":
        optax = pytest.importorskip("optax")
        solver = optx.OptaxMinimiser(optax.adam(3e-2), rtol=1e-3, atol=1e-6)
    res = vq.best_view(mesh, "kl", model=model, solver=solver, starts=8, max_steps=300)
    assert _corner_angle(res.direction) < 4.0
    assert res.exact_value == pytest.approx(0.7053, rel=1e-2)  # the BFGS optimum at 3 radii


def test_invariant_to_translation_and_scale() -> None:
    # two unequal boxes, offset in y and z: no mirror symmetry, so one optimum (with the
    # symmetric two_boxes a rounding-level difference can pick the mirror-image view)
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(0.6, 1.3, 0.8))
    b.apply_translation((1.6, 0.3, -0.2))
    mesh = vq.load_mesh(trimesh.util.concatenate([a, b]))
    res = vq.best_view(mesh, "kl")
    scale, shift = 37.5, np.array([1e3, -2e3, 5e2])
    moved = vq.load_mesh((mesh.vertices * scale + shift, mesh.faces))
    other = vq.best_view(moved, "kl")
    angle = np.degrees(np.arccos(np.clip(res.direction @ other.direction, -1, 1)))
    assert angle < 1.0
    assert other.exact_value == pytest.approx(res.exact_value, rel=2e-3)
    assert other.distance == pytest.approx(res.distance)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"measure": "beauty"}, r"unknown measure 'beauty'"),
        ({"starts": 0}, r"starts must be an integer >= 1"),
        ({"starts": 50, "coarse": 20}, r"starts \(50\) cannot exceed"),
        ({"distance": 0.5}, r"distance must be > 1 bounding radius"),
        ({"distance": (4.0, 2.0)}, r"min <= max"),
        ({"max_steps": 2.5}, r"max_steps must be an integer"),
        ({"resolution": 4}, r"resolution must be 'auto' or an integer >= 8, got 4"),
        ({"resolution": "fine"}, r"resolution must be 'auto' or an integer >= 8, got 'fine'"),
    ],
)
def test_bad_arguments(cube, kwargs, match) -> None:
    mesh, model = cube
    with pytest.raises(vq.VPQError, match=match):
        vq.best_view(mesh, model=model, **kwargs)


def test_model_of_another_mesh(cube, two_boxes) -> None:
    with pytest.raises(vq.VPQError, match=r"model has 12 faces but the mesh has 24"):
        vq.best_view(two_boxes[0], model=cube[1])


@pytest.mark.parametrize("form", ["point", "exact"])
def test_host_search_matches_the_jax_search(monkeypatch, form) -> None:
    """The search with every face on the host (`_host.model_sums`: numpy and the
    numba kernels, the default on CPU in float32) finds the same optimum as the pure JAX
    search (forced here by making the kernels unusable): a non-convex blob, all faces in
    the point form, then all in the exact form."""
    pytest.importorskip("numba")
    blob = trimesh.creation.icosphere(subdivisions=4)
    v = blob.vertices
    blob.vertices = v * (1.0 + 0.25 * np.sin(3 * v[:, :1]) * np.cos(2 * v[:, 1:2]))
    mesh = vq.load_mesh(blob)
    model = vq.SoftModel.build(mesh, samples=642, form=form)
    assert model.n_exact == (0 if form == "point" else mesh.num_faces)
    got = vq.best_view(mesh, "kl", model=model, starts=8)
    monkeypatch.setattr(vq.SoftModel, "host_unusable", lambda self, eyes=None: "forced")
    ref = vq.best_view(mesh, "kl", model=model, starts=8)
    np.testing.assert_allclose(got.start_eyes, ref.start_eyes)
    # the same optimum, and the same end for each start but at most one: a start on the
    # ridge between two basins may go either way under the two paths' float32 sums (seen
    # once, in a clean-clone CI run at 55f7bb2 and in none of nine runs here: start 7
    # ended at 1.2391 on the host and at 1.2332, start 2's minimum, in JAX)
    assert got.final_values.min() == pytest.approx(ref.final_values.min(), rel=1e-3, abs=1e-4)
    same = np.isclose(got.final_values, ref.final_values, rtol=1e-3, atol=1e-4)
    assert same.sum() >= len(same) - 1, (got.final_values, ref.final_values)
    assert got.exact_value == pytest.approx(ref.exact_value, rel=1e-3)


# `choose`: the decision among the candidates. Values, errors and soft values are made up
# here so that each rule is met on its own; minimise (KL) unless said otherwise.
@pytest.mark.parametrize(
    ("values", "errors", "soft", "maximise", "expected"),
    [
        # the lucy case (KL at 2048^2): two end points truly beat the coarse sample
        # (last); apart by more than their error bars, the best value wins
        ([1.1197, 1.1186, 1.1235], [4e-4, 4e-4, 4e-4], [1.087, 1.090, 1.080], False, 1),
        # the two end points tied within their bars (0.0011 <= 0.0012): the better soft
        # value of the two; the coarse sample, 0.0049 from the best, is not tied
        ([1.1197, 1.1186, 1.1235], [6e-4, 6e-4, 6e-4], [1.087, 1.090, 1.080], False, 0),
        # |a - b| == err_a + err_b (exact in binary) is a tie
        ([1.0, 1.5], [0.25, 0.25], [0.9, 0.8], False, 1),
        # just outside it is not
        ([1.0, 1.5], [0.25, 0.2499], [0.9, 0.8], False, 0),
        # only candidates tied with the best count: 2 is tied with 1 but not with 0
        ([1.0, 1.25, 1.5], [0.125, 0.125, 0.125], [0.9, 0.8, 0.1], False, 1),
        # maximise (entropy): larger is better for the values and the soft values
        ([3.0, 3.25, 2.5], [0.0625, 0.0625, 0.0625], [3.1, 3.0, 9.0], True, 1),
        ([3.0, 3.25, 2.5], [0.25, 0.0625, 0.0625], [3.1, 3.0, 9.0], True, 0),
        # an unknown error (NaN, VMI) counts as 0: no tie unless equal
        ([1.0, 1.001], [np.nan, np.nan], [0.9, 0.1], False, 0),
        ([1.0, 1.0], [np.nan, np.nan], [0.9, 0.1], False, 1),
        # an empty view (KL +inf) is never tied, whatever its bars
        ([1.0, np.inf], [0.1, np.inf], [0.9, 0.1], False, 0),
    ],
)
def test_choose(values, errors, soft, maximise, expected) -> None:
    assert _best_view.choose(np.array(values), np.array(errors), np.array(soft), maximise) == (
        expected
    )


def test_choose_never_picks_an_empty_view() -> None:
    # entropy: an empty view's 0 ties with a view of one face (entropy 0 too), and has the
    # better soft value; it still loses, unless every view is empty
    values, errors, soft = np.array([0.0, 0.0]), np.zeros(2), np.array([0.0, 5.0])
    assert _best_view.choose(values, errors, soft, True, np.array([False, True])) == 0
    assert _best_view.choose(values, errors, soft, True, np.array([True, False])) == 1
    assert _best_view.choose(values, errors, soft, True, np.array([True, True])) == 0


@pytest.mark.parametrize("measure", ["kl", "heuristic"])
def test_a_model_best_view_built_is_freed_before_the_exact_pass(cube, measure, monkeypatch):
    """`best_view` without a model builds one and lets it go once searched: by the first
    exact view the model is gone and the host registry holds none of its arrays (the
    heuristic's search is JAX's, but its sweeps still register the model); a model the
    caller gives stays registered. (The registry holds at most 8 models, so what counts
    is which arrays it holds, not how many entries.)"""
    import gc
    import weakref

    import jax

    from vpq_jax._soft._backend import _host

    mesh, _ = cube
    seen = {}

    def held(ids: tuple[int, ...]) -> bool:
        return ids in _host._MODELS._tokens  # the registry's key: the arrays' ids

    real, build = _best_view.exact_view, _best_view.build_model

    def spy(mesh, eye, **kw):  # the model must be gone by the first exact view
        gc.collect()
        seen.setdefault("alive", seen["model"]() is not None)
        seen.setdefault("held", held(seen["ids"]))
        return real(mesh, eye, **kw)

    def keep(mesh, distance):
        model = build(mesh, distance)
        seen["model"] = weakref.ref(model)
        seen["ids"] = tuple(id(x) for x in jax.tree.leaves(model))
        return model

    monkeypatch.setattr(_best_view, "exact_view", spy)
    monkeypatch.setattr(_best_view, "build_model", keep)
    vq.best_view(mesh, measure, starts=2, coarse=42, rescore=1)
    assert (seen["alive"], seen["held"]) == (False, False)
    given = build(mesh, 3.0)
    vq.best_view(mesh, measure, starts=2, coarse=42, rescore=1, model=given)
    assert held(tuple(id(x) for x in jax.tree.leaves(given)))  # registered by its sweeps
