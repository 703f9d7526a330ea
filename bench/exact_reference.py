"""Converged reference values of KL and entropy, for judging the default exact pass.

For each mesh of a folder (every file `load_mesh` reads, scenes included) and each of
``--views`` eyes (Fibonacci directions at 3 radii), KL and entropy from item buffers at
1024^2, 2048^2 and 4096^2, and the Richardson reference from the two finest,
v* = v_4096 + (v_4096 - v_2048) / (2^p - 1), with p the order observed from the three
(clipped to [0.5, 3]; p = 1 where the steps do not shrink monotonically). The reference's
own error is stated as |v* - v_4096|, the size of the step it takes.

The values are cached in a JSON file (``--cache``, one entry per mesh and view set, written
whole after each mesh), so `bench/exact_accuracy.py` can be rerun without recasting ~17 M
rays per view. Run: ``python bench/exact_reference.py [--views 16] [--meshes DIR]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path

import numpy as np
from _common import SHARED_MESHES

import vpq_jax

MEASURES = ("kl", "entropy")
RESOLUTIONS = (1024, 2048, 4096)
DEFAULT_CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vpq_jax"
DEFAULT_CACHE = DEFAULT_CACHE / "exact_reference.json"
SUFFIXES = {".obj", ".ply", ".stl", ".off", ".glb", ".gltf"}


def observed_order(v: list[float]) -> float:
    """The convergence order seen in three values, each a halving of the pixel size."""
    d1, d2 = v[-3] - v[-2], v[-2] - v[-1]
    if d1 == 0 or d2 == 0 or d1 * d2 < 0 or abs(d2) >= abs(d1):
        return 1.0
    return float(np.clip(math.log2(d1 / d2), 0.5, 3.0))


def richardson(v: list[float]) -> tuple[float, float]:
    """The extrapolated value from the finest two of ``v`` and its stated error."""
    p = observed_order(v) if len(v) >= 3 else 1.0
    step = (v[-1] - v[-2]) / (2.0**p - 1.0)
    return v[-1] + step, abs(step)


def mesh_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in SUFFIXES)


def key(path: Path, views: int) -> str:
    return f"{path.name}:{views}"


def reference(mesh: vpq_jax.Mesh, views: int) -> dict:
    """Raw values at each resolution and the reference, per view."""
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(views))
    rows = []
    for eye in eyes:
        v = {m: [] for m in MEASURES}
        for r in RESOLUTIONS:
            res = vpq_jax.view_measures(mesh, vpq_jax.exact_view(mesh, eye, resolution=r))
            for m in MEASURES:
                v[m].append(res[m])
        row = {"eye": eye.tolist()}
        for m in MEASURES:
            ok = all(math.isfinite(x) for x in v[m])
            ref, err = richardson(v[m]) if ok else (None, None)
            row[m] = {
                "values": [x if math.isfinite(x) else None for x in v[m]],
                "reference": ref,
                "reference_error": err,
            }
        rows.append(row)
    return {"faces": mesh.num_faces, "resolutions": list(RESOLUTIONS), "views": rows}


def load_cache(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {}


def save_cache(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)  # whole or not at all


def arguments(description: str) -> argparse.ArgumentParser:
    """The options of this bench and of bench/exact_accuracy.py: views per mesh, the
    meshes' folder, the cache, and ``--only`` some files."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--views", type=int, default=16)
    ap.add_argument("--meshes", default=str(SHARED_MESHES))
    ap.add_argument("--cache", default=str(DEFAULT_CACHE))
    ap.add_argument("--only", default=None, help="comma-separated file names")
    return ap


def chosen_files(args: argparse.Namespace) -> list[Path]:
    """The mesh files that `arguments` asked for, smallest first."""
    files = mesh_files(Path(args.meshes))
    if args.only:
        files = [f for f in files if f.name in args.only.split(",")]
    return sorted(files, key=lambda p: p.stat().st_size)


def main(argv: list[str] | None = None) -> int:
    args = arguments(__doc__.splitlines()[0]).parse_args(argv)
    cache = Path(args.cache)
    warnings.simplefilter("ignore")
    for f in chosen_files(args):
        data = load_cache(cache)
        if key(f, args.views) in data:
            continue
        try:
            mesh = vpq_jax.load_mesh(f)
        except vpq_jax.VPQError as exc:
            print(f"{f.name}: skipped ({exc})", file=sys.stderr, flush=True)
            continue
        entry = reference(mesh, args.views)
        data = load_cache(cache)
        data[key(f, args.views)] = entry
        save_cache(cache, data)
        print(f"{f.name}: done", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
