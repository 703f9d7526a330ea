"""The one module allowed to read other libraries' underscore names.

`tests/test_architecture.py` fails on any ``x._name`` access or ``from m import _name``
outside this file (``self``/``cls`` and namedtuple's ``_replace``/``_asdict``/``_fields``
aside). Each function here wraps one such access and says why there is no public way:

- `hard_exit`: ``os._exit``, to end the ``vpq`` process without interpreter teardown
  (numba's and XLA's thread pools at exit crash it, rarely: `vpq_jax._cli._main.main`).
- `frame`: ``sys._getframe``, to find the first stack frame outside vpq_jax, so that
  warnings point at the user's line (`warnings.warn` has no "skip this package" option).
- `backends_started`: whether JAX has started its backends (``jax._src.xla_bridge``),
  after which ``XLA_FLAGS`` no longer applies (`vpq_jax._cache`); JAX has no public way
  to ask that does not start them.

Other modules of vpq_jax never import underscore names from each other: what several
modules share is a public name of a private module.
"""

from __future__ import annotations

import os
import sys
from types import FrameType
from typing import NoReturn


def hard_exit(code: int) -> NoReturn:
    """End the process now, with exit status ``code`` (no atexit handlers, no teardown)."""
    os._exit(code)


def frame(depth: int) -> FrameType | None:
    """The caller's frame ``depth`` levels up (1: the caller of the function calling this)."""
    return sys._getframe(depth + 1)


def backends_started() -> bool:
    """Whether JAX has started its backends (True if it cannot tell: assume the worst)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # another JAX
        return True
