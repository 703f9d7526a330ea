"""Exceptions. All derive from `ValueError` so that callers catching bad input keep working."""


class VPQError(ValueError):
    """Base class of every error vpq_jax raises for bad input."""


class MeshError(VPQError):
    """The mesh cannot be used: unreadable, empty, a point cloud, non-finite, bad indices."""


class CameraError(VPQError):
    """A camera or viewpoint is invalid (eye inside the bounding sphere, bad fov, ...)."""


class EmptyViewError(VPQError):
    """No view of a search, selection or sphere sees the mesh, so there is no best view.
    (A single view that sees nothing is not an error: it gets the empty-view values.)"""


class DegenerateFacesWarning(UserWarning):
    """Some faces have zero area; they are kept (indices stable) with zero weight."""


def check_int(name: str, value: object, low: int) -> int:
    """``value`` as an int if it is an integer >= ``low`` (bools are not); `VPQError`
    naming ``name`` otherwise."""
    import numpy as np

    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise VPQError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


# The word for converged exact values (`vpq_jax._exact._view.AUTO`, which tests/test_cli.py checks
# against this one: this module imports nothing of the package).
AUTO = "auto"


def check_resolution(name: str, value: object, low: int) -> int | str:
    """An exact pass's ``resolution``: ``"auto"`` (converged values; any case, spaces
    around it ignored) or an integer >= ``low`` (pixels a side); `VPQError` naming ``name``
    otherwise."""
    import numpy as np

    if isinstance(value, str) and value.strip().lower() == AUTO:
        return AUTO
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise VPQError(f"{name} must be 'auto' or an integer >= {low}, got {value!r}")
    return int(value)
