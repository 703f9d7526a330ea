"""``vpq batch`` / `vpq_jax.batch`: INPUT expansion, options, rows against direct calls and
a closed form, resume semantics, a killed run resumed, a dead worker, Dask against the
local pool, and the command's errors.

Speed: compiling the search costs seconds per process and per mesh *shape*, so the 20
meshes are boxes (one topology, 12 faces) with different extents, rotations and positions,
and every run uses small settings (`SMALL`). Subprocesses and Dask workers share a
persistent compilation cache in a temporary directory (`worker_env`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import multiprocessing
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle

import vpq_jax as vq
from vpq_jax._batch._inputs import BatchInputError, expand_inputs
from vpq_jax._batch._job import MEASURES, BatchError, BatchOptions
from vpq_jax._batch._store import (
    COLUMNS,
    JOURNAL_SUFFIX,
    LOCK_SUFFIX,
    ResultsError,
    _arrow_schema,
    read_results,
)
from vpq_jax._cli._main import main

REPO = Path(__file__).resolve().parents[1]
N_BOXES = 20
# How far two processes' batch results may differ: numba's compiled and cache-loaded
# gradient kernels differ by an ulp in their sums, which BFGS can carry to 2e-5 in an eye.
NUMBA_ULP = 1e-4
SMALL = {"starts": 4, "coarse": 162, "resolution": 128, "max_steps": 20, "samples": 300}
SMALL_ARGS = [f"--{k.replace('_', '-')}={v}" for k, v in SMALL.items()]
KILL_AFTER = 5  # rows
try:
    import pyarrow  # noqa: F401

    FORMATS = ["jsonl", "parquet"]
except ImportError:
    FORMATS = ["jsonl"]


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> Path:
    """20 boxes in two sub-folders, a garbage .obj, an .obj with a NaN vertex, and a
    file that is not a mesh."""
    d = tmp_path_factory.mktemp("meshes")
    rng = np.random.default_rng(7)
    for i in range(N_BOXES):
        box = trimesh.creation.box(extents=rng.uniform(0.5, 2.0, 3))
        box.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        box.apply_translation(rng.normal(size=3))
        sub = d / ("odd" if i % 2 else "even")
        sub.mkdir(exist_ok=True)
        box.export(sub / f"box{i:02d}.stl")
    (d / "garbage.obj").write_bytes(bytes(range(256)) * 4)
    (d / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 0 1\nf 1 2 3\n")
    (d / "notes.md").write_text("not a mesh: passed over by the folder scan\n")
    return d


def _boxes(meshes: Path) -> list[Path]:
    return sorted(meshes.rglob("box*.stl"))


def _error_message(name: str) -> str:
    return {
        "garbage.obj": r"^MeshError: cannot read mesh file .*garbage\.obj: not a valid \.obj",
        "nan.obj": r"^MeshError: vertices contain NaN or inf",
    }[name]


@pytest.fixture(scope="module")
def worker_env(tmp_path_factory) -> dict[str, str]:
    """The environment of the batch subprocesses: this checkout first on the path, and
    JAX's persistent compilation cache on, in a temporary directory (this process keeps
    it off: conftest sets VPQ_COMPILATION_CACHE=0)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    env["VPQ_COMPILATION_CACHE"] = "1"
    env["VPQ_CACHE_DIR"] = str(tmp_path_factory.mktemp("jax-cache"))
    return env


# ---------------------------------------------------------------------------- inputs, options


def test_expand_inputs_folders_manifests_dedup(meshes: Path, tmp_path: Path) -> None:
    boxes = _boxes(meshes)
    found = expand_inputs([meshes])
    assert list(found.paths) == sorted(
        str(p) for p in [*boxes, meshes / "garbage.obj", meshes / "nan.obj"]
    )
    assert found.ignored == {".md": 1}
    assert "22 mesh files" in found.describe() and ".md 1" in found.describe()
    manifest = tmp_path / "list.txt"
    rel = os.path.relpath(boxes[0], tmp_path)
    manifest.write_text(f"# two boxes, one twice\n\n{rel}\n  {boxes[1]}  \n{boxes[0]}\n")
    found = expand_inputs([manifest, boxes[1], meshes / "odd"])
    odd = sorted(str(p) for p in boxes if p.parent.name == "odd")
    assert list(found.paths) == sorted({str(boxes[0]), str(boxes[1]), *odd})


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda t: [t / "missing.stl"], r"INPUT not found: .*missing\.stl"),
        (lambda t: [t / "empty"], r"folder .*empty holds no mesh files"),
        (lambda t: [t / "photo.png"], r"photo\.png is not a mesh format trimesh reads \(\.png\)"),
        (lambda t: [t / "bad.txt"], r"bad\.txt line 2: not found: .*nowhere\.obj"),
        (lambda t: [t / "nested.lst"], r"manifests do not nest"),
        (lambda t: [t / "blank.txt"], r"manifest .*blank\.txt lists no paths"),
        (lambda t: [], r"no INPUT given"),
    ],
    ids=["missing", "empty-folder", "unknown-ext", "manifest-missing", "nested", "blank", "none"],
)
def test_expand_inputs_errors(tmp_path: Path, make, pattern: str) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.md").write_text("x")
    (tmp_path / "photo.png").write_bytes(b"\x89PNG")
    (tmp_path / "bad.txt").write_text("# header\nnowhere.obj\n")
    (tmp_path / "nested.lst").write_text("bad.txt\n")
    (tmp_path / "blank.txt").write_text("# nothing\n\n")
    with pytest.raises(BatchInputError, match=pattern):
        expand_inputs(make(tmp_path))


def test_options_validation_and_key() -> None:
    from vpq_jax._search._best_view import MEASURES as SEARCH

    assert MEASURES == SEARCH  # repeated in _batch_job so that checking imports no jax
    a, b = BatchOptions(**SMALL), BatchOptions(**{**SMALL, "distance_factor": 3})
    assert a.key() == b.key() and json.loads(a.key())["starts"] == 4
    assert BatchOptions(measure="entropy").key() != BatchOptions().key()
    # converged exact values by default; "auto" in any case is one key
    assert BatchOptions().resolution == "auto" == json.loads(BatchOptions().key())["resolution"]
    assert BatchOptions(resolution=" AUTO").key() == BatchOptions().key()
    assert BatchOptions(resolution=512).key() != BatchOptions().key()
    for kwargs, pattern in [
        ({"measure": "beauty"}, r"unknown measure 'beauty'"),
        ({"select": 0}, r"select must be an integer >= 1"),
        ({"starts": 0}, r"starts must be an integer >= 1"),
        ({"starts": 20, "coarse": 12}, r"starts \(20\) cannot exceed .* 12 views"),
        ({"resolution": 4}, r"resolution must be 'auto' or an integer >= 8, got 4"),
        ({"resolution": "fine"}, r"resolution must be 'auto' or an integer >= 8, got 'fine'"),
        ({"samples": 6}, r"samples must be an integer >= 7"),
        ({"candidates": 1}, r"candidates must be an integer >= 2"),
        ({"distance_factor": 1.0}, r"distance_factor must be a number > 1"),
        ({"distance_factor": float("nan")}, r"distance_factor must be a number > 1"),
        ({"images": "yes"}, r"images must be True or False"),
    ]:
        with pytest.raises(BatchError if "measure" in kwargs else ValueError, match=pattern):
            BatchOptions(**kwargs)
    for workers in (-1, 1.5, True):  # checked before anything else
        with pytest.raises(BatchError, match=r"workers must be an integer >= 0 \(0: in this"):
            vq.batch(["nowhere"], "nowhere.jsonl", workers=workers)


# ------------------------------------------------------------------ in this process: the rows


INLINE_BOXES = 8


@pytest.fixture(scope="module")
def inline(meshes: Path, tmp_path_factory):
    """8 boxes and the 2 bad files computed in this process (manifest input), with a
    2-view selection and pictures. (All 22 files go through the local pool below.)"""
    d = tmp_path_factory.mktemp("inline")
    paths = [*_boxes(meshes)[:INLINE_BOXES], meshes / "garbage.obj", meshes / "nan.obj"]
    (d / "meshes.txt").write_text("".join(f"{p}\n" for p in paths))
    return vq.batch(
        [d / "meshes.txt"],
        d / f"results.{FORMATS[-1]}",
        workers=0,
        select=2,
        candidates=42,
        images=True,
        progress=False,
        **SMALL,
    )


def test_inline_batch_rows(inline, meshes: Path) -> None:
    assert (inline.total, inline.ok, inline.error, inline.skipped) == (10, 8, 2, 0)
    assert inline.errors == 2 and inline.rate > 0
    rows = {r["name"]: r for r in inline.rows}
    for name in ("garbage.obj", "nan.obj"):
        assert rows[name]["status"] == "error"
        assert rows[name]["eye"] is None and rows[name]["faces"] is None
        assert re.search(_error_message(name), rows[name]["error"])
    for box in _boxes(meshes)[:INLINE_BOXES]:
        row = rows[box.name]
        assert row["status"] == "ok" and row["error"] is None, row["error"]
        assert row["path"] == str(box) and (row["faces"], row["vertices"]) == (12, 36)
        assert row["sha256"] == hashlib.sha256(box.read_bytes()).hexdigest()
        assert len(row["selected_eyes"]) == 2 and len(row["selected_view_kl"]) == 2
        # two views see all six sides of a box: far closer to the area distribution
        assert row["selected_kl"] < 0.5 * row["exact_kl"]
        assert row["exact_value"] == row["exact_kl"] and row["measure"] == "kl"
        assert row["exact_error"] == row["exact_kl_error"]
        for key in ERROR_COLUMNS:  # the error estimates, positive numbers
            assert isinstance(row[key], float) and 0 < row[key] < 0.05, key
        assert len(row["selected_view_kl_error"]) == 2
        assert all(0 < e < 0.05 for e in row["selected_view_kl_error"])
        assert row["distance"] == pytest.approx(3.0, rel=1e-6)
        assert row["seconds_total"] >= row["seconds_best_view"] > 0
        assert json.loads(row["options"]) == json.loads(
            BatchOptions(select=2, candidates=42, images=True, **SMALL).key()
        )
        assert row["version"] == vq.__version__ and row["run_id"] == inline.run_id
    # the store gives back the rows (a round trip through the file)
    stored = {r["name"]: r for r in read_results(inline.out)}
    assert stored == rows
    assert "ok          8" in inline.table() and "error       2" in inline.table()


def test_rows_equal_direct_calls(inline, meshes: Path) -> None:
    """Reference: best_view and select_views called here with the same options (the
    batch computes with jax_enable_x64 off, `BatchOptions.x64`, whatever this process's).
    Equal to `NUMBA_ULP`, not bit for bit: the numba gradient kernels give sums that differ
    by an ulp (6e-8) between a process that compiled them and one that loaded them from
    numba's cache (measured on ac71fb4 too), and from a fresh cache these boxes' BFGS paths
    then end 2e-5 apart."""
    import jax

    rows = {r["path"]: r for r in inline.rows}
    for box in _boxes(meshes)[:3]:
        mesh = vq.load_mesh(box)
        with jax.enable_x64(False):
            model = vq.SoftModel.build(mesh, samples=SMALL["samples"], distance_factor=3.0)
            res = vq.best_view(
                mesh,
                "kl",
                starts=4,
                coarse=162,
                max_steps=20,
                resolution=128,
                distance=3.0,
                model=model,
            )
            sel = vq.select_views(mesh, 2, candidates=42, distance=3.0, model=model, resolution=128)
        row = rows[str(box)]
        # to NUMBA_ULP: see the docstring
        close = functools.partial(np.testing.assert_allclose, rtol=NUMBA_ULP, atol=NUMBA_ULP)
        close(row["eye"], res.eye)
        close([row["exact_value"], row["soft_value"]], [res.exact_value, res.value])
        close(row["exact_entropy"], res.exact["entropy"])
        close(row["exact_error"], res.exact_error)
        for k in ("kl", "entropy", "entropy_background"):
            close(row[f"exact_{k}_error"], res.exact[f"{k}_error"])
        close(row["selected_eyes"], sel.eyes)
        close([row["selected_kl"], row["selected_kl_error"]], [sel.exact_kl, sel.exact_kl_error])
        close(row["selected_view_kl_error"], sel.exact_errors)


def _closed_form_kl(mesh, eyes: np.ndarray) -> np.ndarray:
    """KL of the views from ``eyes`` (E, 3) of a convex mesh: every face whose front side
    faces the eye is wholly visible, so its visible solid angle is the triangle's (Van
    Oosterom & Strackee, conftest), and p_i = Omega_i / sum Omega, q_i = A_i / A."""
    eyes = np.atleast_2d(eyes)
    rel = mesh.triangles[None] - eyes[:, None, None, :]  # (E, F, 3, 3) from each eye
    omega = triangle_solid_angle(np.zeros(3), rel.reshape(-1, 3, 3)).reshape(len(eyes), -1)
    to_eye = eyes[:, None, :] - mesh.centroids[None]
    front = np.einsum("fk,efk->ef", mesh.face_normals, to_eye) > 0
    omega = np.where(front, omega, 0.0)
    p = omega / omega.sum(axis=1, keepdims=True)
    q = mesh.face_areas / mesh.total_area
    terms = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0) / q), 0.0)
    return terms.sum(axis=1)


ERROR_COLUMNS = (
    "exact_error",
    "exact_kl_error",
    "exact_entropy_error",
    "exact_entropy_background_error",
    "selected_kl_error",
)


@pytest.mark.parametrize("fmt", FORMATS)
def test_results_of_an_older_version_are_read_and_resumed(meshes: Path, tmp_path: Path, fmt):
    """A results file written before the error columns existed (this version's rows without
    them, in that version's schema) is read with those columns null; a rerun with the same
    options keeps its rows (same options, same results), and one under the new default,
    converged values, replaces them with rows that have the errors. No row is lost."""
    folder = tmp_path / "m"
    folder.mkdir()
    for box in _boxes(meshes)[:2]:
        (folder / box.name).write_bytes(box.read_bytes())
    out = tmp_path / f"r.{fmt}"

    def run(**kw):
        return vq.batch([folder], out, workers=0, progress=False, **{**SMALL, **kw})

    first = run()
    new = [c for c in COLUMNS if c.endswith("_error")]
    assert set(new) == {*ERROR_COLUMNS, "selected_view_kl_error"}
    old = [{k: v for k, v in r.items() if k not in new} for r in first.rows]
    if fmt == "jsonl":
        out.write_text("".join(json.dumps(r) + "\n" for r in old))
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        schema = pa.schema([f for f in _arrow_schema() if f.name not in new])
        pq.write_table(pa.Table.from_pylist(old, schema=schema), out)
    rows = read_results(out)
    assert len(rows) == 2 and all(r[c] is None for r in rows for c in new)
    kept = run()
    assert (kept.skipped, kept.ok) == (2, 0)
    assert [r["exact_kl"] for r in read_results(out)] == [r["exact_kl"] for r in first.rows]
    converged = run(resolution="auto")
    assert (converged.ok, converged.skipped) == (2, 0)
    rows = read_results(out)
    assert len(rows) == 2
    for row in rows:
        assert json.loads(row["options"])["resolution"] == "auto"
        for c in ERROR_COLUMNS[:4]:  # (selected_kl_error: no --select here)
            assert isinstance(row[c], float) and row[c] > 0, c


def test_images_are_pictures_of_the_box(inline) -> None:
    import matplotlib.image

    for row in inline.rows:
        if row["status"] != "ok":
            assert row["image"] is None
            continue
        path = Path(row["image"])
        assert path.parent == Path(str(inline.out).rsplit(".", 1)[0] + "_images")
        rgb = matplotlib.image.imread(path)
        assert rgb.shape[:2] == (128, 128)
        background = np.all(rgb[..., :3] > 0.99, axis=-1)
        assert 0.05 < 1 - background.mean() < 0.95  # the box fills part of the picture


def test_resume_skips_replaces_and_retries(inline, meshes: Path, tmp_path: Path) -> None:
    """Same content and options: kept. Changed file: redone, its row replaced. Retry:
    error rows redone. Options changed: everything redone. Always one row per mesh."""
    folder = tmp_path / "m"
    folder.mkdir()
    box = folder / "box.stl"
    box.write_bytes(_boxes(meshes)[0].read_bytes())
    (folder / "garbage.obj").write_bytes((meshes / "garbage.obj").read_bytes())
    (folder / "nan.obj").write_bytes((meshes / "nan.obj").read_bytes())
    out = tmp_path / "r.jsonl"

    def run(**kw):
        return vq.batch([folder], out, workers=0, progress=False, **{**SMALL, **kw})

    def stored():
        rows = read_results(out)
        assert len(rows) == len({r["path"] for r in rows}) == 3
        return {Path(r["path"]).name: r for r in rows}

    first = run()
    assert (first.ok, first.error, first.skipped) == (1, 2, 0)
    again = run()
    assert (again.ok, again.error, again.skipped, again.skipped_error) == (0, 0, 3, 2)
    assert stored() == {Path(r["path"]).name: r for r in first.rows}
    (folder / "garbage.obj").write_bytes(bytes(range(255, -1, -1)) * 4)  # changed content
    changed = run()
    assert (changed.error, changed.skipped) == (1, 2)
    assert [Path(r["path"]).name for r in changed.rows] == ["garbage.obj"]
    rows = stored()
    assert (
        rows["garbage.obj"]["sha256"]
        == hashlib.sha256((folder / "garbage.obj").read_bytes()).hexdigest()
    )
    assert rows["box.stl"]["run_id"] == first.run_id
    retried = run(retry_errors=True)
    assert (retried.error, retried.skipped) == (2, 1)
    trimesh.load(box, process=False).export(folder / "nan.obj")  # fixed: now a box
    fixed = run()
    assert (fixed.ok, fixed.skipped) == (1, 2) and stored()["nan.obj"]["status"] == "ok"
    other = run(distance_factor=4.0)  # a result-affecting option changed
    assert (other.ok, other.error, other.skipped) == (2, 1, 0)
    rows = stored()
    assert {json.loads(r["options"])["distance_factor"] for r in rows.values()} == {4.0}
    assert rows["box.stl"]["distance"] == pytest.approx(4.0, rel=1e-6)


def test_picture_problems_end_the_batch_and_are_not_kept(meshes: Path, tmp_path: Path, monkeypatch):
    """A picture that cannot be written (here: a full disk) is an error of the whole batch,
    not an error row: `ResultsError`, the rows written until then kept, none for that mesh.
    An error row of an earlier version that names the pictures' folder (it checked the
    folder only after the work) is an output problem too: computed again, not kept."""
    import vpq_jax._exact._render as render
    from vpq_jax._batch._job import error_row
    from vpq_jax._batch._store import ResultStore

    folder = tmp_path / "m"
    folder.mkdir()
    (folder / "a_bad.obj").write_bytes((meshes / "nan.obj").read_bytes())
    box = folder / "b_box.stl"
    box.write_bytes(_boxes(meshes)[0].read_bytes())
    out, images = tmp_path / "r.jsonl", tmp_path / "r_images"
    legacy = f"FileExistsError: [Errno 17] File exists: '{images}'"
    with ResultStore(out) as store:
        store.append(error_row(str(box), BatchOptions(images=True, **SMALL), legacy))

    def run():
        return vq.batch([folder], out, workers=0, images=True, progress=False, **SMALL)

    def full(path, rgb):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(render, "save_image", full)
    with pytest.raises(
        ResultsError, match=r"cannot write the picture .*b_box-\w+\.png: \[Errno 28\] No"
    ):
        run()
    rows = {Path(r["path"]).name: r for r in read_results(out)}
    assert re.search(_error_message("nan.obj"), rows["a_bad.obj"]["error"])
    assert rows["b_box.stl"]["error"] == legacy  # still the old row: not replaced
    monkeypatch.undo()
    res = run()
    assert (res.ok, res.error, res.skipped) == (1, 0, 1)
    (row,) = res.rows
    assert row["path"] == str(box) and Path(row["image"]).parent == images
    assert Path(row["image"]).is_file()


# -------------------------------------------------------- subprocess: killed, then resumed


def _start(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "vpq_jax._cli", "batch", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: the kill takes the worker too
    )


def _count(out: Path) -> int:
    try:
        return len(read_results(out))
    except ResultsError:  # not created yet
        return 0


def _stop_all(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate()


@pytest.fixture(scope="module")
def killed_and_resumed(meshes: Path, worker_env, tmp_path_factory) -> dict:
    """For each format, in parallel: ``vpq batch`` on the 22 files, SIGKILLed (process
    group: driver and worker) once it has written `KILL_AFTER` rows; a torn line appended
    (JSONL: to the results; Parquet: to its journal); then the same command again."""
    d = tmp_path_factory.mktemp("kill")
    outs = {f: d / f"results.{f}" for f in FORMATS}

    def args(f: str) -> list[str]:
        return [str(meshes), "--out", str(outs[f]), *SMALL_ARGS, "--quiet", "--json"]

    procs = {f: _start(args(f), worker_env) for f in FORMATS}
    waiting, deadline = set(FORMATS), time.monotonic() + 300
    try:
        while waiting:
            for f in sorted(waiting):
                if _count(outs[f]) >= KILL_AFTER:
                    os.killpg(procs[f].pid, signal.SIGKILL)
                    procs[f].communicate()
                    waiting.discard(f)
                elif procs[f].poll() is not None:
                    pytest.fail(f"{f}: finished before it was killed: {procs[f].stderr.read()}")
            assert time.monotonic() < deadline, "the batches did not get going"
            time.sleep(0.02)
    finally:
        _stop_all(procs.values())
    result: dict = {}
    for f in FORMATS:
        log = outs[f] if f == "jsonl" else Path(f"{outs[f]}{JOURNAL_SUFFIX}")
        before_bytes = log.read_bytes() if log.exists() else b""
        complete = before_bytes[: before_bytes.rfind(b"\n") + 1]
        with open(log, "ab") as fh:
            fh.write(b'{"path": "/torn/line.obj", "name": "li')
        result[f] = {
            "before": read_results(outs[f]),
            "complete": complete,
            "lock_left": Path(f"{outs[f]}{LOCK_SUFFIX}").exists(),
        }
    procs = {f: _start(args(f), worker_env) for f in FORMATS}
    try:
        for f, p in procs.items():
            stdout, stderr = p.communicate(timeout=300)
            assert p.returncode == 0, stderr
            result[f].update(summary=json.loads(stdout.strip().splitlines()[-1]), stderr=stderr)
            result[f]["after"] = read_results(outs[f])
            result[f]["out"] = outs[f]
    finally:
        _stop_all(procs.values())
    return result


@pytest.mark.parametrize("fmt", FORMATS)
def test_killed_batch_resumes_where_it_stopped(killed_and_resumed, meshes: Path, fmt) -> None:
    run = killed_and_resumed[fmt]
    before, after, summary = run["before"], run["after"], run["summary"]
    k = len(before)
    assert KILL_AFTER <= k < 22
    assert run["lock_left"]  # the killed run could not remove its lock file ...
    assert not Path(f"{run['out']}{LOCK_SUFFIX}").exists()  # ... the rerun took and removed it
    # exactly one row per mesh, 20 ok and the 2 planted errors
    expected = sorted(str(p) for p in [*_boxes(meshes), meshes / "garbage.obj", meshes / "nan.obj"])
    assert sorted(r["path"] for r in after) == expected
    by_name = {r["name"]: r for r in after}
    assert sum(r["status"] == "ok" for r in after) == 20
    for name in ("garbage.obj", "nan.obj"):
        assert re.search(_error_message(name), by_name[name]["error"])
    # the rerun did only the missing ones, and left the earlier rows as they were
    assert summary["total"] == 22 and summary["skipped"] == k
    assert summary["ok"] + summary["error"] == 22 - k
    rows = {r["path"]: r for r in after}
    assert all(rows[r["path"]] == r for r in before)
    assert len({r["run_id"] for r in before}) == 1
    new_runs = {r["run_id"] for r in after if r["path"] not in {b["path"] for b in before}}
    assert new_runs == {summary["run_id"]} and summary["run_id"] != before[0]["run_id"]
    if fmt == "jsonl":  # the torn line is gone, the complete lines are untouched
        data = run["out"].read_bytes()
        assert data.startswith(run["complete"]) and b"/torn/line.obj" not in data
        assert data.count(b"\n") == 22
    else:
        assert not Path(f"{run['out']}{JOURNAL_SUFFIX}").exists()


RERUN_KILL_AFTER = 1  # new rows
SIGNALS = [signal.SIGINT, signal.SIGKILL]


def _new_lines(out: Path, fmt: str) -> int:
    """Rows a rerun has written so far, from the raw files (cheap enough to poll without
    falling behind a fast rerun: parsing four results files each round did, in a CI run,
    until the reruns had finished): the lines appended to the 22 of a JSONL file, or the
    lines of a Parquet file's journal."""
    try:
        if fmt == "jsonl":
            return out.read_bytes().count(b"\n") - 22
        return Path(f"{out}{JOURNAL_SUFFIX}").read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


@pytest.fixture(scope="module")
def rerun_killed(killed_and_resumed, meshes: Path, worker_env, tmp_path_factory) -> dict:
    """For each format and signal, in parallel: a copy of the complete results of
    `killed_and_resumed` (22 rows), then the same command with another
    ``--distance-factor`` (every row to be replaced), sent the signal (process group: as
    Ctrl-C or kill -9 of the job) once it has written `RERUN_KILL_AFTER` new rows."""
    d = tmp_path_factory.mktemp("rerun")
    cases = [(f, s) for f in FORMATS for s in SIGNALS]
    runs: dict = {}
    for f, s in cases:
        out = d / f"{s.name}.{f}"
        shutil.copyfile(killed_and_resumed[f]["out"], out)
        runs[f, s] = {"out": out, "before": read_results(out)}
    # --samples too: each row then builds its soft model anew (seconds), so that the rerun
    # cannot finish between two polls (on a fresh clone it did, with the cached models)
    args = [str(meshes), *SMALL_ARGS, "--distance-factor=4", "--samples=600", "--quiet", "--json"]
    procs = {c: _start([*args, "--out", str(runs[c]["out"])], worker_env) for c in cases}
    waiting, deadline = set(cases), time.monotonic() + 300
    try:
        while waiting:
            for c in sorted(waiting, key=str):
                if _new_lines(runs[c]["out"], c[0]) >= RERUN_KILL_AFTER:
                    os.killpg(procs[c].pid, c[1])
                    runs[c]["stderr"] = procs[c].communicate(timeout=60)[1]
                    runs[c]["returncode"] = procs[c].returncode
                    waiting.discard(c)
                elif procs[c].poll() is not None:
                    pytest.fail(f"{c}: finished before it was killed: {procs[c].stderr.read()}")
            assert time.monotonic() < deadline, "the reruns did not get going"
            time.sleep(0.02)
    finally:
        _stop_all(procs.values())
    for run in runs.values():
        run["after"] = read_results(run["out"])
    return runs


@pytest.mark.parametrize("sig", SIGNALS, ids=lambda s: s.name)
@pytest.mark.parametrize("fmt", FORMATS)
def test_a_killed_rerun_with_changed_options_loses_no_row(rerun_killed, fmt, sig) -> None:
    """Every mesh still has a row: the earlier one, untouched, or its replacement (new
    options, the same status); the rows written before the signal are there. Ctrl-C (exit
    130) ends with a compact file; after kill -9 (JSONL) the replaced rows are still in the
    file, before their replacements. (Before the fix the rerun removed all 22 rows before
    computing, and left only its new ones.)"""
    run = rerun_killed[fmt, sig]
    before = {r["path"]: r for r in run["before"]}
    after = {r["path"]: r for r in run["after"]}
    assert len(before) == 22 and sorted(after) == sorted(before)
    new = [p for p, r in after.items() if r != before[p]]
    assert len(new) >= RERUN_KILL_AFTER
    for p in new:
        assert json.loads(after[p]["options"])["distance_factor"] == 4.0
        assert after[p]["run_id"] != before[p]["run_id"]
        assert after[p]["status"] == before[p]["status"]
        if after[p]["status"] == "ok":
            assert after[p]["distance"] == pytest.approx(4.0, rel=1e-6)
    log = run["out"] if fmt == "jsonl" else Path(f"{run['out']}{JOURNAL_SUFFIX}")
    if sig == signal.SIGINT:
        assert run["returncode"] == 130 and run["stderr"].strip() == "vpq: interrupted"
        assert not log.exists() if fmt == "parquet" else log.read_text().count("\n") == 22
    else:
        assert run["returncode"] == -signal.SIGKILL
        if fmt == "jsonl":
            assert len(log.read_text().splitlines()) == 22 + len(new)
        else:  # the journal holds the rows since the last rewrite of the Parquet file
            assert log.exists()


def test_box_rows_against_the_closed_form(killed_and_resumed, meshes: Path) -> None:
    """Each box row's exact KL matches the closed form at its eye to the pixel sampling
    error at 128^2 and within its own error estimate (measured <= 2.3e-4 nats when this
    was written; with the dependencies a fresh install took on 2026-12-22, numpy 2.4.6,
    trimesh 5.2.5 and embreex 4.4.0, box05's eye is one where 128^2 is off by 1.86e-3,
    inside its estimate of 1.87e-3, and the code of ac71fb4 gives the same row), and its
    eye is at least as good, in the
    closed form, as the best of 2562 directions at the same distance, up to that error
    (the exact pass, not the closed form, chooses among the candidates)."""
    rows = {r["path"]: r for r in killed_and_resumed["jsonl"]["after"]}
    dirs = vq.sphere_points(2562)
    for box in _boxes(meshes):
        mesh, row = vq.load_mesh(box), rows[str(box)]
        eye = np.array(row["eye"])
        at_eye = float(_closed_form_kl(mesh, eye)[0])
        assert abs(row["exact_kl"] - at_eye) < 3e-3, box.name
        assert abs(row["exact_kl"] - at_eye) <= row["exact_kl_error"], box.name  # honest
        best = float(_closed_form_kl(mesh, mesh.center + 3.0 * mesh.radius * dirs).min())
        assert at_eye <= best + 3e-4, (box.name, at_eye, best)


def test_strict_exit_code_and_nothing_to_do(killed_and_resumed, meshes, worker_env) -> None:
    out = killed_and_resumed["jsonl"]["out"]
    cmd = [sys.executable, "-m", "vpq_jax._cli", "batch", str(meshes), "--out", str(out)]
    run = subprocess.run(
        [*cmd, *SMALL_ARGS, "--strict", "--quiet", "--json"],
        env=worker_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 1, run.stderr  # two error rows among the INPUTs
    summary = json.loads(run.stdout)
    assert (summary["skipped"], summary["skipped_error"], summary["ok"]) == (22, 2, 0)


def test_inline_and_local_pool_agree(inline, killed_and_resumed) -> None:
    """The same computation in this process (x64 on globally, off for the batch) and in
    worker subprocesses gives the same result: bit for bit once numba's kernels are in its
    disk cache. On a fresh installation the process that compiles a kernel runs that
    compilation's code, which rounds differently from the same kernel loaded from the cache
    by the others (measured: sums 1e-6 apart, reproducibly; cause not found). A box has
    mirror-image views of equal KL, so such a difference can move the eye to a twin (seen
    in a clean-clone CI run). So: the same status, the same exact KL, and both eyes equally
    good in the closed form (`_closed_form_kl`). The twins' converged exact KL agree within
    their error estimates (each converged view errs by up to its estimate: 0.70354 and
    0.70340 were seen for twins in a clean-clone run), so: the same status, exact values
    within the sum of their errors, and both eyes equally good in the closed form."""
    pool = {r["path"]: r for r in killed_and_resumed["jsonl"]["after"]}
    for row in inline.rows:
        other = pool[row["path"]]
        assert other["status"] == row["status"]
        if row["status"] == "ok":
            tol = row["exact_error"] + other["exact_error"] + 1e-6
            assert abs(other["exact_value"] - row["exact_value"]) <= tol
            mesh = vq.load_mesh(row["path"])
            kls = _closed_form_kl(mesh, np.array([row["eye"], other["eye"]]))
            assert kls[0] == pytest.approx(kls[1], abs=1e-4)


# ------------------------------------------------------------------ dead workers, Dask


def _worker_computing(timeout: float = 60.0) -> multiprocessing.Process:
    """The local pool's worker process once it is computing its first mesh: it has sent
    its ready message (the compilation cache is off, so jax is not imported in its
    start-up) and run_one has imported jaxlib."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for p in multiprocessing.active_children():
            if p.name == "vpq-batch-0" and p.pid:
                try:
                    if "jaxlib" in Path(f"/proc/{p.pid}/maps").read_text():
                        return p
                except OSError:
                    pass
        time.sleep(0.02)
    pytest.fail("no batch worker started computing")


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
def test_a_dead_worker_becomes_an_error_row(meshes: Path, tmp_path: Path, monkeypatch) -> None:
    """SIGKILL the worker while it computes a box: that box is an error row naming the
    signal, a new worker does the rest; the pool (passed in) then serves another batch
    with that same worker."""
    monkeypatch.setenv("VPQ_COMPILATION_CACHE", "0")
    paths = [_boxes(meshes)[0], meshes / "garbage.obj", meshes / "nan.obj"]
    done: dict = {}
    with vq.LocalPool(1) as pool:

        def run() -> None:
            done["res"] = vq.batch(
                paths, tmp_path / "a.jsonl", workers=pool, progress=False, **SMALL
            )

        thread = threading.Thread(target=run)
        thread.start()
        victim = _worker_computing()
        os.kill(victim.pid, signal.SIGKILL)
        thread.join(120)
        assert not thread.is_alive() and "res" in done
        rows = {Path(r["path"]).name: r for r in done["res"].rows}
        died = rows[paths[0].name]
        assert died["status"] == "error"
        assert died["error"].startswith("WorkerDied: the worker process died while running")
        assert "killed by SIGKILL" in died["error"] and str(victim.pid) in died["worker"]
        for name in ("garbage.obj", "nan.obj"):  # computed by a new worker
            assert re.search(_error_message(name), rows[name]["error"])
            assert str(victim.pid) not in rows[name]["worker"]
        assert died["sha256"] == hashlib.sha256(paths[0].read_bytes()).hexdigest()
        assert len(read_results(tmp_path / "a.jsonl")) == 3
        kept = vq.batch(paths, tmp_path / "a.jsonl", workers=pool, progress=False, **SMALL)
        assert (kept.skipped, kept.skipped_error) == (3, 3)  # like any error row
        again = vq.batch(paths[1:], tmp_path / "b.jsonl", workers=pool, progress=False, **SMALL)
        assert [r["worker"] for r in again.rows] == [rows[p.name]["worker"] for p in paths[1:]]
        (worker,) = [p for p in multiprocessing.active_children() if p.name == "vpq-batch-0"]
    worker.join(10)
    assert not worker.is_alive()  # closed with the pool


def test_a_worker_that_cannot_start_is_a_clear_error(meshes, tmp_path, worker_env) -> None:
    script = tmp_path / "unguarded.py"  # spawned workers import it again: batch in a worker
    out = tmp_path / "r.jsonl"
    script.write_text(
        f"import vpq_jax\nvpq_jax.batch([{str(meshes / 'nan.obj')!r}], {str(out)!r}, "
        "progress=False)\n"
    )
    run = subprocess.run(
        [sys.executable, str(script)], env=worker_env, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 1
    assert "batch worker process 0 failed while starting" in run.stderr
    assert "if __name__ == '__main__':" in run.stderr


def test_dask_local_cluster_gives_the_local_pool_results(
    killed_and_resumed, meshes: Path, worker_env, tmp_path: Path, monkeypatch
) -> None:
    """Same options on a dask.distributed LocalCluster of 2 worker processes. Tolerance:
    the same float32 program on the same CPU, so the same numbers (measured bit for bit
    with 1 and 2 CPUs per process); 1e-6 allows for XLA choosing another vectorisation."""
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed")
    for key in ("PYTHONPATH", "VPQ_COMPILATION_CACHE", "VPQ_CACHE_DIR"):  # for the workers
        monkeypatch.setenv(key, worker_env[key])
    paths = _boxes(meshes)[:4] + [meshes / "nan.obj"]
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        res = vq.batch(paths, tmp_path / "dask.jsonl", client=client, progress=False, **SMALL)
    assert (res.ok, res.error, res.skipped) == (4, 1, 0)
    assert res.backend.startswith("Dask cluster at tcp://")
    pool = {r["path"]: r for r in killed_and_resumed["jsonl"]["after"]}
    for row in res.rows:
        assert row["worker"].startswith("dask tcp://")
        local = pool[row["path"]]
        assert row["status"] == local["status"] and row["options"] == local["options"]
        if row["status"] == "ok":
            # NUMBA_ULP: the kernels' compiled and cache-loaded sums differ by an ulp
            np.testing.assert_allclose(row["eye"], local["eye"], rtol=NUMBA_ULP, atol=NUMBA_ULP)
            assert row["exact_value"] == pytest.approx(local["exact_value"], rel=NUMBA_ULP)
        else:
            assert row["error"] == local["error"]


# ------------------------------------------------------------------------- command errors


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["{m}/missing.obj", "--out", "{o}.jsonl"], r"INPUT not found"),
        (["{m}", "--out", "{o}.csv"], r"must end in \.parquet or \.jsonl \(got \.csv\)"),
        (["{m}", "--out", "{o}"], r"must end in .* \(got no extension\)"),
        (["{m}", "--out", "{o}.jsonl", "--workers", "0"], r"--workers must be an integer >= 1"),
        (["{m}", "--out", "{o}.jsonl", "--measure", "beauty"], r"invalid choice: 'beauty'"),
        (["{m}", "--out", "{o}.jsonl", "--select", "0"], r"select must be an integer >= 1"),
        (["{m}", "--out", "{o}.jsonl", "--starts", "0"], r"starts must be an integer >= 1"),
        (["{m}", "--out", "{o}.jsonl", "--resolution", "4"], r"resolution must be"),
        (["{m}", "--out", "{o}.jsonl", "--distance-factor", "1"], r"distance_factor must be"),
        (["{m}", "--out", "{o}.jsonl", "--dask-local", "0"], r"--dask-local must be an integer"),
        (["{m}", "--out", "{o}.jsonl", "--workers", "2", "--dask-local", "2"], r"--workers sets"),
        (
            ["{m}", "--out", "{o}.jsonl", "--scheduler", "tcp://x:1", "--dask-local", "2"],
            r"not allowed with",
        ),
        (["{m}/notes.md", "--out", "{o}.jsonl"], r"notes\.md is not a mesh format"),
        (["{e}", "--out", "{o}.jsonl"], r"holds no mesh files"),
        (["{m}", "--out", "{d}"], r"results path is a directory"),
        (
            ["{m}", "--out", "{f}/r.jsonl"],
            r"cannot write the results file: .*/file is not a folder",
        ),
        (["{m}", "--out", "{o}.jsonl", "--images"], r"pictures: .*/results_images is not a folder"),
        (
            ["{m}", "--out", "{o}.parquet", "--images"],
            r"pictures: .*results_images is not a folder",
        ),
        (["--out", "{o}.jsonl"], r"the following arguments are required: INPUT"),
    ],
)
def test_bad_arguments_are_one_line_errors(meshes, tmp_path, capsys, argv, pattern) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "dir.jsonl").mkdir()
    (tmp_path / "file").write_text("a file where a folder must go\n")
    (tmp_path / "results_images").write_text("a file where the pictures must go\n")
    fill = {"m": meshes, "o": tmp_path / "results", "e": tmp_path / "empty"}
    fill.update(d=tmp_path / "dir.jsonl", f=tmp_path / "file")
    before = sorted(tmp_path.rglob("*"))
    assert main(["batch", *(a.format(**fill) for a in argv)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vpq: error: "), err
    assert re.search(pattern, err[0]), err[0]
    assert sorted(tmp_path.rglob("*")) == before  # nothing written


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes anywhere")
def test_a_read_only_results_folder_is_refused_before_any_work(meshes, tmp_path, capsys) -> None:
    """Rows are appended to the file, but replaced rows are compacted by an atomic
    rewrite, which needs the folder: a writable file in a read-only folder is refused at
    once (it used to run to the end)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    out = folder / "r.jsonl"
    out.write_text("")
    folder.chmod(0o555)
    try:
        assert main(["batch", str(meshes), "--out", str(out), *SMALL_ARGS, "--quiet"]) == 2
    finally:
        folder.chmod(0o755)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(
        r"cannot write the results file in .*/ro: Permission", err[0]
    )
    assert out.read_text() == "" and sorted(p.name for p in folder.iterdir()) == ["r.jsonl"]


@pytest.mark.parametrize(
    "module, flag, pattern",
    [
        (
            "distributed",
            ["--dask-local", "1"],
            r"needs dask\.distributed .*pip install vpq_jax\[dask\]",
        ),
        ("pyarrow", [], r"needs pyarrow: pip install vpq_jax\[parquet\]"),
    ],
)
def test_missing_extras_are_named(meshes, tmp_path, capsys, monkeypatch, module, flag, pattern):
    monkeypatch.setitem(sys.modules, module, None)  # import -> ImportError
    monkeypatch.delitem(sys.modules, "vpq_jax._batch._dask", raising=False)
    monkeypatch.delattr(vq, "_batch_dask", raising=False)
    out = tmp_path / ("r.parquet" if module == "pyarrow" else "r.jsonl")
    assert main(["batch", str(meshes), "--out", str(out), *flag]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(pattern, err[0]), err
    assert not out.exists()


def test_batch_help(capsys) -> None:
    assert main(["batch", "--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--out", "--select", "--images", "--workers", "--scheduler", "--dask-local"):
        assert flag in text
