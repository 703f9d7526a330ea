"""vpq_jax: differentiable viewpoint quality for 3D meshes, on JAX."""

import importlib.metadata

from ._camera import Camera as Camera, make_camera as make_camera
from ._errors import (
    CameraError as CameraError,
    DegenerateFacesWarning as DegenerateFacesWarning,
    EmptyViewError as EmptyViewError,
    MeshError as MeshError,
    VPQError as VPQError,
)
from ._exact import (
    ExactRenderer as ExactRenderer,
    ExactView as ExactView,
    exact_view as exact_view,
    exact_views as exact_views,
)
from ._measures import (
    entropy as entropy,
    heuristic as heuristic,
    kl as kl,
    mixture_kl as mixture_kl,
    vmi as vmi,
)
from ._mesh import Mesh as Mesh, load_mesh as load_mesh
from ._sweep import MAXIMISE as MAXIMISE, exact_sweep as exact_sweep, view_measures as view_measures
from ._viewpoints import (
    DEFAULT_DISTANCE_FACTOR as DEFAULT_DISTANCE_FACTOR,
    sphere_points as sphere_points,
    viewpoints as viewpoints,
)

try:
    __version__ = importlib.metadata.version("vpq_jax")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
