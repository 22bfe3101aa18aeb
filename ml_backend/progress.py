"""One way for every long job to report progress and be cancelled.

A job takes a ``progress: ProgressCallback`` and calls it with a fraction in
[0, 1] and a short message.  The CLI turns it into a terminal bar (or JSON
lines with ``--progress-json``), the extension into the status bar.  A job
checks ``cancel.is_set()`` between steps and raises
:class:`~ml_backend.errors.CancelledError`.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

from .errors import CancelledError

ProgressCallback = Callable[[float, str], None]


def null_progress(fraction: float, message: str) -> None:
    """A progress callback that ignores everything."""


def sub_progress(progress: ProgressCallback, start: float, end: float) -> ProgressCallback:
    """Map a sub-step's [0, 1] onto [start, end] of the parent's progress."""

    def report(fraction: float, message: str) -> None:
        clamped = min(max(fraction, 0.0), 1.0)
        progress(start + (end - start) * clamped, message)

    return report


def check_cancel(cancel: threading.Event | None) -> None:
    """Raise :class:`CancelledError` when the cancel event is set."""
    if cancel is not None and cancel.is_set():
        raise CancelledError("cancelled by the user; the last good result was kept")


class TerminalBar:
    """A dependency-free progress bar with ETA for a terminal (or plain lines when not a TTY)."""

    WIDTH = 30
    MIN_INTERVAL_S = 0.1

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.start = time.monotonic()
        self._last = 0.0
        self._tty = self.stream.isatty()
        self._last_tenth = -1

    def __call__(self, fraction: float, message: str) -> None:
        now = time.monotonic()
        fraction = min(max(fraction, 0.0), 1.0)
        if self._tty:
            if now - self._last < self.MIN_INTERVAL_S and fraction < 1.0:
                return
            self._last = now
            elapsed = now - self.start
            eta = elapsed * (1.0 - fraction) / fraction if fraction > 0 else float("nan")
            filled = int(self.WIDTH * fraction)
            bar = "#" * filled + "-" * (self.WIDTH - filled)
            self.stream.write(
                f"\r{self.label} [{bar}] {fraction * 100:5.1f}% ETA {eta:6.1f}s {message[:40]:<40}"
            )
            if fraction >= 1.0:
                self.stream.write("\n")
        else:
            tenth = int(fraction * 10)
            if tenth == self._last_tenth:
                return
            self._last_tenth = tenth
            self.stream.write(f"{self.label}: {fraction * 100:5.1f}% {message}\n")
        self.stream.flush()


class JsonLinesProgress:
    """Progress as one JSON object per line (``{"progress": f, "message": m}``) for the extension."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stdout

    def __call__(self, fraction: float, message: str) -> None:
        self.stream.write(json.dumps({"progress": round(fraction, 4), "message": message}) + "\n")
        self.stream.flush()
