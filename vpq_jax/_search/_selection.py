"""The result of an n-view selection (`Selection`, with the joint optimisation's
`JointResult`) and the error estimate of an exact mixture KL (`mixture_error`), shared
by the selection around an object (`_select`) and in a region (`_region_select`)."""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from .._exact._sweep import ERROR_MEASURES, measure_errors
from .._exact._view import ExactView
from .._geometry._mesh import Mesh
from .._geometry._pose import Pose
from .._measures._formulas import mixture_kl

# Default bound on the number of views (n, or max_views in threshold mode): each view is
# refined by gradient, rendered exactly and pictured, so 10000 views run for hours.
MAX_N = 64


@dataclasses.dataclass(frozen=True)
class JointResult:
    """The joint optimisation of `select_views` (``joint=True``): the soft and exact mixture
    KL of the views before and after it, the exact values' error estimates, whether it was
    kept (only if it did not raise the exact mixture KL), and the solver's steps and status.
    ``result["kept"]`` reads a field as the dict of earlier releases did."""

    soft_before: float
    soft_after: float
    exact_before: float
    exact_before_error: float
    exact_after: float
    exact_after_error: float
    kept: bool
    steps: int
    status: str

    def to_dict(self) -> dict:
        """JSON-ready record: the fields, in this order."""
        return dataclasses.asdict(self)

    def __getitem__(self, key: str):
        """``result[key]``: the field ``key`` (the dict of earlier releases)."""
        if key not in self.to_dict():
            raise KeyError(key)
        return getattr(self, key)


@dataclasses.dataclass(frozen=True, eq=False)
class Selection:
    """Result of `select_views`.

    Attributes:
        eyes, directions: (n, 3) chosen eyes (world) and unit directions, in order.
        kl_curve: (n,) soft mixture KL after each added view (the paper's Fig. 8).
        exact_kl_curve: (n,) the same from the exact pass at the greedy eyes (converged
            under ``resolution="auto"``); exact_kl_curve_errors: (n,) their error estimates
            (`mixture_error`; NaN without ``errors``).
        greedy_eyes: (n, 3) the greedy (and refined) views, before joint optimisation;
            ``eyes`` is the same unless the joint optimisation was kept.
        exact_kl, exact_kl_error: exact mixture KL of ``eyes`` and its error estimate.
        exact_values, exact_errors: (n,) exact KL of each of ``eyes`` alone and its error
            estimate (`vpq_jax.view_measures`).
        increases: indices of the steps at which the mixture KL went up (soft).
        stop: why selection stopped: "n", "threshold" or "max_views".
        joint: None, or the joint optimisation's `JointResult`: soft and exact mixture KL
            before and after (with the exact values' error estimates) and whether it was
            kept (only if it did not raise the exact mixture KL).
        seconds, timings: wall time in total and per stage.
        poses: the chosen `Pose` of a selection in a region (`_region_select`; None
            otherwise); ``directions`` are then the eyes' directions from the centre.
    """

    eyes: Float[np.ndarray, "n 3"]
    directions: Float[np.ndarray, "n 3"]
    kl_curve: Float[np.ndarray, " n"]
    exact_kl_curve: Float[np.ndarray, " n"]
    exact_kl_curve_errors: Float[np.ndarray, " n"]
    greedy_eyes: Float[np.ndarray, "n 3"]
    exact_kl: float
    exact_kl_error: float
    exact_values: Float[np.ndarray, " n"]
    exact_errors: Float[np.ndarray, " n"]
    increases: list[int]
    stop: str
    joint: JointResult | None
    seconds: float
    timings: dict[str, float]
    poses: list[Pose] | None = None

    def to_dict(self) -> dict:
        """JSON-ready record (lists and numbers)."""
        poses = {} if self.poses is None else {"poses": [p.to_dict() for p in self.poses]}
        return {
            **poses,
            "eyes": self.eyes.tolist(),
            "directions": self.directions.tolist(),
            "kl_curve": self.kl_curve.tolist(),
            "exact_kl_curve": self.exact_kl_curve.tolist(),
            "exact_kl_curve_errors": self.exact_kl_curve_errors.tolist(),
            "greedy_eyes": self.greedy_eyes.tolist(),
            "exact_kl": self.exact_kl,
            "exact_kl_error": self.exact_kl_error,
            "exact_values": self.exact_values.tolist(),
            "exact_errors": self.exact_errors.tolist(),
            "increases": self.increases,
            "stop": self.stop,
            "joint": None if self.joint is None else self.joint.to_dict(),
            "seconds": self.seconds,
            "timings": self.timings,
        }

    def summary(self) -> dict:
        """`to_dict` (its name before release 0.2)."""
        return self.to_dict()


def _per_view(sa: Float[np.ndarray, "views faces"]) -> Float[np.ndarray, " faces"]:
    """Sum of the views' distributions over faces (a view that sees nothing adds nothing,
    as in `mixture_kl`): the mixture, up to a scale that no measure of `_sweep` sees."""
    total = sa.sum(axis=1, keepdims=True)
    return (sa / np.where(total > 0, total, 1.0)).sum(axis=0)


def mixture_error(mesh: Mesh, views: list[ExactView], value: float) -> float:
    """Error estimate of the exact mixture KL ``value`` of ``views``. The converged
    mixture is one view to `measure_errors`: its solid angles the sum of the converged
    views' distributions, its change from the next coarser level (``step``) the sum's
    change when each view's solid angles drop theirs (each view renormalised, as the
    mixture weighs views by their distributions). For item buffers, plus the distance of
    ``value`` from the converged mixture KL (computing the converged views)."""
    conv = [v.converged_view() for v in views]
    fine = np.stack([c.solid_angles for c in conv])
    if not np.any(fine > 0):
        return 0.0
    coarse = np.stack([np.maximum(c.solid_angles - c.step, 0.0) for c in conv])
    mix, mix_coarse = _per_view(fine), _per_view(coarse)
    as_view = dataclasses.replace(conv[0], solid_angles=mix, step=mix - mix_coarse)
    # a converged view's estimate needs no values (`measure_errors`)
    error = measure_errors(mesh, as_view, dict.fromkeys(ERROR_MEASURES, np.nan))["kl_error"]
    if any(c is not v for c, v in zip(conv, views, strict=True)):
        error += abs(value - float(mixture_kl(fine, mesh.area_fractions)))
    return float(error)
