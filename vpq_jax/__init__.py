"""vpq_jax: differentiable viewpoint quality for 3D meshes, on JAX.

Public names are imported lazily (PEP 562), so that ``vpq --help`` and
``import vpq_jax`` do not pay for importing jax until a name that needs it is used.
"""

import importlib
import importlib.metadata
from typing import TYPE_CHECKING

_EXPORTS = {
    "Camera": "_geometry._camera",
    "make_camera": "_geometry._camera",
    "Pose": "_geometry._pose",
    "FreeSpace": "_exact._clearance",
    "free_space": "_exact._view",
    "CameraError": "_errors",
    "DegenerateFacesWarning": "_errors",
    "EmptyViewError": "_errors",
    "MeshError": "_errors",
    "VPQError": "_errors",
    "ExactRenderer": "_exact._view",
    "ExactView": "_exact._view",
    "exact_view": "_exact._view",
    "exact_views": "_exact._view",
    "entropy": "_measures._formulas",
    "heuristic": "_measures._formulas",
    "kl": "_measures._formulas",
    "mixture_kl": "_measures._formulas",
    "vmi": "_measures._formulas",
    "Mesh": "_geometry._mesh",
    "load_mesh": "_geometry._mesh",
    "SoftModel": "_soft._model",
    "FreeModel": "_soft._free",
    "MAXIMISE": "_measures._registry",
    "exact_sweep": "_exact._sweep",
    "view_measures": "_exact._sweep",
    "DEFAULT_DISTANCE_FACTOR": "_geometry._viewpoints",
    "sphere_points": "_geometry._viewpoints",
    "viewpoints": "_geometry._viewpoints",
    "VerifyReport": "_search._verify",
    "verify": "_search._verify",
    "demo_mesh": "_geometry._demo",
    "town": "_geometry._town",
    "walkthrough": "_geometry._town",
    "enable_compilation_cache": "_cache",
    "BestView": "_search._best_view",
    "best_view": "_search._best_view",
    "JointResult": "_search._select",
    "Selection": "_search._select",
    "select_views": "_search._select",
    "CameraPath": "_path._camera_path",
    "camera_path": "_path._camera_path",
    "smooth_path": "_path._camera_path",
    "PathWeights": "_path._terms",
    "FreePath": "_path._free_path",
    "FreePathWeights": "_path._free_path",
    "BatchOptions": "_batch._job",
    "BatchResult": "_batch._run",
    "LocalPool": "_batch._pool",
    "batch": "_batch._run",
    "read_results": "_batch._store",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'vpq_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


if TYPE_CHECKING:  # explicit re-exports for type checkers and IDEs
    from ._batch._job import BatchOptions as BatchOptions
    from ._batch._pool import LocalPool as LocalPool
    from ._batch._run import BatchResult as BatchResult, batch as batch
    from ._batch._store import read_results as read_results
    from ._cache import enable_compilation_cache as enable_compilation_cache
    from ._errors import (
        CameraError as CameraError,
        DegenerateFacesWarning as DegenerateFacesWarning,
        EmptyViewError as EmptyViewError,
        MeshError as MeshError,
        VPQError as VPQError,
    )
    from ._exact._clearance import FreeSpace as FreeSpace
    from ._exact._sweep import (
        exact_sweep as exact_sweep,
        view_measures as view_measures,
    )
    from ._exact._view import (
        ExactRenderer as ExactRenderer,
        ExactView as ExactView,
        exact_view as exact_view,
        exact_views as exact_views,
        free_space as free_space,
    )
    from ._geometry._camera import Camera as Camera, make_camera as make_camera
    from ._geometry._demo import demo_mesh as demo_mesh
    from ._geometry._mesh import Mesh as Mesh, load_mesh as load_mesh
    from ._geometry._pose import Pose as Pose
    from ._geometry._town import town as town, walkthrough as walkthrough
    from ._geometry._viewpoints import (
        DEFAULT_DISTANCE_FACTOR as DEFAULT_DISTANCE_FACTOR,
        sphere_points as sphere_points,
        viewpoints as viewpoints,
    )
    from ._measures._formulas import (
        entropy as entropy,
        heuristic as heuristic,
        kl as kl,
        mixture_kl as mixture_kl,
        vmi as vmi,
    )
    from ._measures._registry import MAXIMISE as MAXIMISE
    from ._path._camera_path import (
        CameraPath as CameraPath,
        camera_path as camera_path,
        smooth_path as smooth_path,
    )
    from ._path._free_path import FreePath as FreePath, FreePathWeights as FreePathWeights
    from ._path._terms import PathWeights as PathWeights
    from ._search._best_view import BestView as BestView, best_view as best_view
    from ._search._select import (
        JointResult as JointResult,
        Selection as Selection,
        select_views as select_views,
    )
    from ._search._verify import VerifyReport as VerifyReport, verify as verify
    from ._soft._free import FreeModel as FreeModel
    from ._soft._model import SoftModel as SoftModel

try:
    __version__ = importlib.metadata.version("vpq_jax")
except importlib.metadata.PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"
