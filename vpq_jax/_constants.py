"""Geometric tolerances and ranges, kept in one place (as trimesh's `constants.tol`)."""

from dataclasses import dataclass


@dataclass(frozen=True)
class _Tolerance:
    # A face whose area is below `degenerate_area * radius**2` is degenerate: it keeps its
    # index but gets area 0, normal 0 and hence zero weight in every measure.
    degenerate_area: float = 1e-14
    # An eye must be farther than `(1 + eye_margin) * radius` from the bounding sphere's
    # centre: on or inside the sphere the fitted field of view is 180 degrees or undefined.
    eye_margin: float = 1e-9
    # Bounding radii a mesh may have (in its own units). Everything is computed in the
    # bounding-sphere frame, so results do not depend on the radius; but `Mesh.face_areas`
    # (~ radius**2, down to `degenerate_area` times that) must be normal float64 numbers.
    min_radius: float = 1e-140
    max_radius: float = 1e140
    # The farthest eye, in bounding radii from the centre. Solid angles fall as
    # (radius / distance)**2 and the exact pass and the soft model hold them in float32
    # (smallest normal number ~1e-38): at 1e12 radii one pixel of a 16384^2 image still
    # subtends ~1e-32 sr. Farther views differ from a parallel projection by < 1e-12.
    max_eye_distance: float = 1e12
    # Item-buffer hits closer than this to an edge of their triangle (in bounding radii,
    # per unit of ray direction length) are re-decided in float64: Embree intersects in
    # float32, whose error there is ~1e-7 to 1e-6 radii (`vpq_jax._exact._raycast`).
    grazing: float = 1e-5
    # The soft model imitates an image of `resolution`^2 pixels fitting the bounding
    # sphere. A view it expects to cover fewer pixels than `faint_view` (mostly a flat mesh
    # within a hair of edge-on) fades smoothly to the empty-view values (`_soft.finish`);
    # below `faint_floor` pixels the fade stops changing, so gradients stay finite.
    faint_view: float = 1.0
    faint_floor: float = 1e-20


tol = _Tolerance()
