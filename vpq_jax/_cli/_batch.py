"""``vpq batch``: best views of many meshes into one results file (`vpq_jax._batch._run`).

Exit codes: 0 when the batch ran to its end, even if some meshes gave error rows (they are
counted in the summary); 1 with ``--strict`` if any mesh of the INPUTs has an error row
(new or kept); 2 for bad arguments, INPUTs or outputs (the results file and its folder,
the pictures' folder), found before any mesh is computed, or a picture that cannot be
written after all (one line ``vpq: error: ...``); 130 on Ctrl-C (rows written so far are
kept).
This process only plans and writes: the meshes are computed by worker processes (or Dask
workers), so it neither imports jax nor turns on the compilation cache itself.
"""

from __future__ import annotations

import argparse
import sys

from .._json import dumps
from .._measures._registry import SEARCH_MEASURES
from ._common import add_command, add_distance, add_resolution


def add(sub) -> None:
    p = add_command(
        sub,
        "batch",
        help="best views of many meshes into one results file (resumable; local or Dask)",
        description="Best view (and optionally an n-view selection and a picture) of every "
        "mesh of the INPUTs, one row per mesh in RESULTS, written as each mesh finishes. "
        "Rerunning the same command resumes: meshes whose row exists with the same content "
        "hash and options are skipped. A bad mesh becomes a row with status 'error'.",
        epilog="Exit code 0 when the batch completes, even with error rows (1 with --strict); "
        "2 for bad arguments or outputs that cannot be written.",
        mesh=False,
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="mesh file, folder (searched recursively) or manifest (.txt/.lst, one path a line)",
    )
    p.add_argument(
        "--out", required=True, metavar="RESULTS", help="results file: .parquet or .jsonl"
    )
    p.add_argument("--measure", choices=SEARCH_MEASURES, default="kl", help="default kl")
    p.add_argument("--select", type=int, default=None, metavar="N", help="also select N views")
    p.add_argument("--images", action="store_true", help="PNG of each best view")
    g = p.add_argument_group("backend (default: a local pool of one worker process)")
    g.add_argument("--workers", type=int, default=None, help="local worker processes (1)")
    x = g.add_mutually_exclusive_group()
    x.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler")
    x.add_argument("--dask-local", type=int, metavar="N", help="start a local Dask cluster")
    s = p.add_argument_group("search settings (they are part of the resume key)")
    s.add_argument("--starts", type=int, default=16, help="multi-start count (16)")
    s.add_argument("--coarse", type=int, default=642, help="coarse sweep views (642)")
    s.add_argument("--max-steps", type=int, default=100, help="solver steps per start (100)")
    add_resolution(s)
    s.add_argument("--samples", type=int, default=None, help="soft model sample views")
    s.add_argument("--candidates", type=int, default=2562, help="--select candidates (2562)")
    add_distance(s)
    s.add_argument("--x64", action="store_true", help="compute with jax_enable_x64")
    p.add_argument("--retry-errors", action="store_true", help="recompute error rows")
    p.add_argument("--strict", action="store_true", help="exit code 1 if any error row")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run, uses_jax=False)


def run(args: argparse.Namespace) -> int:
    from .._batch._inputs import expand_inputs
    from .._batch._job import BatchError
    from .._batch._run import BatchOptions, batch, check_outputs, load_dask

    # everything that can be checked is checked before a cluster or worker starts
    settings = {
        "measure": args.measure,
        "select": args.select,
        "images": args.images,
        "starts": args.starts,
        "coarse": args.coarse,
        "max_steps": args.max_steps,
        "resolution": args.resolution,
        "samples": args.samples,
        "candidates": args.candidates,
        "distance_factor": args.distance,  # BatchOptions keeps the stored key
        "x64": args.x64,
    }
    BatchOptions(**settings)
    dask = args.scheduler is not None or args.dask_local is not None
    if args.workers is not None and dask:
        raise BatchError("--workers sets the local pool; with Dask give --dask-local N instead")
    workers = 1 if args.workers is None else args.workers
    if workers < 1:
        raise BatchError(f"--workers must be an integer >= 1, got {workers}")
    if args.dask_local is not None and args.dask_local < 1:
        raise BatchError(f"--dask-local must be an integer >= 1, got {args.dask_local}")
    check_outputs(args.out, args.images)
    inputs = expand_inputs(args.inputs)
    common = {
        "retry_errors": args.retry_errors,
        "progress": not args.quiet,
        **settings,
    }
    if dask:
        backend = load_dask()
        with backend.dask_client(scheduler=args.scheduler, local=args.dask_local) as client:
            if not args.quiet:
                print(f"vpq batch: Dask dashboard {client.dashboard_link}", file=sys.stderr)
            result = batch(inputs, args.out, client=client, **common)
    else:
        result = batch(inputs, args.out, workers=workers, **common)
    if args.json:
        print(dumps(result.to_dict()))  # strict, as every --json
    else:
        print(result.table())
    return 1 if args.strict and result.errors else 0
