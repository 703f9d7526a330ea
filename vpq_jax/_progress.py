"""Progress: the one callback convention of vpq_jax, and a tiny progress bar on stderr.

Every ``progress=`` argument of the API (`exact_views`, `exact_sweep`, `verify`,
`best_view`, `select_views`, `camera_path`, `smooth_path`, `batch`) takes the same thing,
normalised once by `reporter`: None or False (nothing), True (a bar on stderr), or a
callable ``progress(stage, done, total)``, called with ``done = 0`` when a stage starts
and again as its steps finish (``total = 0`` for a stage without steps).

On a terminal one line is redrawn (count, percent, elapsed, ETA); otherwise (a log file,
a pipe) at most about ten lines are printed; nothing at all when disabled.
"""

from __future__ import annotations

import inspect
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

Report = Callable[[str, int, int], None]

_BAR_WIDTH = 24
_REDRAW_SECONDS = 0.1
_LOG_LINES = 10


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Progress of ``total`` steps labelled ``label``; call it with ``(done, total)``."""

    def __init__(
        self, total: int, label: str = "", enabled: bool = True, stream: TextIO | None = None
    ):
        self.total = max(int(total), 0)
        self.label = label
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self._last_draw = -float("inf")
        self._last_step = -1  # last tenth printed when not a terminal
        self._finished = False
        self._width = 0

    def __call__(self, *args: Any) -> None:
        """``(stage, done, total)`` (the `reporter` convention) or ``(done[, total])``."""
        if len(args) == 3:
            args = args[1:]
        done, total = (args[0], args[1] if len(args) > 1 else None)
        if not self.enabled or self._finished:
            return
        if total is not None:
            self.total = max(int(total), 0)
        done = min(max(int(done), 0), self.total)
        last = done >= self.total
        now = time.monotonic()
        if self.tty:
            if last or now - self._last_draw >= _REDRAW_SECONDS:
                self._last_draw = now
                text = self._line(done, now, bar=True)
                pad = " " * max(self._width - len(text), 0)  # blank what a longer line left
                self._width = len(text)
                self.stream.write("\r" + text + pad + ("\n" if last else ""))
                self.stream.flush()
        else:
            step = (_LOG_LINES * done) // self.total if self.total else _LOG_LINES
            if step > self._last_step and (step > 0 or done == 0):
                self._last_step = step
                self.stream.write(self._line(done, now, bar=False) + "\n")
                self.stream.flush()
        self._finished = last

    def _line(self, done: int, now: float, *, bar: bool) -> str:
        frac = done / self.total if self.total else 1.0
        elapsed = now - self.start
        eta = elapsed * (1.0 - frac) / frac if frac > 0 else float("nan")
        parts = [self.label] if self.label else []
        if bar:
            full = int(round(_BAR_WIDTH * frac))
            parts.append("[" + "#" * full + "." * (_BAR_WIDTH - full) + "]")
        parts.append(f"{done}/{self.total} {100 * frac:3.0f}%")
        parts.append(f"elapsed {_clock(elapsed)}")
        if done < self.total:
            parts.append(f"ETA {_clock(eta)}" if frac > 0 else "ETA ?")
        return " ".join(parts)

    def close(self) -> None:
        """End the line on a terminal if the bar stopped before the end (e.g. an error)."""
        if self.enabled and self.tty and not self._finished and self._last_draw > -float("inf"):
            self.stream.write("\n")
            self.stream.flush()
        self._finished = True


class _StderrReport:
    """``progress=True``: one `Progress` bar on stderr per stage that has steps."""

    def __init__(self) -> None:
        self.bar: Progress | None = None
        self.stage = ""

    def __call__(self, stage: str, done: int, total: int) -> None:
        if total <= 0:
            return
        if self.bar is None or stage != self.stage:
            if self.bar is not None:
                self.bar.close()
            self.bar, self.stage = Progress(total, stage), stage
        self.bar(done, total)


def _positional(fn: Callable) -> int | None:
    """How many positional arguments ``fn`` takes (None: any number, or unknown)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):  # builtins without a signature
        return None
    if any(p.kind is p.VAR_POSITIONAL for p in params):
        return None
    return sum(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params)


def _nothing(stage: str, done: int, total: int) -> None:
    return None


def reporter(progress: bool | Callable | None) -> Report:
    """``progress`` as a ``report(stage, done, total)`` function (module docstring).

    The conventions of earlier releases are accepted silently for one release: a callable
    of one argument (the searches' stage names) gets the stage name when a stage starts,
    and one of two (the sweeps' ``(done, total)``) gets the steps.
    """
    if progress is None or progress is False:
        return _nothing
    if progress is True:
        return _StderrReport()
    if not callable(progress):
        raise TypeError(f"progress must be None, a bool or a callable, got {progress!r}")
    arity = _positional(progress)
    if arity == 1:
        return lambda stage, done, total: progress(stage) if done == 0 else None
    if arity == 2:
        return lambda stage, done, total: progress(done, total) if total > 0 else None
    return progress
