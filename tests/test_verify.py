"""`verify` (soft model against the exact pass), its statistics, its JSON and picture, and
``vpq verify``.

Tolerances come from measured runs (views 32, resolution 128, samples 162, points 4000,
float32 model): the convex ellipsoid gave rho 0.997 (entropy) / 0.999 (KL) and median
relative errors 5.0e-4 / 2.1e-3; the box-on-plate scene rho 0.998 / 0.979 and 6.0e-3 /
1.1e-2. Each threshold has a few times headroom, and each is shown to fail for a model with
broken visibility (no back-face culling; no occlusion), so the checks can fail. These runs
pin the exact pass at 128² (its convergence is not what they test); the default, converged
exact values are tested against closed forms on the convex ellipsoid.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._cli._main import main
from vpq_jax._exact._sweep import ERROR_MEASURES, MAXIMISE
from vpq_jax._plot._sphere import plot_error_band, plot_verify
from vpq_jax._search._verify import VERIFY_MEASURES, agreement

matplotlib.use("Agg")

OPTIONS = dict(views=32, resolution=128)
MODEL = dict(samples=162, points=4000)


@pytest.fixture(scope="module")
def ellipsoid():
    # convex and closed; an ellipsoid rather than the round icosphere, whose entropy is
    # nearly the same from every side (its rank order over views is pixel noise)
    mesh = trimesh.creation.icosphere(2)
    mesh.apply_scale([1.0, 0.6, 0.35])
    return vq.load_mesh(mesh, name="ellipsoid")


@pytest.fixture(scope="module")
def scene():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    plate = trimesh.creation.box((3.0, 0.1, 3.0))
    plate.apply_translation([0.0, -0.6, 0.0])
    return vq.load_mesh(trimesh.util.concatenate([box, plate]), name="scene")  # occlusion


@pytest.fixture(scope="module")
def ellipsoid_run(ellipsoid):
    model = vq.SoftModel.build(ellipsoid, resolution=OPTIONS["resolution"], **MODEL)
    return model, vq.verify(ellipsoid, model=model, **OPTIONS)


@pytest.fixture(scope="module")
def scene_run(scene):
    model = vq.SoftModel.build(scene, resolution=OPTIONS["resolution"], **MODEL)
    return model, vq.verify(scene, model=model, errors=False, **OPTIONS)


def _broken_stats(model, mesh, report, **changes) -> dict[str, dict[str, float]]:
    """Stats of ``model`` with fields replaced, against ``report``'s exact values."""
    bad = dataclasses.replace(model, **changes)
    eyes = jnp.asarray(vq.viewpoints(mesh, report.directions), jnp.float32)
    soft = bad.sweep(eyes)
    return {
        k: agreement(np.asarray(soft[k]), report.exact[k], maximise=MAXIMISE[k])
        for k in ("entropy", "kl")
    }


def _passes(stats, rho: float, entropy_rel: float, kl_rel: float) -> bool:
    return (
        stats["entropy"]["rho"] > rho
        and stats["kl"]["rho"] > rho
        and stats["entropy"]["median_rel"] < entropy_rel
        and stats["kl"]["median_rel"] < kl_rel
    )


def test_convex_mesh_soft_agrees_with_exact(ellipsoid, ellipsoid_run):
    model, report = ellipsoid_run
    assert _passes(report.stats, rho=0.98, entropy_rel=3e-3, kl_rel=1e-2), report.table()
    assert report.stats["entropy"]["regret_pct"] < 5 and report.stats["kl"]["regret_pct"] < 5
    # without back-face culling (open mesh, every face visible from every sample) the
    # same thresholds fail: measured rho 0.85, median relative errors 0.20 / 0.82
    full = jnp.full_like(model.front_masks, 255)
    assert not _passes(
        _broken_stats(model, ellipsoid, report, closed=False, front_masks=full, back_masks=full),
        rho=0.98,
        entropy_rel=3e-3,
        kl_rel=1e-2,
    )


def test_occluding_scene_soft_agrees_with_exact(scene, scene_run):
    model, report = scene_run
    assert _passes(report.stats, rho=0.95, entropy_rel=2e-2, kl_rel=3e-2), report.table()
    # masks that see every front face fully (no occlusion): measured rho 0.80 / 0.71,
    # median relative errors 0.066 / 0.078
    full = jnp.full_like(model.front_masks, 255)
    broken = _broken_stats(model, scene, report, front_masks=full, back_masks=full)
    assert not _passes(broken, rho=0.95, entropy_rel=2e-2, kl_rel=3e-2)


def test_small_mesh_search_model_keeps_its_accuracy(scene):
    # A mesh of fewer than 1024 faces gets 8 points a face on average in the search model
    # (`POINTS_PER_FACE`: 192 for this scene's 24, not 8192), and must still pass the
    # issue's bar against the converged exact values (rho >= 0.98, regret <= 1 % of the
    # range). Measured at 162 views: rho 0.998 / 0.992 (entropy / KL), regret 0 / 0;
    # with 8192 points 0.999 / 0.994, 0 / 0.
    from vpq_jax._search._best_view import _search_samples, build_model

    most, first = _search_samples(scene)
    assert vq.SoftModel.check(scene, samples=most, min_samples=first, corners=True)[1] == 192
    model = build_model(scene)
    report = vq.verify(scene, model=model, views=162, errors=False)
    for k in ("entropy", "kl"):
        assert report.stats[k]["rho"] >= 0.98, report.table()
        assert report.stats[k]["regret_pct"] <= 1.0, report.table()
    # the same bar fails without occlusion (every front face fully visible): measured
    # rho 0.82 / 0.73
    full = jnp.full_like(model.front_masks, 255)
    broken = _broken_stats(model, scene, report, front_masks=full, back_masks=full)
    assert min(broken[k]["rho"] for k in ("entropy", "kl")) < 0.98, broken


def test_report_contents(ellipsoid, ellipsoid_run):
    _, report = ellipsoid_run
    assert (report.mesh, report.faces, report.views) == ("ellipsoid", ellipsoid.num_faces, 32)
    assert (report.resolution, report.samples, report.kind) == (128, 162, "fibonacci")
    assert report.image_resolution == 128 and report.exact_label == "128² item buffer"
    assert report.directions.shape == (32, 3)
    assert set(report.stats) == set(VERIFY_MEASURES)
    for k in VERIFY_MEASURES:
        assert report.soft[k].shape == report.exact[k].shape == (32,)
    assert report.exact["visible_faces"].shape == (32,)
    # a pinned 128^2 item buffer's error estimate is its distance from the converged value
    # (plus that one's own): at 128^2 a few 1e-4 to 1e-3 of KL (measured median 2.2e-3)
    for k in ERROR_MEASURES:
        err = report.exact[f"{k}_error"]
        assert np.all(np.isfinite(err)) and np.median(err / np.abs(report.exact[k])) > 1e-4
        assert report.stats[k]["exact_rel_error"] == pytest.approx(
            np.median(err / np.abs(report.exact[k]))
        )
    assert "exact_rel_error" not in report.stats["heuristic"]  # defined on pixels
    t = report.timings
    assert all(t[k] > 0 for k in ("soft_first_call_s", "soft_sweep_s", "exact_sweep_s"))
    assert t["speedup_per_view"] == pytest.approx(t["exact_sweep_s"] / t["soft_sweep_s"])
    table = report.table().splitlines()
    assert len(table) == 2 + len(VERIFY_MEASURES)
    assert [row.split("|")[1].strip() for row in table[2:]] == list(VERIFY_MEASURES)
    assert [row.split("|")[-2].strip() == "—" for row in table[2:]] == [
        k not in ERROR_MEASURES for k in VERIFY_MEASURES
    ]


def test_json_round_trips(ellipsoid_run, tmp_path: Path):
    _, report = ellipsoid_run
    record = report.to_json()
    text = json.dumps(record, allow_nan=False)  # strict JSON: NaN would be None
    assert json.loads(text) == record
    again = vq.VerifyReport.from_json(json.loads(text))
    assert again.to_json() == record
    np.testing.assert_array_equal(again.soft["kl"], report.soft["kl"])
    np.testing.assert_array_equal(again.directions, report.directions)
    assert again.table() == report.table()
    plot_verify(again, tmp_path / "v.png", measure="entropy")
    assert matplotlib.pyplot.imread(tmp_path / "v.png").ndim == 3
    with pytest.raises(ValueError, match="unknown measure 'vmi'"):
        plot_verify(again, tmp_path / "bad.png", measure="vmi")
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("maximise", [True, False])
def test_agreement_closed_cases(maximise: bool):
    exact = np.array([0.3, 1.2, 0.7, 2.0, 1.5, 0.9])
    same = agreement(exact, exact.copy(), maximise=maximise)
    assert same["rho"] == pytest.approx(1.0)
    assert same["median_rel"] == same["p95_rel"] == same["regret_pct"] == 0.0
    assert same["soft_best"] == same["exact_best"] == (3 if maximise else 0)
    # a reversed ranking: the soft best is the exact worst, regret = the whole range
    reversed_ = agreement(-exact, exact, maximise=maximise)
    assert reversed_["rho"] == pytest.approx(-1.0)
    assert reversed_["regret_pct"] == pytest.approx(100.0)
    # soft 10 % high everywhere: the same ranking, relative error 0.1 at every view
    scaled = agreement(1.1 * exact, exact, maximise=maximise)
    assert scaled["rho"] == pytest.approx(1.0) and scaled["regret_pct"] == 0.0
    assert scaled["median_rel"] == pytest.approx(0.1) and scaled["p95_rel"] == pytest.approx(0.1)


def test_agreement_partial_regret_and_edge_cases():
    # the soft model picks view 1 (exact 8) where the exact best is 10, range 10 - 0: 20 %
    exact = np.array([10.0, 8.0, 0.0, 5.0])
    soft = np.array([1.0, 9.0, 0.0, 5.0])
    assert agreement(soft, exact, maximise=True)["regret_pct"] == pytest.approx(20.0)
    # exact 0: relative error 0 where soft is 0 too, inf otherwise
    st = agreement(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 2.0]), maximise=True)
    assert st["median_rel"] == 0.0 and st["p95_rel"] == np.inf
    # constant values: no rank correlation, no regret; non-finite views are left out
    flat = agreement(np.ones(5), np.ones(5), maximise=False)
    assert np.isnan(flat["rho"]) and flat["regret_pct"] == 0.0
    gap = agreement(np.array([1.0, np.nan, 3.0]), np.array([1.0, 2.0, 3.0]), maximise=True)
    assert gap["rho"] == pytest.approx(1.0) and gap["soft_best"] == 2
    with pytest.raises(ValueError, match="one shape"):
        agreement(np.ones(3), np.ones(4), maximise=True)


def _front_solid_angles(mesh, eye: np.ndarray) -> np.ndarray:
    """Closed form for a convex mesh seen whole: every face that faces ``eye`` is wholly
    visible, so its visible solid angle is its triangle's (Van Oosterom & Strackee 1983,
    written out here in float64 numpy), and every other face's is 0."""
    r = mesh.triangles - eye  # (F, 3, 3)
    a, b, c = r[:, 0], r[:, 1], r[:, 2]
    na, nb, nc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    triple = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (
        na * nb * nc
        + np.einsum("ij,ij->i", a, b) * nc
        + np.einsum("ij,ij->i", a, c) * nb
        + np.einsum("ij,ij->i", b, c) * na
    )
    omega = 2.0 * np.arctan2(np.abs(triple), den)
    facing = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles.mean(axis=1) - eye) < 0
    return np.where(facing, omega, 0.0)


def _kl_entropy(a: np.ndarray, areas: np.ndarray) -> tuple[float, float]:
    p = a / a.sum()
    q = areas / areas.sum()
    s = p > 0
    return float((p[s] * np.log(p[s] / q[s])).sum()), float(-(p[s] * np.log(p[s])).sum())


def test_default_exact_values_are_converged(ellipsoid, ellipsoid_run, tmp_path: Path):
    """verify's default is the converged exact pass: its KL and entropy are those of the
    closed form (the ellipsoid is convex and in the image whole) within their own error
    estimates, which the pinned 128^2 item buffer is not (measured: KL 2e-3 off)."""
    model, pinned = ellipsoid_run
    report = vq.verify(ellipsoid, model=model, views=8)
    assert (report.resolution, report.image_resolution) == ("auto", 512)
    eyes = vq.viewpoints(ellipsoid, report.directions)
    closed = np.array(
        [_kl_entropy(_front_solid_angles(ellipsoid, e), ellipsoid.face_areas) for e in eyes]
    )
    for col, k in enumerate(("kl", "entropy")):
        exact, err = report.exact[k], report.exact[f"{k}_error"]
        assert np.all(np.abs(exact - closed[:, col]) <= err), (k, exact - closed[:, col], err)
        assert np.all(err < 1e-4 * np.abs(exact))  # and the error bars are tight
    # the same views at 128^2 are further off
    coarse = vq.exact_sweep(ellipsoid, eyes, resolution=128, errors=False)
    assert np.median(np.abs(coarse["kl"] / closed[:, 0] - 1)) > 3e-4
    # the report keeps "auto" through its JSON, and its table shows the exact errors
    again = vq.VerifyReport.from_json(json.loads(json.dumps(report.to_json())))
    assert (again.resolution, again.image_resolution) == ("auto", 512)
    assert again.exact_label == "converged (heuristic: 512² image)"
    np.testing.assert_array_equal(again.exact["kl_error"], report.exact["kl_error"])
    plot_verify(again, tmp_path / "auto.png")
    assert matplotlib.pyplot.imread(tmp_path / "auto.png").ndim == 3


def test_error_band_is_the_exact_errors():
    """The band of `plot_error_band` rises to error / |exact| at each view, in the order of
    the exact values, and the dots are |soft - exact| / |exact| (closed-form inputs)."""
    import matplotlib.pyplot as plt

    exact = np.array([2.0, 1.0, 4.0])
    soft = np.array([2.2, 1.05, 4.0])  # the last view exact: left out of the log plot
    error = np.array([0.02, 0.001, 0.4])
    fig, ax = plt.subplots()
    plot_error_band(ax, exact, soft, error, measure="kl")
    (band,) = ax.collections[1:]  # the dots first, then the band
    top = band.get_paths()[0].vertices[:, 1].max()
    assert top == pytest.approx(0.1)  # 0.4 / 4
    dots = ax.collections[0].get_offsets()
    np.testing.assert_allclose(dots, [[0, 0.05], [1, 0.1]])  # order of exact: 1, 2 (4: 0)
    plt.close(fig)
    fig, ax = plt.subplots()
    plot_error_band(ax, exact, soft, None, measure="heuristic")
    assert len(ax.collections) == 1 and "no exact error estimate" in ax.get_title()
    plt.close(fig)


def test_agreement_reports_the_exact_errors():
    exact = np.array([1.0, 2.0, 4.0, np.nan])
    st = agreement(exact, exact, maximise=True, exact_error=np.array([0.1, 0.1, 0.1, 9.0]))
    assert st["exact_rel_error"] == pytest.approx(0.05)  # median of 0.1, 0.05, 0.025
    assert "exact_rel_error" not in agreement(exact, exact, maximise=True)
    with pytest.raises(ValueError, match="exact_error must have the shape"):
        agreement(exact, exact, maximise=True, exact_error=np.ones(3))


def test_verify_validates_arguments(ellipsoid, ellipsoid_run, scene):
    model, _ = ellipsoid_run
    with pytest.raises(TypeError, match=r"model options \['samples'\] given with a prebuilt"):
        vq.verify(ellipsoid, model=model, samples=42)
    with pytest.raises(ValueError, match="model has 320 faces but the mesh has 24"):
        vq.verify(scene, model=model)
    with pytest.raises(ValueError, match="resolution must be 'auto' or a positive integer"):
        vq.verify(ellipsoid, model=model, resolution=0)
    with pytest.raises(vq.CameraError, match="resolution must be 'auto' or an integer"):
        vq.verify(ellipsoid, model=model, resolution="fine")
    with pytest.raises(ValueError, match="n must be a positive integer"):
        vq.verify(ellipsoid, model=model, views=0)


# ---- command line ------------------------------------------------------------------------


def _files(out: Path) -> list[str]:
    return sorted(p.name for p in out.rglob("*")) if out.exists() else []


def test_cli_writes_picture_and_json(tmp_path: Path, capsys):
    out = tmp_path / "out"
    argv = ["verify", "demo:mug", "--views", "12", "--resolution", "48", "--samples", "42"]
    assert main([*argv, "--out", str(out), "--json", "--quiet"]) == 0
    assert _files(out) == ["verify.json", "verify.png"]  # and no temporary directory
    captured = capsys.readouterr()
    printed = json.loads(captured.out)  # stdout is the JSON alone
    assert captured.err == ""
    record = json.loads((out / "verify.json").read_text())
    assert record == printed
    assert (record["mesh"], record["views"], record["resolution"]) == ("demo:mug", 12, 48)
    assert len(record["exact"]["kl_error"]) == 12  # the exact values' error estimates
    assert record["samples"] == 42 and set(record["stats"]) == set(VERIFY_MEASURES)
    assert len(record["soft"]["kl"]) == len(record["exact"]["kl"]) == 12
    image = matplotlib.pyplot.imread(out / "verify.png")
    assert image.ndim == 3 and image.shape[0] > image.shape[1]  # three rows of two disks


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["verify", "{tmp}/missing.obj"], r"not found: .*missing\.obj"),
        (["verify", "demo:mug", "--views", "0"], r"--views must be a positive integer"),
        (["verify", "demo:mug", "--samples", "0"], r"--samples must be a positive integer"),
        (["verify", "demo:mug", "--resolution", "-4"], r"--resolution must be a positive"),
        (["verify", "demo:mug", "--measure", "vmi"], r"invalid choice: 'vmi'"),
        (["verify", "demo:mug", "--distance-factor", "1"], r"distance_factor must be > 1"),
    ],
    ids=["missing", "views", "samples", "resolution", "measure", "distance"],
)
def test_cli_errors_are_one_line_and_write_nothing(tmp_path: Path, capsys, argv, pattern):
    out = tmp_path / "out"
    args = [a.format(tmp=tmp_path) for a in argv]
    assert main([*args, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vpq: error: "), err
    assert re.search(pattern, err[0]), err[0]
    assert _files(tmp_path) == []
