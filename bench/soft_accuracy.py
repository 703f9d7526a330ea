"""Accuracy of the soft model against the exact pass (issues 7 and 15).

For each mesh: 642 Fibonacci views on the default viewpoint sphere, the exact pass with its
converged default (``--resolution auto``: README "The exact pass"; an integer pins that
item buffer, as the figures before issue 15 did), a `SoftModel` with default options; per
measure the Spearman rho across views, the median and p95 relative error, the exact regret
of the soft model's best sample view in % of the range (`vpq_jax._search._verify.agreement`) and
the exact values' own error estimate (median, relative; the heuristic has none: it is
defined on a 512^2 image's pixels). Then, on three meshes (two non-convex), the gradient of
the soft KL and entropy against float64 central differences of the same soft function at
50 random eyes.

The exact sweeps are slow (minutes per mesh): ``--cache DIR`` keeps them as .npz files
keyed by mesh, resolution and views, reused while the vpq_jax version and the mesh file
are unchanged. ``--quick`` checks the script: 64 views of two small meshes, no gradients.

Run (the README's figures): ``python bench/soft_accuracy.py --cache DIR``; options
``[--meshes DIR] [--views 642] [--resolution auto|N] [--only NAME ...] [--quick]``.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

MESHES = (
    "lucy.obj",
    "armadillo.obj",
    "stanford-bunny.obj",
    "chair_model24765.obj",
    "mug.obj",
    "quadknot.obj",
    "testscene_flat.ply",
    "cesium_milk_truck_flat.ply",
)
GRADIENT_MESHES = ("chair_model24765.obj", "testscene_flat.ply", "quadknot.obj")


QUICK_MESHES = ("chair_model24765.obj", "mug.obj")


def exact_sweep_cached(mesh, path: Path, views: int, resolution, cache: Path | None):
    import vpq_jax as vq

    eyes = vq.viewpoints(mesh, vq.sphere_points(views))
    key = hashlib.sha1(path.read_bytes()).hexdigest()[:12]
    fn = None
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        fn = cache / f"{path.name}-{key}-{resolution}-{views}-{vq.__version__}.npz"
        if fn.exists():
            return dict(np.load(fn)), float("nan")
    t0 = time.perf_counter()
    ex = vq.exact_sweep(mesh, eyes, resolution=resolution, errors=resolution == "auto")
    dt = time.perf_counter() - t0
    if fn is not None:
        np.savez(fn, **ex)
    return ex, dt


def accuracy(meshes_dir: Path, views: int, cache: Path | None, resolution, names=MESHES) -> None:
    import jax

    import vpq_jax as vq
    from vpq_jax._search._best_view import build_model

    rows = []
    for name in names:
        path = meshes_dir / name
        if not path.exists():
            print(f"skipped {name}: not found", file=sys.stderr)
            continue
        mesh = vq.load_mesh(path)
        ex, t_exact = exact_sweep_cached(mesh, path, views, resolution, cache)
        eyes = vq.viewpoints(mesh, vq.sphere_points(views))
        builds = {}
        for kind, build in (("build", vq.SoftModel.build), ("search", build_model)):
            t0 = time.perf_counter()
            model = build(mesh)
            builds[kind] = t_build = time.perf_counter() - t0
            soft = jax.tree.map(np.asarray, model.sweep(eyes))
            rows += accuracy_rows(name, mesh, resolution, kind, soft, ex, t_build)
        print(
            f"[{name}] build {builds['build']:.1f} s, search model {builds['search']:.1f} s, "
            f"exact sweep {t_exact:.0f} s",
            file=sys.stderr,
        )
    print(f"## Soft vs exact, {views} Fibonacci views\n")
    print(
        markdown_table(
            [
                "mesh",
                "faces",
                "exact res",
                "model",
                "measure",
                "rho",
                "median rel %",
                "p95 rel %",
                "regret % range",
                "exact's own error, median rel %",
                "build s",
            ],
            rows,
        )
    )


def accuracy_rows(name, mesh, resolution, kind, soft, ex, t_build) -> list[list]:
    """One table row per measure: the soft sweep ``soft`` of the model ``kind`` ("build":
    `SoftModel.build`'s defaults; "search": the model `best_view` builds) against ``ex``."""
    import vpq_jax as vq
    from vpq_jax._search._verify import agreement

    rows = []
    for k in ("entropy", "kl", "heuristic"):
        err = ex.get(f"{k}_error")
        a = agreement(soft[k], ex[k], maximise=vq.MAXIMISE[k], exact_error=err)
        own = a.get("exact_rel_error", float("nan"))
        rows.append(
            [
                name,
                mesh.num_faces,
                resolution,
                kind,
                k,
                f"{a['rho']:.4f}",
                f"{a['median_rel'] * 100:.2f}",
                f"{a['p95_rel'] * 100:.2f}",
                f"{a['regret_pct']:.2f}",
                f"{own * 100:.3f}" if np.isfinite(own) else "—",
                f"{t_build:.2f}",
            ]
        )
    return rows


def gradients(meshes_dir: Path, count: int = 50) -> None:
    import jax
    import jax.numpy as jnp

    import vpq_jax as vq

    jax.config.update("jax_enable_x64", True)
    rows = []
    for name in GRADIENT_MESHES:
        path = meshes_dir / name
        if not path.exists():
            continue
        mesh = vq.load_mesh(path)
        model = vq.SoftModel.build(mesh, dtype=jnp.float64)
        rng = np.random.default_rng(5)
        d = rng.normal(size=(count, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        eyes = jnp.asarray(mesh.center + (2.0 + 2.0 * rng.random((count, 1))) * mesh.radius * d)
        h = 1e-6 * mesh.radius
        for measure in ("kl", "entropy"):
            f = jax.jit(jax.vmap(lambda e, m=measure, mod=model: mod.measure(e, m)))
            g = np.asarray(
                jax.jit(jax.vmap(jax.grad(lambda e, m=measure, mod=model: mod.measure(e, m))))(eyes)
            )
            fd = np.stack(
                [
                    (np.asarray(f(eyes + s)) - np.asarray(f(eyes - s))) / (2 * h)
                    for s in np.eye(3) * h
                ],
                axis=1,
            )
            err = np.linalg.norm(g - fd, axis=1) / np.linalg.norm(fd, axis=1)
            rows.append(
                [
                    name,
                    measure,
                    count,
                    f"{np.median(err):.1e}",
                    f"{err.max():.1e}",
                    int((err < 1e-3).sum()),
                ]
            )
    print(f"\n## Gradients vs float64 central differences (h = 1e-6 radius), {count} eyes\n")
    print(
        markdown_table(
            ["mesh", "measure", "eyes", "median rel err", "max rel err", "eyes with err < 1e-3"],
            rows,
        )
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=Path, default=SHARED_MESHES)
    ap.add_argument("--cache", type=Path, default=None, help="directory for exact sweeps")
    ap.add_argument("--views", type=int, default=None, help="default 642 (--quick: 64)")
    ap.add_argument("--resolution", default="auto", help="exact pass: auto (converged) or pixels")
    ap.add_argument("--only", action="append", metavar="NAME", help="this mesh file only")
    ap.add_argument("--quick", action="store_true", help="64 views of two meshes, no gradients")
    ap.add_argument("--no-gradients", action="store_true")
    args = ap.parse_args(argv)
    resolution = args.resolution if args.resolution == "auto" else int(args.resolution)
    names = args.only or (QUICK_MESHES if args.quick else MESHES)
    views = args.views or (64 if args.quick else 642)
    warnings.simplefilter("ignore")  # degenerate-face notices of the real meshes
    accuracy(args.meshes, views, args.cache, resolution, names)
    if not (args.no_gradients or args.quick):
        gradients(args.meshes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
