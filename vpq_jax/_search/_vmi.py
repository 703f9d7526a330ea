"""Viewpoint mutual information for single eyes: the reference distribution p(z).

VMI(v) = sum_z p(z|v) log(p(z|v) / p(z)) (Feixas et al. 2009; `vpq_jax.vmi`) is the KL of
the view's distribution to p(z) = sum_v a_z(v) / sum_v a_t(v), the distribution of a set of
reference views. To score or optimise one eye, vpq_jax fixes that set: the `VMI_VIEWS`
icosphere directions at the search distance. With p(z) fixed, VMI is the KL measure with
q = p(z) in place of the true area distribution, so the soft model computes it by swapping
its ``log_q`` (`with_reference`) and the exact pass by `kl` against p(z).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._exact._view import exact_views
from .._geometry._mesh import Mesh
from .._geometry._viewpoints import sphere_points
from .._soft._model import SoftModel
from .._state import PerObject

VMI_VIEWS = 162


def reference_eyes(mesh_or_model, distance: float) -> Float[np.ndarray, "n 3"]:
    """The reference views of VMI: `VMI_VIEWS` icosphere directions at ``distance``
    bounding radii."""
    center = np.asarray(mesh_or_model.center, np.float64)
    radius = float(mesh_or_model.radius)
    return center + distance * radius * sphere_points(VMI_VIEWS, "icosphere")


@eqx.filter_jit
def _soft_totals(model: SoftModel, eyes: Array) -> Array:
    """sum_v a_z(v) over ``eyes`` (internal face order), one view at a time."""

    def body(total, e):
        return total + model.internal_solid_angles(e), None

    zero = jnp.zeros(model.log_q.shape, model.log_q.dtype)
    return jax.lax.scan(body, zero, eyes)[0]


def _log(p: np.ndarray) -> np.ndarray:
    return np.log(np.where(p > 0, p, 1.0))


def soft_model(model: SoftModel, distance: float) -> SoftModel:
    """``model`` with q replaced by its own soft p(z): its KL is the soft VMI."""
    eyes = jnp.asarray(reference_eyes(model, distance), model.center.dtype)
    total = np.asarray(_soft_totals(model, eyes), np.float64)
    log_p = _log(total / total.sum())
    return eqx.tree_at(lambda m: m.log_q, model, jnp.asarray(log_p, model.log_q.dtype))


_EXACT: PerObject[Mesh, dict] = PerObject()  # p(z) per (distance, resolution), per mesh


def exact_reference(
    mesh: Mesh, distance: float, resolution: int | str = "auto"
) -> Float[np.ndarray, " faces"]:
    """p(z) of the exact pass over the reference views (mesh face order) at ``resolution``
    (``"auto"``: converged solid angles, `exact_view`), cached per mesh."""
    cache = _EXACT.get(mesh, lambda m: {})
    res = resolution if isinstance(resolution, str) else int(resolution)
    key = (round(float(distance), 9), res)
    if key not in cache:
        eyes = reference_eyes(mesh, distance)
        total = np.zeros(mesh.num_faces)
        for view in exact_views(mesh, eyes, resolution=resolution):
            total += view.solid_angles
        cache[key] = total / total.sum()
    return cache[key]
