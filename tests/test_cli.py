"""The ``vpq`` command line, run in-process through `vpq_jax._cli._main.main` (plus one real
subprocess for the entry point), and its helpers: progress bar, demo meshes, pictures."""

from __future__ import annotations

import io
import json
import math
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import matplotlib
import numpy as np
import pytest
import trimesh

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vpq_jax._cli._main import main  # noqa: E402
from vpq_jax._progress import Progress  # noqa: E402

OUTPUTS = ("sphere.png", "best.png", "worst.png", "sphere.json")


@pytest.fixture
def cube(tmp_path: Path) -> Path:
    path = tmp_path / "cube.stl"
    trimesh.creation.box().export(path)
    return path


def _files(out: Path) -> list[str]:
    return sorted(p.name for p in out.rglob("*")) if out.exists() else []


def _one_line_error(capsys: pytest.CaptureFixture[str], pattern: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vpq: error: "), err
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


def test_measure_json_axis_view_of_cube(cube: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Reference: from far along +z only the top square is seen, as its 2 equal triangles,
    # so p = (1/2, 1/2): H = ln 2; the 12 triangles have equal area, q_i = 1/12, so
    # KL = sum p ln(p/q) = ln 6. Pixel sampling of the diagonal gives errors ~1e-5.
    assert main(["measure", str(cube), "--eye", "0,0,1000", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"entropy", "entropy_background", "kl", "heuristic", "visible_faces"} <= set(res)
    assert res["entropy"] == pytest.approx(math.log(2), abs=1e-4)
    assert res["kl"] == pytest.approx(math.log(6), abs=1e-4)
    assert res["visible_faces"] == 2
    assert res["faces"] == 12


def test_measure_text_and_negative_eye(cube: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["measure", str(cube), "--eye", "-5,0,0", "--resolution", "64"]) == 0
    out = capsys.readouterr().out
    for key in ("entropy", "entropy_background", "kl", "heuristic", "visible_faces"):
        assert key in out
    assert "64x64 pixels" in out


def _measure(argv: list[str], capsys) -> tuple[dict, dict[str, list[str]]]:
    """The JSON record of ``vpq measure argv`` and its text lines, split into words by
    their first word."""
    assert main([*argv, "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    lines = capsys.readouterr().out.splitlines()
    return rec, {line.split()[0]: line.split()[1:] for line in lines[1:]}


ERRORS = ("kl_error", "entropy_error", "entropy_background_error")


def test_measure_reports_converged_values_with_error_bars(cube: Path, capsys) -> None:
    """The default, "auto": converged values, each with a positive finite error estimate
    that covers the closed form of the far axis view (ln 6 and ln 2, see above), printed as
    value ± error. Every face of a convex mesh seen is wholly visible, so the converged
    value is the analytic one, and the estimates are small."""
    rec, text = _measure(["measure", str(cube), "--eye", "0,0,1000"], capsys)
    assert rec["resolution"] == "auto" and rec["converged"] is True
    assert rec["image_resolution"] == 512  # the pixel counts' and the heuristic's image
    for key in ERRORS:
        assert isinstance(rec[key], float) and 0.0 < rec[key] < 1e-4, key
    assert abs(rec["kl"] - math.log(6)) <= rec["kl_error"]
    assert abs(rec["entropy"] - math.log(2)) <= rec["entropy_error"]
    for key in ("kl", "entropy", "entropy_background"):
        value, pm, error = text[key]
        assert pm == "±" and float(value) == pytest.approx(rec[key], rel=1e-5)
        assert float(error) == pytest.approx(rec[f"{key}_error"], rel=0.05)
    assert len(text["heuristic"]) == 1  # the heuristic is its image's: no estimate


def test_measure_at_a_given_resolution_estimates_its_error(cube: Path, capsys) -> None:
    """An integer resolution is that item buffer; its error estimate is its distance from
    the converged value plus that value's own, so it covers the closed form too."""
    argv = ["measure", str(cube), "--eye", "0.4,0.3,1000", "--resolution", "256"]
    rec, text = _measure(argv, capsys)
    assert rec["resolution"] == rec["image_resolution"] == 256 and rec["converged"] is False
    auto, _ = _measure(argv[:-2], capsys)
    for key in ERRORS:
        assert isinstance(rec[key], float) and math.isfinite(rec[key]) and rec[key] > 0, key
        name = key.removesuffix("_error")
        assert abs(rec[name] - auto[name]) <= rec[key]
        assert rec[key] > auto[key]  # the item buffer's pixels cost it accuracy
    assert abs(rec["kl"] - math.log(6)) <= rec["kl_error"]
    assert text["kl"][1] == "±"


@pytest.mark.parametrize("resolution", [[], ["--resolution", "32"]], ids=["auto", "32"])
def test_measure_an_empty_view_has_zero_errors(tmp_path: Path, capsys, resolution) -> None:
    """A view that sees nothing has the empty-view values (entropies 0, KL +inf: null in
    JSON), which are exact: every error estimate is 0, at either resolution; the text
    prints the infinite KL without one."""
    path = tmp_path / "plane.obj"
    square = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    plane = trimesh.Trimesh(square, [[0, 1, 2], [0, 2, 3]], process=False)
    plane.export(path)
    rec, text = _measure(["measure", str(path), "--eye", "3,0,0", *resolution], capsys)
    assert rec["visible_faces"] == 0 and rec["kl"] is None and rec["entropy"] == 0.0
    assert all(rec[key] == 0.0 for key in ERRORS), rec
    assert text["kl"] == ["inf"] and text["entropy"] == ["0", "±", "0"]


def test_resolution_words_agree() -> None:
    """The CLI and `_errors` accept the word of `_exact` (they do not import it)."""
    from vpq_jax import _errors
    from vpq_jax._cli._common import resolution_arg
    from vpq_jax._exact import _view as _exact

    assert _errors.AUTO == _exact.AUTO == resolution_arg(" AUTO ") == "auto"
    assert resolution_arg("256") == 256 and resolution_arg("-4") == -4  # ranges: the commands
    assert _errors.check_resolution("r", "Auto", 8) == "auto"
    assert _errors.check_resolution("r", np.int64(8), 8) == 8
    for bad in ("fine", 4, 8.0, True, None):
        with pytest.raises(_errors.VPQError, match=r"r must be 'auto' or an integer >= 8"):
            _errors.check_resolution("r", bad, 8)


@pytest.mark.parametrize(
    ("value", "error", "text"),
    [
        (1.234567891, 0.000314159, "1.23457 ± 0.00031"),
        (-0.0, -0.0, "0 ± 0"),  # no negative zero
        (math.inf, 0.0, "inf"),  # an empty view's KL
        (1.5, math.nan, "1.5"),  # VMI: no estimate
        (0.75, None, "0.75"),  # the heuristic
    ],
)
def test_value_with_error_text(value, error, text) -> None:
    from vpq_jax._cli._common import with_error

    assert with_error(value, error) == text


_BAD_RESOLUTION = r"argument --resolution: must be 'auto' or a number of pixels, got 'foo'"


@pytest.mark.parametrize(
    "argv",
    [
        ["measure", "{cube}", "--eye", "0,0,5"],
        ["sphere", "{cube}", "--out", "{out}"],
        ["verify", "{cube}", "--out", "{out}"],
        ["best-view", "{cube}", "--out", "{out}"],
        ["select", "{cube}", "--out", "{out}"],
        ["demo", "--out", "{out}"],
        ["path", "{cube}", "--out", "{out}"],
        ["smooth", "{cube}", "{cube}", "--out", "{out}"],
        ["batch", "{cube}", "--out", "{out}.jsonl"],
    ],
    ids=lambda a: a[0],
)
def test_bad_resolution_is_one_line_error(cube: Path, tmp_path: Path, capsys, argv) -> None:
    out = tmp_path / "out"
    args = [a.format(cube=cube, out=out) for a in argv]
    assert main([*args, "--resolution", "foo"]) == 2
    _one_line_error(capsys, _BAD_RESOLUTION)
    assert _files(tmp_path) == ["cube.stl"]


@pytest.mark.parametrize(
    "argv",
    [
        ["best-view", "{cube}", "--out", "{out}"],
        ["select", "{cube}", "--out", "{out}"],
        ["path", "{cube}", "--out", "{out}"],
        ["batch", "{cube}", "--out", "{out}.jsonl"],
    ],
    ids=lambda a: a[0],
)
def test_too_small_resolution_is_one_line_error(cube: Path, tmp_path: Path, capsys, argv):
    args = [a.format(cube=cube, out=tmp_path / "out") for a in argv]
    assert main([*args, "--resolution", "4"]) == 2
    _one_line_error(capsys, r"resolution must be 'auto' or an integer >= 8, got 4")
    assert _files(tmp_path) == ["cube.stl"]


def test_sphere_writes_four_files(cube: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    argv = ["sphere", str(cube), "--views", "12", "--kind", "icosphere"]
    assert main([*argv, "--resolution", "64", "--out", str(out), "--quiet"]) == 0
    assert _files(out) == sorted(OUTPUTS)  # and no temporary directory left behind
    rec = json.loads((out / "sphere.json").read_text())
    kl = rec["measures"]["kl"]
    assert rec["views"] == len(kl) == len(rec["directions"]) == len(rec["eyes"]) == 12
    assert rec["measure"] == "kl" and rec["faces"] == 12 and rec["resolution"] == 64
    assert kl[rec["best_index"]] == min(kl) and kl[rec["worst_index"]] == max(kl)
    assert set(rec["measures"]) >= {"entropy", "entropy_background", "kl", "heuristic"}
    for name in ("best.png", "worst.png"):
        assert plt.imread(out / name).shape[:2] == (64, 64)
    assert plt.imread(out / "sphere.png").ndim == 3
    stdout = capsys.readouterr().out
    assert "best" in stdout and str(out / "sphere.png") in stdout
    # an item buffer's error estimates: its distance from the converged values, and more
    errors = np.array(rec["measures"]["kl_error"])
    assert np.all(np.isfinite(errors)) and np.all(errors > 0)


def test_sphere_converged_by_default(cube: Path, tmp_path: Path, capsys) -> None:
    """Without --resolution: converged values, each with its error estimate (a cube's
    faces are wholly visible or hidden: the estimates are at the float floor), and the
    pictures from the 512x512 image; the printed values carry their ± error."""
    out = tmp_path / "out"
    argv = ["sphere", str(cube), "--views", "12", "--kind", "icosphere", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 0
    rec = json.loads((out / "sphere.json").read_text())
    assert rec["resolution"] == "auto" and rec["image_resolution"] == 512
    for key in ("kl", "entropy", "entropy_background"):
        errors = np.array(rec["measures"][f"{key}_error"])
        assert np.all(errors > 0) and np.all(errors < 1e-4), key
    assert plt.imread(out / "best.png").shape[:2] == (512, 512)
    best = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("best"))
    value, error = re.search(r"kl = (\S+) ± (\S+) at view", best).groups()
    i = rec["best_index"]
    assert float(value) == pytest.approx(rec["measures"]["kl"][i], rel=1e-5)
    assert float(error) == pytest.approx(rec["measures"]["kl_error"][i], rel=0.05)


DEMO_OUTPUTS = (
    "best.png",
    "sphere.png",
    "result.json",
    "views.png",
    "kl_curve.png",
    "selection.json",
)


def test_demo_runs_best_view_and_selection(tmp_path: Path, capsys) -> None:
    """The README's first command: best view and 6-view selection of the mug. The JSON
    records are checked against exact views recomputed here."""
    import vpq_jax as vq
    from vpq_jax._cli._common import load

    out = tmp_path / "demo"
    assert main(["demo", "--resolution", "64", "--out", str(out), "--quiet"]) == 0
    assert _files(out) == sorted(DEMO_OUTPUTS)
    stdout = capsys.readouterr().out
    for name in DEMO_OUTPUTS:
        assert str(out / name) in stdout
    mesh = load("demo:mug")
    best = json.loads((out / "result.json").read_text())
    assert best["mesh"] == "demo:mug" and best["measure"] == "kl" and len(best["starts"]) == 16
    again = vq.view_measures(mesh, vq.exact_view(mesh, np.array(best["eye"]), resolution=64))
    assert best["exact_value"] == pytest.approx(again["kl"], rel=1e-5)
    sel = json.loads((out / "selection.json").read_text())
    assert len(sel["eyes"]) == 6 and sel["stop"] == "n" and sel["joint"] is not None
    sa = np.stack(
        [vq.exact_view(mesh, np.array(e), resolution=64).solid_angles for e in sel["eyes"]]
    )
    mix = float(vq.mixture_kl(sa, mesh.face_areas))
    assert sel["exact_kl"] == pytest.approx(mix, rel=1e-5)
    assert sel["exact_kl_curve"][-1] == pytest.approx(sel["joint"]["exact_before"])
    assert sel["exact_kl"] <= sel["joint"]["exact_before"] + 1e-9  # joint never worse
    assert plt.imread(out / "best.png").shape[:2] == (64, 64)
    for name in ("sphere.png", "views.png", "kl_curve.png"):
        assert plt.imread(out / name).ndim == 3


def test_best_view_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bv"
    argv = [
        "best-view",
        "demo:blocks",
        "--measure",
        "entropy",
        "--starts",
        "4",
        "--resolution",
        "64",
        "--out",
        str(out),
        "--json",
        "--quiet",
    ]
    t0 = time.perf_counter()
    assert main(argv) == 0
    wall = time.perf_counter() - t0
    record = json.loads(capsys.readouterr().out)  # the JSON document alone on stdout
    assert record["measure"] == "entropy" and record["maximise"] is True
    assert record["exact_value"] == pytest.approx(record["exact"]["entropy"])
    assert record["exact_error"] == pytest.approx(record["exact"]["entropy_error"])
    assert math.isfinite(record["exact_error"]) and record["exact_error"] > 0
    assert len(record["starts"]) == 4
    assert _files(out) == ["best.png", "result.json", "sphere.png"]
    # every stage's time, each within the call's wall time (bench/cold.py reads them)
    stages = ("load", "build", "starts", "optimise", "rescore", "pictures")
    assert set(stages) <= set(record["timings"])
    assert all(0 <= record["timings"][k] < wall for k in stages)
    assert sum(record["timings"][k] for k in stages) < wall


def test_select_threshold(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sel"
    argv = [
        "select",
        "demo:blocks",
        "--threshold",
        "0.05",
        "--candidates",
        "162",
        "--resolution",
        "64",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    sel = json.loads((out / "selection.json").read_text())
    assert sel["stop"] in ("threshold", "max_views")
    drops = -np.diff(sel["kl_curve"])
    assert np.all(drops >= 0.05)  # every added view lowered the soft mixture KL enough
    assert _files(out) == ["kl_curve.png", "selection.json", "views.png"]


_UNREADABLE = r"cannot read mesh file .*{name}|{name} has zero faces"


def _garbage(tmp_path: Path, ext: str) -> Path:
    path = tmp_path / f"garbage.{ext}"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def _point_cloud(tmp_path: Path) -> Path:
    path = tmp_path / "cloud.ply"
    pts = np.random.default_rng(0).normal(size=(30, 3))
    trimesh.PointCloud(pts).export(path)
    return path


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda tmp: tmp / "missing.obj", r"not found: .*missing\.obj"),
        # depending on the bytes, trimesh fails to decode garbage or reads an empty scene
        (lambda tmp: _garbage(tmp, "stl"), _UNREADABLE.format(name=r"garbage\.stl")),
        (lambda tmp: _garbage(tmp, "obj"), _UNREADABLE.format(name=r"garbage\.obj")),
        (_point_cloud, r"point cloud"),
    ],
    ids=["missing", "garbage-stl", "garbage-obj", "point-cloud"],
)
def test_bad_mesh_is_one_line_error(tmp_path: Path, capsys, make, pattern: str) -> None:
    mesh = make(tmp_path)
    out = tmp_path / "out"
    argv = ["sphere", str(mesh), "--views", "12", "--kind", "icosphere", "--out", str(out)]
    assert main([*argv, "--resolution", "16", "--quiet"]) == 2
    _one_line_error(capsys, pattern)
    assert _files(out) == []


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["measure", "{cube}", "--eye", "0,0,0.5"], r"inside the bounding sphere"),
        (["measure", "{cube}", "--eye", "1,2"], r"--eye must be three .*'1,2'"),
        (["measure", "{cube}", "--eye", "a,b,c"], r"--eye must be three"),
        (["measure", "{cube}", "--eye", "0,0,nan"], r"--eye must be three"),
        (["measure", "demo:teapot", "--eye", "0,0,9"], r"unknown demo mesh 'teapot'.*'mug'"),
        (["measure", "{cube}", "--eye", "0,0,5", "--fov", "200"], r"fov"),
        (["measure", "{cube}", "--eye", "0,0,5", "--resolution", "x"], r"--resolution"),
        (["sphere", "{cube}", "--distance-factor", "0.5", "--out", "{out}"], r"distance_factor"),
        (["sphere", "{cube}", "--views", "100", "--kind", "icosphere", "--out", "{out}"], "100"),
        (["sphere", "{cube}", "--views", "0", "--out", "{out}"], r"--views"),
        (["sphere", "demo:teapot", "--out", "{out}"], r"unknown demo mesh"),
        (["nonsense"], r"invalid choice"),
        (["select", "{cube}", "--n", "0", "--out", "{out}"], r"n must be an integer >= 1"),
        (["select", "{cube}", "--threshold", "-1", "--out", "{out}"], r"threshold must be"),
        (["select", "{cube}", "--n", "2", "--threshold", "0.1"], r"not allowed with"),
        (["best-view", "{cube}", "--measure", "beauty"], r"invalid choice: 'beauty'"),
        (["best-view", "{cube}", "--starts", "0", "--out", "{out}"], r"starts must be"),
        (["best-view", "{cube}", "--distance-factor", "1", "--out", "{out}"], r"distance"),
        (["best-view", "demo:teapot", "--out", "{out}"], r"unknown demo mesh"),
    ],
)
def test_bad_arguments_are_one_line_errors(cube: Path, tmp_path: Path, capsys, argv, pattern):
    out = tmp_path / "out"
    before = _files(tmp_path)
    args = [a.format(cube=cube, out=out) for a in argv]
    assert main(args) == 2
    _one_line_error(capsys, pattern)
    assert _files(out) == [] and _files(tmp_path) == before


def test_out_is_a_file(cube: Path, capsys) -> None:
    assert main(["sphere", str(cube), "--views", "12", "--out", str(cube)]) == 2
    _one_line_error(capsys, r"not a directory")


def test_failure_while_writing_leaves_no_files(cube: Path, tmp_path: Path, monkeypatch, capsys):
    import vpq_jax._exact._render

    def broken(path, rgb):
        raise OSError("disk full")

    monkeypatch.setattr(vpq_jax._exact._render, "save_image", broken)
    out = tmp_path / "out"
    argv = ["sphere", str(cube), "--views", "12", "--resolution", "16", "--out", str(out)]
    assert main([*argv, "--quiet"]) == 2
    _one_line_error(capsys, "disk full")
    assert _files(out) == []
    out.mkdir()
    assert main([*argv, "--quiet"]) == 2  # an existing directory keeps only what it had
    assert _files(out) == []


def test_degenerate_faces_warn_on_one_line(tmp_path: Path, capsys) -> None:
    box = trimesh.creation.box()
    faces = np.vstack([box.faces, [[0, 0, 1]]])  # one zero-area face
    path = tmp_path / "degenerate.obj"
    trimesh.Trimesh(box.vertices, faces, process=False).export(path)
    assert main(["measure", str(path), "--eye", "0,0,9", "--resolution", "32"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vpq: warning: ") and "degenerate" in err[0]


def test_help_exits_zero(capsys) -> None:
    assert main(["--help"]) == 0
    assert "measure" in capsys.readouterr().out


def test_entry_point_subprocess() -> None:
    script = shutil.which("vpq", path=str(Path(sys.executable).parent))
    cmd = [script] if script else [sys.executable, "-m", "vpq_jax._cli"]
    run = subprocess.run([*cmd, "sphere", "--help"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "--views" in run.stdout
    run = subprocess.run(
        [sys.executable, "-m", "vpq_jax._cli", "measure"], capture_output=True, text=True
    )
    assert run.returncode == 2 and run.stderr.count("\n") == 1
    assert run.stderr.startswith("vpq: error: ")


def test_progress_log_lines_and_silence() -> None:
    log = io.StringIO()
    bar = Progress(1000, "views", stream=log)
    for i in range(1, 1001):
        bar(i, 1000)
    lines = log.getvalue().splitlines()
    assert 1 <= len(lines) <= 11 and lines[-1].startswith("views 1000/1000 100%")
    quiet = io.StringIO()
    silent = Progress(10, "views", enabled=False, stream=quiet)
    for i in range(1, 11):
        silent(i, 10)
    assert quiet.getvalue() == ""


def test_fov_printed_below_the_bound(cube: Path, capsys) -> None:
    """fov 178.96 is valid ((0, 179) degrees): printed to 4 digits it read "179"."""
    argv = ["measure", str(cube), "--eye", "1,0,0", "--fov", "178.96", "--resolution", "256"]
    assert main(argv) == 0
    assert "fov 178.96 degrees" in capsys.readouterr().out
    assert main(["measure", str(cube), "--eye", "0,0,9", "--fov", "40", "--resolution", "16"]) == 0
    assert "fov 40 degrees" in capsys.readouterr().out


def test_entropy_of_one_face_is_not_negative_zero(tmp_path: Path, capsys) -> None:
    """A view of a single triangle: p = (1,), H = -1 ln 1 = 0, which IEEE arithmetic makes
    -0.0; the CLI printed "-0" (text) and -0.0 (JSON)."""
    path = tmp_path / "tri.obj"
    tri = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], process=False)
    tri.export(path)
    argv = ["measure", str(path), "--eye", "0.3,0.3,5", "--resolution", "32"]
    assert main([*argv, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["visible_faces"] == 1
    assert res["entropy"] == 0.0 and math.copysign(1.0, res["entropy"]) == 1.0
    assert main(argv) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "entropy " in x)
    assert line.split() == ["entropy", "0", "±", "0"]  # one face: H = 0 at any resolution
