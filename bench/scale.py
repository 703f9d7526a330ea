"""Scale: `vpq best-view` on meshes of millions of faces, wall time and peak resident memory
of the fresh process, against the budget of the scale issue (0.5 GB + 1 KB per face) and,
with ``--baseline-src DIR``, against an older checkout in the same run.

The default meshes are icospheres of 8 and 9 subdivisions (1.31 M and 5.24 M faces),
written once as binary PLY into ``--work`` (default: a temporary folder). Each mesh runs
``vpq best-view MESH --quiet`` in a fresh process, the baseline first; peak memory is the
child's ``ru_maxrss`` (`os.wait4`), time its wall time; the stages come from its
``result.json``.

Run: ``python bench/scale.py [--subdivisions 8 9] [--baseline-src DIR] [--work DIR]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table, run_vpq  # noqa: E402

BUDGET_BASE, BUDGET_PER_FACE = 0.5e9, 1e3  # bytes


def icosphere(subdivisions: int, work: Path) -> Path:
    path = work / f"icosphere{subdivisions}.ply"
    if not path.exists():
        import trimesh

        trimesh.creation.icosphere(subdivisions=subdivisions).export(path, encoding="binary")
    return path


def run(mesh: Path, out: Path, src: Path | None) -> dict:
    """Wall seconds, peak RSS bytes and stage timings of one fresh ``vpq best-view``."""
    wall, rss = run_vpq(["best-view", str(mesh), "--quiet", "--out", str(out)], src=src)
    record = json.loads((out / "result.json").read_text())
    return {"wall": wall, "rss": rss, "timings": record["timings"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subdivisions", type=int, nargs="+", default=[8, 9])
    ap.add_argument("--baseline-src", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="vpq-bench-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for s in a.subdivisions:
        mesh = icosphere(s, work)
        faces = 20 * 4**s
        budget = BUDGET_BASE + BUDGET_PER_FACE * faces
        base = run(mesh, work / f"base{s}", a.baseline_src) if a.baseline_src else None
        new = run(mesh, work / f"new{s}", None)
        stages = ", ".join(f"{k} {v:.1f}" for k, v in new["timings"].items())
        row = [faces, f"{new['wall']:.1f}", f"{new['rss'] / 1e9:.2f}", f"{budget / 1e9:.2f}"]
        row += ["yes" if new["rss"] <= budget else "NO"]
        if base:
            row += [f"{base['wall']:.1f}", f"{base['rss'] / 1e9:.2f}"]
            row += [
                f"{new['wall'] / base['wall']:.2f}",
                "yes" if new["wall"] <= base["wall"] / 3 else "NO",
            ]
        rows.append([*row, stages])
        print(f"[{mesh.name}] done", file=sys.stderr, flush=True)
    headers = ["faces", "wall s", "peak RSS GB", "budget GB", "within"]
    if a.baseline_src:
        headers += ["baseline wall s", "baseline RSS GB", "time / baseline", "<= 1/3"]
    print(markdown_table([*headers, "stages s (this checkout)"], rows))


if __name__ == "__main__":
    main()
