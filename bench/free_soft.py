"""The soft model for free-space poses against the exact pass (issue 18): build time,
probes, memory, and how well it ranks poses inside a scene.

On the built-in town: `FreeModel.build` over the streets' air (x and z over the whole town,
y from 0.3 to 12 m) with its defaults, then ``--poses`` random free-space poses there
(`bench/interior_exact.random_poses`, seed 5: eyes uniform, directions with a third of the
vertical spread, fov 40-90 degrees), each scored by the soft model and by the converged
exact pass. Per measure: Spearman's rho across the poses, and the exact regret of the
soft model's best pose (% of the exact values' range over the poses). Build time, piece
and probe counts and peak resident memory are reported with the table.

Gradients: at ``--gradient-poses`` more random poses (seed 6), whether the gradients of KL
and of the entropy with background in eye and direction are finite (where the value is:
a frame that sees nothing has KL +inf).

Run: ``python bench/free_soft.py [--poses 500] [--gradient-poses 10000] [--crown 5]``
(``--crown 5``: the town with finely tessellated trees, ~250k faces).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import markdown_table  # noqa: E402
from interior_exact import random_poses  # noqa: E402

import vpq_jax as vq  # noqa: E402
from vpq_jax._geometry._town import BLOCK, BLOCKS, STREET  # noqa: E402
from vpq_jax._soft._free import FreeModel  # noqa: E402

MEASURES = (("entropy_background", True), ("kl", False), ("entropy", True))
CHUNK = 32  # poses per vmapped gradient: each holds ~20 arrays of the pieces' size


def rank_figures(exact: np.ndarray, soft: np.ndarray, maximise: bool) -> tuple[float, float, int]:
    from scipy.stats import spearmanr

    ok = np.isfinite(exact) & np.isfinite(soft)
    e, s = exact[ok], soft[ok]
    best = int(np.argmax(s) if maximise else np.argmin(s))
    span = e.max() - e.min()
    regret = (e.max() - e[best]) if maximise else (e[best] - e.min())
    return float(spearmanr(e, s).correlation), 100 * float(regret / span), int(ok.sum())


def finite_gradients(model: FreeModel, poses: list) -> tuple[int, int]:
    """How many of the poses have finite gradients of KL and of the entropy with
    background, in eye and direction together; and how many poses."""
    import jax
    import jax.numpy as jnp

    def value(row, fov):
        m = model.measures(row[:3], row[3:], fov)
        return jnp.stack([m["kl"], m["entropy_background"]])

    both = jax.jit(jax.vmap(lambda x, f: (value(x, f), jax.jacrev(value)(x, f))))
    ok = 0
    for a in range(0, len(poses), CHUNK):
        chunk = poses[a : a + CHUNK]
        real = len(chunk)
        chunk += chunk[-1:] * (CHUNK - real)  # one shape: one compilation
        x = jnp.asarray(np.stack([p.array for p in chunk]), jnp.float32)
        fov = jnp.asarray([p.fov for p in chunk], jnp.float32)
        m, g = (np.asarray(v) for v in both(x, fov))
        # a frame that sees nothing has KL +inf and no gradient: count the finite values'
        good = np.isfinite(m)[:, :, None] <= np.isfinite(g)
        ok += int(good.all(axis=(1, 2))[:real].sum())
    return ok, len(poses)


def main() -> None:
    import jax
    import jax.numpy as jnp

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=500)
    ap.add_argument("--gradient-poses", type=int, default=10000)
    ap.add_argument("--crown", type=int, default=2, help="5: the ~250k-face town")
    opts = ap.parse_args()
    from vpq_jax._geometry._town import town

    mesh = vq.load_mesh(town(crown=opts.crown), name=f"town (crown {opts.crown})")
    half = 0.5 * (BLOCKS * BLOCK + (BLOCKS + 1) * STREET)
    region = (np.array([-half, 0.3, -half]), np.array([half, 12.0, half]))
    vq.free_space(mesh, region[0][None])  # the Embree scene and the kernels, untimed
    t0 = time.perf_counter()
    model = FreeModel.build(mesh, region=region)
    build = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    poses = random_poses(mesh, opts.poses, seed=5)
    e = jnp.asarray(np.stack([p.eye for p in poses]), jnp.float32)
    d = jnp.asarray(np.stack([p.direction for p in poses]), jnp.float32)
    fov = jnp.asarray([p.fov for p in poses], jnp.float32)
    t0 = time.perf_counter()
    soft = jax.block_until_ready(jax.jit(jax.vmap(model.measures))(e, d, fov))
    t_soft = time.perf_counter() - t0
    t0 = time.perf_counter()
    exact = [vq.view_measures(mesh, vq.exact_view(mesh, p)) for p in poses]
    t_exact = time.perf_counter() - t0
    rows = []
    for name, maximise in MEASURES:
        ex = np.array([m[name] for m in exact])
        rho, regret, n = rank_figures(ex, np.asarray(soft[name]), maximise)
        rows.append([name, n, f"{rho:.3f}", f"{regret:.2f}"])
    print(
        f"{mesh.name}: {mesh.num_faces} faces, {model.owner.shape[0]} pieces, "
        f"{model.probes.shape[0]} probes; build {build:.1f} s, peak RSS {rss:.2f} GB; "
        f"{len(poses)} poses: soft {t_soft:.1f} s (compile included), exact {t_exact:.1f} s\n"
    )
    print(markdown_table(["measure", "poses", "Spearman rho", "regret %"], rows))
    if opts.gradient_poses:
        ok, n = finite_gradients(model, random_poses(mesh, opts.gradient_poses, seed=6))
        print(f"\nfinite gradients (KL and entropy with background, eye and direction): {ok}/{n}")


if __name__ == "__main__":
    main()
