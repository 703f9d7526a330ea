"""The mask builder (`_soft._masks`): every ray cast gives the masks of the plain per-eye
computation; the adaptive build casts fewer rays and gets almost every entry right."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._soft import _mask_kernels, _masks
from vpq_jax._soft._model import sample_directions
from vpq_jax._soft._occlusion import LEVELS, MaskBuilder, is_closed


def _build(mesh, eyes, order, closed, count, seed, reach, threads, rays):
    """Front and back masks of ``eyes`` in their order, filled, and what they cost (every
    level of `_masks.MaskBuild`, as `SoftModel.build` runs it without ``min_samples``; the
    small faces sampled at their corners, as the search model does)."""
    with _masks.MaskBuild(
        mesh, eyes, order, closed, count, seed, threads, rays, corners=True
    ) as build:
        for lo, hi in _masks.levels(len(eyes)):
            build.cast(lo, hi, reach)
        front, back = build.masks(len(eyes), reach)
        rows = np.argsort(build.seq)
        return front[rows], back[rows], build.stats


def _scene() -> vq.Mesh:
    """A box behind a thin wall, a ball and an open floor (two triangles): an open mesh
    with occlusion."""
    move = trimesh.transformations.translation_matrix
    floor = trimesh.Trimesh([[-2, -2, -0.6], [2, -2, -0.6], [2, 2, -0.6], [-2, 2, -0.6]],
                            [[0, 1, 2], [0, 2, 3]])  # fmt: skip
    parts = [
        trimesh.creation.box((1.0, 1.0, 1.0)),
        trimesh.creation.box((3.0, 0.1, 2.0), move((0, 1.2, 0))),
        trimesh.creation.icosphere(2, 0.4).apply_translation((1.2, -1.0, 0.0)),
        floor,
    ]
    return vq.load_mesh(trimesh.util.concatenate(parts))


def _reference(mesh, eyes, order, closed, count, reach):
    """The masks by the rule of `_occlusion`'s docstring, from `MaskBuilder.visible_fraction`
    per eye and numpy (an independent computation of the same definition), with each
    face's points of `_masks.mask_points` as its own copies."""
    pts, _, starts, cols = _masks.mask_points(mesh, count, 0)
    owner = np.repeat(np.arange(mesh.num_faces), np.diff(starts))
    builder = MaskBuilder(mesh, pts[cols], owner, closed)
    rows = [builder.visible_fraction(e) for e in eyes]
    vis = np.rint(np.stack([r[0] for r in rows]) * LEVELS).astype(np.uint8)[:, order]
    facing = np.stack([r[1] for r in rows])[:, order]
    out = []
    for sign in (1.0,) if closed else (1.0, -1.0):
        s = sign * facing
        measured = s > 0
        near = measured & (s < reach)
        fill = np.where(
            near.sum(0) > 0,
            np.where(near, vis, 0).sum(0) / np.maximum(near.sum(0), 1),
            np.where(measured, vis, 0).sum(0) / np.maximum(measured.sum(0), 1),
        )
        out.append(np.where(measured, vis, np.rint(fill).astype(np.uint8)))
    return out


@pytest.mark.parametrize(
    "closed_mesh, count",
    [(True, 4096), (True, 512), (False, 4096)],
    ids=["closed", "closed-corners", "open-mixed"],
)
def test_every_ray_gives_the_reference_masks(closed_mesh: bool, count: int) -> None:
    """The torus's 2048 faces have 2 points each at 4096 and are sampled at their corners
    at 512; the scene's ball at its corners, its boxes, wall and floor at their own
    points."""
    tm = trimesh.creation.torus(1.0, 0.4) if closed_mesh else None
    mesh = vq.load_mesh(tm) if closed_mesh else _scene()
    closed = is_closed(mesh)
    assert closed == closed_mesh
    pts, _, starts, cols = _masks.mask_points(mesh, count, 0)
    shared = len(np.unique(cols)) < len(cols)  # some faces share corner points
    assert shared == (count == 512 or not closed_mesh)
    eyes = 3.0 * sample_directions(200)
    order = np.random.default_rng(1).permutation(mesh.num_faces)
    reach = 0.4
    front, back, stats = _build(mesh, eyes, order, closed, count, 0, reach, 2, "all")
    ref = _reference(mesh, eyes, order, closed, count, reach)
    np.testing.assert_array_equal(front, ref[0])
    if closed:
        assert back.shape == (len(eyes), 0)
    else:
        np.testing.assert_array_equal(back, ref[1])
    assert stats.rays == stats.pairs > 0


def test_rays_cast_in_chunks_give_the_same_masks(monkeypatch) -> None:
    """A chunk of 97 rays (a view of the scene needs hundreds) against one chunk a view:
    the same masks and rays, bit for bit."""
    mesh = _scene()
    eyes = 3.0 * sample_directions(100)
    args = (mesh, eyes, np.arange(mesh.num_faces), False, 4096, 0, 0.4, 2, "adaptive")
    whole = _build(*args)
    monkeypatch.setattr(_masks, "RAY_CHUNK", 97)
    chunked = _build(*args)
    np.testing.assert_array_equal(whole[0], chunked[0])
    np.testing.assert_array_equal(whole[1], chunked[1])
    assert whole[2] == chunked[2]


def test_fine_faces_are_sampled_at_a_cover_of_their_corners() -> None:
    """A fine sphere (5120 faces, 2562 vertices) at a density of 1024 points: every face
    has one to three corners among the points, which are vertices, and there are about a
    third as many as vertices (each covers up to six faces)."""
    mesh = vq.load_mesh(trimesh.creation.icosphere(4))
    pts, _, starts, cols = _masks.mask_points(mesh, 1024, 0)
    lens = np.diff(starts)
    assert lens.min() >= 1 and lens.max() <= 3
    assert 5120 / 6 <= len(pts) < 0.5 * 2562, len(pts)
    corners = mesh.local(mesh.vertices[mesh.faces])  # (faces, 3, 3)
    owner = np.repeat(np.arange(mesh.num_faces), lens)
    gap = np.linalg.norm(corners[owner] - pts[cols][:, None, :], axis=2).min(axis=1)
    assert gap.max() < 1e-12  # each face's points are corners of that face


@pytest.mark.parametrize("closed_mesh", [True, False], ids=["closed", "open"])
def test_adaptive_masks_cast_fewer_rays_and_agree(closed_mesh: bool) -> None:
    mesh = vq.load_mesh(trimesh.creation.torus(1.0, 0.4)) if closed_mesh else _scene()
    closed = is_closed(mesh)
    eyes = 3.0 * sample_directions(400)
    order = np.arange(mesh.num_faces)
    reach = 1.5 * 3.0 * np.sqrt(4 * np.pi / 400)
    args = (mesh, eyes, order, closed, 8192, 0, reach, 2)
    f_all, b_all, s_all = _build(*args, "all")
    f_ad, b_ad, s_ad = _build(*args, "adaptive")
    assert s_ad.pairs == s_all.pairs
    assert s_ad.rays < 0.6 * s_all.rays, (s_ad.rays, s_all.rays)  # measured: 0.47, 0.45
    # Measured (torus, scene), with the grazing guard band at half the fill's
    # (`_masks.CAST_BAND`): 1.4 %, 1.3 % of the entries differ from casting every ray,
    # by 0.10, 0.11 levels of 255 on average; at the whole band 0.03 %, 0.14 % and 0.05,
    # 0.07 levels; without the band 4.0 %, 1.6 % and 0.24, 0.12 levels.
    wrong = np.mean(f_ad != f_all)
    assert wrong < 0.025, wrong
    assert np.abs(f_ad.astype(int) - f_all).mean() < 0.2
    if not closed:
        assert np.mean(b_ad != b_all) < 0.025


def test_coarse_to_fine_order_and_levels() -> None:
    dirs = sample_directions(500)
    seq = _masks.coarse_to_fine(dirs)
    assert sorted(seq.tolist()) == list(range(500))
    assert _masks.levels(500) == [(0, 125), (125, 250), (250, 500)]
    assert [hi for _, hi in _masks.levels(2562, 642)] == [81, 161, 321, 642, 1284, 2562]
    assert [_masks.coarse_min(p) for p in (8192, 10**5, 1310720, 10**8)] == [80, 80, 20, 20]
    assert [hi for _, hi in _masks.levels(300, 300, 20)] == [38, 75, 150, 300]
    # every prefix is spread: the largest gap of the first 63 directions is near the
    # spacing of 63 evenly spread ones (a random choice would leave holes twice as wide)
    first = dirs[seq[:63]]
    gap = np.arccos(np.clip((dirs @ first.T).max(axis=1), -1, 1)).max()
    assert gap < 1.5 * np.sqrt(4 * np.pi / 63), gap


def test_masks_are_aligned_for_the_model() -> None:
    a = _masks.aligned_zeros((7, 13))
    assert a.shape == (7, 13) and a.dtype == np.uint8 and not a.any()
    assert a.ctypes.data % _masks.ALIGN == 0


def test_unknown_rays_option_is_an_error() -> None:
    mesh = vq.load_mesh(trimesh.creation.box())
    with pytest.raises(ValueError, match="rays must be one of"):
        vq.SoftModel.build(mesh, samples=20, rays="some")


def test_rank_correlation_is_spearmans_rho() -> None:
    from scipy.stats import spearmanr

    from vpq_jax._soft._model import rank_correlation

    rng = np.random.default_rng(3)
    a = rng.normal(size=200)
    b = a + 0.5 * rng.normal(size=200)
    assert rank_correlation(a, b) == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)
    assert rank_correlation(a, np.full(200, 2.0)) == 1.0  # constant values agree


def test_refining_build_stops_where_the_ranking_settles() -> None:
    """A box's views rank alike at 321 and 642 sample views (no occlusion: the masks are
    exact), so a refining build from 642 stops there; without min_samples it takes all."""
    mesh = vq.load_mesh(trimesh.creation.box((1.0, 2.0, 3.0)))
    refined = vq.SoftModel.build(mesh, samples=2562, min_samples=642, points=2048)
    assert refined.front_masks.shape == (642, 12)
    assert refined.sample_dirs.shape == (642, 3)
    full = vq.SoftModel.build(mesh, samples=2562, points=2048)
    assert full.front_masks.shape == (2562, 12)
    # the same coarse-to-fine order: its first 642 sample views are the refined model's
    np.testing.assert_array_equal(
        np.asarray(full.sample_dirs[:642]), np.asarray(refined.sample_dirs)
    )


def test_a_build_whose_first_level_is_its_last_compares_nothing(monkeypatch) -> None:
    """With min_samples = samples (the search model of a mesh of millions of faces) the
    model is returned whatever a comparison would say: no coarser model is assembled and
    no sweep is run, and the masks are those of the build without min_samples (the
    unmeasured entries are refilled from the measured ones, whatever filled them before)."""
    from vpq_jax._soft import _model

    mesh = vq.load_mesh(trimesh.creation.box((1.0, 2.0, 3.0)))
    full = vq.SoftModel.build(mesh, samples=300, points=2048)
    calls = []
    assemble = _model._assemble
    monkeypatch.setattr(_model, "_assemble", lambda *a: calls.append(a[2]) or assemble(*a))
    monkeypatch.setattr(_model, "_world_sweep", lambda *a: pytest.fail("swept"))
    once = vq.SoftModel.build(mesh, samples=300, min_samples=300, points=2048)
    assert calls == [300]
    np.testing.assert_array_equal(np.asarray(once.front_masks), np.asarray(full.front_masks))


def _closed_cases() -> dict[str, trimesh.Trimesh]:
    box = trimesh.creation.box()
    move = trimesh.transformations.translation_matrix
    flipped = box.copy()
    flipped.invert()
    one_flip = box.copy()
    f = one_flip.faces.copy()
    f[0] = f[0, ::-1]
    doubled = trimesh.Trimesh(box.vertices, np.concatenate([box.faces, box.faces[:1]]))
    soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3))
    return {
        "box": box,
        "torus": trimesh.creation.torus(1.0, 0.4),
        "two boxes": trimesh.util.concatenate([box, box.copy().apply_transform(move((3, 0, 0)))]),
        "box of separate triangles": soup,  # closed once coincident vertices merge
        "open box": trimesh.Trimesh(box.vertices, box.faces[1:]),
        "inside out": flipped,
        "one face flipped": trimesh.Trimesh(box.vertices, f),
        "a face twice": doubled,
    }


@pytest.mark.parametrize("name", list(_closed_cases()))
def test_is_closed_agrees_with_trimesh(name: str) -> None:
    """`is_closed` against trimesh's own watertight, winding and volume tests (an
    independent implementation) on closed and broken surfaces."""
    tm = _closed_cases()[name]
    merged = trimesh.Trimesh(tm.vertices, tm.faces, process=True)
    expect = bool(merged.is_watertight and merged.is_winding_consistent and merged.volume > 0)
    assert expect == (name in ("box", "torus", "two boxes", "box of separate triangles"))
    assert is_closed(vq.load_mesh(tm)) == expect


def test_top_regret_is_the_other_models_loss_at_ones_best() -> None:
    from vpq_jax._soft._model import converged, top_regret

    a = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    b = np.array([0.0, 1.0, 2.0, 4.0, 3.9])  # the top two swapped, by 0.1 of 4
    assert top_regret(a, b, maximise=True) == pytest.approx(0.1 / 4.0)
    assert top_regret(b, a, maximise=True) == pytest.approx(1.0 / 4.0)
    assert top_regret(a, -a, maximise=False) == pytest.approx(1.0)  # best by a is worst by -a
    assert top_regret(a, np.ones(5), maximise=True) == 0.0
    # entropy is maximised: the ranks agree to rho = 0.9, but by a the best of b is a
    # quarter of the range from a's best
    assert not converged({"entropy": a}, {"entropy": b}, rho=0.5)
    assert converged({"entropy": a}, {"entropy": a + 1e-3}, rho=0.99)
    assert converged({"kl": a}, {"kl": b}, rho=0.5)  # minimised: both best at 0


def test_unique_rows_is_numpys_unique_by_rows() -> None:
    """`unique_rows` against ``np.unique(axis=0, return_inverse=True)`` (the reference it
    replaces) on rows with many repeats, signed zeros and one column constant."""
    from vpq_jax._geometry._sorting import unique_rows

    rng = np.random.default_rng(5)
    a = rng.integers(-3, 4, size=(5000, 3)).astype(np.float64)
    a[:, 1] *= 0.5
    a[::7, 2] = -0.0
    a[:, 0] = np.where(a[:, 0] == 0, 0.0, a[:, 0])
    want, want_inv = np.unique(a, axis=0, return_inverse=True)
    got, got_inv = unique_rows(a)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_inv, want_inv.reshape(-1))
    ints = rng.integers(0, 50, size=(300, 3))
    np.testing.assert_array_equal(unique_rows(ints)[0], np.unique(ints, axis=0))
    assert unique_rows(np.zeros((0, 3)))[0].shape == (0, 3)


def test_corner_normals_are_numpys_sums() -> None:
    """`_mask_kernels.corner_normals` against its numpy definition (np.bincount of area x
    normal over the faces' corners, corner 0 of every face first), bit for bit, with a
    vertex whose faces cancel (NaN)."""
    rng = np.random.default_rng(3)
    at = rng.integers(0, 40, size=(300, 3))
    at[0] = [5, 6, 7]
    at[1] = [5, 8, 9]  # vertex 5: two opposite faces of equal area, and nothing else
    at[2:][np.isin(at[2:], [5])] = 10
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    normals[1] = -normals[0]
    areas = rng.random(300)
    areas[1] = areas[0]
    faces = np.arange(300)
    cover = np.unique(at)
    weighted = normals * areas[:, None]
    flat, w = at.T.reshape(-1), np.tile(weighted, (3, 1))
    n = np.stack([np.bincount(flat, weights=w[:, c], minlength=41) for c in range(3)], 1)
    n = n[cover]
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        want = np.where(norm > 0, n / norm, np.nan)
    got = np.empty((len(cover), 3))
    _mask_kernels.corner_normals(at, normals, areas, faces, cover, got)
    assert np.isnan(got[cover == 5]).all()
    np.testing.assert_array_equal(got, want)


def _edges_pair_up_by_sorting(c: np.ndarray) -> bool:
    """The sort-based definition `_mesh_numba.edges_pair_up` replaces: no face with two
    equal corners, and the sorted directed edges equal their sorted reverses, with no
    value twice."""
    a, b = c.reshape(-1), c[:, [1, 2, 0]].reshape(-1)
    if np.any(a == b):
        return False
    n = np.int64(c.max()) + 1
    out, back = np.sort(a * n + b), np.sort(b * n + a)
    return not np.any(out[1:] == out[:-1]) and np.array_equal(out, back)


def test_edges_pair_up_as_sorting_says() -> None:
    from vpq_jax._geometry._mesh_numba import edges_pair_up

    sphere = trimesh.creation.icosphere(3).faces
    fan = np.array([[0, i, i + 1] for i in range(1, 60)] + [[0, 60, 1]])  # a 60-edge vertex
    cap = np.array([[61, i + 1, i] for i in range(1, 60)] + [[61, 1, 60]])
    cases = {
        "sphere": sphere,
        "flipped face": np.r_[sphere[:-1], sphere[-1:, ::-1]],
        "missing face": sphere[:-1],
        "duplicate face": np.r_[sphere, sphere[:1]],
        "doubled sheet": np.r_[sphere[:5], sphere[:5, ::-1]],
        "two equal corners": np.r_[sphere[:-1], [[3, 3, 4]]],
        "fan and cap": np.r_[fan, cap],  # closed, with two hubs past the insertion sort
        "fan only": fan,
    }
    rng = np.random.default_rng(0)
    for i in range(20):  # a sphere with faces relabelled, rotated and some reversed
        perm = rng.permutation(sphere.max() + 1)
        f = np.roll(perm[sphere], rng.integers(3), axis=1)
        f[rng.random(len(f)) < (0.002 if i % 2 else 0.0)] = f[:1, ::-1]
        cases[f"random {i}"] = f[rng.permutation(len(f))]
    for name, c in cases.items():
        c = np.ascontiguousarray(c, np.int64)
        want = _edges_pair_up_by_sorting(c)
        assert edges_pair_up(c, int(c.max()) + 1) == want, name
    assert edges_pair_up(np.ascontiguousarray(sphere, np.int64), len(sphere))
    assert not _edges_pair_up_by_sorting(np.ascontiguousarray(cases["flipped face"]))
    assert _edges_pair_up_by_sorting(np.ascontiguousarray(cases["fan and cap"], np.int64))
