"""Shape aliases used across vpq_jax (one place, as in diffrax `_custom_types.py`).

Axis names: ``faces`` (F) index the mesh's faces in `Mesh.faces` order, ``views`` (N)
index viewpoints, ``verts`` (V) vertices, ``rows``/``cols`` image pixels.
"""

from typing import TypeAlias

import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

Vector3: TypeAlias = Float[ArrayLike, "3"]
Eyes: TypeAlias = Float[ArrayLike, "views 3"]
PerFace: TypeAlias = Float[Array, "*views faces"]
PerFaceLike: TypeAlias = Float[ArrayLike, "*views faces"]
Scalar: TypeAlias = Float[Array, "*views"]
HostPerFace: TypeAlias = Float[np.ndarray, " faces"]
ItemBuffer: TypeAlias = Int[np.ndarray, "rows cols"]
FaceMask: TypeAlias = Bool[np.ndarray, " faces"]

__all__ = [
    "Vector3",
    "Eyes",
    "PerFace",
    "PerFaceLike",
    "Scalar",
    "HostPerFace",
    "ItemBuffer",
    "FaceMask",
]
