"""Where the meshes of a batch are computed: in this process or in a local pool of worker
processes (Dask: `_dask`). Each backend's ``run(paths, options, image_dir)`` yields one
row per path as it finishes (in completion order); the caller (the driver) writes them.

Local pool. ``workers`` spawned processes (the ``spawn`` start method: JAX and XLA are not
fork-safe), each computing one mesh at a time, long-lived so that compiled programs stay
warm across meshes. Each worker is pinned before it imports jax: with W workers on the C
CPUs this process may use, worker i gets CPUs [i k, (i + 1) k) (mod C), k = max(1, C // W),
through its CPU affinity, and ``OMP_NUM_THREADS`` = ``NUMBA_NUM_THREADS`` = k. XLA sizes
its CPU thread pool from the affinity mask: on jax 0.10.1 a 2-core matmul used 1.95 cores
unpinned and 0.95 with one CPU. The flags often suggested instead do not work there:
``--xla_cpu_multi_thread_eigen=false`` left it at 1.87 cores, and
``intra_op_parallelism_threads`` is not an XLA flag (with dashes XLA aborts on it, without
them it is ignored). Each row records the worker's CPUs (``worker_cpus``). Workers turn on
JAX's persistent compilation cache as the ``vpq`` command does (``VPQ_COMPILATION_CACHE=0``
turns it off).

This pool is built on `multiprocessing` processes and pipes rather than
`concurrent.futures.ProcessPoolExecutor`, for what happens when a worker dies (segfault,
OOM kill): an executor marks every pending future broken without saying whose process
died, so the mesh that killed it cannot be told from the innocent ones in flight, and the
whole pool (every worker's warm compiled programs) has to be rebuilt. Here the dead
worker's own mesh becomes an error row naming its exit code, only that worker is
replaced, and the others go on.

The Dask backend is in `_dask` (it imports distributed, which this module does not).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
from collections import deque
from collections.abc import Sequence

from ._job import BatchError, BatchOptions, describe_error, error_row, run_one

_SETUP_DONE = False  # per process: pinning and the compilation cache, once


def available_cpus() -> list[int]:
    """CPUs this process may run on (its affinity), or ``range(cpu_count)``."""
    if hasattr(os, "sched_getaffinity"):
        return sorted(os.sched_getaffinity(0))
    return list(range(os.cpu_count() or 1))


def worker_cpus(index: int, workers: int, cpus: Sequence[int]) -> list[int]:
    """The CPUs of worker ``index`` of ``workers`` sharing ``cpus``: k = max(1, C // W)
    consecutive ones from ``index * k`` (wrapping round when W > C)."""
    k = max(1, len(cpus) // workers)
    return [cpus[(index * k + j) % len(cpus)] for j in range(k)]


def setup_worker(cpus: Sequence[int] | None) -> None:
    """Once per process: pin it to ``cpus`` (None: leave it) and turn on JAX's
    persistent compilation cache unless ``VPQ_COMPILATION_CACHE=0``. Must run before the
    process first uses jax or imports numba for the pinning to take effect."""
    global _SETUP_DONE
    if _SETUP_DONE:
        return
    if cpus is not None:
        threads = str(len(cpus))
        os.environ["OMP_NUM_THREADS"] = threads
        os.environ["NUMBA_NUM_THREADS"] = threads
        if hasattr(os, "sched_setaffinity"):
            for tid in _threads():  # every thread (a Dask worker has several), then new ones
                with contextlib.suppress(OSError):
                    os.sched_setaffinity(tid, set(cpus))
    if os.environ.get("VPQ_COMPILATION_CACHE", "1") != "0":
        from .._cache import enable_compilation_cache

        enable_compilation_cache()
    _SETUP_DONE = True


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


class InlineBackend:
    """Compute in this process, one mesh after another (no isolation: a crash ends the
    batch). Neither pins nor touches the compilation cache: this is the caller's process."""

    description = "in this process"

    def run(self, paths: Sequence[str], options: BatchOptions, image_dir: str | None):
        label = f"inline {socket.gethostname()}:{os.getpid()}"
        for path in paths:
            yield run_one(path, options, image_dir, worker=label)


_READY = "ready"  # a worker's first message, once it is set up


def _worker_main(conn, index: int, cpus: list[int]) -> None:
    """A local pool worker: setup, `_READY`, then ``(path, options, image_dir)`` -> row
    until None or the driver is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    setup_worker(cpus)
    label = f"local-{index} {socket.gethostname()}:{os.getpid()}"
    try:
        conn.send(_READY)
        while (task := conn.recv()) is not None:
            try:
                row = run_one(*task, worker=label)
            except Exception as exc:  # run_one raises only for a bad call; report it anyway
                row = error_row(task[0], task[1], describe_error(exc), worker=label)
            conn.send(row)
    except (EOFError, OSError):  # the driver is gone
        return


class _Worker:
    """One worker process, its pipe, the mesh it holds (``task``) and whether it has
    finished starting (``ready``)."""

    def __init__(self, ctx, index: int, cpus: list[int]):
        self.index, self.cpus = index, cpus
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main, args=(child, index, cpus), name=f"vpq-batch-{index}", daemon=True
        )
        self.process.start()
        child.close()
        self.task: str | None = None
        self.ready = False

    def stop(self, timeout: float = 5.0) -> None:
        with contextlib.suppress(OSError):
            if self.task is None and self.process.is_alive():
                self.conn.send(None)
        self.process.join(timeout if self.task is None else 0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout)
            if self.process.is_alive():
                self.process.kill()
                self.process.join()
        self.conn.close()


def _exit_text(code: int | None) -> str:
    if code is None:
        return "exit code unknown"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


class LocalPool:
    """``workers`` long-lived spawned worker processes, pinned (see the module doc),
    started as meshes come and kept between `run` calls until `close` (or the end of a
    ``with`` block), so that one pool can serve several batches with warm workers."""

    def __init__(self, workers: int):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise BatchError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = workers
        cpus = available_cpus()
        self.cpus = [worker_cpus(i, workers, cpus) for i in range(workers)]
        self.description = (
            f"local pool of {workers} worker process{'es' * (workers > 1)} on CPUs "
            + " | ".join(",".join(map(str, c)) for c in self.cpus)
            + f" (of {len(cpus)})"
        )
        self._ctx = multiprocessing.get_context("spawn")
        self._pool: list[_Worker | None] = [None] * workers

    def run(self, paths: Sequence[str], options: BatchOptions, image_dir: str | None):
        """Yield the row of each of ``paths`` as it finishes. If the caller stops early
        (an exception, Ctrl-C), every worker is stopped: their meshes are abandoned."""
        from multiprocessing.connection import wait

        queue = deque(paths)
        pool = self._pool
        try:
            while queue or any(w is not None and w.task is not None for w in pool):
                for i, w in enumerate(pool):
                    if queue and (w is None or w.task is None):
                        pool[i] = self._send(w, i, queue.popleft(), (options, image_dir))
                busy = [w for w in pool if w is not None and w.task is not None]
                fired = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
                for w in busy:
                    row = self._collect(w, fired, options)
                    if row is not None:
                        if not w.process.is_alive():  # died with its mesh: start another
                            pool[w.index] = None
                        yield row
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop every worker process (idle ones are asked to exit, busy ones terminated)."""
        for i, w in enumerate(self._pool):
            if w is not None:
                w.stop()
                self._pool[i] = None

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def _collect(w: _Worker, fired: set, options: BatchOptions) -> dict | None:
        """The row of busy worker ``w`` if it has one (or an error row if it died with
        its mesh); None if it is still working. `BatchError` if it died starting up."""
        message = None
        if w.conn in fired:
            with contextlib.suppress(EOFError, OSError):
                message = w.conn.recv()
        if message == _READY:
            w.ready = True
            return None
        if message is None and w.process.sentinel not in fired and w.process.is_alive():
            return None
        path, w.task = w.task, None
        if message is not None:
            return message
        w.process.join()
        exit_text = _exit_text(w.process.exitcode)
        w.stop()
        if not w.ready:
            raise BatchError(
                f"batch worker process {w.index} failed while starting ({exit_text}); its "
                "error is printed above. A script that calls vpq_jax.batch must do so under "
                "`if __name__ == '__main__':` (workers are spawned and import the main module)"
            )
        return error_row(
            path,
            options,
            f"WorkerDied: the worker process died while running this mesh ({exit_text}: a "
            "crash or an out-of-memory kill); the batch went on with a new worker",
            worker=f"local-{w.index} pid {w.process.pid}",
        )

    def _send(self, w: _Worker | None, i: int, path: str, rest: tuple) -> _Worker:
        """Give ``path`` to worker ``i`` (started if it is not running, or replaced if it
        died while idle)."""
        for _ in range(2):
            if w is None:
                w = _Worker(self._ctx, i, self.cpus[i])
            try:
                w.conn.send((path, *rest))
                w.task = path
                return w
            except OSError:  # the process is gone: start another
                w.stop()
                w = None
        raise BatchError(f"cannot start a batch worker process (worker {i})")
