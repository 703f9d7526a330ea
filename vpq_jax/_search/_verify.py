"""Soft against exact: how well the differentiable model reproduces the exact pass.

`verify` sweeps N viewpoints with both the soft model (`SoftModel.sweep`) and the exact pass
(`exact_sweep`, converged by default: README "The exact pass") and compares every measure
across the views: the per-view relative error, Spearman's rank correlation (does the soft
model order the views as the exact pass does?) and the regret of trusting it (how much
worse, exactly, the soft model's best sample view is than the exact best, in % of the
measure's range over the sphere). The exact values carry their own error estimates
(``"<measure>_error"``), so a soft error can be told from the reference's.

`verify`'s stages: `check_model`, `soft_sweep` (build and sweep, timed), the exact sweep,
`compare` (`agreement` per measure) and `per_view` (the timings).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from jaxtyping import Float

from .._compat import renamed
from .._exact._view import AUTO, parse_resolution
from .._geometry._mesh import Mesh, load_mesh
from .._json import finite_or_none
from .._measures._registry import MAXIMISE, VERIFY_MEASURES  # the measures compared, in order
from .._progress import reporter
from ._verify_poses import pose_sweeps


def _exact_resolution(resolution: int | str | None) -> tuple[int | str, int]:
    """The report's ``resolution`` ("auto" or a number of pixels) and the side of the
    item buffer behind it (the heuristic's image), from `verify`'s argument (None: "auto")."""
    if resolution is None or isinstance(resolution, str):
        side, _ = parse_resolution(AUTO if resolution is None else resolution)
        return AUTO, side
    if (
        isinstance(resolution, bool)
        or not isinstance(resolution, (int, np.integer))
        or resolution < 1
    ):
        raise ValueError(f"resolution must be 'auto' or a positive integer, got {resolution!r}")
    return int(resolution), int(resolution)


def agreement(
    soft: Float[np.ndarray, " views"],
    exact: Float[np.ndarray, " views"],
    *,
    maximise: bool,
    exact_error: Float[np.ndarray, " views"] | None = None,
) -> dict[str, float]:
    """How well ``soft`` values of one measure track ``exact`` ones over the same views.

    Returns a dict of:
        rho: Spearman's rank correlation across views (NaN if either side is constant).
        median_rel, p95_rel: median and 95th percentile over views of |soft - exact| / |exact|
            (0 where both are 0, inf where only the exact value is 0).
        regret_pct: exact value at the soft model's best view against the exact best, in %
            of the exact range (max - min) over the views; 0 if the range is 0.
        soft_best, exact_best: indices of the best view by each (first on ties).
        exact_rel_error: with ``exact_error`` (the exact values' error estimates), their
            median over views relative to |exact|: how far the reference itself may be off,
            next to ``median_rel``.
    Views where either value is not finite are left out.
    """
    from scipy.stats import spearmanr

    s = np.asarray(soft, dtype=np.float64)
    e = np.asarray(exact, dtype=np.float64)
    if s.ndim != 1 or s.shape != e.shape:
        raise ValueError(
            f"soft and exact must be (views,) arrays of one shape, got {s.shape} and {e.shape}"
        )
    idx = np.flatnonzero(np.isfinite(s) & np.isfinite(e))
    nan = float("nan")
    extra = {}
    if exact_error is not None:
        u = np.asarray(exact_error, dtype=np.float64)
        if u.shape != e.shape:
            raise ValueError(f"exact_error must have the shape of exact {e.shape}, got {u.shape}")
        u, den = u[idx], np.abs(e[idx])
        rel = np.where(den > 0, u / np.where(den > 0, den, 1.0), np.where(u == 0, 0.0, np.inf))
        extra["exact_rel_error"] = float(np.median(rel)) if len(idx) else nan
    if len(idx) == 0:
        keys = ("rho", "median_rel", "p95_rel", "regret_pct", "soft_best", "exact_best")
        return {**dict.fromkeys(keys, nan), **extra}
    s, e = s[idx], e[idx]
    constant = len(s) < 2 or np.ptp(s) == 0 or np.ptp(e) == 0
    rho = nan if constant else float(spearmanr(s, e).statistic)
    err, den = np.abs(s - e), np.abs(e)
    rel = np.where(den > 0, err / np.where(den > 0, den, 1.0), np.where(err == 0, 0.0, np.inf))
    with np.errstate(invalid="ignore"):  # inf - inf when interpolating between infs
        p95 = float(np.percentile(rel, 95))
    p95 = np.inf if np.isnan(p95) else p95
    pick = np.argmax if maximise else np.argmin
    i_soft, i_exact = int(pick(s)), int(pick(e))
    span = float(e.max() - e.min())
    regret = abs(float(e[i_exact] - e[i_soft]))
    return {
        "rho": rho,
        "median_rel": float(np.median(rel)),
        "p95_rel": p95,
        "regret_pct": 100.0 * regret / span if span > 0 else 0.0,
        "soft_best": int(idx[i_soft]),
        "exact_best": int(idx[i_exact]),
        **extra,
    }


@dataclasses.dataclass(frozen=True, eq=False)
class VerifyReport:
    """Soft model against the exact pass over one viewpoint sphere (see `verify`).

    Attributes:
        mesh: the mesh's name; faces: its face count.
        views, kind, distance_factor: the viewpoint sphere (eyes at
            ``center + distance_factor * radius * direction``).
        resolution: the exact pass's: "auto" (converged solid angles) or the side of the
            item buffer that gave every value.
        image_resolution: the side of the item buffer behind the heuristic (512 under
            "auto"); samples: the soft model's sample views.
        directions: (views, 3) unit view directions.
        soft, exact: measure name -> (views,) values; exact also has "visible_faces" and,
            unless verified with ``errors=False``, "<measure>_error" for the measures of
            `vpq_jax._exact._sweep.ERROR_MEASURES` (`exact_sweep`).
        stats: measure name -> `agreement` dict (rho, median_rel, p95_rel, regret_pct, ...,
            and exact_rel_error where the exact values have error estimates).
        timings: seconds: "build_s" (soft model), "soft_first_call_s" (sweep including jit
            compilation), "soft_sweep_s" (compiled sweep), "exact_sweep_s"; per view in
            milliseconds: "soft_ms_per_view", "exact_ms_per_view"; and "speedup_per_view"
            (exact / compiled soft time per view).
        eyes: (views, 3) the eyes of free-space poses (``kind`` "poses": `_verify_poses`,
            ``directions`` then their viewing directions, ``samples`` the model's probes);
            None for a viewpoint sphere.
    """

    mesh: str
    faces: int
    views: int
    kind: str
    distance_factor: float
    resolution: int | str
    image_resolution: int
    samples: int
    directions: Float[np.ndarray, "views 3"]
    soft: dict[str, np.ndarray]
    exact: dict[str, np.ndarray]
    stats: dict[str, dict[str, float]]
    timings: dict[str, float]
    eyes: Float[np.ndarray, "views 3"] | None = None

    @property
    def exact_label(self) -> str:
        """What the exact values are: "converged (heuristic: 512² image)" or "128² item
        buffer"."""
        if self.resolution == AUTO:
            return f"converged (heuristic: {self.image_resolution}² image)"
        return f"{self.resolution}² item buffer"

    def table(self) -> str:
        """The stats as a markdown table, one row per measure; the last column is the exact
        values' own error estimate (median, relative), "—" where there is none."""
        rows = [
            "| measure | Spearman ρ | median rel. error | p95 rel. error | regret (% of range) "
            "| exact's own error (median rel.) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for name, st in self.stats.items():
            own = st.get("exact_rel_error", float("nan"))
            rows.append(
                f"| {name} | {st['rho']:.4f} | {st['median_rel']:.2e} | {st['p95_rel']:.2e} "
                f"| {st['regret_pct']:.2f} | {f'{own:.1e}' if np.isfinite(own) else '—'} |"
            )
        return "\n".join(rows)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (lists and numbers; NaN and inf as None); `from_dict` inverts it."""
        return {
            "mesh": self.mesh,
            "faces": self.faces,
            "views": self.views,
            "kind": self.kind,
            "distance_factor": self.distance_factor,
            "resolution": self.resolution,
            "image_resolution": self.image_resolution,
            "samples": self.samples,
            "stats": finite_or_none(self.stats),
            "timings": finite_or_none(self.timings),
            "directions": finite_or_none(self.directions.tolist()),
            "soft": {k: finite_or_none(v.tolist()) for k, v in self.soft.items()},
            "exact": {k: finite_or_none(v.tolist()) for k, v in self.exact.items()},
            **({} if self.eyes is None else {"eyes": self.eyes.tolist()}),
        }

    def to_json(self) -> dict[str, Any]:
        """`to_dict` (its name before release 0.2)."""
        return self.to_dict()

    @classmethod
    def from_dict(cls, record: dict[str, Any]) -> VerifyReport:
        """The report that `to_dict` wrote (None read back as NaN)."""

        def arr(x: Any) -> np.ndarray:
            a = np.asarray(x)
            return np.array(x, dtype=np.float64) if a.dtype == object else a

        def num(x: Any) -> float:
            return float("nan") if x is None else x

        resolution, side = _exact_resolution(record["resolution"])
        return cls(
            mesh=record["mesh"],
            faces=int(record["faces"]),
            views=int(record["views"]),
            kind=record["kind"],
            distance_factor=float(record["distance_factor"]),
            resolution=resolution,
            image_resolution=int(record.get("image_resolution", side)),
            samples=int(record["samples"]),
            directions=arr(record["directions"]),
            soft={k: arr(v) for k, v in record["soft"].items()},
            exact={k: arr(v) for k, v in record["exact"].items()},
            stats={k: {s: num(x) for s, x in st.items()} for k, st in record["stats"].items()},
            timings={k: num(v) for k, v in record["timings"].items()},
            eyes=None if record.get("eyes") is None else arr(record["eyes"]),
        )

    @classmethod
    def from_json(cls, record: dict[str, Any]) -> VerifyReport:
        """`from_dict` (its name before release 0.2)."""
        return cls.from_dict(record)

    def plot(self, path: str | os.PathLike[str], measure: str = "kl") -> None:
        """Save the exact, soft and error spheres of ``measure`` (`plot_verify`)."""
        from .._plot._sphere import plot_verify

        if self.eyes is not None:
            raise ValueError("the verify spheres are of object-centred views, not poses")
        plot_verify(self, path, measure=measure)


def check_model(mesh: Mesh, model: Any, model_options: dict[str, Any]) -> None:
    """`verify` takes a prebuilt model of ``mesh`` or options to build one, not both."""
    if model is not None and model_options:
        raise TypeError(f"model options {sorted(model_options)} given with a prebuilt model")
    if model is not None and model.num_faces != mesh.num_faces:
        raise ValueError(f"model has {model.num_faces} faces but the mesh has {mesh.num_faces}")


def soft_sweep(
    mesh: Mesh, model: Any, eyes: Float[np.ndarray, "views 3"], options: dict[str, Any]
) -> tuple[Any, dict[str, np.ndarray], dict[str, float]]:
    """The soft model (``model``, or one built with ``options`` and timed), its
    `VERIFY_MEASURES` at ``eyes`` and the seconds: "build_s", "soft_first_call_s" (the
    sweep including jit compilation) and "soft_sweep_s" (the same sweep again)."""
    import jax
    import jax.numpy as jnp

    from .._soft._model import SoftModel

    if model is None:
        t0 = time.perf_counter()
        model = SoftModel.build(mesh, **options)
        build_s = time.perf_counter() - t0
    else:
        build_s = float(model.build_seconds)
    soft_eyes = jnp.asarray(eyes, model.center.dtype)
    t0 = time.perf_counter()
    jax.block_until_ready(model.sweep(soft_eyes))
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    soft = jax.block_until_ready(model.sweep(soft_eyes))
    soft_s = time.perf_counter() - t0
    values = {k: np.asarray(soft[k], dtype=np.float64) for k in VERIFY_MEASURES}
    seconds = {"build_s": float(build_s), "soft_first_call_s": first_s, "soft_sweep_s": soft_s}
    return model, values, seconds


def compare(
    soft: dict[str, np.ndarray], exact: dict[str, np.ndarray]
) -> dict[str, dict[str, float]]:
    """`agreement` of every measure of `VERIFY_MEASURES`, in report order."""
    return {
        k: agreement(soft[k], exact[k], maximise=MAXIMISE[k], exact_error=exact.get(f"{k}_error"))
        for k in VERIFY_MEASURES
    }


def per_view(seconds: dict[str, float], n: int) -> dict[str, float]:
    """The report's timings: ``seconds`` (`soft_sweep`'s and "exact_sweep_s") and the
    compiled soft and the exact sweep's milliseconds per view, and their ratio."""
    soft_s, exact_s = seconds["soft_sweep_s"], seconds["exact_sweep_s"]
    return {
        **seconds,
        "soft_ms_per_view": 1e3 * soft_s / n,
        "exact_ms_per_view": 1e3 * exact_s / n,
        "speedup_per_view": exact_s / soft_s if soft_s > 0 else float("inf"),
    }


@renamed(distance_factor="distance")
def verify(
    mesh: Mesh | Any,
    *,
    model: Any = None,
    views: int = 642,
    kind: str = "fibonacci",
    resolution: int | str | None = AUTO,
    distance: float = 3.0,
    errors: bool = True,
    progress: bool | Callable | None = None,
    poses=None,
    region=None,
    **model_options: Any,
) -> VerifyReport:
    """Compare the soft model with the exact pass over ``views`` viewpoints; or, with
    ``poses`` or ``region``, the free-space model over poses (`_verify_poses`).

    Args:
        mesh: a `Mesh` (or anything `load_mesh` takes).
        model: a prebuilt `SoftModel` of ``mesh``; by default one is built (and timed) with
            ``model_options``, whose distance and ``resolution`` default to this call's,
            so that its masks and heuristic match the views compared.
        views, kind: the viewpoint sphere (`sphere_points`); eyes at ``distance`` bounding
            radii from the centre (``distance_factor``, its name before release 0.2, is
            accepted too).
        resolution: the exact pass's: ``"auto"`` (the default; None is the same) for
            converged values, the heuristic from a 512² image; an integer for that item
            buffer alone (`exact_sweep`).
        errors: give the exact values their error estimates (``exact["<measure>_error"]``;
            for an integer resolution this computes the converged values too).
        progress: `vpq_jax._progress.reporter`'s: ``progress("exact", done, total)`` as the
            exact sweep's views finish, first with ``done = 0`` as it starts (after the soft
            model is built and swept), or True for a bar on stderr; a callable of two
            arguments gets ``(done, total)``, as in earlier releases.
        **model_options: passed to `SoftModel.build` (e.g. ``samples``, ``points``).
    """
    from .._exact._sweep import exact_sweep
    from .._geometry._viewpoints import sphere_points, viewpoints

    if not isinstance(mesh, Mesh):
        mesh = load_mesh(mesh)
    if poses is not None or region is not None:
        return pose_report(mesh, poses, region, views, model, resolution, errors, model_options)
    check_model(mesh, model, model_options)
    resolution, side = _exact_resolution(resolution)
    report = reporter(progress)
    dirs = sphere_points(views, kind)
    eyes = viewpoints(mesh, dirs, distance)
    own = {("distance" if k == "distance_factor" else k): v for k, v in model_options.items()}
    options = {"distance": distance, "resolution": side, **own}  # model_options win
    model, soft, seconds = soft_sweep(mesh, model, eyes, options)
    n = len(eyes)
    report("exact", 0, n)
    t0 = time.perf_counter()
    exact = exact_sweep(
        mesh,
        eyes,
        resolution=resolution,
        errors=errors,
        progress=lambda done, total: report("exact", done, total),
    )
    seconds["exact_sweep_s"] = time.perf_counter() - t0
    return VerifyReport(
        mesh=mesh.name,
        faces=mesh.num_faces,
        views=n,
        kind=kind,
        distance_factor=float(distance),
        resolution=resolution,
        image_resolution=side,
        samples=int(model.sample_dirs.shape[0]),
        directions=np.asarray(dirs, dtype=np.float64),
        soft=soft,
        exact=exact,
        stats=compare(soft, exact),
        timings=per_view(seconds, n),
    )


def pose_report(
    mesh: Mesh, poses, region, views: int, model, resolution, errors: bool, options: dict
) -> VerifyReport:
    """`verify` of free-space poses (`_verify_poses.pose_sweeps`), compared as the object
    model's views are, over the measures a pose has; ``options``: ``clearance`` and
    ``seed``."""
    unknown = set(options) - {"clearance", "seed"}
    if unknown:
        raise TypeError(f"verify of poses takes clearance and seed, not {sorted(unknown)}")
    ps, model, soft, exact, seconds = pose_sweeps(
        mesh, poses, region=region, views=views, model=model,
        resolution=AUTO if resolution is None else resolution, errors=errors, **options,
    )  # fmt: skip
    stats = {
        k: agreement(soft[k], exact[k], maximise=MAXIMISE[k], exact_error=exact.get(f"{k}_error"))
        for k in soft
    }
    return VerifyReport(
        mesh=mesh.name, faces=mesh.num_faces, views=len(ps), kind="poses",
        distance_factor=float("nan"), resolution=AUTO if resolution is None else resolution,
        image_resolution=512, samples=int(model.probes.shape[0]),
        directions=np.stack([p.direction for p in ps]), soft=soft, exact=exact, stats=stats,
        timings=per_view(seconds, len(ps)), eyes=np.stack([p.eye for p in ps]),
    )  # fmt: skip
