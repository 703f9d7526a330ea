"""The Dask backend of a batch: each mesh is a task (`run_one`) on a ``distributed``
cluster; the driver consumes the results with ``as_completed`` and writes them itself.

Workers keep their compiled programs warm across meshes simply by being long-lived
processes. Each turns on JAX's persistent compilation cache before its first mesh (as the
local pool's workers do; ``VPQ_COMPILATION_CACHE=0`` in the workers' environment turns it
off). A worker process that dies is Dask's to handle: its task is rescheduled until the
scheduler's ``distributed.scheduler.allowed-failures`` is exceeded, then fails with
``KilledWorker``, which becomes the mesh's error row.

Workers are pinned (CPU affinity and thread counts, `_pool.setup_worker`) only on a
cluster that `dask_client` starts with ``local=N``: its workers are numbered 0..N-1 on this
machine, and a worker plugin pins each (including any the nanny restarts) before it
imports jax. On another cluster the operator decides.

Importing this module needs dask.distributed (``pip install vpq_jax[dask]``); the rest of
vpq_jax does not import it.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator, Sequence
from typing import Any

from distributed import Client, LocalCluster, as_completed, get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from ._job import BatchError, BatchOptions, describe_error, error_row, run_one
from ._pool import available_cpus, setup_worker, worker_cpus


class DaskBackend:
    """Run each mesh as a Dask task on ``client``'s cluster."""

    def __init__(self, client: Client):
        self.client = client
        self.description = f"Dask cluster at {client.scheduler.address}"

    def run(
        self, paths: Sequence[str], options: BatchOptions, image_dir: str | None
    ) -> Iterator[dict[str, Any]]:
        futures = {
            self.client.submit(_task, path, options, image_dir, pure=False): path for path in paths
        }
        try:
            for future in as_completed(futures):
                path = futures.pop(future)
                try:
                    row = future.result()
                except Exception as exc:  # KilledWorker, a lost worker or connection
                    row = error_row(
                        path, options, f"{describe_error(exc)} (the Dask task of this mesh failed)"
                    )
                future.release()
                yield row
        finally:
            if futures:  # interrupted: do not leave the cluster computing
                self.client.cancel(list(futures))


def _task(path: str, options: BatchOptions, image_dir: str | None) -> dict[str, Any]:
    """`run_one` on a Dask worker (after `setup_worker`, a no-op if the plugin did it)."""
    worker = get_worker()
    setup_worker(None)
    label = f"dask {worker.address} {socket.gethostname()}:{os.getpid()}"
    return run_one(path, options, image_dir, worker=label)


class PinWorkers(WorkerPlugin):
    """Pin worker ``name`` (0..workers-1) of a local cluster to its share of the CPUs."""

    name = "vpq-batch-pin"

    def __init__(self, workers: int):
        self.workers = workers

    def setup(self, worker) -> None:
        index = worker.name
        cpus = None
        if isinstance(index, int) and 0 <= index < self.workers:
            cpus = worker_cpus(index, self.workers, available_cpus())
        setup_worker(cpus)


@contextlib.contextmanager
def dask_client(*, scheduler: str | None = None, local: int | None = None) -> Iterator[Client]:
    """A ``distributed.Client`` connected to ``scheduler``, or to a new pinned
    ``LocalCluster(n_workers=local, threads_per_worker=1, processes=True)`` (dashboard on
    a free port) that is closed on exit."""
    if (scheduler is None) == (local is None):
        raise BatchError("give exactly one of a Dask scheduler address and a local worker count")
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise BatchError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from exc
        with client:
            yield client
        return
    if isinstance(local, bool) or not isinstance(local, int) or local < 1:
        raise BatchError(f"the local Dask cluster needs an integer >= 1 workers, got {local!r}")
    with (
        LocalCluster(
            n_workers=local, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        client.register_plugin(PinWorkers(local))
        yield client
