"""Process state: everything vpq_jax keeps from one call to the next, with one helper per kind.

- `PerObject`: values built once for a live object and dropped with it (the Embree scene
  of a mesh, `vpq_jax._exact._view.renderer`; the exact reference distribution of VMI).
  Keyed by the object itself in a `weakref.WeakKeyDictionary`, never by its ``id()``: an
  entry goes when its object goes, so a new object that is given a dead one's address
  cannot find the dead one's value. The objects must hash by identity (`Mesh` is an
  ``eq=False`` dataclass): two equal-looking meshes never share an entry.
- `Tokens`: values named by a small integer token, for a `jax.pure_callback` that should
  receive a token rather than the arrays themselves (passing a 130 MB mask through the
  callback copies it on every call). An entry is keyed by the ``id()`` of each of a
  tuple of objects and holds those objects until it is dropped: while the entry exists
  no other object can have one of those ids, so a key never names someone else's values.
  At most ``limit`` entries; registering one more drops the oldest (first in, first out),
  whose token is then unknown until its objects are registered again.
- `collect_rarely`: the cyclic collector's thresholds for a process that is one ``vpq``
  command.
- `gc_paused`: Python's cyclic garbage collector off for a while (JAX registers a callback
  on every collection that waits while XLA compiles, so a collection in the foreground
  stalls until a background compilation ends). The pauses are counted: the collector
  comes back on when the last one ends, and only if it was on when the first began.

Other process state, each with its own reason to stay where it is: the casting threads
(`vpq_jax._exact._raycast.run_all`: one pool, grown on demand, forgotten in a forked
child), a batch worker's one-time setup (`vpq_jax._batch._pool.setup_worker`: CPU pinning,
before jax starts) and JAX's persistent compilation cache (`vpq_jax._cache`: a setting of
JAX's own).

Nothing here imports jax or numpy.
"""

from __future__ import annotations

import contextlib
import gc
import threading
import weakref
from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

K = TypeVar("K")
V = TypeVar("V")


class PerObject(Generic[K, V]):
    """A value per live object ``K``, built on first use and dropped with the object
    (module docstring: why the key cannot be reused wrongly)."""

    def __init__(self) -> None:
        self._values: weakref.WeakKeyDictionary[K, V] = weakref.WeakKeyDictionary()
        self._lock = threading.Lock()

    def get(self, key: K, build: Callable[[K], V]) -> V:
        """The value of ``key``, ``build(key)`` on first use (outside the lock: building
        may be slow; if two threads race, the first value stored wins)."""
        value = self._values.get(key)
        if value is None:
            made = build(key)
            with self._lock:
                value = self._values.setdefault(key, made)
        return value

    def pop(self, key: K, default: V | None = None) -> V | None:
        """Forget ``key``'s value (a benchmark timing a first use); ``default`` if there
        was none."""
        with self._lock:
            return self._values.pop(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self._values

    def __len__(self) -> int:
        return len(self._values)


class Tokens(Generic[V]):
    """Values named by int tokens (1, 2, ...), at most ``limit`` of them, the oldest
    dropped first (module docstring: why a key never names the wrong values)."""

    def __init__(self, limit: int) -> None:
        if limit < 1:
            raise ValueError(f"limit must be at least 1, got {limit}")
        self.limit = limit
        self._values: dict[int, tuple[V, tuple[object, ...]]] = {}
        self._tokens: dict[tuple[int, ...], int] = {}  # ids of the key objects -> token
        self._lock = threading.Lock()

    def token(self, keys: tuple[object, ...], build: Callable[[], V]) -> int:
        """The token of the objects ``keys`` (in order), registering ``build()`` for them
        if they have none."""
        ids = tuple(id(k) for k in keys)
        with self._lock:
            token = self._tokens.get(ids)
            if token is None:
                if len(self._values) >= self.limit:
                    del self._values[self._tokens.pop(next(iter(self._tokens)))]
                token = max(self._values, default=0) + 1
                self._values[token] = (build(), keys)  # keys held: their ids stay theirs
                self._tokens[ids] = token
            return token

    def drop(self, keys: tuple[object, ...]) -> None:
        """Forget the entry of the objects ``keys``, if there is one (its objects are no
        longer held here: a caller done with a large model frees its memory)."""
        with self._lock:
            token = self._tokens.pop(tuple(id(k) for k in keys), None)
            if token is not None:
                del self._values[token]

    def __getitem__(self, token: int) -> V:
        """The value registered under ``token`` (`KeyError` if it was dropped)."""
        return self._values[int(token)][0]

    def __len__(self) -> int:
        return len(self._values)


# A ``vpq`` command's process collects cycles once this many more container objects have
# been made than freed (Python's default: 700). Measured on a cold `vpq best-view lucy.obj`:
# the collector's passes took 0.51 s by default (489 of generation 0, 45 of 1, 4 full ones
# over the heap of jax, optimistix, trimesh and matplotlib: 0.33 s), 0.17 s in 3 passes
# with this threshold. vpq_jax's large arrays are not held in cycles: what the collector
# would free late is small objects (JAX's traces, matplotlib's artists).
COMMAND_GC_THRESHOLD = 100_000


def collect_rarely() -> None:
    """The cyclic collector of a process that is one ``vpq`` command: the first
    generation after `COMMAND_GC_THRESHOLD` allocations, each older one after 50 passes of
    the one below (the defaults: 700, 10, 10)."""
    gc.set_threshold(COMMAND_GC_THRESHOLD, 50, 50)


class _GcPause:
    """The state behind `gc_paused`: how many pauses are running, and whether the
    collector was on when the first began."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = 0
        self.was_enabled = False

    def begin(self) -> None:
        with self.lock:
            if self.depth == 0:
                self.was_enabled = gc.isenabled()
                gc.disable()
            self.depth += 1

    def end(self) -> None:
        with self.lock:
            self.depth -= 1
            if self.depth == 0 and self.was_enabled:
                gc.enable()


GC_PAUSE = _GcPause()


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic collector off inside (module docstring). Reference counting still
    frees memory meanwhile."""
    GC_PAUSE.begin()
    try:
        yield
    finally:
        GC_PAUSE.end()
