"""The results store of `vpq batch` (`vpq_jax._batch._store`): round trips in both formats,
torn last lines, atomic rewrites, the Parquet journal, one row per path, the lock."""

from __future__ import annotations

import json
import math
import os
import stat
import sys
from pathlib import Path

import pytest

from vpq_jax._batch._store import (
    COLUMNS,
    JOURNAL_SUFFIX,
    LOCK_SUFFIX,
    ResultsError,
    ResultStore,
    atomic_write,
    empty_row,
    read_results,
)

REPO = Path(__file__).resolve().parents[1]


def _row(path: str, i: int, **extra) -> dict:
    """A row with a value of every kind of column."""
    row = empty_row()
    row.update(
        path=path,
        name=Path(path).name,
        sha256=f"{i:064x}",
        status="ok",
        warnings=[f"UserWarning: note {i}"],
        faces=12 + i,
        vertices=8,
        measure="kl",
        eye=[1.5 + i, -2.0, 0.25],
        direction=[0.6, -0.8, 0.0],
        distance=3.0,
        soft_value=0.7 + i / 100,
        exact_value=0.71,
        exact_visible_faces=6,
        selected_eyes=[[1.0, 2.0, 3.0], [-1.0, -2.0, -3.0]],
        selected_kl=0.02,
        selected_view_kl=[0.7, 0.72],
        seconds_total=0.5,
        worker_cpus=[0, 1],
        version="0.1.0",
        options='{"measure":"kl"}',
        run_id="run1",
        finished="2026-01-01T00:00:00+00:00",
    )
    row.update(extra)
    return row


def _formats() -> list:
    try:
        import pyarrow  # noqa: F401

        has_arrow = True
    except ImportError:
        has_arrow = False
    skip = pytest.mark.skipif(not has_arrow, reason="pyarrow is not installed")
    return ["jsonl", pytest.param("parquet", marks=skip)]


@pytest.mark.parametrize("fmt", _formats())
def test_rows_survive_a_round_trip(tmp_path: Path, fmt: str) -> None:
    out = tmp_path / f"results.{fmt}"
    rows = [_row(f"/m/{i}.obj", i) for i in range(3)]
    rows[1].update(status="error", error="MeshError: empty", eye=None, selected_eyes=None)
    rows[2].update(soft_value=float("nan"))  # stored as null
    with ResultStore(out, rewrite_seconds=0) as store:
        for r in rows:
            store.append(r)
    got = read_results(out)
    expected = [dict(r) for r in rows]
    expected[2]["soft_value"] = None
    assert got == expected
    assert list(got[0]) == list(COLUMNS)
    assert not (tmp_path / f"results.{fmt}{LOCK_SUFFIX}").exists()
    assert not (tmp_path / f"results.{fmt}{JOURNAL_SUFFIX}").exists()
    with ResultStore(out) as store:  # reopened: the same rows
        assert list(store.rows.values()) == expected


def test_parquet_types(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "r.parquet"
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
    schema = pq.read_schema(out)
    assert str(schema.field("faces").type) == "int64"
    assert str(schema.field("eye").type) == "list<element: double>"
    assert str(schema.field("selected_eyes").type) == "list<element: list<element: double>>"
    assert schema.names == list(COLUMNS)


def test_torn_last_line_is_skipped_then_cut(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
        store.append(_row("/m/b.obj", 1))
    good = out.read_bytes()
    with open(out, "ab") as fh:  # what a kill in the middle of a write leaves
        fh.write(b'{"path":"/m/c.obj","name":"c.o')
    assert [r["path"] for r in read_results(out)] == ["/m/a.obj", "/m/b.obj"]
    assert out.read_bytes().startswith(good) and len(out.read_bytes()) > len(good)  # read-only
    with ResultStore(out) as store:
        assert out.read_bytes() == good  # cut when opened for writing
        store.append(_row("/m/c.obj", 2))
    lines = out.read_bytes().splitlines()
    assert len(lines) == 3 and [json.loads(x)["path"] for x in lines][-1] == "/m/c.obj"


@pytest.mark.parametrize("fmt", _formats())
def test_a_complete_last_row_without_its_newline_is_kept(tmp_path: Path, fmt: str) -> None:
    """Bytes after the last newline that are JSON are a whole row (a torn write is never
    JSON: a row ends with its closing brace): kept, and ended with a newline before the
    next row is appended. (Written by hand, or by a tool that omits the last newline.)"""
    out = tmp_path / f"r.{fmt}"
    log = out if fmt == "jsonl" else Path(f"{out}{JOURNAL_SUFFIX}")
    if fmt == "parquet":
        with ResultStore(out) as store:
            store.append(_row("/m/p.obj", 9))
    lines = [json.dumps(_row("/m/a.obj", 0)), json.dumps(_row("/m/b.obj", 1))]
    log.write_text(lines[0] + "\n" + lines[1])
    expected = ["/m/a.obj", "/m/b.obj"] if fmt == "jsonl" else ["/m/p.obj", "/m/a.obj", "/m/b.obj"]
    assert [r["path"] for r in read_results(out)] == expected
    store = ResultStore(out)
    assert list(store.rows) == expected
    store.append(_row("/m/c.obj", 2))
    _kill(store)  # to see the journal as it is before the close folds it in
    assert [json.loads(x)["path"] for x in log.read_text().splitlines()] == [
        "/m/a.obj",
        "/m/b.obj",
        "/m/c.obj",
    ]
    assert [r["path"] for r in read_results(out)] == [*expected, "/m/c.obj"]


def test_temp_files_of_a_killed_writer_are_removed(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    (tmp_path / ".r.jsonl.abc123.tmp").write_text("half a rewrite")
    (tmp_path / ".other.tmp").write_text("not ours")
    with ResultStore(out):
        assert sorted(p.name for p in tmp_path.iterdir()) == [
            ".other.tmp",
            "r.jsonl",
            "r.jsonl.lock",
        ]


def test_corrupt_line_in_the_middle_is_an_error(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    line = json.dumps(_row("/m/a.obj", 0))
    out.write_text(f"{line}\nnot json\n{line}\n")
    with pytest.raises(ResultsError, match=r"line 2 is not valid JSON.*corrupt"):
        read_results(out)
    with pytest.raises(ResultsError, match=r"line 2 is not valid JSON"):
        ResultStore(out)
    assert not Path(f"{out}{LOCK_SUFFIX}").exists()  # the lock is released on failure
    out.write_text('{"name": "x"}\n')
    with pytest.raises(ResultsError, match=r"line 1 is not a vpq batch row"):
        read_results(out)
    out.write_text(json.dumps({**_row("/m/a.obj", 0), "colour": "red"}) + "\n")
    with pytest.raises(ResultsError, match=r"columns this vpq_jax does not know \(colour\)"):
        read_results(out)


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path: Path) -> None:
    target = tmp_path / "r.jsonl"
    target.write_text("old contents\n")

    def half_then_fail(tmp: str) -> None:
        with open(tmp, "w") as fh:
            fh.write("new cont")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(str(target), half_then_fail)
    assert target.read_text() == "old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.jsonl"]  # no temp file left


@pytest.mark.parametrize("fmt", _formats())
def test_rewrites_keep_the_mode_and_new_files_get_the_umask(tmp_path: Path, fmt: str) -> None:
    """A new results file gets 0666 & ~umask, as `open` gives (umask 027: 0640); a rewrite
    (JSONL: the compaction of a replaced row; Parquet: every write) keeps the file's mode."""
    out = tmp_path / f"r.{fmt}"
    old = os.umask(0o027)
    try:
        with ResultStore(out, rewrite_seconds=0) as store:
            store.append(_row("/m/a.obj", 0))
            store.append(_row("/m/a.obj", 1))  # a replacement: the file is rewritten
        assert stat.S_IMODE(out.stat().st_mode) == 0o640
        out.chmod(0o664)
        with ResultStore(out, rewrite_seconds=0) as store:
            store.append(_row("/m/a.obj", 2))
            store.append(_row("/m/b.obj", 3))
        assert stat.S_IMODE(out.stat().st_mode) == 0o664
        new = tmp_path / "new.txt"
        atomic_write(str(new), lambda tmp: Path(tmp).write_text("x"))
        assert stat.S_IMODE(new.stat().st_mode) == 0o640
    finally:
        os.umask(old)
    assert [r["sha256"] for r in read_results(out)] == [f"{2:064x}", f"{3:064x}"]


def test_parquet_rewrite_failure_keeps_the_old_file(tmp_path: Path, monkeypatch) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "r.parquet"
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
        store.append(_row("/m/b.obj", 1))
    before = out.read_bytes()
    real = pq.write_table

    def broken(table, where, **kw):
        real(table.slice(0, 0), where, **kw)  # a partial file, then the failure
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", broken)
    store = ResultStore(out, rewrite_seconds=0)
    with pytest.raises(OSError, match="disk full"):
        store.append(_row("/m/a.obj", 5))  # in the journal, then the rewrite fails
    assert out.read_bytes() == before
    names = sorted(p.name for p in tmp_path.iterdir())  # no temporary file left
    assert names == ["r.parquet", f"r.parquet{JOURNAL_SUFFIX}", f"r.parquet{LOCK_SUFFIX}"]
    assert [r["sha256"] for r in read_results(out)] == [f"{1:064x}", f"{5:064x}"]
    assert list(store.rows) == ["/m/b.obj", "/m/a.obj"]  # the store still matches the files
    monkeypatch.setattr(pq, "write_table", real)
    store.close()
    assert [r["sha256"] for r in read_results(out)] == [f"{1:064x}", f"{5:064x}"]
    assert pq.read_table(out).column("path").to_pylist() == ["/m/b.obj", "/m/a.obj"]


def test_parquet_journal_replay_after_a_kill(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    out = tmp_path / "r.parquet"
    journal = Path(f"{out}{JOURNAL_SUFFIX}")
    store = ResultStore(out, rewrite_seconds=0)
    store.append(_row("/m/a.obj", 0))  # rewritten into the Parquet file at once
    store.rewrite_seconds = 3600.0
    store.append(_row("/m/b.obj", 1))  # only in the journal
    store.append(_row("/m/c.obj", 2))
    # a kill now: nothing more is written, the lock dies with the process
    store._log.close()
    store._lock.fh.close()
    with open(journal, "ab") as fh:
        fh.write(b'{"path":"/m/d.o')  # torn
    assert [r["path"] for r in read_results(out)] == ["/m/a.obj", "/m/b.obj", "/m/c.obj"]
    with ResultStore(out) as store:
        assert list(store.rows) == ["/m/a.obj", "/m/b.obj", "/m/c.obj"]
    assert not journal.exists()  # folded into the Parquet file on close
    import pyarrow.parquet as pq

    assert pq.read_table(out).column("path").to_pylist() == ["/m/a.obj", "/m/b.obj", "/m/c.obj"]


def _kill(store: ResultStore) -> None:
    """What a SIGKILL of the writer leaves: nothing more is written, the lock dies with
    the process."""
    store._log.close()
    store._lock.fh.close()


@pytest.mark.parametrize("fmt", _formats())
def test_a_replaced_row_is_appended_then_compacted(tmp_path: Path, fmt: str) -> None:
    """A row replacing one of the same path is appended, not rewritten into the file, so
    the old row stays until the new one is there; the file is compacted to one row per
    path on close. A kill at any point leaves the old or the new row of every path."""
    out = tmp_path / f"r.{fmt}"
    log = out if fmt == "jsonl" else Path(f"{out}{JOURNAL_SUFFIX}")
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
        store.append(_row("/m/b.obj", 1))
        store.append(_row("/m/c.obj", 2))
    store = ResultStore(out, rewrite_seconds=3600)
    assert [r["sha256"] for r in read_results(out)] == [f"{i:064x}" for i in (0, 1, 2)]
    store.append(_row("/m/a.obj", 7, run_id="run2"))  # the options changed
    paths = [json.loads(line)["path"] for line in log.read_text().splitlines()]
    assert paths == (
        ["/m/a.obj", "/m/b.obj", "/m/c.obj", "/m/a.obj"] if fmt == "jsonl" else ["/m/a.obj"]
    )
    _kill(store)
    rows = read_results(out)
    assert [(r["path"], r["sha256"]) for r in rows] == [
        ("/m/b.obj", f"{1:064x}"),
        ("/m/c.obj", f"{2:064x}"),
        ("/m/a.obj", f"{7:064x}"),
    ]
    with ResultStore(out) as store:  # the next run: the same rows
        assert list(store.rows.values()) == rows
        store.append(_row("/m/b.obj", 8))
    after = read_results(out)
    assert [r["sha256"] for r in after] == [f"{i:064x}" for i in (2, 7, 8)]
    if fmt == "jsonl":  # compacted on close
        assert [json.loads(x) for x in out.read_text().splitlines()] == after
    else:
        assert not log.exists()


def test_replaced_rows_are_compacted_as_they_outnumber_the_rows(tmp_path: Path) -> None:
    """JSONL: the file holds at most twice the lines of its rows, whatever is replaced."""
    out = tmp_path / "r.jsonl"
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
        store.append(_row("/m/b.obj", 1))
        for i in range(2, 9):
            store.append(_row("/m/a.obj", i))
            assert len(out.read_text().splitlines()) <= 2 * 2
            assert read_results(out)[-1]["sha256"] == f"{i:064x}"


def test_duplicate_lines_are_compacted_last_wins(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    first, second = _row("/m/a.obj", 0), _row("/m/a.obj", 1)
    out.write_text(json.dumps(first) + "\n" + json.dumps(second) + "\n")  # concatenated files
    assert read_results(out) == [second]
    with ResultStore(out):
        pass
    assert out.read_text().splitlines() == [json.dumps(second, separators=(",", ":"))]


def test_a_second_writer_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "r.jsonl"
    with ResultStore(out):
        with pytest.raises(ResultsError, match=r"being written by another vpq batch \(pid \d+\)"):
            ResultStore(out)
    with ResultStore(out):  # released
        pass


def test_bad_results_paths(tmp_path: Path, monkeypatch) -> None:
    with pytest.raises(ResultsError, match=r"must end in .parquet or .jsonl \(got \.csv\)"):
        ResultStore(tmp_path / "r.csv")
    with pytest.raises(ResultsError, match=r"got no extension"):
        ResultStore(tmp_path / "results")
    (tmp_path / "d.jsonl").mkdir()
    with pytest.raises(ResultsError, match=r"results path is a directory"):
        ResultStore(tmp_path / "d.jsonl")
    with pytest.raises(ResultsError, match=r"results file not found"):
        read_results(tmp_path / "none.jsonl")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    with pytest.raises(ResultsError, match=r"needs pyarrow: pip install vpq_jax\[parquet\]"):
        ResultStore(tmp_path / "r.parquet")


def test_rows_must_have_known_columns(tmp_path: Path) -> None:
    with ResultStore(tmp_path / "r.jsonl") as store:
        with pytest.raises(ResultsError, match=r"unknown columns \['colour'\]"):
            store.append({**_row("/m/a.obj", 0), "colour": "red"})
        with pytest.raises(ResultsError, match=r"row has no path"):
            store.append(empty_row())
        store.append({"path": "/m/b.obj", "exact_value": math.inf})
    (row,) = read_results(tmp_path / "r.jsonl")
    assert row["exact_value"] is None and row["path"] == "/m/b.obj"


# A holder of the results lock, run in a subprocess: open and close a ResultStore (take and
# release RESULTS.lock) in a loop; while holding it, create a marker file with O_EXCL, which
# fails if another process holds the lock at the same time (an overlap).
_HAMMER = """
import json, os, sys, time
from vpq_jax._batch._store import ResultsError, ResultStore
out, marker, go, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
print("ready", flush=True)
while not os.path.exists(go):
    time.sleep(0.001)
held = overlaps = refused = 0
end = time.monotonic() + seconds
while time.monotonic() < end:
    try:
        store = ResultStore(out)
    except ResultsError:
        refused += 1
        continue
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        overlaps += 1
    else:
        os.close(fd)
        os.unlink(marker)
    held += 1
    store.close()
print(json.dumps({"held": held, "overlaps": overlaps, "refused": refused}), flush=True)
"""


@pytest.mark.skipif(sys.platform == "win32", reason="no fcntl lock on Windows")
def test_the_lock_is_exclusive_under_contention(tmp_path: Path) -> None:
    """Four processes take and release the lock of one results file in a loop for 3 s:
    never two holders at once. (Before the lock checked that its path still names the file
    it locked, this test saw 27 to 58 overlaps in 3 s.)"""
    import subprocess

    out, marker, go = tmp_path / "r.jsonl", tmp_path / "held", tmp_path / "go"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), *sys.path])}
    args = [sys.executable, "-c", _HAMMER, str(out), str(marker), str(go), "3"]
    procs = [subprocess.Popen(args, env=env, stdout=subprocess.PIPE, text=True) for _ in range(4)]
    try:
        assert all(p.stdout.readline().strip() == "ready" for p in procs)
        go.touch()
        stats = [json.loads(p.communicate(timeout=60)[0]) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    assert all(p.returncode == 0 for p in procs)
    assert all(s["held"] > 0 and s["refused"] > 0 for s in stats), stats  # real contention
    assert sum(s["overlaps"] for s in stats) == 0, stats


@pytest.mark.parametrize("replacing", [False, True], ids=["new", "replacing"])
@pytest.mark.parametrize("fmt", _formats())
def test_ctrl_c_after_a_rows_fsync_keeps_the_row(tmp_path: Path, monkeypatch, fmt, replacing):
    """Ctrl-C can land after a row is fsynced but before the store has noted it in memory
    (a reader already sees it). Closing must keep that row: the compaction on close reads
    the files back instead of writing what memory holds. (The store compacted from memory
    and dropped the row; a killed-rerun test saw it once in CI.)"""
    import vpq_jax._batch._store as store_module

    out = tmp_path / f"r.{fmt}"
    with ResultStore(out) as store:
        store.append(_row("/m/a.obj", 0))
        store.append(_row("/m/b.obj", 1))
    store = ResultStore(out, rewrite_seconds=3600)
    store.append(_row("/m/c.obj", 2))  # a row in memory and in the journal before the signal
    real_fsync = os.fsync

    def fsync_then_interrupt(fd):
        real_fsync(fd)
        raise KeyboardInterrupt  # as the signal handler would, right after the fsync

    monkeypatch.setattr(store_module.os, "fsync", fsync_then_interrupt)
    late = _row("/m/a.obj" if replacing else "/m/d.obj", 9, run_id="late")
    with pytest.raises(KeyboardInterrupt):
        store.append(late)
    monkeypatch.setattr(store_module.os, "fsync", real_fsync)
    assert late["path"] in {r["path"] for r in read_results(out)}  # durable already
    store.close()
    rows = {r["path"]: r for r in read_results(out)}
    expected = {"/m/a.obj", "/m/b.obj", "/m/c.obj"} | {late["path"]}
    assert set(rows) == expected
    assert rows[late["path"]]["run_id"] == "late" and rows[late["path"]]["sha256"] == f"{9:064x}"
    if fmt == "parquet":
        assert not Path(f"{out}{JOURNAL_SUFFIX}").exists()  # compacted into the Parquet file
    else:
        assert out.read_text().count("\n") == len(expected)  # one line per path
