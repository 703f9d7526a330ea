"""A tiny progress bar on stderr, callable as ``progress(done, total)`` (the ``progress``
callback of `exact_views` and `exact_sweep`).

On a terminal one line is redrawn (count, percent, elapsed, ETA); otherwise (a log file,
a pipe) at most about ten lines are printed; nothing at all when disabled.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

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

    def __call__(self, done: int, total: int | None = None) -> None:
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
