"""Hostile input through the ``vpq`` command line (issue 14): the cases a new user's
hostile-input run found, each run in-process through `vpq_jax._cli._main.main`, with small meshes
made here.

Every case ends in one of two ways, and the test asserts which:
- exit 0, with values equal to a closed form or to the same mesh at unit scale;
- exit 2, with exactly one line on stderr, ``vpq: error: ...``, that names the problem.
Either way: no traceback, and no file left behind that the case did not ask for.

The fixes themselves are tested where they live (test_batch_store, test_batch, test_exact,
test_mesh, test_invariance, test_orient, test_empty_views, test_memory, test_cli_output,
test_cache, test_cli, test_cli_path); this module is the user's view of them. The cases
that need a subprocess are there: SIGTERM (test_cli_output), killed reruns and the lock
(test_batch, test_batch_store), a real address-space limit (test_memory), the second run
with the compilation cache (test_cache).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

import vpq_jax._cli._common
from vpq_jax import _memory
from vpq_jax._cli._main import main
from vpq_jax._memory import Available

# ----------------------------------------------------------------------------- meshes


def _obj(path: Path, vertices, faces, *, digits: bool = False) -> Path:
    """An OBJ file; ``digits``: vertices with every digit (repr), so a scaled mesh is the
    unit mesh times the scale to the last bit."""
    fmt = repr if digits else (lambda x: f"{x:.9g}")
    lines = [f"v {fmt(float(x))} {fmt(float(y))} {fmt(float(z))}" for x, y, z in vertices]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hostile-meshes")
    box = trimesh.creation.box()  # unit cube: 12 equal triangles, radius sqrt(3)/2
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    fan_angles = np.array([0.0, 0.7, 1.9, 2.6, 3.9, 5.1])
    fan_radii = np.array([1.0, 0.6, 1.3, 0.8, 1.1, 0.5])
    fan_v = np.vstack(
        [
            [0, 0, 0],
            np.c_[fan_radii * np.cos(fan_angles), fan_radii * np.sin(fan_angles), 0 * fan_radii],
        ]
    )
    fan_f = [[0, 1 + i, 1 + (i + 1) % 6] for i in range(6)]
    out = {
        "box": _obj(d / "box.obj", v, f, digits=True),
        "tiny_box": _obj(d / "tiny_box.obj", v * 1e-25, f, digits=True),
        "far_box": _obj(d / "far_box.obj", v + [1e6, -2e6, 3e5], f, digits=True),
        "big": _obj(d / "big.obj", v * 1e155, f, digits=True),
        "tiny": _obj(d / "tiny.obj", v * 1e-300, f, digits=True),
        "huge_box": _obj(d / "huge_box.obj", v * 1e35, f, digits=True),
        "plane": _obj(
            d / "plane.obj",
            [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
            [[0, 1, 2], [0, 2, 3]],
        ),
        "tri": _obj(d / "tri.obj", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]),
        "fan": _obj(d / "fan.obj", fan_v, fan_f),
    }
    oob = d / "oob.obj"
    oob.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n")
    out["oob"] = oob
    return out


@pytest.fixture
def work(tmp_path: Path, monkeypatch) -> Path:
    """An empty working folder, the current directory during the case."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _run(argv: list[str], capsys, folder: Path) -> tuple[int, str, str]:
    """``vpq argv`` in-process; (exit code, stdout, stderr); the folder must hold nothing
    new unless the case asks for it (checked by the callers through `_tree`)."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out, err
    return rc, out, err


def _error(argv: list[str], pattern: str, capsys, folder: Path) -> str:
    before = _tree(folder)
    rc, out, err = _run(argv, capsys, folder)
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and lines[0].startswith("vpq: error: "), err
    assert re.search(pattern, lines[0]), lines[0]
    assert _tree(folder) == before  # nothing left behind
    return lines[0]


def _ok(argv: list, capsys, folder: Path) -> dict:
    """``vpq argv --quiet --json``: exit 0, nothing on stderr; its JSON document."""
    rc, out, err = _run([*argv, "--quiet", "--json"], capsys, folder)
    assert rc == 0 and err == "", err
    return json.loads(out)


def _measure(mesh: Path, eye: str, capsys, folder: Path, *extra: str) -> dict:
    rc, out, err = _run(["measure", mesh, "--eye", eye, "--json", *extra], capsys, folder)
    assert rc == 0 and err == "", err
    return json.loads(out)


# ------------------------------------------------- scale, position and far eyes (7, 8)


@pytest.mark.parametrize(
    "eye, pattern",
    [
        ("1e19,0,0", r"eye .* is 1\.15e\+19 bounding radii from the centre"),
        ("1e13,0,0", r"1\.15e\+13 bounding radii"),
        ("1e308,0,0", r"more than 1e\+?308 bounding radii"),
        ("1e308,-1e308,1e308", r"more than 1e\+?308 bounding radii"),
    ],
)
def test_far_eyes_are_refused(meshes, work, capsys, eye, pattern) -> None:
    # they gave KL 0 and entropy 0 (1e19) or blamed a fov never given (1e308)
    _error(["measure", meshes["box"], "--eye", eye], pattern, capsys, work)


def test_far_eye_within_the_limit_has_the_closed_form(meshes, work, capsys) -> None:
    # from far along (1,1,1) three faces show, 6 equal triangles: p = 1/6 each, so
    # H = ln 6 and KL = sum p ln(p / (1/12)) = ln 2 (closed form); the far view is a
    # parallel projection to ~1e-11, pixel sampling of the equal thirds ~1e-5
    res = _measure(meshes["box"], "5e10,5e10,5e10", capsys, work, "--resolution", "256")
    assert res["visible_faces"] == 6
    assert res["entropy"] == pytest.approx(math.log(6), abs=2e-4)
    assert res["kl"] == pytest.approx(math.log(2), abs=2e-4)


@pytest.mark.parametrize(
    "name, pattern",
    [
        ("big", r"mesh size out of range: its bounding radius is 8\.66e\+154"),
        ("tiny", r"mesh size out of range"),
    ],
)
def test_meshes_out_of_range(meshes, work, capsys, name, pattern) -> None:
    # 1e155 was an OverflowError traceback from radius**2
    _error(["measure", meshes[name], "--eye", "3,2,1"], pattern, capsys, work)


@pytest.mark.parametrize(
    "name, scale, offset",
    [
        ("tiny_box", 1e-25, (0.0, 0.0, 0.0)),
        ("far_box", 1.0, (1e6, -2e6, 3e5)),
    ],
)
def test_scaled_and_moved_box_equals_the_unit_box(meshes, work, capsys, name, scale, offset):
    # reference: the unit box seen from (3, 2, 1) (independent of the case's arithmetic:
    # the same file at unit scale); eyes scale and move with the mesh
    unit = _measure(meshes["box"], "3,2,1", capsys, work, "--resolution", "128")
    eye = np.array([3.0, 2.0, 1.0]) * scale + np.array(offset)
    res = _measure(
        meshes[name], ",".join(repr(float(x)) for x in eye), capsys, work, "--resolution", "128"
    )
    for key in ("entropy", "entropy_background", "kl", "heuristic"):
        assert res[key] == pytest.approx(unit[key], rel=1e-5, abs=1e-7), key
    assert res["visible_faces"] == unit["visible_faces"] == 6


def test_sphere_distance_factor_beyond_the_limit(meshes, work, capsys) -> None:
    _error(
        ["sphere", meshes["box"], "--distance-factor", "1e13", "--out", work / "o"],
        r"distance_factor must be at most 1e\+12",
        capsys,
        work,
    )


@pytest.mark.parametrize("command", ["best-view", "select", "verify"])
def test_soft_model_refuses_what_float32_cannot_hold(meshes, work, capsys, command) -> None:
    # one line, before the "building the soft model" progress line
    _error(
        [command, meshes["huge_box"], "--out", work / "o"],
        r"the soft model computes in float32, which cannot hold this mesh",
        capsys,
        work,
    )


def test_obj_index_is_the_files_own(meshes, work, capsys) -> None:
    # the file says 99 (1-based); it was reported as 98
    _error(
        ["measure", meshes["oob"], "--eye", "3,0,0"],
        r"line 4 refers to vertex 99, but the file has 3 vertices",
        capsys,
        work,
    )


# ------------------------------------------------------------------ empty views (6)


def test_measure_an_empty_view(meshes, work, capsys) -> None:
    # edge-on, the plane shows nothing: the README's empty-view values
    res = _measure(meshes["plane"], "3,0,0", capsys, work, "--resolution", "32")
    assert res["entropy"] == 0.0 and res["entropy_background"] == 0.0
    assert res["kl"] is None and res["heuristic"] == 0.0 and res["visible_faces"] == 0


def test_sphere_of_a_triangle_ranks_its_empty_view_worst(meshes, work, capsys) -> None:
    # view 21 of 43 Fibonacci directions lies at z = 0, in the triangle's plane
    out = work / "o"
    argv = ["sphere", meshes["tri"], "--views", "43", "--resolution", "32", "--out", out, "--quiet"]
    rc, _, err = _run(argv, capsys, work)
    assert rc == 0 and err == "", err
    rec = json.loads((out / "sphere.json").read_text())
    kl = rec["measures"]["kl"]
    assert kl[21] is None and rec["empty_views"] == 1 and rec["worst_index"] == 21
    assert kl[rec["best_index"]] == min(x for x in kl if x is not None)


def test_sphere_where_no_view_sees_the_mesh(meshes, work, capsys) -> None:
    # found only once the views are cast, so --quiet: else the progress line comes first
    _error(
        [
            "sphere",
            meshes["plane"],
            "--views",
            "1",
            "--resolution",
            "16",
            "--out",
            work / "o",
            "--quiet",
        ],
        r"none of the 1 views sees the mesh",
        capsys,
        work,
    )


def test_select_on_a_plane(meshes, work, capsys) -> None:
    args = "--n 3 --candidates 42 --resolution 32".split()
    rec = _ok(["select", meshes["plane"], *args, "--out", work / "o"], capsys, work)
    # it aborted on the exactly edge-on candidate (soft KL 0, exact re-score: no pixel).
    # Closed form: from the plane's axis its two triangles are mirror images, so p = (1/2,
    # 1/2) = q and KL = 0; at 32^2 the pixels along the diagonal leave ~1e-3
    assert all(x is not None and 0.0 <= x < 5e-3 for x in rec["exact_kl_curve"])
    assert all(abs(abs(d[2]) - 1.0) < 1e-6 for d in rec["directions"])


def test_best_view_vmi_on_a_plane(meshes, work, capsys) -> None:
    args = "--measure vmi --starts 4 --resolution 32".split()
    rec = _ok(["best-view", meshes["plane"], *args, "--out", work / "o"], capsys, work)
    # it aborted: the soft VMI rewarded the edge-on view. Both triangles seen, p ~ q: VMI
    # ~ 0 (it is the KL of p to the area distribution)
    assert rec["exact"]["visible_faces"] == 2 and 0.0 <= rec["exact_value"] < 1e-3
    assert abs(rec["direction"][2]) > 0.1  # not edge-on


def test_verify_on_a_flat_fan(meshes, work, capsys) -> None:
    args = "--views 43 --resolution 32 --samples 64".split()
    rec = _ok(["verify", meshes["fan"], *args, "--out", work / "o"], capsys, work)
    assert rec["exact"]["kl"][21] is None and rec["exact"]["visible_faces"][21] == 0


# ----------------------------------------------- outputs checked before any work (4)


@pytest.mark.parametrize(
    "argv",
    [
        ["sphere", "{box}"],
        ["verify", "{box}"],
        ["best-view", "{box}"],
        ["select", "{box}"],
        ["path", "{box}"],
        ["smooth", "{box}", "{path}"],
        ["demo"],
    ],
    ids=lambda a: a[0],
)
def test_unwritable_output_before_any_work(meshes, work, capsys, monkeypatch, argv) -> None:
    def load(spec):  # the check comes before any work, of which loading is the first
        raise AssertionError(f"{spec} was loaded before the output was checked")

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    blocker = work / "file.txt"
    blocker.write_text("a file where a folder must go\n")
    path = work / "eyes.json"
    path.write_text("[[3, 0, 0], [0, 3, 0], [-3, 0, 0]]")
    args = [a.format(box=meshes["box"], path=path) for a in argv]
    # (path computed for 12 s before it found the output unwritable)
    _error(
        [*args, "--out", blocker / "sub"],
        r"cannot write to the output directory .*sub",
        capsys,
        work,
    )


@pytest.mark.parametrize("images", [True, False], ids=["images-folder", "results-folder"])
def test_batch_outputs_before_any_work(meshes, work, capsys, images) -> None:
    src = work / "in"
    src.mkdir()
    (src / "box.obj").write_bytes(meshes["box"].read_bytes())
    if images:
        (work / "r_images").write_text("a file where the pictures folder must go\n")
        argv = ["batch", src, "--out", work / "r.jsonl", "--images", "--workers", "1"]
        pattern = r"r_images"
    else:
        (work / "r").write_text("a file where the results folder must go\n")
        argv = ["batch", src, "--out", work / "r" / "r.jsonl", "--workers", "1"]
        pattern = r"r\.jsonl|results"
    _error(argv, pattern, capsys, work)


# ------------------------------------------------------------------------ bounds (11)


@pytest.fixture
def one_gib(monkeypatch):
    """The process has 1 GiB available, whatever the machine (the limits themselves are
    read and tested in test_memory, with a real RLIMIT_AS in a subprocess)."""
    monkeypatch.setattr(_memory, "available", lambda: Available(2**30, "a test limit"))


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (
            ["sphere", "{box}", "--views", "1000000000", "--quiet"],
            r"a sphere of 1000000000 points needs about [\d.]+ GiB",
        ),
        (
            ["verify", "{box}", "--samples", "1000000000", "--quiet"],
            r"a soft model of 12 faces with 1000000000 sample views .* needs about [\d.]+ TiB",
        ),
        (
            ["verify", "{box}", "--samples", "1000000000"],  # not quiet: still one line
            r"a soft model of 12 faces with 1000000000 sample views .* needs about [\d.]+ TiB",
        ),
        (
            ["measure", "{box}", "--eye", "3,2,1", "--resolution", "16384"],
            r"an exact view of 16384x16384 pixels needs about [\d.]+ GiB .* 1\.0 GiB is "
            r"available \(a test limit\)",
        ),
    ],
    ids=["sphere-views", "verify-samples-quiet", "verify-samples", "measure-16384"],
)
def test_what_will_not_fit_is_refused(meshes, work, capsys, one_gib, argv, pattern) -> None:
    args = [a.format(box=meshes["box"]) for a in argv]
    if args[0] != "measure":
        args += ["--out", str(work / "o")]
    _error(args, pattern, capsys, work)


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["select", "{box}", "--n", "10000"], r"n = 10000 views is more than max_n = 64"),
        (
            ["select", "{box}", "--n", "13", "--candidates", "12"],
            r"n = 13 views is more than the 12 candidates",
        ),
        (
            ["select", "{box}", "--threshold", "0.1", "--max-views", "100"],
            r"max_views = 100 is more than max_n = 64",
        ),
        (["path", "{box}", "--views", "10000"], r"--views must be at most 64"),
    ],
    ids=["n", "n-candidates", "max-views", "path-views"],
)
def test_view_counts_are_bounded(meshes, work, capsys, argv, pattern) -> None:
    args = [a.format(box=meshes["box"]) for a in argv]
    _error([*args, "--out", work / "o"], pattern, capsys, work)


@pytest.mark.parametrize(
    "extra, pattern",
    [
        (["--select", "100"], r"select = 100 views is more than 64"),
        (["--select", "13", "--candidates", "12"], r"select = 13 views is more than the 12 cand"),
    ],
    ids=["max", "candidates"],
)
def test_batch_select_is_bounded_up_front(meshes, work, capsys, extra, pattern) -> None:
    # it became an error row for every mesh, each after its best view was computed
    src = work / "in"
    src.mkdir()
    (src / "box.obj").write_bytes(meshes["box"].read_bytes())
    _error(["batch", src, "--out", work / "r.jsonl", *extra], pattern, capsys, work)


def test_memory_error_is_one_line(meshes, work, capsys, monkeypatch) -> None:
    def load(spec):
        raise MemoryError

    monkeypatch.setattr(vpq_jax._cli._common, "load", load)
    _error(["measure", meshes["box"], "--eye", "3,2,1"], r"out of memory", capsys, work)


# ------------------------------------------------------- paths and one-liners (10, 13)


@pytest.mark.parametrize(
    "content, pattern",
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00", r"eyes\.bad is not UTF-8 text"),
        (b"", r"eyes\.bad is empty"),
        (b"   \n\n", r"eyes\.bad is empty"),
        (b"# only a comment\n", r"eyes\.bad holds no eyes"),
        (b'{"frames": 3}', r"eyes\.bad.*'eyes'"),
    ],
    ids=["binary", "empty", "blank", "comment", "no-eyes-key"],
)
def test_garbage_path_file_is_named(meshes, work, capsys, content, pattern) -> None:
    bad = work / "eyes.bad"
    bad.write_bytes(content)
    _error(["smooth", meshes["box"], bad, "--out", work / "o"], pattern, capsys, work)


@pytest.mark.parametrize("count", [1, 4])
def test_keyframes_need_two_distinct_eyes(meshes, work, capsys, count) -> None:
    kf = work / "kf.json"
    kf.write_text(json.dumps([[3.0, 0.0, 0.0]] * count))
    pattern = r"the only keyframe is at" if count == 1 else r"at least 2 distinct keyframes"
    _error(
        ["path", meshes["box"], "--keyframes", kf, "--frames", "8", "--out", work / "o", "--quiet"],
        pattern,
        capsys,
        work,
    )


def test_fov_is_not_rounded_to_its_bound(meshes, work, capsys) -> None:
    rc, out, err = _run(
        ["measure", meshes["box"], "--eye", "1,0,0", "--fov", "178.96", "--resolution", "64"],
        capsys,
        work,
    )
    assert rc == 0 and err == "", err
    assert "178.96" in out and "179" not in out


def test_no_negative_zero(meshes, work, capsys) -> None:
    # a view of one face: H = -(1 log 1) = 0 exactly, which IEEE makes -0.0
    for extra in ([], ["--json"]):
        rc, out, err = _run(
            ["measure", meshes["tri"], "--eye", "0.3,0.3,5", "--resolution", "32", *extra],
            capsys,
            work,
        )
        assert rc == 0 and err == "", err
        assert not re.search(r"-0(\.0*)?\b(?![.\d])", out), out
        assert re.search(r"entropy\W+0", out), out


def test_smooth_a_sparse_path(meshes, work, capsys) -> None:
    # the carried up vector met a viewing direction equal to it and became NaN:
    # "up must be a finite non-zero vector ..., got [nan, nan, nan]"
    path = work / "sparse.json"
    path.write_text(json.dumps([[3, 0, 0], [0, 3, 0], [-3, 0, 0], [0, -3, 0], [0, 0, 3]]))
    out = work / "o"
    args = "--max-steps 5 --resolution 16 --video none".split()
    _ok(["smooth", meshes["box"], path, *args, "--out", out], capsys, work)
    rec = json.loads((out / "path.json").read_text())
    eyes, targets, up = (np.array(rec[k], float) for k in ("eyes", "targets", "up"))
    forward = targets - eyes
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    assert np.all(np.isfinite(up))
    np.testing.assert_allclose(np.linalg.norm(up, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.einsum("ij,ij->i", up, forward), 0.0, atol=1e-6)
