"""Old spellings of renamed arguments, accepted silently for one release.

Release 0.2 gave the public API one name per idea (README, "Renamed arguments"):
``distance`` for the viewpoint distance in bounding radii (it was ``distance_factor`` in
`verify`, `batch`, `viewpoints` and `SoftModel.build`), and one progress convention
(`vpq_jax._progress.reporter`). `renamed` maps the old keyword to the new one; passing both
is an error that names them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


def renamed(**old_to_new: str) -> Callable[[F], F]:
    """Decorator: take each old keyword as its new one, ``renamed(distance_factor="distance")``."""

    def wrap(fn: F) -> F:
        @functools.wraps(fn)
        def call(*args: Any, **kwargs: Any) -> Any:
            for old, new in old_to_new.items():
                if old in kwargs:
                    if new in kwargs:
                        raise TypeError(
                            f"{fn.__name__}() got both {new}= and its old spelling {old}="
                        )
                    kwargs[new] = kwargs.pop(old)
            return fn(*args, **kwargs)

        return call  # type: ignore[return-value]

    return wrap
