"""Batch throughput: meshes per minute of `vpq_jax.batch` over the meshes of
``../shared/meshes``, with 1 and 2 local worker processes, cold and warm.

For each worker count W, one `vpq_jax.LocalPool` of W workers serves two passes over the
same meshes, each into a new results file (so nothing is skipped):

- cold: new worker processes and JAX's persistent compilation cache in a new empty
  directory (``VPQ_CACHE_DIR``): every program is traced and compiled;
- warm: the same worker processes again: their compiled programs are in memory (and the
  disk cache is filled). A new collection of meshes gains less than this: most programs
  are compiled per mesh *shape* (face count), so only a rerun or same-topology meshes hit.

Meshes: every file ``vpq batch`` takes from the folder (recursive; `_batch_inputs`),
smallest files first; ``--limit N`` keeps the N smallest, ``--quick`` the 4 smallest.
Settings: the ``vpq batch`` defaults (kl, 16 starts, 642 coarse views, 512^2 exact pass),
no selection, no pictures. The ratio column is meshes/min against 1 worker cold, all
measured in this run.

Run: ``python bench/batch.py [--meshes DIR] [--limit N] [--quick] [--workers 1 2]
[--cold-only]``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

WORKERS = (1, 2)
QUICK = 4


def mesh_paths(folder: Path, limit: int | None) -> list[str]:
    from vpq_jax._batch._inputs import expand_inputs

    paths = sorted(expand_inputs([folder]).paths, key=lambda p: (os.path.getsize(p), p))
    return paths[:limit] if limit is not None else paths


def run_pass(vq, pool, paths: list[str], out: Path) -> dict:
    t0 = time.perf_counter()
    res = vq.batch(paths, out, workers=pool)
    seconds = time.perf_counter() - t0
    per_mesh = [r["seconds_total"] for r in res.rows if r["seconds_total"] is not None]
    return {
        "meshes": len(res.rows),
        "ok": res.ok,
        "error": res.error,
        "seconds": seconds,
        "rate": 60.0 * len(res.rows) / seconds,
        "median": statistics.median(per_mesh) if per_mesh else float("nan"),
        "errors": [(r["name"], r["error"]) for r in res.rows if r["status"] != "ok"],
        "backend": res.backend,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=str(SHARED_MESHES), help="folder of meshes")
    ap.add_argument("--limit", type=int, default=None, help="the N smallest files only")
    ap.add_argument("--quick", action="store_true", help=f"the {QUICK} smallest files")
    ap.add_argument("--workers", type=int, nargs="+", default=list(WORKERS))
    ap.add_argument("--cold-only", action="store_true", help="no warm pass")
    a = ap.parse_args()
    folder = Path(a.meshes)
    if not folder.is_dir():
        sys.exit(f"batch bench: no mesh folder {folder}")
    limit = QUICK if a.quick else a.limit
    paths = mesh_paths(folder, limit)
    import importlib.metadata

    import vpq_jax as vq

    print(
        f"jax {importlib.metadata.version('jax')}, {os.cpu_count()} CPUs, vpq_jax "
        f"{vq.__version__}; {len(paths)} meshes from {folder}: "
        + ", ".join(Path(p).name for p in paths)
    )
    work = Path(tempfile.mkdtemp(prefix="vpq-bench-batch-"))
    results: dict[tuple[int, str], dict] = {}
    try:
        for w in a.workers:
            os.environ["VPQ_COMPILATION_CACHE"] = "1"
            os.environ["VPQ_CACHE_DIR"] = str(work / f"cache-{w}")  # new and empty
            with vq.LocalPool(w) as pool:
                for name in ("cold",) if a.cold_only else ("cold", "warm"):
                    print(f"-- {w} worker(s), {name}", file=sys.stderr, flush=True)
                    results[w, name] = run_pass(vq, pool, paths, work / f"{w}-{name}.jsonl")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    base = results[a.workers[0], "cold"]["rate"]
    rows = [
        [
            w,
            name,
            r["meshes"],
            r["ok"],
            r["error"],
            f"{r['seconds']:.1f}",
            f"{r['rate']:.2f}",
            f"{r['median']:.2f}",
            f"{r['rate'] / base:.2f}",
        ]
        for (w, name), r in results.items()
    ]
    headers = [
        "workers",
        "pass",
        "meshes",
        "ok",
        "error",
        "seconds",
        "meshes/min",
        "median s/mesh",
        f"vs {a.workers[0]} worker(s) cold",
    ]
    print(markdown_table(headers, rows))
    for w in a.workers:
        print(f"{w} worker(s): {results[w, 'cold']['backend']}")
    errors = sorted({e for r in results.values() for e in r["errors"]})
    for mesh, error in errors:
        print(f"error row {mesh}: {error}")


if __name__ == "__main__":  # spawned workers import this file again
    main()
