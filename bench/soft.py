"""Benchmark of the soft model: `SoftModel.build` and `SoftModel.sweep` on CPU.

Four markdown tables (medians of ``--repeats`` timed calls; ratios are measured in the same
process, so that a busy machine slows both sides of a ratio alike):

1. **lucy** (100k faces; or the generated stand-in closest to 100k faces when the meshes
   directory is absent): load s, build s (`SoftModel.build`: Embree occlusion masks and the
   face tables), the first ``model.sweep`` over ``--views`` Fibonacci views (compilation
   included) and the median of the warm calls (``jax.block_until_ready``), ns per
   face-view pair, the median seconds per view of ``vpq_jax.exact_view(resolution=512)``
   over ``--exact-views`` views of the same run and the per-view speedup soft / exact, and
   memory: the process's ``ru_maxrss``, the peak RSS of the sweep alone in this process
   (``VmHWM`` after resetting it through ``/proc/self/clear_refs``), and the peak of a fresh
   subprocess that only unpickles the model and sweeps.
2. **Scaling**: ns per face-view pair of the warm sweep for meshes from ~500 to ~270k faces
   at ``--scaling-views`` views, and for the lucy model at ``--view-counts`` views, so that
   the table shows whether the cost is linear in faces x views.
3. **Fraction of the machine's peak**, measured in this process at the start and at the end
   (best of the two): float32 SGEMM (jitted ``jnp.dot`` of 2048 x 2048) and copy bandwidth
   (``np.copyto`` and a jitted JAX copy of a 256 MB array, bytes read + written), against
   the sweep's logical bytes read and its estimated FLOP rate (hand count and XLA's
   cost_analysis; estimates explained in the printed notes).

4. **Host sweep against the per-view kernel**: the host sweep of this checkout and of an
   earlier commit (``--baseline``, default `BASELINE`, the last per-view kernel; loaded by
   ``bench/_baseline.py``) timed alternately in this process over the lucy eyes, H and KL
   and all four measures, their ratio, and the largest relative difference of the
   measures.

"cores" columns are process CPU seconds per wall second: on this 2-core VM, ~1.0 while
another job holds the other core, ~1.9 when the machine is free.

Run: ``python bench/soft.py [--quick] [--views 2562] [--repeats 3] [--form auto|exact|point]
[--meshes DIR] [--batch-size N] [--no-subprocess] [--baseline REF|none]``. ``--quick`` skips
armadillo and igea (and, for generated meshes, those above 50k faces other than the lucy
stand-in) and uses 642 views for lucy.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    SHARED_MESHES,
    MeshSpec,
    fmt_s,
    markdown_table,
    median,
    mesh_specs,
    timed,
)

# --- memory ------------------------------------------------------------------------------


def maxrss_mb() -> float:
    """Peak resident set of this process so far (Linux ru_maxrss is in KiB), MB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _status_kb(key: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return float(line.split()[1])
    except OSError:
        pass
    return None


def rss_mb() -> float:
    v = _status_kb("VmRSS")
    return float("nan") if v is None else v / 1024.0


def reset_peak_rss() -> bool:
    """Reset this process's VmHWM to its current RSS (Linux >= 4.0); False if unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return False
    return True


def peak_rss_mb() -> float:
    """VmHWM (peak RSS since the last `reset_peak_rss`), MB."""
    v = _status_kb("VmHWM")
    return float("nan") if v is None else v / 1024.0


def fmt_mb(x: float) -> str:
    return "-" if x != x else f"{x:.0f}"


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


# --- sweep timing ------------------------------------------------------------------------


def sweep_batch_default() -> int | None:
    """The library's default ``batch_size`` of `SoftModel.sweep` (None if it has none)."""
    from vpq_jax._soft._model import SoftModel

    p = inspect.signature(SoftModel.sweep).parameters.get("batch_size")
    return None if p is None or p.default is inspect.Parameter.empty else p.default


def sweep_backend(model: Any, eyes: Any) -> str:
    """Which backend ``model.sweep(eyes)`` uses by default: "kernel", or "jax (why)"."""
    # `host_unusable` since the soft backends' redesign (issue 16), `_kernel_unusable` before
    why = getattr(model, "host_unusable", None) or getattr(model, "_kernel_unusable", None)
    if why is None:
        return "jax (this version has no kernel)"
    reason = why(eyes)
    return "kernel" if reason is None else f"jax ({reason})"


def sweep_has_names() -> bool:
    """Whether `SoftModel.sweep` takes ``names`` (compute only the requested measures)."""
    from vpq_jax._soft._model import SoftModel

    return "names" in inspect.signature(SoftModel.sweep).parameters


def time_sweep(
    model: Any,
    eyes: Any,
    repeats: int,
    batch_size: int | None,
    names: tuple[str, ...] | None = None,
    backend: str | None = None,
) -> dict[str, Any]:
    """First ``model.sweep`` (compile + run) and ``repeats`` warm calls, and the peak RSS
    during them (VmHWM reset before the first call). ``batch_size`` None: the library's
    default; ``names`` None: all measures; ``backend`` None: the library's default."""
    import jax

    kw: dict[str, Any] = {} if backend is None else {"backend": backend}
    if batch_size is not None:
        kw["batch_size"] = batch_size
    if names is not None:
        kw["names"] = tuple(names)
    reset = reset_peak_rss()
    before = rss_mb()
    out, first = timed(lambda: jax.block_until_ready(model.sweep(eyes, **kw)))
    cpu0 = sum(os.times()[:2])
    warm = [
        timed(lambda: jax.block_until_ready(model.sweep(eyes, **kw)))[1] for _ in range(repeats)
    ]
    cpu = sum(os.times()[:2]) - cpu0
    peak = peak_rss_mb() if reset else float("nan")
    bad = {k: int((~np.isfinite(np.asarray(v))).sum()) for k, v in out.items()}
    return {
        "first": first,
        "warm": warm,
        "median": median(warm),
        "cores": cpu / max(sum(warm), 1e-12),  # process CPU seconds per wall second
        "rss_before": before,
        "peak": peak,
        "nonfinite": {k: n for k, n in bad.items() if n},
        "measures": sorted(out),
    }


def time_selected(model: Any, eyes: Any, names: tuple[str, ...], repeats: int, batch_size: int):
    """Warm median of a sweep that returns only ``names``, for a `SoftModel.sweep` without
    ``names``: ``jax.lax.map`` over the public ``model.measures`` (XLA drops the unused
    measures), after one compiling call."""
    import equinox as eqx
    import jax

    @eqx.filter_jit
    def run(m, e):
        return jax.lax.map(lambda x: {k: m.measures(x)[k] for k in names}, e, batch_size=batch_size)

    eyes = jax.numpy.asarray(eyes, model.center.dtype)
    jax.block_until_ready(run(model, eyes))
    return median(
        [timed(lambda: jax.block_until_ready(run(model, eyes)))[1] for _ in range(repeats)]
    )


# --- per-pair cost estimates ---------------------------------------------------------------

# Hand count of floating-point operations per face-view pair (float32; sqrt, rsqrt, division,
# log and exp counted as 1 each; compares, selects, integer mask ops and converts not
# counted), from _solid_angle.signed_solid_angles and _soft.SoftModel at commit 3a635fd
# ("Point form without the per-vertex products", after 3b3db64's one-mask-per-side
# interpolation); re-count when those formulas change (the XLA cost_analysis row of
# section 3 is computed, not counted by hand):
#   both forms: N.(e - v0) (6), inv_scale = dist2 / A (1)                          = 7
#   exact form: e.v0, e.v1, e.v2 (3 x 5), |e - c|^2 (5), |a|,|b|,|c| (3 x 4),
#     a.b, a.c, b.c (3 x 3), denominator (8), polynomial atan2 (6 + 1 division +
#     16 polynomial + 2), 2 * atan2 (1)                                            = 75
#   point form: e.c (5), |e - c|^2 (3), rsqrt (1), 0.5 num r^3 (4)                 = 13
#   per face, both forms: back-facing test N.e < D (5, if not CSE'd with N.(e - v0)),
#     smooth_abs (6), a = |omega| vis (1), measures: s0, a log a, a log q (7), the
#     heuristic's P, 1 - exp(-P), sum (6); k-sample interpolation: a multiply-add per
#     sample (2 k) on the front-side mask, twice that for open meshes (both sides)
FLOPS_EXACT = 7 + 75
FLOPS_POINT = 7 + 13
FLOPS_COMMON_BASE = 5 + 6 + 1 + 7 + 6  # + 2 k (closed) or 4 k (open)


def flops_per_pair(model: Any) -> float:
    """Hand-counted FLOPs per face-view pair of ``model.measures`` (see the table above)."""
    fe, fp = _form_counts(model)
    per_face = (fe * FLOPS_EXACT + fp * FLOPS_POINT) / max(fe + fp, 1)
    return per_face + _common_flops(model)


def _common_flops(model: Any) -> int:
    return FLOPS_COMMON_BASE + (2 if model.closed else 4) * model.k


def _form_counts(model: Any) -> tuple[int, int]:
    return int(model.exact_faces.d.shape[0]), int(model.point_faces.d.shape[0])


def bytes_per_view(model: Any) -> dict[str, Any]:
    """Logical bytes of model data one view reads: every array leaf that ``model.measures``
    references (found from its jaxpr: leaves never used, e.g. the centroid rows or the face
    order, are left out), whole, except the (samples, faces) mask table, of which one view
    gathers ``k`` rows."""
    import jax

    flat, treedef = jax.tree_util.tree_flatten_with_path(model)
    paths = [jax.tree_util.keystr(p) for p, _ in flat]
    leaves = [x for _, x in flat]
    eye = model.center + 3.0 * model.radius * jax.numpy.asarray([0.0, 0.0, 1.0], model.center.dtype)
    closed = jax.make_jaxpr(lambda ls, e: jax.tree_util.tree_unflatten(treedef, ls).measures(e))(
        leaves, eye
    )
    used = {id(v) for eqn in closed.jaxpr.eqns for v in eqn.invars if type(v).__name__ != "Literal"}
    used |= {id(v) for v in closed.jaxpr.outvars}
    m = int(model.sample_dirs.shape[0])
    f = model.num_faces
    total, masks, unused = 0.0, 0.0, []
    for path, var, leaf in zip(paths, closed.jaxpr.invars[: len(leaves)], leaves, strict=True):
        nbytes = float(np.prod(leaf.shape)) * leaf.dtype.itemsize
        if id(var) not in used:
            if nbytes:
                unused.append(path.lstrip("."))
            continue
        if leaf.ndim == 2 and leaf.shape == (m, f) and f != 3:  # per-sample mask rows
            part = nbytes * model.k / m
            masks += part
            total += part
        else:
            total += nbytes
    return {"bytes": total, "mask_bytes": masks, "unused": unused}


def xla_cost(model: Any, batch: int = 32) -> dict[str, float]:
    """XLA's own cost analysis of ``vmap(model.measures)`` over ``batch`` eyes, per pair."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    params, static = eqx.partition(model, eqx.is_array)
    f = jax.jit(lambda p, e: jax.vmap(eqx.combine(p, static).measures)(e))
    eyes = jnp.tile(model.center + 3.0 * model.radius * jnp.asarray([0.0, 0.0, 1.0]), (batch, 1))
    try:
        ca = f.lower(params, eyes.astype(model.center.dtype)).compile().cost_analysis()
    except Exception:  # noqa: BLE001 - cost analysis is optional
        return {}
    if isinstance(ca, list):
        ca = ca[0] if ca else {}
    pairs = batch * model.num_faces
    return {
        "flops": float(ca.get("flops", float("nan"))) / pairs,
        "transcendentals": float(ca.get("transcendentals", float("nan"))) / pairs,
        "bytes": float(ca.get("bytes accessed", float("nan"))) / pairs,
    }


# --- machine peaks -------------------------------------------------------------------------


def machine_peaks(repeats: int, n: int = 2048, mbytes: int = 256) -> dict[str, float]:
    """SGEMM GFLOP/s (jitted jnp.dot, n x n float32) and copy bandwidths (GB/s, bytes read +
    written) of a ``mbytes`` MB float32 array: np.copyto into a preallocated array and a
    jitted JAX copy (-x into a donated buffer, so that XLA cannot elide it); and JAX read
    bandwidth (sum)."""
    import jax
    import jax.numpy as jnp

    reps = max(5, repeats)
    rng = np.random.default_rng(0)
    mats = [jnp.asarray(rng.standard_normal((n, n), dtype=np.float32)) for _ in range(2)]
    dot = jax.jit(jnp.dot)
    jax.block_until_ready(dot(*mats))
    cpu0 = sum(os.times()[:2])
    dots = [timed(lambda: jax.block_until_ready(dot(*mats)))[1] for _ in range(reps)]
    dot_cores = (sum(os.times()[:2]) - cpu0) / max(sum(dots), 1e-12)
    t_dot = median(dots)
    mats.clear()

    count = mbytes * 2**20 // 4
    src = np.ones(count, np.float32)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    t_np = median([timed(np.copyto, dst, src)[1] for _ in range(reps)])
    del dst
    x = jnp.asarray(src)
    del src
    # -x into a donated, preallocated output buffer: a read + write stream without fresh
    # allocation (and page faults) per call
    neg = jax.jit(lambda out, v: -v, donate_argnums=0)
    total = jax.jit(jnp.sum)
    buf = [jax.block_until_ready(neg(jnp.zeros_like(x), x))]

    def copy_once() -> None:
        buf[0] = jax.block_until_ready(neg(buf[0], x))

    copy_once()
    jax.block_until_ready(total(x))
    t_jcopy = median([timed(copy_once)[1] for _ in range(reps)])
    t_jsum = median([timed(lambda: jax.block_until_ready(total(x)))[1] for _ in range(reps)])
    buf.clear()
    size = count * 4
    return {
        "sgemm_gflops": 2.0 * n**3 / t_dot / 1e9,
        "sgemm_cores": dot_cores,
        "np_copy_gbs": 2.0 * size / t_np / 1e9,
        "jax_copy_gbs": 2.0 * size / t_jcopy / 1e9,
        "jax_read_gbs": size / t_jsum / 1e9,
        "n": n,
        "mbytes": mbytes,
    }


# --- exact pass ----------------------------------------------------------------------------


def time_exact(mesh: Any, eyes: np.ndarray, count: int, resolution: int) -> list[float]:
    """Seconds of ``count`` ``exact_view`` calls at eyes spread over ``eyes``, after one
    warm-up view (which also builds the cached Embree scene if needed)."""
    import vpq_jax

    idx = np.linspace(0, len(eyes) - 1, count + 1).round().astype(int)
    vpq_jax.exact_view(mesh, eyes[idx[0]], resolution=resolution)
    return [timed(vpq_jax.exact_view, mesh, eyes[i], resolution=resolution)[1] for i in idx[1:]]


# --- the fresh-process sweep ---------------------------------------------------------------


def child_main(path: str) -> int:
    """``--_child PATH``: unpickle (model, eyes, repeats, batch_size), sweep, print JSON."""
    base = rss_mb()
    import jax

    import vpq_jax._soft._model  # noqa: F401  (the class the pickle refers to)

    after_import = rss_mb()
    with open(path, "rb") as f:
        model, eyes, repeats, batch_size = pickle.load(f)
    jax.block_until_ready(model)
    eyes = jax.numpy.asarray(eyes, model.center.dtype)
    loaded = rss_mb()
    r = time_sweep(model, eyes, repeats, batch_size)
    print(
        json.dumps(
            {
                "rss_start": base,
                "rss_after_import": after_import,
                "rss_model": loaded,
                "sweep_peak": r["peak"],
                "maxrss": maxrss_mb(),
                "first": r["first"],
                "median": r["median"],
            }
        )
    )
    return 0


def fresh_process_sweep(model: Any, eyes: np.ndarray, repeats: int, batch_size: int) -> dict:
    """Run the sweep in a fresh Python process (model passed by pickle) and return its
    memory and timing report; {} on failure."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "model.pkl"
        with open(p, "wb") as f:
            pickle.dump((model, np.asarray(eyes), repeats, batch_size), f, protocol=5)
        proc = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--_child", str(p)],
            capture_output=True,
            text=True,
        )
    if proc.returncode != 0:
        print(f"fresh-process sweep failed:\n{proc.stderr[-2000:]}", file=sys.stderr)
        return {}
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --- the host sweep against an earlier commit's ---------------------------------------------

# The last commit whose host sweep summed every face for one eye after the other (per-view
# kernel, numpy weights); `--baseline` names another
BASELINE = "ac71fb4"


def host_against_baseline(model: Any, eyes: Any, ref: str, repeats: int) -> dict[str, Any]:
    """The host sweep of this checkout (`model.sweep`, backend "kernel") and of commit
    ``ref`` (its `_soft._backend._host.sweep`, loaded by `_baseline`) on the same model
    and eyes, timed alternately in this process (``repeats`` >= 5 calls each, after a
    first call), for H and KL and for all four measures; and the largest relative
    difference of each measure between the two."""
    import jax
    from _baseline import baseline_package

    from vpq_jax._soft._backend._cull import CHUNK
    from vpq_jax._soft._model import SOFT_MEASURES

    pkg = baseline_package(ref)
    old_sweep = __import__(f"{pkg}._soft._backend._host", fromlist=["sweep"]).sweep
    out: dict[str, Any] = {"ref": ref, "repeats": max(repeats, 5), "chunk": CHUNK}
    for label, names in (("H and KL", ("entropy", "kl")), ("all four", tuple(SOFT_MEASURES))):
        calls = {
            "old": lambda names=names: old_sweep(model, eyes, names),
            "new": lambda names=names: model.sweep(eyes, names=names, backend="kernel"),
        }
        got = {k: jax.block_until_ready(f()) for k, f in calls.items()}  # first calls
        times: dict[str, list[float]] = {"old": [], "new": []}
        for _ in range(out["repeats"]):
            for k, f in calls.items():
                times[k].append(timed(lambda f=f: jax.block_until_ready(f()))[1])
        diff = {}
        for name in names:
            a, b = (np.asarray(got[k][name], np.float64) for k in ("old", "new"))
            fin = np.isfinite(a) & np.isfinite(b)
            diff[name] = float(np.max(np.abs(b[fin] - a[fin]) / np.maximum(np.abs(a[fin]), 1e-30)))
            diff[name + " same non-finite"] = bool(np.array_equal(np.isfinite(a), np.isfinite(b)))
        out[label] = {"old": median(times["old"]), "new": median(times["new"]), "diff": diff}
        out[label]["ratio"] = out[label]["old"] / out[label]["new"]
        if label == "all four":
            out["float64"] = float64_errors(model, eyes, got, 64)
    return out


def float64_errors(model: Any, eyes: Any, got: dict[str, dict], count: int) -> dict[str, dict]:
    """Per sweep of ``got`` (label -> measures over ``eyes``), the largest relative error of
    each measure against the JAX backend in float64 on the same model (its arrays cast to
    float64: the reference for the float32 inputs both host sweeps read) at ``count`` of
    the eyes, spread over them."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    pick = np.unique(np.linspace(0, len(eyes) - 1, count).round().astype(int))
    names = tuple(next(iter(got.values())))
    with jax.enable_x64(True):
        floating = lambda x: eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.floating)  # noqa: E731
        m64 = jax.tree.map(lambda x: x.astype(jnp.float64) if floating(x) else x, model)
        e64 = jnp.asarray(np.asarray(eyes, np.float64)[pick])
        ref = {k: np.asarray(v) for k, v in m64.sweep(e64, names=names, backend="jax").items()}
    out = {}
    for label, measures in got.items():
        out[label] = {}
        for name in names:
            a, r = np.asarray(measures[name], np.float64)[pick], ref[name]
            fin = np.isfinite(r)
            out[label][name] = float(np.max(np.abs(a[fin] - r[fin]) / np.abs(r[fin])))
    return out


def baseline_rows(r: dict[str, Any], f: int, views: int) -> list[list[str]]:
    """Rows of section 4 from `host_against_baseline`."""
    rows = []
    for label in ("H and KL", "all four"):
        x = r[label]
        rows += [
            [f"host sweep s, {label}, this checkout", fmt_s(x["new"]), "<= 0.3"],
            ["  ns per face-view pair", f"{x['new'] / (f * views) * 1e9:.2f}", ""],
            [f"host sweep s, {label}, per-view kernel of {r['ref']}", fmt_s(x["old"]), ""],
            ["  ratio per-view / this checkout (same process)", f"{x['ratio']:.2f}x", ""],
        ]
        worst = max((v for k, v in x["diff"].items() if not k.endswith("non-finite")))
        same = all(v for k, v in x["diff"].items() if k.endswith("non-finite"))
        detail = ", ".join(
            f"{k} {v:.1e}" for k, v in x["diff"].items() if not k.endswith("non-finite")
        )
        rows.append(["  max relative difference of the measures", f"{worst:.1e}", ""])
        rows.append([f"    by measure (non-finite alike: {same})", detail, ""])
    for who, label in (("new", "this checkout"), ("old", r["ref"])):
        err = r["float64"][who]
        detail = ", ".join(f"{k} {v:.1e}" for k, v in err.items())
        rows.append([f"max relative error against float64 (64 eyes), {label}", detail, ""])
    return rows


# --- main ------------------------------------------------------------------------------------


def pick_main_mesh(specs: list[MeshSpec]) -> MeshSpec:
    for s in specs:
        if s.name == "lucy.obj":
            return s
    return min(specs, key=lambda s: abs(s.faces - 100_000))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=Path, default=None, help=f"mesh directory ({SHARED_MESHES})")
    ap.add_argument("--quick", action="store_true", help="skip armadillo/igea, lucy at 642 views")
    ap.add_argument("--views", type=int, default=None, help="lucy views (2562; --quick 642)")
    ap.add_argument("--scaling-views", type=int, default=642, help="views of the mesh scaling")
    ap.add_argument("--view-counts", default=None, help="lucy view scaling (162,642,2562)")
    ap.add_argument("--repeats", type=int, default=3, help="warm sweep calls per cell (>= 3)")
    ap.add_argument("--exact-views", type=int, default=5, help="timed exact_view calls (>= 5)")
    ap.add_argument("--exact-resolution", type=int, default=512)
    ap.add_argument("--form", choices=("auto", "exact", "point"), default="auto")
    ap.add_argument("--samples", type=int, default=None, help="SoftModel.build samples")
    ap.add_argument(
        "--batch-size", type=int, default=None, help="model.sweep batch_size (library default)"
    )
    ap.add_argument("--no-subprocess", action="store_true", help="skip the fresh-process sweep")
    ap.add_argument(
        "--baseline",
        default=BASELINE,
        help=f"commit whose host sweep section 4 compares against ({BASELINE}; 'none': skip)",
    )
    ap.add_argument("--_child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("-q", "--silent", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    if args._child:
        return child_main(args._child)
    if args.repeats < 1 or args.exact_views < 1:
        ap.error("--repeats and --exact-views must be >= 1")
    views = args.views or (642 if args.quick else 2562)
    counts = args.view_counts or ("162,642" if args.quick else "162,642,2562")
    view_counts = [int(v) for v in counts.split(",") if v.strip()]

    def log(msg: str) -> None:
        if not args.silent:
            print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    load_start = load_average()
    t = time.perf_counter()
    import jax

    import vpq_jax
    from vpq_jax._soft._model import SoftModel

    t_import = time.perf_counter() - t
    batch = args.batch_size if args.batch_size is not None else sweep_batch_default()
    batch_desc = (
        f"{args.batch_size}" if args.batch_size is not None else f"{batch} (library default)"
    )
    build_opts: dict[str, Any] = {"form": args.form}
    if args.samples is not None:
        build_opts["samples"] = args.samples

    specs = mesh_specs(args.meshes)
    main_spec = pick_main_mesh(specs)
    src = main_spec.source
    where = src if src == "trimesh.creation" else str(Path(src).parent)
    print(
        f"# soft model benchmark (meshes: {where})\n\n"
        f"vpq_jax {vpq_jax.__version__}, jax {jax.__version__}, numpy {np.__version__}, "
        f"devices {[str(d) for d in jax.devices()]}, {os.cpu_count()} CPUs; "
        f"import vpq_jax + jax {t_import:.2f} s.\n"
        f"Medians of {args.repeats} warm calls per cell (first call timed separately); "
        f"sweep batch_size {batch_desc}. Load average at start: {load_start}.\n"
    )

    log("machine peaks")
    peaks = machine_peaks(args.repeats)

    # --- 1. lucy ---------------------------------------------------------------------------
    log(f"{main_spec.name}: load + build")
    mesh, t_load = timed(main_spec.load)
    model, t_build = timed(SoftModel.build, mesh, **build_opts)
    fe, fp = _form_counts(model)
    opts_used = {
        "form": model.form,
        "samples": int(model.sample_dirs.shape[0]),
        "k": model.k,
        "kappa": round(model.kappa, 3),
        "width": model.width,
        "resolution": model.resolution,
        "closed": model.closed,
        "dtype": str(model.center.dtype),
    }
    print(
        f"SoftModel.build options passed: {build_opts}; model: {opts_used}; "
        f"faces exact/point form: {fe}/{fp}.\n"
    )
    f = mesh.num_faces
    eyes = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(views))
    log(f"{main_spec.name}: sweep {views} views")
    sw = time_sweep(model, eyes, args.repeats, args.batch_size)
    log(f"  first {sw['first']:.2f} s, warm {sw['median']:.3f} s")
    hkl = ("entropy", "kl")
    if sweep_has_names():
        hkl_how = "model.sweep(eyes, names=('entropy', 'kl'))"
        t_hkl = time_sweep(model, eyes, args.repeats, args.batch_size, names=hkl)["median"]
    else:
        hkl_how = "jax.lax.map over model.measures keeping those two outputs"
        t_hkl = time_selected(model, eyes, hkl, args.repeats, args.batch_size or 32)
    backend = sweep_backend(model, eyes)
    t_hkl_jax = None
    if backend == "kernel":
        log(f"{main_spec.name}: sweep {views} views, H and KL, backend='jax'")
        t_hkl_jax = time_sweep(model, eyes, args.repeats, args.batch_size, hkl, "jax")["median"]
    log(f"{main_spec.name}: exact_view x {args.exact_views}")
    ex = time_exact(mesh, eyes, args.exact_views, args.exact_resolution)
    soft_view = sw["median"] / views
    maxrss_1 = maxrss_mb()
    child: dict = {}
    if not args.no_subprocess:
        log(f"{main_spec.name}: fresh-process sweep")
        child = fresh_process_sweep(model, eyes, args.repeats, args.batch_size)
    bpv = bytes_per_view(model)
    fpp = flops_per_pair(model)
    cost = xla_cost(model)

    rows = [
        ["load s", fmt_s(t_load), ""],
        ["SoftModel.build s", fmt_s(t_build), "<= 60"],
        [f"first sweep s ({views} views, compile included)", fmt_s(sw["first"]), ""],
        [f"warm sweep s ({views} views, all 4 measures)", fmt_s(sw["median"]), "<= 1.0"],
        [f"warm sweep s ({views} views, H and KL only)", fmt_s(t_hkl), "<= 1.0"],
        ["  sweep backend (library default)", backend, ""],
        ["warm sweep, each call s", " ".join(f"{x:.3f}" for x in sw["warm"]), ""],
        ["ns per face-view pair", f"{sw['median'] / (f * views) * 1e9:.2f}", ""],
        ["CPU s / wall s during the warm sweeps (cores busy)", f"{sw['cores']:.2f}", ""],
        ["soft s/view", fmt_s(soft_view), ""],
        [
            f"exact_view s/view ({args.exact_resolution}^2, median of {len(ex)})",
            fmt_s(median(ex)),
            "",
        ],
        ["speedup per view, exact / soft", f"{median(ex) / soft_view:.0f}x", ">= 100x"],
        [
            "speedup per view, exact / soft (H and KL only)",
            f"{median(ex) / (t_hkl / views):.0f}x",
            "",
        ],
        ["process ru_maxrss MB (after load, build, sweeps, exact)", fmt_mb(maxrss_1), "<= 4096"],
        ["peak RSS MB during the sweeps (this process, VmHWM reset)", fmt_mb(sw["peak"]), ""],
        ["  RSS MB just before the sweeps", fmt_mb(sw["rss_before"]), ""],
    ]
    if t_hkl_jax is not None:
        rows += [
            [f"warm sweep s ({views} views, H and KL, backend='jax')", fmt_s(t_hkl_jax), ""],
            ["  kernel speedup over the JAX sweep (H and KL)", f"{t_hkl_jax / t_hkl:.2f}x", ""],
        ]
    if child:
        rows += [
            [
                "fresh process: ru_maxrss MB (import + model + sweeps)",
                fmt_mb(child["maxrss"]),
                "<= 4096",
            ],
            ["fresh process: peak RSS MB during the sweeps", fmt_mb(child["sweep_peak"]), ""],
            [
                "fresh process: RSS MB after import / with model",
                f"{child['rss_after_import']:.0f} / {child['rss_model']:.0f}",
                "",
            ],
            [
                "fresh process: first / warm sweep s",
                f"{child['first']:.2f} / {child['median']:.3f}",
                "",
            ],
        ]
    print(f"## 1. {main_spec.name} ({f} faces, {views} views)\n")
    print(markdown_table(["quantity", "value", "target"], rows))
    if sw["nonfinite"]:
        print(f"\nWARNING: non-finite sweep outputs: {sw['nonfinite']}")
    print(
        "\nThe sweep returns all four soft measures (entropy, entropy_background, kl, "
        f"heuristic) in one pass; 'H and KL only' is {hkl_how}. exact_view eyes are spread "
        "over the same viewpoints after one warm-up view. The fresh process unpickles the "
        "model and eyes, then sweeps; its sweep peak is VmHWM after a reset."
    )

    # --- 2. scaling ------------------------------------------------------------------------
    srows: list[list[str]] = []
    main_sweeps: list[tuple[str, dict]] = [("section 1", sw)]

    def add_row(name: str, m: Any, nf: int, nv: int, t_b: float, r: dict) -> None:
        b = bytes_per_view(m)["bytes"]
        fe_, fp_ = _form_counts(m)
        srows.append(
            [
                name,
                str(nf),
                f"{fe_ / max(nf, 1):.3f}",
                str(int(m.sample_dirs.shape[0])),
                str(nv),
                fmt_s(t_b),
                fmt_s(r["first"]),
                fmt_s(r["median"]),
                f"{r['median'] / (nf * nv) * 1e9:.2f}",
                f"{r['cores']:.2f}",
                f"{b * nv / r['median'] / 1e9:.1f}",
                f"{flops_per_pair(m) * nf * nv / r['median'] / 1e9:.1f}",
            ]
        )
        log("  " + " | ".join(srows[-1][3:]))

    scaling = [s for s in specs if s.faces >= 500]
    if args.quick:
        scaling = [s for s in scaling if s.faces <= 50_000 or s is main_spec]
    for spec in scaling:
        if spec is main_spec:
            for nv in sorted(set(view_counts) | {args.scaling_views}):
                log(f"{spec.name}: sweep {nv} views")
                e = vpq_jax.viewpoints(mesh, vpq_jax.sphere_points(nv))
                r = time_sweep(model, e, args.repeats, args.batch_size)
                add_row(spec.name, model, f, nv, t_build, r)
                if nv == views:
                    main_sweeps.append(("section 2", r))
            continue
        log(f"{spec.name}: load + build")
        msh = spec.load()
        mdl, tb = timed(SoftModel.build, msh, **build_opts)
        e = vpq_jax.viewpoints(msh, vpq_jax.sphere_points(args.scaling_views))
        log(f"{spec.name}: sweep {args.scaling_views} views")
        add_row(
            spec.name,
            mdl,
            msh.num_faces,
            args.scaling_views,
            tb,
            time_sweep(mdl, e, args.repeats, args.batch_size),
        )
        del msh, mdl
    title = f"{args.scaling_views} views, and {main_spec.name} at {counts} views"
    print(f"\n## 2. Scaling (warm sweep; {title})\n")
    print(
        markdown_table(
            [
                "mesh",
                "faces",
                "exact-form share",
                "samples",
                "views",
                "build s",
                "first s",
                "warm s",
                "ns/pair",
                "cores",
                "GB/s (est)",
                "GFLOP/s (est)",
            ],
            srows,
        )
    )
    print(
        "\nns/pair = warm s / (faces x views); linear cost in faces x views means a constant "
        "ns/pair (small meshes pay the per-view overhead: top_k over the samples, dispatch of "
        "the lax.map batches). exact-form share = fraction of faces on the exact triangle "
        "solid-angle path (the rest use the cheaper point form). samples = the model's sample "
        "views (masks). cores = process CPU "
        "seconds per wall second over the warm calls. GB/s and GFLOP/s use the estimates of "
        "section 3."
    )

    # --- 3. fraction of peak ---------------------------------------------------------------
    log("machine peaks (again)")
    peaks_end = machine_peaks(args.repeats)
    keys = ("sgemm_gflops", "np_copy_gbs", "jax_copy_gbs", "jax_read_gbs")
    best = {k: max(peaks[k], peaks_end[k]) for k in keys}
    copy_bw = max(best["np_copy_gbs"], best["jax_copy_gbs"])
    where_sw, fast = min(main_sweeps, key=lambda x: x[1]["median"])
    t_sw = fast["median"]
    achieved_bw = bpv["bytes"] * views / t_sw / 1e9
    achieved_fl = fpp * f * views / t_sw / 1e9

    def both(k: str) -> str:
        return f"{peaks[k]:.1f} / {peaks_end[k]:.1f} / {best[k]:.1f}"

    mb = peaks["mbytes"]
    prow = [
        [
            f"SGEMM float32 {peaks['n']}^2 (jitted jnp.dot), GFLOP/s: start / end / best",
            both("sgemm_gflops"),
        ],
        [
            "  SGEMM cores busy (start / end)",
            f"{peaks['sgemm_cores']:.2f} / {peaks_end['sgemm_cores']:.2f}",
        ],
        [f"copy np.copyto {mb} MB, GB/s (read + write): start / end / best", both("np_copy_gbs")],
        [f"copy jitted JAX -x {mb} MB, GB/s (read + write): s / e / best", both("jax_copy_gbs")],
        [f"read jitted jnp.sum {mb} MB, GB/s: start / end / best", both("jax_read_gbs")],
        [
            f"{main_spec.name} warm sweep s used ({views} views, fastest of "
            f"{len(main_sweeps)}: {where_sw})",
            f"{t_sw:.3f}",
        ],
        ["  its cores busy", f"{fast['cores']:.2f}"],
        [f"{main_spec.name} model bytes read per view (logical), MB", f"{bpv['bytes'] / 1e6:.2f}"],
        ["  of which mask rows (k rows of uint8), MB", f"{bpv['mask_bytes'] / 1e6:.2f}"],
        ["  bytes per face-view pair", f"{bpv['bytes'] / f:.1f}"],
        [f"sweep bytes/s ({views} views), GB/s", f"{achieved_bw:.1f}"],
        ["  fraction of copy bandwidth", f"{achieved_bw / copy_bw:.3f}"],
        ["FLOPs per face-view pair (hand count)", f"{fpp:.1f}"],
    ]
    if cost:
        prow += [
            [
                "  XLA cost_analysis flops / transcendentals per pair",
                f"{cost['flops']:.1f} / {cost['transcendentals']:.2f}",
            ],
        ]
    prow += [
        [f"sweep GFLOP/s ({views} views, hand count)", f"{achieved_fl:.1f}"],
        ["  fraction of SGEMM", f"{achieved_fl / peaks['sgemm_gflops']:.3f}"],
    ]
    if cost:
        xfl = cost["flops"] * f * views / t_sw / 1e9
        prow += [
            [f"sweep GFLOP/s ({views} views, XLA count)", f"{xfl:.1f}"],
            ["  fraction of SGEMM", f"{xfl / peaks['sgemm_gflops']:.3f}"],
        ]
    rows_mb = (bpv["bytes"] - bpv["mask_bytes"]) / 1e6
    print(f"\n## 3. Fraction of the machine's peak ({main_spec.name}, {views} views)\n")
    print(markdown_table(["quantity", "value"], prow))
    print(
        "\nBytes: every model array that model.measures reads (found from its jaxpr), whole, "
        f"plus k = {model.k} of the {int(model.sample_dirs.shape[0])} uint8 mask rows (one "
        f"gather per sample used); not read, not counted: {', '.join(bpv['unused']) or '-'}. "
        f"This is logical traffic: the per-face rows ({rows_mb:.1f} MB here) are re-read for "
        f"every view (sweep backend: {backend}; the numba kernel reads them once per block of "
        "neighbouring eyes and tile of faces, and on a closed mesh skips the chunks of faces "
        "that turn their backs to an eye (section 4), so it reads fewer bytes than this "
        "count and the fraction of copy bandwidth can exceed 1; the JAX path one pass "
        "per batch of views) and may partly come from the CPU caches, so DRAM traffic can be "
        "lower. Peaks are measured at the start and at the end of the "
        f"run and the best of each is used; the sweep time is the fastest {main_spec.name} median "
        "at this view count (sections 1 and 2), since other jobs on the machine only slow things "
        "down. Copy bandwidth = the better of the two copy measurements (bytes read + "
        "written). FLOPs (hand count, FLOPS_* in this script): "
        f"exact form {FLOPS_EXACT}, point form {FLOPS_POINT} per pair for the solid angle, "
        "plus "
        f"{_common_flops(model)} for the back-facing test, the silhouette clamp, the "
        "mask interpolation and the measures' sums (all four measures), weighted by the form "
        "shares; sqrt, division, log and exp count 1 each (XLA's CPU log/exp, like the "
        "kernel's, are ~10-20 instruction polynomials); compares, selects, integer mask ops "
        "and converts are not counted. SGEMM is the FMA-bound arithmetic "
        "peak; this kernel is elementwise and select-heavy, so only a fraction of it is "
        "reachable."
    )
    if args.baseline != "none" and backend == "kernel":
        log(f"{main_spec.name}: host sweep against {args.baseline}")
        base = host_against_baseline(model, eyes, args.baseline, args.repeats)
        print(f"\n## 4. Host sweep against the per-view kernel ({main_spec.name}, {views} views)\n")
        print(markdown_table(["quantity", "value", "target"], baseline_rows(base, f, views)))
        print(
            f"\nMedians of {base['repeats']} calls each, the two alternating in this process "
            f"after one first call each: `model.sweep(eyes, names=..., backend='kernel')` of "
            f"this checkout, and the host sweep (`_soft._backend._host.sweep`) of commit "
            f"{base['ref']} loaded beside it (bench/_baseline.py: `git archive` of its "
            "vpq_jax/ imported as a package of its own), on the same model and eyes. That "
            "commit's kernel summed every face for one eye after the other; this one takes "
            "blocks of neighbouring eyes over tiles of faces and skips, on closed meshes, the "
            f"chunks of {base['chunk']} faces whose normal cone faces away from the eye "
            "(_soft/_backend/_cull.py; SoftModel.build stores the point-form faces in that "
            "order, which the old kernel, summing every face, does not depend on), and finds "
            "the sample views' nearest directions in numba instead of numpy's argpartition. "
            "Relative differences are |new - old| / |old| over the views; the float64 "
            "reference is the JAX backend on the model's arrays cast to float64, at 64 of the "
            "eyes."
        )
    print(
        f"\nTotal {time.perf_counter() - t_start:.0f} s; process ru_maxrss at the end "
        f"{maxrss_mb():.0f} MB; load average at the end: {load_average()} "
        f"({os.cpu_count()} CPUs: a load above that means other jobs shared the machine)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
