"""Best views for collections of meshes: `batch`, resumable, on a local process pool or a
Dask cluster.

The driver (the calling process) expands the INPUTs (`_inputs`), opens the results
store (`_store`), hashes each mesh file and skips the ones whose row already exists
with the same content hash and options, then hands the rest to a backend
(`_pool`) and writes each row as it comes back (`_job.run_one` computes it).
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from .._compat import renamed
from .._progress import Progress, Report, reporter
from ._inputs import Inputs, expand_inputs
from ._job import (
    BatchError,
    BatchOptions,
    PictureError,
    describe_error,
    error_row,
    file_sha256,
    output_problem,
)
from ._store import ResultStore, check_folder, check_results_path

if TYPE_CHECKING:
    from ._pool import LocalPool


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """What a `batch` call did.

    Attributes:
        out: the results file.
        total: meshes in the INPUTs.
        ok, error: rows computed by this call, by status.
        skipped: meshes whose row was kept (same content and options);
            skipped_error: how many of those are error rows.
        seconds: wall time of the call; compute_seconds: of the computing part (after
            planning), the base of the rate.
        slowest: (path, seconds) of the slowest mesh computed, or None.
        backend: where the meshes were computed.
        rows: the rows computed by this call, in completion order.
        run_id: stored in those rows.
    """

    out: str
    total: int
    ok: int
    error: int
    skipped: int
    skipped_error: int
    seconds: float
    compute_seconds: float
    slowest: tuple[str, float] | None
    backend: str
    rows: list[dict[str, Any]]
    run_id: str

    @property
    def rate(self) -> float:
        """Meshes computed per minute (0 if none)."""
        done = self.ok + self.error
        return 60.0 * done / self.compute_seconds if done and self.compute_seconds > 0 else 0.0

    @property
    def errors(self) -> int:
        """Error rows among the INPUTs' meshes after the call (new and kept)."""
        return self.error + self.skipped_error

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no rows)."""
        return {
            "out": self.out,
            "total": self.total,
            "ok": self.ok,
            "error": self.error,
            "skipped": self.skipped,
            "skipped_error": self.skipped_error,
            "seconds": round(self.seconds, 3),
            "meshes_per_minute": round(self.rate, 3),
            "slowest": None if self.slowest is None else list(self.slowest),
            "backend": self.backend,
            "run_id": self.run_id,
        }

    def summary(self) -> dict[str, Any]:
        """`to_dict` (its name until 0.2)."""
        return self.to_dict()

    def table(self) -> str:
        """The summary as a small aligned table."""
        slow = "-"
        if self.slowest is not None:
            slow = f"{os.path.basename(self.slowest[0])} ({self.slowest[1]:.1f} s)"
        skipped = f"{self.skipped}" + (
            f" ({self.skipped_error} of them error rows)" if self.skipped_error else ""
        )
        items = [
            ("meshes", str(self.total)),
            ("ok", str(self.ok)),
            ("error", str(self.error)),
            ("skipped", skipped),
            ("seconds", f"{self.seconds:.1f}"),
            ("meshes/min", f"{self.rate:.1f}"),
            ("slowest", slow),
            ("backend", self.backend),
            ("results", self.out),
        ]
        width = max(len(k) for k, _ in items)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in items)


def plan(inputs: Inputs, store: ResultStore, options: BatchOptions, retry_errors: bool):
    """(paths to compute, paths whose row is kept): a row is kept if its path, content
    hash and options match (error rows too, unless ``retry_errors``, or unless they record
    an output problem rather than one of the mesh: `output_problem`)."""
    key = options.key()
    image_dir = image_dir_for(store.path) if options.images else None
    todo: list[str] = []
    keep: list[str] = []
    for path in inputs.paths:
        row = store.rows.get(path)
        if row is not None and row["options"] == key and row["sha256"] is not None:
            mesh_error = not retry_errors and output_problem(row, image_dir) is None
            if row["status"] == "ok" or mesh_error:
                try:
                    same = file_sha256(path) == row["sha256"]
                except OSError:  # unreadable now: compute it again, which gives its error row
                    same = False
                if same:
                    keep.append(path)
                    continue
        todo.append(path)
    return todo, keep


def load_dask():
    """The `_dask` module; `BatchError` naming the extra if dask.distributed is not
    installed. (Imported by name, through ``sys.modules``: ``from . import _dask`` would
    take a package attribute left over from an earlier import.)"""
    try:
        _dask = importlib.import_module(f"{__package__}._dask")
    except ImportError as exc:
        if (exc.name or "").split(".")[0] not in ("dask", "distributed"):
            raise
        raise BatchError(
            f"the Dask backend needs dask.distributed ({exc}): pip install vpq_jax[dask]"
        ) from exc
    return _dask


def image_dir_for(out: str | os.PathLike[str]) -> str:
    """The folder of the PNGs of results file ``out``: ``<out without extension>_images``."""
    return os.path.splitext(os.path.abspath(os.fspath(out)))[0] + "_images"


def check_outputs(out: str | os.PathLike[str], images: bool) -> None:
    """`ResultsError` if the results file ``out`` (`check_results_path`) or, with
    ``images``, the folder of its pictures cannot be written. Checked before any work (and
    creating nothing): an output problem is an error of the whole batch, found at once,
    not after every mesh was computed."""
    check_results_path(out)
    if images:
        check_folder(image_dir_for(out), "the pictures")


@renamed(distance_factor="distance")
def batch(
    inputs: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    measure: str = "kl",
    select: int | None = None,
    images: bool = False,
    starts: int = 16,
    coarse: int = 642,
    max_steps: int = 100,
    resolution: int | str = "auto",
    samples: int | None = None,
    candidates: int = 2562,
    distance: float = 3.0,
    x64: bool = False,
    workers: int | LocalPool = 1,
    client: Any = None,
    retry_errors: bool = False,
    progress: bool | Callable | None = True,
    rewrite_seconds: float = 10.0,
) -> BatchResult:
    """Best view of every mesh of ``inputs``, one row each in the results file ``out``
    (the Python form of ``vpq batch``; see the README's "Batch" section).

    Args:
        inputs: mesh files, folders (searched recursively) and manifests (``.txt`` /
            ``.lst``: a path per line), or their expansion (`vpq_jax._batch._inputs`).
        out: results file, ``.parquet`` (needs pyarrow) or ``.jsonl``. Rows already there
            with the same path, content hash (SHA-256) and options are kept (resume);
            other rows of these meshes are replaced.
        measure, select, images, starts, coarse, max_steps, resolution, samples,
            candidates, distance, x64: the result-affecting options (`BatchOptions`;
            ``distance``, in bounding radii, is its ``distance_factor``, the name it had
            here too until 0.2). PNGs go to ``<out without extension>_images/``.
        workers: worker processes of the local pool (default 1: one process, so that a
            mesh that crashes it becomes an error row); 0 computes in this process; or a
            `vpq_jax.LocalPool`, whose workers (and their compiled programs) are reused
            and left running.
        client: a ``distributed.Client``: run on its cluster instead (``workers`` unused).
        retry_errors: compute error rows again instead of keeping them.
        progress: True (default): a line on what will be computed and a progress bar, on
            stderr; None or False: nothing; a callable: ``progress("batch", done, total)``
            as the rows come in (`vpq_jax._progress.reporter`).
        rewrite_seconds: least time between rewrites of a Parquet file (its journal
            holds every row meanwhile).

    Returns:
        `BatchResult`. A bad mesh is an error row, not an exception.

    Raises:
        VPQError: bad options, missing or empty INPUTs, a results file or pictures'
            folder that cannot be written, a backend that is not installed; all before
            any mesh is computed. ResultsError: a picture that cannot be written after
            all (the rows written until then are kept).
    """
    t_start = time.perf_counter()
    options = BatchOptions(
        measure=measure,
        select=select,
        images=images,
        starts=starts,
        coarse=coarse,
        max_steps=max_steps,
        resolution=resolution,
        samples=samples,
        candidates=candidates,
        distance_factor=distance,
        x64=x64,
    )
    show = progress is True  # what `vpq batch` prints: a line on the plan, then a bar
    report = reporter(None if show else progress)
    backend, own = _backend(workers, client)
    try:
        return _batch(
            t_start, inputs, out, options, backend, retry_errors, (show, report), rewrite_seconds
        )
    finally:
        if own is not None:
            own.close()


def _backend(workers: int | LocalPool, client: Any) -> tuple[Any, LocalPool | None]:
    """Where `batch` computes (``workers``, ``client``: as there), and the pool it started
    and must close (None if it started none)."""
    from ._pool import InlineBackend, LocalPool

    if client is not None:
        return load_dask().DaskBackend(client), None
    if isinstance(workers, LocalPool):
        return workers, None  # the caller's: left running
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise BatchError(
            f"workers must be an integer >= 0 (0: in this process) or a LocalPool, got {workers!r}"
        )
    if workers == 0:
        return InlineBackend(), None
    pool = LocalPool(workers)
    return pool, pool


def _batch(t_start, inputs, out, options, backend, retry_errors, progress, rewrite_seconds):
    found = inputs if isinstance(inputs, Inputs) else expand_inputs(inputs)
    check_outputs(out, options.images)
    run_id = uuid.uuid4().hex[:12]
    with ResultStore(out, rewrite_seconds=rewrite_seconds) as store:
        todo, keep = plan(found, store, options, retry_errors)  # their old rows stay until
        # replaced (`ResultStore.append`): an interrupted rerun loses none of them
        if progress[0]:
            print(
                f"vpq batch: {found.describe()}; {len(keep)} kept in {store.path}, "
                f"{len(todo)} to compute ({backend.description})",
                file=sys.stderr,
                flush=True,
            )
        image_dir = image_dir_for(store.path) if options.images else None
        t_compute = time.perf_counter()
        rows = _run(backend, todo, options, image_dir, store, run_id, progress)
        compute = time.perf_counter() - t_compute
    ok = sum(r["status"] == "ok" for r in rows)
    slowest = max(rows, key=lambda r: r["seconds_total"] or 0.0, default=None)
    return BatchResult(
        out=store.path,
        total=len(found.paths),
        ok=ok,
        error=len(rows) - ok,
        skipped=len(keep),
        skipped_error=sum(store.rows[p]["status"] != "ok" for p in keep),
        seconds=time.perf_counter() - t_start,
        compute_seconds=compute,
        slowest=None if slowest is None else (slowest["path"], slowest["seconds_total"] or 0.0),
        backend=backend.description,
        rows=rows,
        run_id=run_id,
    )


def _run(
    backend, todo, options, image_dir, store, run_id: str, progress: tuple[bool, Report]
) -> list[dict]:
    """Compute ``todo`` on ``backend`` and store each row as it comes (``progress``: show
    the bar, and the caller's `reporter`)."""
    show, report = progress
    bar = Progress(len(todo), "batch", enabled=show and bool(todo))
    rows: list[dict] = []
    failed = 0
    t0 = time.monotonic()
    bar(0, len(todo))
    report("batch", 0, len(todo))
    results = backend.run(todo, options, image_dir)
    try:
        for row in results:
            problem = output_problem(row)
            if problem is not None:  # not a row: the outputs cannot be written
                raise PictureError(problem)
            row["run_id"] = run_id
            try:
                store.append(row)
            except (TypeError, ValueError) as exc:  # a row the store cannot take: keep going
                row = error_row(
                    row["path"], options, f"cannot store the row: {describe_error(exc)}"
                )
                row["run_id"] = run_id
                store.append(row)
            rows.append(row)
            failed += row["status"] != "ok"
            rate = 60.0 * len(rows) / max(time.monotonic() - t0, 1e-9)
            bar.label = f"batch: {len(rows) - failed} ok, {failed} failed, {rate:.1f} meshes/min"
            bar(len(rows), len(todo))
            report("batch", len(rows), len(todo))
    finally:
        results.close()  # now, not when a traceback lets go of it: stops the workers
        bar.close()
    return rows


__all__ = ["BatchError", "BatchOptions", "BatchResult", "batch", "plan"]
