"""The measure registry: each viewpoint-quality measure's name, goal and needs, in one place.

Every other module (the CLI's choices, sweeps, searches, paths, batch columns, plots)
reads its measure names from here; `tests/test_architecture.py` fails on a tuple or set of
measure names written anywhere else. This module imports nothing heavy (no jax, no numpy),
so that a batch driver or ``vpq --help`` can read it for free.

A measure needs one of three things of a view:
- ``"solid_angles"``: the visible solid angle of each face (entropy, entropy with
  background, KL). The exact pass gives them converged with an error estimate; the soft
  model gives them as a differentiable function of the eye, all three from the same sums
  over faces (one compiled search program serves them, `_search._best_view`).
- ``"pixels"``: an image (the Plemenos heuristic counts pixels and faces hit), so an
  exact value has no error estimate beyond its resolution; the soft model has a smooth
  stand-in with its own program.
- ``"reference"``: a reference distribution over many views (viewpoint mutual
  information, VMI); searchable through the soft model, not in per-view sweeps.

Orders are part of the outputs (dict and column orders of JSON, tables and results
files), so the orders below are the ones those outputs have always had.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Needs = Literal["solid_angles", "pixels", "reference"]


@dataclass(frozen=True)
class Measure:
    """One viewpoint-quality measure.

    Attributes:
        name: the key in every dict, column and CLI choice.
        maximise: the goal of the literature (Sbert et al. 2005): True for entropy and
            the heuristic, False for KL and VMI.
        needs: what of a view it is computed from (module docstring).
        soft: the soft model has it as a differentiable function of the eye.
        searchable: `best_view` (and ``vpq best-view --measure``) searches it.
        path: the camera-path objective can use it as its quality term.
    """

    name: str
    maximise: bool
    needs: Needs
    soft: bool
    searchable: bool
    path: bool

    @property
    def error(self) -> bool:
        """Exact values carry an error estimate ("<name>_error"): the solid-angle measures."""
        return self.needs == "solid_angles"

    @property
    def per_view(self) -> bool:
        """Computed from one view alone (exact views and sweeps have it)."""
        return self.needs != "reference"


# In the order of `best_view`'s and the CLI's choices.
REGISTRY: dict[str, Measure] = {
    m.name: m
    for m in (
        Measure("kl", maximise=False, needs="solid_angles", soft=True, searchable=True, path=True),
        Measure(
            "entropy", maximise=True, needs="solid_angles", soft=True, searchable=True, path=True
        ),
        Measure(
            "entropy_background",
            maximise=True,
            needs="solid_angles",
            soft=True,
            searchable=True,
            path=False,
        ),
        Measure("heuristic", maximise=True, needs="pixels", soft=True, searchable=True, path=False),
        Measure("vmi", maximise=False, needs="reference", soft=False, searchable=True, path=False),
    )
}

# The order of an exact view's and a soft model's measure dicts (and of `vpq measure`).
VIEW_ORDER = ("entropy", "entropy_background", "kl", "heuristic")
# The order of `verify`'s report.
VERIFY_ORDER = ("entropy", "kl", "entropy_background", "heuristic")


def _select(order, **want: bool) -> tuple[str, ...]:
    return tuple(n for n in order if all(getattr(REGISTRY[n], k) == v for k, v in want.items()))


MEASURES: tuple[str, ...] = tuple(REGISTRY)
SEARCH_MEASURES: tuple[str, ...] = _select(MEASURES, searchable=True)
PATH_MEASURES: tuple[str, ...] = _select(MEASURES, path=True)
# measures of one view, in the CLI's choice order (``vpq sphere --measure``)
VIEW_MEASURES: tuple[str, ...] = _select(MEASURES, per_view=True)
EXACT_MEASURES: tuple[str, ...] = _select(VIEW_ORDER, per_view=True)
SOFT_MEASURES: tuple[str, ...] = _select(VIEW_ORDER, soft=True)
ERROR_MEASURES: tuple[str, ...] = _select(VIEW_ORDER, error=True)
VERIFY_MEASURES: tuple[str, ...] = _select(VERIFY_ORDER, soft=True, per_view=True)
# The soft measures that share one set of sums over faces, and those with a program each.
SOLID_ANGLE_MEASURES: tuple[str, ...] = _select(VIEW_ORDER, needs="solid_angles")
PIXEL_MEASURES: tuple[str, ...] = _select(VIEW_ORDER, needs="pixels")
MAXIMISE: dict[str, bool] = {
    n: REGISTRY[n].maximise for n in ("entropy", "entropy_background", "kl", "heuristic", "vmi")
}


def measure(name: str, among: tuple[str, ...] = MEASURES) -> Measure:
    """The registry entry of ``name``; `ValueError` naming the valid choices otherwise."""
    if name not in among:
        valid = ", ".join(repr(n) for n in among)
        raise ValueError(f"measure must be one of {valid}, got {name!r}")
    return REGISTRY[name]


def goal_sign(name: str) -> float:
    """+1 for a measure to minimise, -1 for one to maximise: minimise sign * value."""
    return -1.0 if REGISTRY[name].maximise else 1.0
