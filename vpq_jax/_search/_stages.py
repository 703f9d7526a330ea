"""What the orchestrators of the searches and paths share: timing a stage, and running
calls (compilations) in a background thread while the foreground works.

`best_view`, `select_views`, `camera_path` and `smooth_path` are written as a few stages,
each a function with a clear input and output; the orchestrator times them with `timed`
and collects the seconds in its result's ``timings`` (nothing mutates a dict passed in).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import jax

from .._state import GC_PAUSE

T = TypeVar("T")


def timed(fn: Callable[..., T], *args, **kwargs) -> tuple[T, float]:
    """``fn(*args, **kwargs)`` and its wall time in seconds."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


class Background:
    """A context that makes calls one after another in a thread; `wait(i)` waits for the
    i-th. Errors are left to the same calls in the foreground (which then compile again
    and raise).

    Python's cyclic garbage collector is paused inside the context: JAX registers a
    callback on every collection (`xla_client._xla.collect_garbage`) that waits while XLA
    compiles, so any allocation-heavy work in the foreground (importing numba, numpy) sat
    idle until the background compilation ended (seen: 1.6 s). Reference counting still
    frees memory meanwhile; the collector is back on at the end (and collects then)."""

    def __init__(self, calls: list[Callable[[], object]]):
        self.calls = calls

    def __enter__(self) -> Background:
        import threading

        GC_PAUSE.begin()
        self.done = [threading.Event() for _ in self.calls]
        # JAX's configuration contexts are per thread: compile under the caller's x64
        # setting (`vpq batch` turns it off inside a process that may have it on), or the
        # foreground would not find the programs and compile its own
        x64 = bool(jax.config.jax_enable_x64)

        def run():
            with jax.enable_x64(x64):
                for call, done in zip(self.calls, self.done, strict=True):
                    try:
                        call()
                    except Exception:  # noqa: BLE001, S110
                        pass  # the same call in the foreground reports it
                    done.set()

        threading.Thread(target=run, name="vpq-compile", daemon=True).start()
        return self

    def wait(self, i: int) -> None:
        """Wait for the ``i``-th call (nothing to wait for past the last)."""
        if i < len(self.done):
            self.done[i].wait()

    def wait_all(self) -> None:
        for done in self.done:
            done.wait()

    def __exit__(self, *exc) -> None:
        self.wait_all()
        GC_PAUSE.end()
