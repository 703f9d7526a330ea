"""Geometric tolerances, kept in one place (as trimesh's `constants.tol`)."""

from dataclasses import dataclass


@dataclass(frozen=True)
class _Tolerance:
    # A face whose area is below `degenerate_area * radius**2` is degenerate: it keeps its
    # index but gets area 0, normal 0 and hence zero weight in every measure.
    degenerate_area: float = 1e-14
    # An eye must be farther than `(1 + eye_margin) * radius` from the bounding sphere's
    # centre: on or inside the sphere the fitted field of view is 180 degrees or undefined.
    eye_margin: float = 1e-9
    # A view's total solid angle below this (steradians) counts as "sees nothing".
    empty_view: float = 1e-12


tol = _Tolerance()
