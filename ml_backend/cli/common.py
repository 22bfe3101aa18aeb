"""What the verbs share: cancellation on SIGINT / SIGTERM, progress reporting, the final
result line and ``--frames`` parsing."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import threading
from collections.abc import Iterator

from ..errors import InputError
from ..progress import JsonLinesProgress, ProgressCallback, TerminalBar


@contextlib.contextmanager
def cancel_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT / SIGTERM while the block runs (previous handlers restored after).

    Jobs check it between steps and raise ``CancelledError``; files are written atomically, so
    the last good result stays in place.
    """
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield event
        return

    def handler(signum: int, frame: object) -> None:
        event.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield event
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def progress_for(args: argparse.Namespace, label: str) -> ProgressCallback:
    """A JSON-lines reporter with ``--progress-json``, else a terminal bar on stderr."""
    return JsonLinesProgress() if getattr(args, "progress_json", False) else TerminalBar(label)


def emit_result(args: argparse.Namespace, payload: dict[str, object], text: str) -> None:
    """Print the final result: one JSON line with ``--progress-json``, else ``text``."""
    if getattr(args, "progress_json", False):
        print(json.dumps({"progress": 1.0, "message": "done", **payload}), flush=True)
    else:
        print(text)


def parse_frames(text: str | None) -> list[int] | None:
    """``"3,10,25"`` -> [3, 10, 25]; None stays None."""
    if text is None:
        return None
    try:
        frames = [int(part) for part in text.replace(" ", "").split(",") if part]
    except ValueError as error:
        raise InputError(
            f"--frames must be comma-separated frame numbers like 3,10,25, got {text!r}"
        ) from error
    if not frames:
        raise InputError("--frames is empty; list frame numbers like 3,10,25 or leave it out")
    return frames
