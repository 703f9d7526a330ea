"""The results store of a batch: one row per mesh, written by one process (the driver) as
each mesh finishes, so that a killed run loses only the meshes in flight.

Two formats, chosen by the extension of RESULTS:

- ``.jsonl``: one JSON object per line. Each row is appended, flushed and fsynced. A torn
  last line (a kill in the middle of a write: bytes after the last newline that are not
  JSON) is ignored on reading and cut off when the store is opened for writing; a
  complete last row without its newline is kept (the newline is added before appending).
  Any other line that is not a row is an error.
- ``.parquet`` (needs pyarrow): the Parquet file plus an append-only JSON Lines journal
  beside it, ``RESULTS.journal.jsonl``, that takes each row as it comes (fsynced). The
  Parquet file is rewritten from all rows (temporary file in the same folder, then
  `os.replace`) at most every ``rewrite_seconds`` and when the store is closed, which
  then removes the journal. Reading takes the Parquet rows, then the journal's.

A row that replaces one of the same path (the mesh changed, or the options did) is
appended like any other, and the later row of a path wins on reading: the old row stays
until its replacement is written, so an interruption at any point leaves every finished
row, old or new, readable. The file is compacted to one row per path (an atomic rewrite)
when the store is closed, and as it goes once replaced rows outnumber the current ones
(JSONL; Parquet: at each rewrite). Rewrites keep the file's mode. ``RESULTS.lock`` (an
advisory `fcntl.flock`, removed on close) keeps a second writer out. Non-finite numbers
are stored as null.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import stat
import time
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

from .._errors import VPQError
from .._json import finite_or_none

FORMATS = {".jsonl": "jsonl", ".parquet": "parquet"}
JOURNAL_SUFFIX = ".journal.jsonl"
LOCK_SUFFIX = ".lock"

# Column name -> kind: the on-disk schema (Parquet types in `_arrow_schema`).
COLUMNS: dict[str, str] = {
    "path": "str",
    "name": "str",
    "sha256": "str",
    "status": "str",  # "ok" or "error"
    "error": "str",  # "<ExceptionType>: <message>" for error rows
    "warnings": "strs",
    "faces": "int",
    "vertices": "int",
    "measure": "str",
    "eye": "floats",
    "direction": "floats",
    "distance": "float",  # bounding radii
    "soft_value": "float",
    "exact_value": "float",  # converged unless a resolution was given
    "exact_error": "float",  # its error estimate (0 for the heuristic, none for VMI)
    "exact_kl": "float",
    "exact_entropy": "float",
    "exact_entropy_background": "float",
    "exact_heuristic": "float",
    "exact_vmi": "float",  # only with measure "vmi"
    "exact_kl_error": "float",  # error estimates of exact_kl, ...
    "exact_entropy_error": "float",
    "exact_entropy_background_error": "float",
    "exact_visible_faces": "int",
    "converged": "int",  # starts whose solver reported success
    "selected_eyes": "float_rows",  # (n, 3) with --select n
    "selected_kl": "float",  # exact mixture KL of the selected views
    "selected_kl_error": "float",  # its error estimate
    "selected_view_kl": "floats",  # exact KL of each selected view alone
    "selected_view_kl_error": "floats",  # their error estimates
    "image": "str",
    "seconds_load": "float",
    "seconds_build": "float",
    "seconds_best_view": "float",
    "seconds_select": "float",
    "seconds_image": "float",
    "seconds_total": "float",
    "worker": "str",
    "worker_cpus": "ints",
    "version": "str",
    "options": "str",  # canonical JSON of the result-affecting options (the resume key)
    "run_id": "str",
    "finished": "str",  # UTC, ISO 8601
}


class ResultsError(VPQError):
    """An output of a batch cannot be used: the results file (bad extension, pyarrow
    missing, corrupt, in use, or a place where it cannot be written) or the pictures."""


def results_format(path: str | os.PathLike[str]) -> str:
    """ "jsonl" or "parquet" from the extension of ``path``; `ResultsError` otherwise, or if
    Parquet is asked for without pyarrow."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in FORMATS:
        raise ResultsError(
            f"results file {os.fspath(path)!r} must end in .parquet or .jsonl (got "
            f"{ext or 'no extension'})"
        )
    if FORMATS[ext] == "parquet":
        try:
            import pyarrow  # noqa: F401
            import pyarrow.parquet  # noqa: F401
        except ImportError as exc:
            raise ResultsError(
                f"writing {os.fspath(path)} needs pyarrow: pip install vpq_jax[parquet] (or "
                "give a .jsonl results file)"
            ) from exc
    return FORMATS[ext]


def check_results_path(path: str | os.PathLike[str]) -> str:
    """The absolute path of results file ``path`` once it is known to be usable: a known
    extension (`results_format`), not a folder, in a folder where files can be created
    (`check_folder`: rows are appended, and the file is replaced by atomic rewrites).
    Creates nothing."""
    path = os.path.abspath(os.fspath(path))
    results_format(path)
    if os.path.isdir(path):
        raise ResultsError(f"results path is a directory: {path}")
    check_folder(os.path.dirname(path), "the results file")
    return path


def check_folder(folder: str, what: str) -> None:
    """`ResultsError` naming ``what`` unless files can be created in ``folder``, or, if
    it does not exist yet, in its nearest existing ancestor (where it would be made).
    Tried by creating and removing an empty file, which says more than permission bits
    (root, ACLs, read-only file systems)."""
    probe = os.path.abspath(folder)
    while not os.path.lexists(probe) and os.path.dirname(probe) != probe:
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ResultsError(f"cannot write {what}: {probe} is not a folder")
    try:
        os.unlink(_new_temp_file(probe, "vpq-check"))
    except OSError as exc:
        raise ResultsError(f"cannot write {what} in {probe}: {exc.strerror or exc}") from None


def empty_row() -> dict[str, Any]:
    """A row with every column, all None."""
    return dict.fromkeys(COLUMNS)


def normalise(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with exactly the columns of `COLUMNS` (in order), non-finite floats as
    None and -0.0 as 0.0 (`vpq_jax._json.finite_or_none`). Unknown keys are an error (they
    would be lost in Parquet)."""
    unknown = set(row) - set(COLUMNS)
    if unknown:
        raise ResultsError(f"row has unknown columns {sorted(unknown)}")
    if not row.get("path"):
        raise ResultsError("row has no path")
    return {k: finite_or_none(row.get(k)) for k in COLUMNS}


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a results file (either format, with its journal), one per path (the
    later row of a path wins, in its position), in file order. Read-only: safe while a
    batch is writing the file (a torn last line is skipped, not repaired)."""
    path = os.path.abspath(os.fspath(path))
    fmt = results_format(path)
    if not os.path.exists(path) and not (
        fmt == "parquet" and os.path.exists(path + JOURNAL_SUFFIX)
    ):
        raise ResultsError(f"results file not found: {path}")
    return list(_read_all(path, fmt).rows.values())


def _read_all(path: str, fmt: str) -> _Contents:
    """Every row of a results file (and its journal), the later row of a path winning."""
    rows: dict[str, dict] = {}
    sources: list[Iterable[dict]] = []
    if fmt == "parquet" and os.path.exists(path):
        sources.append(_read_parquet(path))
    lines = path + JOURNAL_SUFFIX if fmt == "parquet" else path
    log = _read_jsonl(lines) if os.path.exists(lines) else _Lines([], None, False)
    sources.append(log.rows)
    superseded = 0
    for source in sources:
        for row in source:
            superseded += rows.pop(row["path"], None) is not None  # the later row wins,
            rows[row["path"]] = row  # in the later position
    return _Contents(rows, lines, log, superseded)


class _Lines(NamedTuple):
    """The rows of a JSON Lines file and the state of its end: ``cut`` is the byte length
    before a torn last line (None if there is none); ``unterminated``, whether the last
    row lacks its newline."""

    rows: list[dict]
    cut: int | None
    unterminated: bool


class _Contents(NamedTuple):
    """A results file read back: ``rows`` by path; ``log``, the JSON Lines file the rows
    are appended to (JSONL: the results; Parquet: the journal) and ``lines``, what was in
    it; ``superseded``, rows replaced by a later row of the same path."""

    rows: dict[str, dict]
    log: str
    lines: _Lines
    superseded: int


def _check_row(row: Any, where: str) -> dict[str, Any]:
    if not isinstance(row, dict) or not isinstance(row.get("path"), str):
        raise ResultsError(f"{where} is not a vpq batch row (no 'path')")
    unknown = set(row) - set(COLUMNS)
    if unknown:
        raise ResultsError(
            f"{where} has columns this vpq_jax does not know ({', '.join(sorted(unknown))}): "
            "written by a newer version?"
        )
    return {k: row.get(k) for k in COLUMNS}


def _read_jsonl(path: str) -> _Lines:
    """The rows of a JSON Lines file, and how it ends. A row is written as one line ending
    in a newline, so a write cut short by a kill leaves bytes after the last newline that
    are not JSON: a torn line. Bytes there that are JSON are a complete row whose newline
    is missing (written by hand, or by another tool), kept like any other line."""
    with open(path, "rb") as fh:
        data = fh.read()
    lines = data.split(b"\n")
    tail = lines.pop()  # after the last newline: b"" for a complete file
    unterminated = False
    if tail.strip():
        try:
            json.loads(tail)
        except ValueError:
            pass
        else:
            lines.append(tail)
            unterminated = True
    rows: list[dict] = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            value = json.loads(line)
        except ValueError as exc:
            raise ResultsError(
                f"{path} line {number} is not valid JSON ({exc}): the file is corrupt (only "
                "a torn last line, from a killed run, is repaired)"
            ) from exc
        rows.append(_check_row(value, f"{path} line {number}"))
    cut = len(data) - len(tail) if tail and not unterminated else None
    return _Lines(rows, cut, unterminated)


def _read_parquet(path: str) -> list[dict]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ...
        raise ResultsError(f"cannot read {path} as Parquet: {exc}".splitlines()[0]) from exc
    return [_check_row(r, f"{path} row {i}") for i, r in enumerate(table.to_pylist())]


def _arrow_schema():
    import pyarrow as pa

    kinds = {
        "str": pa.string(),
        "int": pa.int64(),
        "float": pa.float64(),
        "floats": pa.list_(pa.float64()),
        "ints": pa.list_(pa.int64()),
        "strs": pa.list_(pa.string()),
        "float_rows": pa.list_(pa.list_(pa.float64())),
    }
    return pa.schema([(name, kinds[kind]) for name, kind in COLUMNS.items()])


def atomic_write(path: str, write: Callable[[str], None]) -> None:
    """``write(tmp)`` to a temporary file in the folder of ``path``, fsync it, then
    `os.replace` it onto ``path``. If anything fails the old file is untouched and the
    temporary file is removed. The file keeps the mode of the one it replaces; a new one
    gets the umask's (0666 & ~umask, as `open` gives)."""
    folder, name = os.path.split(os.path.abspath(path))
    tmp = _new_temp_file(folder, name)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            with contextlib.suppress(FileNotFoundError):  # after writing: it may be 0444
                os.fchmod(fh.fileno(), stat.S_IMODE(os.stat(path).st_mode))
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def _new_temp_file(folder: str, name: str) -> str:
    """Create an empty file ``.<name>.<random>.tmp`` in ``folder`` (mode 0666 & ~umask,
    unlike `tempfile.mkstemp`'s 0600) and return its path."""
    while True:
        tmp = os.path.join(folder, f".{name}.{secrets.token_hex(6)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp


def _fsync_dir(folder: str) -> None:
    with contextlib.suppress(OSError):  # not possible on every platform / file system
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _jsonl(rows: Iterable[dict]) -> str:
    return "".join(json.dumps(r, allow_nan=False, separators=(",", ":")) + "\n" for r in rows)


class ResultStore:
    """The results file of a batch, open for writing (see the module doc).

    Use as a context manager; `close` compacts the file (JSONL) or writes the final Parquet
    file, and releases the lock. ``rewrite_seconds``: least time between Parquet rewrites
    (0: after every row).
    """

    def __init__(self, path: str | os.PathLike[str], *, rewrite_seconds: float = 10.0):
        self.path = check_results_path(path)
        self.format = results_format(self.path)
        self.rewrite_seconds = float(rewrite_seconds)
        self._log = None
        try:
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            self._lock = _Lock(self.path + LOCK_SUFFIX)
        except OSError as exc:
            raise ResultsError(f"cannot open the results file {self.path}: {exc}") from None
        try:
            self._open()
        except OSError as exc:
            self._lock.release()
            raise ResultsError(f"cannot open the results file {self.path}: {exc}") from None
        except BaseException:
            self._lock.release()
            raise

    def _open(self) -> None:
        folder, name = os.path.split(self.path)
        for stale in os.listdir(folder):  # `atomic_write` temp files of a killed writer
            if stale.startswith(f".{name}.") and stale.endswith(".tmp"):
                with contextlib.suppress(OSError):
                    os.unlink(os.path.join(folder, stale))
        contents = _read_all(self.path, self.format)
        self._rows = contents.rows
        self._log_path = contents.log
        lines = contents.lines
        if lines.cut is not None or lines.unterminated:  # end it before appending after it
            with open(self._log_path, "rb+") as fh:
                if lines.cut is not None:
                    fh.truncate(lines.cut)  # a torn last line
                else:
                    fh.seek(0, os.SEEK_END)
                    fh.write(b"\n")
                os.fsync(fh.fileno())
        self._superseded = contents.superseded  # JSONL: lines a later line replaces
        self._log = open(self._log_path, "a", encoding="utf-8")
        self._last_rewrite = time.monotonic()

    @property
    def rows(self) -> dict[str, dict[str, Any]]:
        """The current rows by path (do not modify)."""
        return self._rows

    def append(self, row: dict[str, Any]) -> None:
        """Store ``row`` durably: appended to the JSON Lines file (the results, or the
        Parquet file's journal), flushed and fsynced. A row replacing one of the same path
        is appended too: the later row wins on reading, and the file holds the old row
        until the new one is written."""
        row = normalise(row)
        self._log.write(_jsonl([row]))
        self._log.flush()
        os.fsync(self._log.fileno())
        replaced = self._rows.pop(row["path"], None) is not None
        self._rows[row["path"]] = row
        if self.format == "jsonl":
            self._superseded += replaced
            if self._superseded > len(self._rows):  # at most twice the lines of its rows
                self._rewrite()
        else:
            if time.monotonic() - self._last_rewrite >= self.rewrite_seconds:
                self._rewrite()

    def _rewrite(self, disk: dict[str, dict] | None = None) -> None:
        """Write the rows, one per path, to the file atomically (Parquet: then empty the
        journal, whose rows it now holds). The rows are read back from the files (or are
        ``disk``, what the caller has just read of them), not taken from memory: a Ctrl-C
        between a row's fsync and its entry in memory leaves a row that only the file
        knows of, and a compaction must not drop it."""
        if disk is None:
            if self._log is not None:
                self._log.flush()
            disk = _read_all(self.path, self.format).rows
        for p, r in self._rows.items():  # never newer than the file's; kept if missing there
            disk.setdefault(p, r)
        self._rows = disk
        rows = list(disk.values())
        if self.format == "jsonl":
            text = _jsonl(rows)
            atomic_write(self.path, lambda tmp: _write_text(tmp, text))
            self._superseded = 0
            if self._log is not None:  # append to the new file from now on
                self._log.close()
                self._log = open(self._log_path, "a", encoding="utf-8")
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pylist(rows, schema=_arrow_schema())
            atomic_write(self.path, lambda tmp: pq.write_table(table, tmp))
            if os.path.exists(self._log_path):
                with open(self._log_path, "rb+") as fh:
                    fh.truncate(0)
                    os.fsync(fh.fileno())
            self._last_rewrite = time.monotonic()

    def close(self) -> None:
        """Compact a JSONL file that holds replaced rows, or write the final Parquet file
        (the journal is then removed); then release the lock."""
        if self._log is None:
            return
        try:
            self._log.close()
            self._log = None
            # decided from the files, not from counts kept in memory (see `_rewrite`)
            contents = _read_all(self.path, self.format)
            if self.format == "jsonl":
                if contents.superseded:
                    self._rewrite(contents.rows)
            else:
                if contents.lines.rows or not os.path.exists(self.path):
                    self._rewrite(contents.rows)
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self._log_path)
        finally:
            self._log = None
            self._lock.release()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


class _Lock:
    """An exclusive advisory lock (`fcntl.flock`) on the file ``path``, held until
    `release`, which removes the file. Without fcntl (Windows) there is no lock.

    Removing a lock file that others may have opened needs care: a process that opened
    it before the removal can lock the orphaned file while another creates and locks a
    new one. So a lock counts only if, once taken, ``path`` still names the file locked
    (the same inode); otherwise it is dropped and taken again. The holder removes the
    file while it still holds the lock, so a lock checked this way is exclusive."""

    def __init__(self, path: str, attempts: int = 1000):
        self.path, self.fh = path, None
        try:
            import fcntl
        except ImportError:
            return
        for _ in range(attempts):
            fh = open(path, "a+", encoding="utf-8")
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                fh.seek(0)
                owner = fh.read().strip() or "?"
                fh.close()
                self._refuse(owner)
            if _same_file(path, fh.fileno()):
                break
            fh.close()  # an orphan, removed by the holder that just released it
        else:
            self._refuse("?")
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self.fh = fh

    def _refuse(self, owner: str) -> None:
        results = self.path[: -len(LOCK_SUFFIX)]
        raise ResultsError(
            f"{results} is being written by another vpq batch (pid {owner}); wait for it "
            "to finish or give another results file"
        ) from None

    def release(self) -> None:
        if self.fh is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.path)  # while still holding the lock (see the class doc)
        self.fh.close()
        self.fh = None


def _same_file(path: str, fd: int) -> bool:
    """Whether ``path`` names the file open as ``fd``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)
