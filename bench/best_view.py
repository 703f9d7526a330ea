"""Best view and n-view selection against the exhaustive exact sweep (issue 3's acceptance).

For each mesh, in one process:
  1. the exhaustive exact sweep: the 2562 icosphere views on the default viewpoint sphere
     (3 bounding radii), item buffer at 512^2, timed;
  2. the soft model best_view builds when given none (`_best_view.build_model`), timed;
  3. for kl and entropy, `best_view` on that model three times: after `jax.clear_caches()`
     with JAX's persistent compilation cache in a new empty directory, so the call pays
     its compilation ("cold"); after `jax.clear_caches()` again, so it traces again and
     loads what that disk cache holds ("disk", close to what a second `vpq` run on the
     same mesh pays; programs with the CPU kernel's host callback, used from
     `_soft._backend._choose.KERNEL_MIN_FACES` point-form faces, are not kept by JAX's cache and are
     compiled again); and warm (in-memory cache).

Quality: the gap between best_view's exact value and the sweep's best, in % of the
measure's range over the sweep (positive = worse than the sweep; target <= 0.2).
Speed: sweep seconds / best_view seconds (target >= 20) and sweep / (build + best_view)
(target >= 5), for the cold and the disk-cache calls.

``--select`` adds the greedy KL selection (n = 6, refined, then joint) on lucy and chair:
the soft and exact mixture-KL curves and the joint optimisation's effect.

Run: ``python bench/best_view.py [--meshes DIR] [--select] [--only NAME ...]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import SHARED_MESHES, markdown_table  # noqa: E402

MESHES = (
    "lucy.obj",
    "armadillo.obj",
    "chair_model24765.obj",
    "quadknot.obj",
    "testscene_flat.ply",
)
SELECT_MESHES = ("lucy.obj", "chair_model24765.obj")
MEASURES = ("kl", "entropy")


def fresh_disk_cache() -> str:
    """Point JAX's persistent compilation cache at a new empty directory."""
    import tempfile

    import jax
    from jax._src import compilation_cache  # private: the reset JAX's own tests use

    d = tempfile.mkdtemp(prefix="vpq-bench-cache-")
    jax.config.update("jax_compilation_cache_dir", d)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    compilation_cache.reset_cache()
    return d


def run_mesh(path: Path) -> tuple[list[list], dict]:
    import jax

    import vpq_jax as vq
    from vpq_jax._search._best_view import build_model

    mesh = vq.load_mesh(path)
    eyes = vq.viewpoints(mesh, vq.sphere_points(2562, "icosphere"))
    t0 = time.perf_counter()
    sweep = vq.exact_sweep(mesh, eyes, resolution=512)
    sweep_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = build_model(mesh)  # what best_view builds when given no model
    build_s = time.perf_counter() - t0
    rows = []
    for name in MEASURES:
        vals = sweep[name]
        maximise = vq.MAXIMISE[name]
        best = vals.max() if maximise else vals.min()
        span = vals.max() - vals.min()
        fresh_disk_cache()  # kl and entropy share compiled programs: empty it for each
        times = []
        for clear in (True, True, False):  # cold, from the disk cache, warm
            if clear:
                jax.clear_caches()
            t0 = time.perf_counter()
            res = vq.best_view(mesh, name, model=model)
            times.append(time.perf_counter() - t0)
        cold, disk, warm = times
        gap = (best - res.exact_value if maximise else res.exact_value - best) / span * 100
        rows.append(
            [
                path.name,
                mesh.num_faces,
                name,
                f"{best:.5f}",
                f"{res.exact_value:.5f}",
                f"{gap:+.3f}",
                "yes" if gap <= 0.2 else "NO",
                f"{sweep_s:.1f}",
                f"{build_s:.1f}",
                f"{cold:.2f}",
                f"{disk:.2f}",
                f"{warm:.2f}",
                f"{sweep_s / cold:.1f}",
                f"{sweep_s / disk:.1f}",
                f"{sweep_s / (build_s + cold):.1f}",
                f"{sweep_s / (build_s + disk):.1f}",
                int(res.iterations.max()),
            ]
        )
        print(
            f"  {path.name} {name}: gap {gap:+.3f} % range, cold {cold:.2f} s, disk "
            f"{disk:.2f} s, warm {warm:.2f} s, timings {res.timings}",
            file=sys.stderr,
            flush=True,
        )
    return rows, {"mesh": mesh, "model": model}


def run_select(path: Path, mesh, model) -> list[str]:
    import vpq_jax as vq

    sel = vq.select_views(mesh, 6, model=model, joint=True)
    out = [f"### {path.name}: greedy KL selection, n = 6 (refined), {sel.seconds:.1f} s"]
    greedy_dirs = sel.greedy_eyes - mesh.center
    greedy_dirs /= np.linalg.norm(greedy_dirs, axis=1, keepdims=True)
    rows = [
        [i + 1, f"{s:.4f}", f"{e:.4f}", " ".join(f"{x:+.3f}" for x in d)]
        for i, (s, e, d) in enumerate(
            zip(sel.kl_curve, sel.exact_kl_curve, greedy_dirs, strict=True)
        )
    ]
    out.append(markdown_table(["views", "soft mixture KL", "exact mixture KL", "direction"], rows))
    j = sel.joint
    out.append(
        f"joint optimisation of the 6 views: soft {j['soft_before']:.4f} -> "
        f"{j['soft_after']:.4f}, exact {j['exact_before']:.4f} -> {j['exact_after']:.4f}, "
        f"kept: {j['kept']} ({j['steps']} steps, {j['status']}); final exact mixture KL "
        f"{sel.exact_kl:.4f}; steps that raised the KL: {sel.increases or 'none'}"
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=str(SHARED_MESHES))
    ap.add_argument("--select", action="store_true", help="also run the n-view selection")
    ap.add_argument("--only", nargs="*", help="mesh file names (default: the issue's five)")
    a = ap.parse_args()
    d = Path(a.meshes)
    names = a.only or MESHES
    missing = [n for n in names if not (d / n).is_file()]
    if missing:
        sys.exit(f"best_view bench: meshes not found in {d}: {', '.join(missing)}")
    import jax

    print(
        f"jax {jax.__version__}, devices {jax.devices()}; persistent compilation cache "
        "in a new empty directory for each (mesh, measure)"
    )
    rows, extra = [], []
    for n in names:
        r, ctx = run_mesh(d / n)
        rows += r
        if a.select and n in SELECT_MESHES:
            extra += run_select(d / n, ctx["mesh"], ctx["model"])
    print(
        markdown_table(
            [
                "mesh",
                "faces",
                "measure",
                "sweep best",
                "best_view exact",
                "gap % range",
                "<= 0.2 %",
                "sweep s",
                "build s",
                "bv s cold",
                "bv s disk cache",
                "bv s warm",
                "sweep / bv cold",
                "sweep / bv disk",
                "sweep / (build + bv cold)",
                "sweep / (build + bv disk)",
                "max steps",
            ],
            rows,
        )
    )
    for line in extra:
        print()
        print(line)


if __name__ == "__main__":
    main()
