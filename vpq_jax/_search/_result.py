"""The result of a best-view search (`BestView`, of `best_view` around an object and in a
region) and the rule that picks it among exactly scored candidates (`choose`)."""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from .._exact._sweep import best_index
from .._exact._view import ExactView
from .._geometry._pose import Pose


@dataclasses.dataclass(frozen=True, eq=False)
class BestView:
    """Result of `best_view`. Eyes are world coordinates; values are the measure's own
    (maximise entropy, entropy_background, heuristic; minimise kl, vmi).

    Attributes:
        eye, direction, distance: the winning eye, its unit direction from the bounding
            sphere's centre and its distance in bounding radii.
        value: soft value at ``eye``; exact_value: exact value (converged under
            ``resolution="auto"``, else the item buffer's); exact_error: its error estimate
            (`vpq_jax.view_measures`; for an item buffer, its distance from the converged
            value plus that value's estimate; 0 for the heuristic, exact on its image's
            pixels; NaN for VMI, which has no estimate); exact: every exact measure there,
            with the ``"<measure>_error"`` estimates.
        measure, maximise: the measure and whether larger is better.
        start_eyes, start_values: (S, 3), (S,) the starts and their soft values.
        final_eyes, final_values: (S, 3), (S,) where each start ended, soft values.
        statuses: optimistix status of each start ("successful", "max_steps", ...).
        iterations: (S,) solver steps per start.
        trace: (S, max_steps + 1, 3) eyes after each step (rows past a start's last step
            repeat its end point).
        candidate_eyes, candidate_values, candidate_errors, candidate_soft_values: the
            exactly re-scored eyes, their exact values, error estimates and soft values
            (what `choose` decided by); the last one is the best coarse sample.
        coarse_eyes, coarse_values: the coarse soft sweep (for sphere plots).
        view: the exact view of ``eye``.
        pose: the winning `Pose` of a search in a region (`_region`; None otherwise):
            its eye, viewing direction and fov (``direction`` above is the eye's
            direction from the centre, as for every result).
        seconds: wall time of the call; timings: per stage (build, starts, optimise,
            rescore), seconds.
    """

    eye: Float[np.ndarray, "3"]
    direction: Float[np.ndarray, "3"]
    distance: float
    value: float
    exact_value: float
    exact_error: float
    exact: dict[str, float]
    measure: str
    maximise: bool
    start_eyes: Float[np.ndarray, "starts 3"]
    start_values: Float[np.ndarray, " starts"]
    final_eyes: Float[np.ndarray, "starts 3"]
    final_values: Float[np.ndarray, " starts"]
    statuses: list[str]
    iterations: Int[np.ndarray, " starts"]
    trace: Float[np.ndarray, "starts steps 3"]
    candidate_eyes: Float[np.ndarray, "candidates 3"]
    candidate_values: Float[np.ndarray, " candidates"]
    candidate_errors: Float[np.ndarray, " candidates"]
    candidate_soft_values: Float[np.ndarray, " candidates"]
    coarse_eyes: Float[np.ndarray, "coarse 3"]
    coarse_values: Float[np.ndarray, " coarse"]
    view: ExactView
    seconds: float
    timings: dict[str, float]
    pose: Pose | None = None

    def to_dict(self) -> dict:
        """JSON-ready record (no per-step trace)."""
        pose = {} if self.pose is None else {"pose": self.pose.to_dict()}
        return {
            **pose,
            "measure": self.measure,
            "maximise": self.maximise,
            "eye": self.eye.tolist(),
            "direction": self.direction.tolist(),
            "distance": self.distance,
            "soft_value": self.value,
            "exact_value": self.exact_value,
            "exact_error": self.exact_error,
            "exact": self.exact,
            "starts": [
                {
                    "start": s.tolist(),
                    "start_value": float(sv),
                    "end": e.tolist(),
                    "end_value": float(ev),
                    "status": st,
                    "iterations": int(it),
                }
                for s, sv, e, ev, st, it in zip(
                    self.start_eyes,
                    self.start_values,
                    self.final_eyes,
                    self.final_values,
                    self.statuses,
                    self.iterations,
                    strict=True,
                )
            ],
            "seconds": self.seconds,
            "timings": self.timings,
        }

    def summary(self) -> dict:
        """`to_dict` (its name before release 0.2)."""
        return self.to_dict()


def choose(
    values: Float[np.ndarray, " n"],
    errors: Float[np.ndarray, " n"],
    soft_values: Float[np.ndarray, " n"],
    maximise: bool,
    empty: np.ndarray | None = None,
) -> int:
    """The candidate `best_view` returns, from the exact ``values`` of the candidates, their
    error estimates and their soft values: the best exact value (`_sweep.best_index`; a
    view that sees nothing, ``empty``, only if all are), unless other candidates are tied
    with it within the error bars, |a - b| <= err_a + err_b; then the one among those with
    the best soft value (the first among equals). An error that is not known (NaN) counts
    as 0: that candidate ties only with an equal value."""
    v = np.asarray(values, np.float64).reshape(-1)
    err = np.nan_to_num(np.abs(np.asarray(errors, np.float64).reshape(-1)), nan=0.0)
    e = np.zeros(len(v), bool) if empty is None else np.asarray(empty, bool).reshape(-1)
    best = best_index(v, maximise, e)
    if e[best] or not np.isfinite(v[best]):
        return best
    with np.errstate(invalid="ignore"):
        tied = ~e & np.isfinite(v) & (np.abs(v - v[best]) <= err + err[best])
    idx = np.flatnonzero(tied)  # holds best
    return int(idx[best_index(np.asarray(soft_values, np.float64)[idx], maximise)])
