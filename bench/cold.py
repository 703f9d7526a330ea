"""Cold start: `vpq best-view` from a fresh process against the item-buffer sweep existing
tools run (`vpq sphere --views 642 --resolution 512`), and the search model's build time.

"Cold" is a fresh process with the OS file cache warm and numba's and JAX's disk caches
filled by one earlier run: the script runs one `vpq best-view` first (not counted) with
JAX's cache in a new directory (``VPQ_CACHE_DIR``), then ``--rounds`` rounds of

1. ``vpq best-view MESH --quiet`` in a fresh process: its wall time, and the stages its
   ``result.json`` records (load, build, starts, optimise, rescore, pictures; "start-up"
   is the rest: the interpreter, imports, argument checks, writing the files);
2. ``vpq sphere MESH --views 642 --resolution 512 --quiet`` in a fresh process;

and, in this process, `build_model` (the search model) on MESH and on SMALL (a mesh under
1000 faces), the median of three builds after one not counted. With ``--baseline-src DIR``
each round also runs ``best-view`` from that checkout (``PYTHONPATH=DIR``), for the
before/after ratio in the same run. Medians over the rounds.

Run: ``python bench/cold.py [--mesh PATH] [--small PATH] [--rounds 3] [--baseline-src DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table, run_vpq  # noqa: E402

STAGES = ("load", "build", "starts", "optimise", "rescore", "pictures")
TARGET_RATIO, TARGET_SECONDS = 0.25, 9.0  # of the sphere sweep's wall time; seconds
BUILD_TARGETS = (2.0, 0.3)  # seconds: MESH (lucy), SMALL (< 1000 faces)


def best_view_round(mesh: Path, env: dict, out: Path, src: Path | None = None) -> dict:
    wall, _ = run_vpq(["best-view", str(mesh), "--quiet", "--out", str(out)], env, src)
    timings = json.loads((out / "result.json").read_text())["timings"]
    row = {k: float(timings.get(k, float("nan"))) for k in STAGES}
    row["start-up"] = wall - sum(v for v in row.values() if v == v)
    row["wall"] = wall
    return row


def build_seconds(path: Path) -> tuple[int, float]:
    """(faces, median seconds of three `build_model` calls after one not counted)."""
    import vpq_jax as vq
    from vpq_jax._search._best_view import build_model

    mesh = vq.load_mesh(path)
    build_model(mesh)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        build_model(mesh)
        times.append(time.perf_counter() - t0)
    return mesh.num_faces, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", type=Path, default=SHARED_MESHES / "lucy.obj")
    ap.add_argument("--small", type=Path, default=SHARED_MESHES / "mug.obj")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline-src", type=Path, default=None, help="checkout of old code")
    a = ap.parse_args()
    for p in (a.mesh, a.small):
        if not p.is_file():
            sys.exit(f"cold bench: mesh not found: {p}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = dict(os.environ, VPQ_CACHE_DIR=str(tmp / "jax-cache"))
        best_view_round(a.mesh, env, tmp / "warm")  # fills the disk caches
        if a.baseline_src:
            best_view_round(a.mesh, env, tmp / "warm-base", a.baseline_src)
        rows, base, sphere = [], [], []
        for r in range(a.rounds):
            rows.append(best_view_round(a.mesh, env, tmp / f"bv{r}"))
            if a.baseline_src:
                base.append(best_view_round(a.mesh, env, tmp / f"base{r}", a.baseline_src))
            sphere_args = ["sphere", str(a.mesh), "--views", "642", "--resolution", "512"]
            sphere.append(run_vpq([*sphere_args, "--quiet", "--out", str(tmp / f"sp{r}")], env)[0])
    report(a, rows, base, sphere)


def report(a, rows: list[dict], base: list[dict], sphere: list[float]) -> None:
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    sp = statistics.median(sphere)
    print(f"## Cold `vpq best-view {a.mesh.name} --quiet`, medians of {len(rows)} rounds\n")
    cols = ["start-up", *STAGES, "wall"]
    table = [["this checkout", *(f"{med[k]:.2f}" for k in cols)]]
    if base:
        bmed = {k: statistics.median(r[k] for r in base) for k in base[0]}
        table.append(["baseline", *(f"{bmed[k]:.2f}" for k in cols)])
    print(markdown_table(["code", *(f"{k} s" for k in cols)], table))
    ratio = med["wall"] / sp
    print(f"\n`vpq sphere {a.mesh.name} --views 642 --resolution 512`: {sp:.1f} s (median)\n")
    checks = [
        ["best-view / sphere", f"{ratio:.3f}", f"<= {TARGET_RATIO}", _ok(ratio <= TARGET_RATIO)],
        ["best-view wall s", f"{med['wall']:.2f}", f"<= {TARGET_SECONDS}", _ok(med["wall"] <= 9)],
    ]
    if base:
        checks.append(["best-view: baseline / this", f"{bmed['wall'] / med['wall']:.2f}", "", ""])
    for path, target in zip((a.mesh, a.small), BUILD_TARGETS, strict=True):
        faces, sec = build_seconds(path)
        checks.append(
            [f"build_model {path.name} ({faces} faces) s", f"{sec:.3f}", f"<= {target}",
             _ok(sec <= target)]
        )  # fmt: skip
    print(markdown_table(["figure", "value", "target", "met"], checks))


def _ok(flag: bool) -> str:
    return "yes" if flag else "NO"


if __name__ == "__main__":
    main()
