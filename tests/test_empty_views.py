"""Views that see nothing (issue 14, item 6): flat meshes seen edge-on.

A view without a single pixel on the mesh is a legitimate point of a sweep. It gets the
empty-view values of the README's Conventions (entropy 0, KL +inf, VMI +inf, heuristic 0;
+inf is null in JSON), is ranked worst by every sweep, search and selection, and the soft
model does not reward it: its KL rises smoothly to +inf as the view empties (an edge-on
view is not the soft KL's global minimum). Meshes are generated here: two triangles at
z = 0 (plane), one triangle, and an irregular flat fan. Reference values are closed forms
(the distribution of a view that sees nothing is undefined; the conventions fix them) or
recomputed independently.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vpq_jax as vq
from vpq_jax._cli._main import main
from vpq_jax._exact import _sweep
from vpq_jax._soft import _finish as _soft

EMPTY = {"entropy": 0.0, "entropy_background": 0.0, "kl": np.inf, "heuristic": 0.0}


def _plane():
    v = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]
    return vq.load_mesh((v, [[0, 1, 2], [0, 2, 3]]), name="plane")


def _triangle():
    return vq.load_mesh(([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0, 1, 2]]))


def _fan():
    """An irregular flat polygon at z = 0: 8 triangles of unequal areas around (0.1, -0.2)."""
    ang = np.array([0.3, 1.1, 1.7, 2.6, 3.2, 4.0, 4.9, 5.6])
    rad = np.array([1.0, 0.6, 1.4, 0.8, 1.2, 0.5, 1.6, 0.9])
    rim = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros(8)], axis=1)
    v = np.concatenate([[[0.1, -0.2, 0.0]], rim])
    f = [[0, 1 + i, 1 + (i + 1) % 8] for i in range(8)]
    return vq.load_mesh((v, f), name="fan")


@pytest.fixture(scope="module")
def plane():
    return _plane()


@pytest.fixture(scope="module")
def fan():
    return _fan()


@pytest.fixture(scope="module")
def fan_model(fan):
    return vq.SoftModel.build(fan, samples=162, points=3000)


def _eyes(mesh, elevations_deg, azimuth=0.4, factor=3.0):
    el = np.radians(np.asarray(elevations_deg, np.float64))
    d = np.stack([np.cos(el) * np.cos(azimuth), np.cos(el) * np.sin(azimuth), np.sin(el)], 1)
    return mesh.center + factor * mesh.radius * d


# -- measures and the exact pass ------------------------------------------------------


def test_measures_of_a_view_that_sees_nothing():
    # closed forms of the conventions; +0.0, not -0.0 (which prints as "-0.0")
    a, areas = jnp.zeros(4), jnp.arange(1.0, 5.0)
    assert vq.entropy(a) == 0.0 and not np.signbit(vq.entropy(a))
    assert vq.entropy(a, 4 * jnp.pi) == 0.0 and not np.signbit(vq.entropy(a, 4 * jnp.pi))
    assert vq.kl(a, areas) == np.inf
    assert vq.heuristic(jnp.zeros(4, int), 64) == 0.0
    # one face only: H = 0 too, +0.0
    assert not np.signbit(vq.entropy(jnp.array([0.0, 2.0, 0.0, 0.0])))


def test_empty_views_are_left_out_of_mixtures_and_vmi():
    # reference: the same sets without the empty view (p(v) = 0: it changes nothing else)
    areas = jnp.array([1.0, 2.0, 3.0])
    seen = jnp.array([[1.0, 0.0, 2.0], [0.0, 3.0, 1.0]])
    with_empty = jnp.concatenate([seen, jnp.zeros((1, 3))])
    assert vq.mixture_kl(with_empty, areas) == pytest.approx(float(vq.mixture_kl(seen, areas)))
    w = jnp.array([1.0, 3.0, 5.0])
    ref = vq.mixture_kl(seen, areas, w[:2])
    assert vq.mixture_kl(with_empty, areas, w) == pytest.approx(float(ref))
    assert vq.mixture_kl(jnp.zeros((2, 3)), areas) == np.inf
    i = np.asarray(vq.vmi(with_empty))
    np.testing.assert_allclose(i[:2], np.asarray(vq.vmi(seen)), rtol=1e-12)
    assert i[2] == np.inf  # minimised: the empty view is the worst, not the best (0)


def test_edge_on_view_is_empty_not_an_error(plane):
    # the eye in the plane z = 0: every ray is parallel to the mesh (was EmptyViewError)
    view = vq.exact_view(plane, [3.0 * plane.radius, 0.0, 0.0], resolution=32)
    assert not view.pixel_counts.any() and view.background == 4 * np.pi
    # an empty view is exactly empty: its values carry no error
    errors = {"entropy_error": 0.0, "entropy_background_error": 0.0, "kl_error": 0.0}
    assert vq.view_measures(plane, view) == {**EMPTY, "visible_faces": 0, **errors}


def test_sweep_with_an_edge_on_view_ranks_it_worst():
    # 43 Fibonacci views: view 21 lies at z = 0, in the triangle's plane. Every other view
    # sees the one face: entropy 0 (a tie with the empty view), KL 0, heuristic > 0
    tri = _triangle()
    dirs = vq.sphere_points(43)
    assert dirs[21, 2] == 0.0
    sweep = vq.exact_sweep(tri, vq.viewpoints(tri, dirs), resolution=32)
    empty = sweep["visible_faces"] == 0
    assert np.flatnonzero(empty).tolist() == [21]
    for name, value in EMPTY.items():
        assert sweep[name][21] == value
        assert np.all(np.isfinite(sweep[name][~empty]))
        maximise = vq.MAXIMISE[name]
        order = _sweep.ranking(sweep[name], maximise, empty)
        assert order[-1] == 21 and _sweep.worst_index(sweep[name], maximise, empty) == 21
        assert _sweep.best_index(sweep[name], maximise, empty) != 21
    assert np.all(sweep["kl"][~empty] < 1e-6)  # one face: p = q


def test_ranking_orders_values_then_nan_then_empty_views():
    v = np.array([0.0, 2.0, np.nan, 2.0, 0.0, 1.0])
    empty = np.array([True, False, False, False, False, False])
    # maximise: 2 (index 1, then 3), 1, 0 (index 4), NaN, then the empty view
    assert _sweep.ranking(v, True, empty).tolist() == [1, 3, 5, 4, 2, 0]
    assert _sweep.ranking(v, False, empty).tolist() == [4, 5, 1, 3, 2, 0]
    assert _sweep.worst_index(v, True, empty) == 0 and _sweep.worst_index(v, True) == 2
    assert _sweep.worst_index(v, False) == 2 and _sweep.worst_index(v[[0, 1, 3]], False) == 1
    assert _sweep.best_index(v, True) == 1 and _sweep.best_index(v, False) == 0


# -- the soft model -------------------------------------------------------------------


def test_fade_of_faint_views_closed_form():
    # a = (1, 3) scaled to s0; q = (1/2, 1/2). With n = s0 px pixels, w = n (2 - n) below
    # one pixel: H -> w H and KL -> KL - log w; from one pixel on, unchanged
    p = np.array([0.25, 0.75])
    h = -(p * np.log(p)).sum()
    d = (p * np.log(p / 0.5)).sum()
    names = ("entropy", "kl", "entropy_background")
    for s0, px, w in ((1e-3, 500.0, 0.75), (1e-3, 1000.0, 1.0), (1e-3, 1e6, 1.0)):
        a = s0 * p
        sums = jnp.array([a.sum(), (a * np.log(a)).sum(), (a * np.log(0.5)).sum()])
        out = _soft.finish(sums, names, jnp.asarray(px))
        assert float(out["entropy"]) == pytest.approx(w * h, rel=1e-9)
        assert float(out["kl"]) == pytest.approx(d - np.log(w), rel=1e-9)
        # H_0 = -(a_0 log a_0 + sum a log a) / 4 pi + log 4 pi, not faded (-> 0 by itself)
        a0 = 4 * np.pi - s0
        ref = np.log(4 * np.pi) - (a0 * np.log(a0) + (a * np.log(a)).sum()) / (4 * np.pi)
        assert float(out["entropy_background"]) == pytest.approx(ref, rel=1e-6)
    out = _soft.finish(jnp.zeros(3), names, jnp.asarray(1e6))
    assert {k: float(v) for k, v in out.items()} == {k: EMPTY[k] for k in names}


@pytest.mark.parametrize("backend", ["jax", "kernel"])
def test_soft_measures_fall_to_the_empty_values_at_edge_on(fan, fan_model, backend):
    # elevations from exactly edge-on to 1 degree: the soft KL falls monotonically from
    # +inf, the soft entropy rises from 0 (before the fix: KL 0 and H 0 at 0 degrees, the
    # shape's values just above)
    el = [0.0, 1e-5, 1e-4, 1e-3, 5e-3, 0.1, 1.0]
    s = fan_model.sweep(jnp.asarray(_eyes(fan, el), jnp.float32), backend=backend)
    kl, h = np.asarray(s["kl"]), np.asarray(s["entropy"])
    assert kl[0] == np.inf and h[0] == 0.0
    assert s["heuristic"][0] == 0.0 and s["entropy_background"][0] == 0.0
    assert np.all(np.diff(kl) < 0) and np.all(np.diff(h) > 0)
    assert kl[1] > 10 * kl[-1]  # at 1e-5 degrees the view covers ~1e-7 pixels


def test_soft_kl_minimum_of_a_flat_mesh_is_not_edge_on(fan, fan_model):
    # 162 icosphere views, 16 of them exactly in the fan's plane: the soft KL's global
    # minimum is the view from above or below (perspective distorts p least there), not
    # an edge-on view; the edge-on views are the maximum (+inf)
    dirs = vq.sphere_points(162, "icosphere")
    eyes = vq.viewpoints(fan, dirs)
    kl = np.asarray(fan_model.sweep(jnp.asarray(eyes, jnp.float32))["kl"])
    edge_on = dirs[:, 2] == 0.0
    assert edge_on.sum() == 16
    assert np.all(kl[edge_on] == np.inf) and np.all(np.isfinite(kl[~edge_on]))
    assert abs(dirs[int(np.argmin(kl)), 2]) > 0.9


@pytest.mark.parametrize("el", [0.0, 1e-6, 1e-3, 0.5], ids=["edge-on", "1e-6", "1e-3", "0.5"])
def test_soft_gradients_finite_at_empty_and_faint_views(fan, fan_model, el):
    from vpq_jax._soft._backend import _host

    eye = jnp.asarray(_eyes(fan, [el])[0], jnp.float32)
    for name in ("kl", "entropy", "entropy_background", "heuristic"):
        g = jax.grad(lambda e, n=name: fan_model.measure(e, n))(eye)
        assert np.all(np.isfinite(np.asarray(g))), name
    token = _host.register(fan_model)  # the host search's sums and derivatives
    c, r = fan_model.center, fan_model.radius

    def host_kl(e):
        local = (e - c) / r
        px, _ = _soft.pixel_scale(local, fan_model.resolution)
        return _soft.finish(_host.model_sums(token, local), ("kl", "entropy"), px)["kl"]

    assert np.all(np.isfinite(np.asarray(jax.grad(host_kl)(eye))))
    assert (host_kl(eye) == np.inf) == (el == 0.0)


# -- search and selection -------------------------------------------------------------


def test_select_on_a_flat_plane_never_picks_an_empty_view(plane):
    # 42 icosphere candidates, 8 of them edge-on (+inf); before the fix the first pick was
    # edge-on (soft KL 0) and the exact re-score raised EmptyViewError
    model = vq.SoftModel.build(plane, samples=162, points=2000)
    sel = vq.select_views(plane, 3, model=model, candidates=42, resolution=32)
    assert len(sel.eyes) == 3 and np.all(np.isfinite(sel.exact_values))
    for e in sel.eyes:
        assert vq.exact_view(plane, e, resolution=32).pixel_counts.sum() > 0
    assert abs(sel.directions[0, 2]) > 0.9  # from above or below: p = q, KL ~ 0
    assert np.all(np.isfinite(sel.kl_curve)) and np.all(np.isfinite(sel.exact_kl_curve))


def test_select_raises_when_no_candidate_sees_the_mesh():
    # a triangle in the plane through the centre and both Fibonacci candidates of count 2
    d = vq.sphere_points(2)
    n = np.cross(d[0], d[1])
    u = d[0]
    w = np.cross(n, u) / np.linalg.norm(np.cross(n, u))
    tri = vq.load_mesh(([-u - 0.5 * w, u - 0.5 * w, w], [[0, 1, 2]]))
    tri_dirs = (vq.viewpoints(tri, d) - tri.center) / (3 * tri.radius)
    assert np.allclose(tri_dirs @ n, 0.0, atol=1e-12)
    model = vq.SoftModel.build(tri, samples=64, points=500)
    with pytest.raises(vq.EmptyViewError, match="none of the 2 candidate views sees the mesh"):
        vq.select_views(tri, 1, model=model, candidates=2, resolution=16)


@pytest.mark.parametrize("measure", ["vmi", "kl"])
def test_best_view_on_a_flat_plane_sees_it(plane, measure):
    model = vq.SoftModel.build(plane, samples=162, points=2000)
    res = vq.best_view(plane, measure, model=model, starts=4, coarse=43, resolution=32)
    assert res.exact["visible_faces"] == 2 and np.isfinite(res.exact_value)
    assert np.isfinite(res.value)


def test_best_view_entropy_ties_never_pick_an_empty_view():
    # a triangle: every view has entropy 0. Coarse Fibonacci 3 has its middle view in the
    # triangle's plane; all three are starts and re-scored: the empty one must not win
    tri = _triangle()
    model = vq.SoftModel.build(tri, samples=64, points=500)
    res = vq.best_view(
        tri, "entropy", model=model, starts=3, coarse=3, rescore=3, separation=0.1,
        resolution=16,
    )  # fmt: skip
    assert res.exact["visible_faces"] == 1 and res.exact_value == 0.0
    assert np.any(np.all(np.isclose(res.candidate_eyes, res.coarse_eyes[1]), axis=1))


def test_best_view_raises_when_no_candidate_sees_the_mesh(plane):
    # Fibonacci 1: a single coarse view, in the plane z = 0
    model = vq.SoftModel.build(plane, samples=64, points=500)
    with pytest.raises(vq.EmptyViewError, match="none of the .* candidate views sees the mesh"):
        vq.best_view(plane, "kl", model=model, starts=1, coarse=1, resolution=16)


def test_camera_path_through_an_edge_on_keyframe_is_optimised(plane):
    # the middle keyframe lies in the plane z = 0: its soft KL is +inf (null) and its
    # exact view empty, but the objective stays finite and the other frames move
    # (before: EmptyViewError from the exact re-score; with +inf alone BFGS stood still)
    model = vq.SoftModel.build(plane, samples=162, points=2000)
    r = 3.0 * plane.radius
    keys = np.array([[0.0, 0.5, 3.0], [3.0, 0.0, 0.0], [0.0, -3.0, 0.5]]) * r / 3.0
    res = vq.camera_path(
        plane, keyframes=keys, frames=12, closed=False, max_steps=15, model=model,
        resolution=16, exact_initial=True,
    )  # fmt: skip
    k = res.key_frames[1]
    assert res.soft[k] == np.inf and res.exact["visible_faces"][k] == 0
    assert np.all(np.isfinite(np.delete(res.soft, k)))
    w = {f: getattr(res.weights, f) for f in ("quality", "coverage", "smooth", "speed", "returns")}
    before = sum(v * res.initial_terms[f] for f, v in w.items())
    after = sum(v * res.terms[f] for f, v in w.items())
    assert np.isfinite(before) and after < before
    assert np.all(np.isfinite(res.eyes))


# -- the command line -----------------------------------------------------------------


def _strict(text: str):
    """json.loads that refuses the non-standard Infinity and NaN."""

    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("flat")
    out = {}
    for name, mesh in (("plane", _plane()), ("tri", _triangle()), ("fan", _fan())):
        lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in mesh.vertices]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
        (d / f"{name}.obj").write_text("\n".join(lines) + "\n")
        out[name] = str(d / f"{name}.obj")
    return out


def test_batch_select_on_a_flat_mesh(files, tmp_path):
    # before the fix: an error row (EmptyViewError: the selection picked an edge-on view)
    out = tmp_path / "r.jsonl"
    res = vq.batch(
        [files["plane"]], out, select=2, starts=2, coarse=43, max_steps=20, resolution=32,
        samples=64, candidates=42, workers=0, progress=False,
    )  # fmt: skip
    assert (res.ok, res.error) == (1, 0)
    for row in vq.read_results(out):
        assert row["exact_visible_faces"] >= 1 and np.isfinite(row["exact_value"])
        assert len(row["selected_view_kl"]) == 2 and np.all(np.isfinite(row["selected_view_kl"]))


def test_cli_measure_edge_on(files, capsys):
    assert main(["measure", files["plane"], "--eye", "3,0,0", "--resolution", "32", "--json"]) == 0
    out, err = capsys.readouterr()
    rec = _strict(out)
    assert {k: rec[k] for k in EMPTY} == {**EMPTY, "kl": None} and rec["visible_faces"] == 0
    assert err == ""


def test_cli_sphere_with_an_edge_on_view(files, tmp_path, capsys):
    out = tmp_path / "s"
    argv = ["sphere", files["tri"], "--views", "43", "--resolution", "32", "--quiet"]
    assert main([*argv, "--out", str(out)]) == 0
    rec = _strict((out / "sphere.json").read_text())
    assert rec["empty_views"] == 1 and rec["measures"]["kl"][21] is None
    assert rec["worst_index"] == 21 and rec["best_index"] != 21
    assert "worst kl = inf at view 21" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["sphere", "{plane}", "--views", "1", "--resolution", "16"],
        ["verify", "{plane}", "--views", "1", "--resolution", "16", "--samples", "64"],
    ],
    ids=["sphere", "verify"],
)
def test_cli_where_no_view_sees_the_mesh(files, tmp_path, capsys, argv):
    out = tmp_path / "none"
    argv = [a.format(plane=files["plane"]) for a in argv]
    assert main([*argv, "--quiet", "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        "vpq: error: none of the 1 views sees the mesh (a flat mesh seen edge-on from every "
        "view?); use more --views\n"
    )
    assert not out.exists()


def test_cli_verify_flat_mesh(files, tmp_path, capsys):
    out = tmp_path / "v"
    argv = ["verify", files["fan"], "--views", "43", "--resolution", "32", "--samples", "64"]
    assert main([*argv, "--quiet", "--out", str(out)]) == 0
    rec = _strict((out / "verify.json").read_text())
    assert rec["exact"]["visible_faces"][21] == 0 and rec["exact"]["kl"][21] is None
    assert rec["soft"]["kl"][21] is None  # exactly edge-on: the soft view is empty too
    assert rec["stats"]["kl"]["rho"] > 0.5
    assert capsys.readouterr().err == ""
