"""Run one benchmark script on two source trees in one run, alternating, and print both.

A redesign that keeps behaviour (issue 16) is checked by running the same benchmark on the
code before and after, on one machine, in one run: the rounds alternate (before, after,
before, after, ...), so that a machine that slows down part-way slows both sides alike.
Each side runs its own copy of the script (``SRC/bench/NAME``) with ``PYTHONPATH=SRC``, as
the scripts import private modules whose paths may have changed. The output is each
round's standard output under a heading; the tables are the scripts' own.

Run: ``python bench/compare.py --baseline-src DIR [--rounds 2] bench/soft.py -- --quick``
(the arguments after ``--`` go to the script on both sides). ``DIR`` is a checkout of the
older revision, e.g. ``git worktree add /tmp/base <rev>``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run_side(src: Path, script: str, args: list[str]) -> tuple[str, float]:
    """One run of ``src/script args`` with ``src`` first on the path: (stdout, seconds)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, str(src / script), *args], env=env, capture_output=True, text=True
    )
    seconds = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"compare: {src / script} failed ({res.returncode}):\n{res.stderr}")
    return res.stdout, seconds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-src", type=Path, required=True, help="checkout of the old code")
    ap.add_argument("--rounds", type=int, default=1, help="before/after pairs (default 1)")
    ap.add_argument("script", help="benchmark script, relative to the checkout (bench/x.py)")
    ap.add_argument("args", nargs="*", help="arguments of the script (after --)")
    opts = ap.parse_args()
    sides = (("before", opts.baseline_src.resolve()), ("after", HERE))
    for r in range(opts.rounds):
        for label, src in sides:
            out, seconds = run_side(src, opts.script, opts.args)
            print(f"## {opts.script} {' '.join(opts.args)}: {label}, round {r + 1} ")
            print(f"({src}, {seconds:.0f} s)\n")
            print(out, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
