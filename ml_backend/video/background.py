"""A bounded, ordered background consumer: hand items to one worker thread, re-raise its errors.

The analysis loop tracks faces on the main thread and hands each frame's cropping, parsing and
writing to this worker, so the two overlap (OpenCV and onnxruntime release the GIL).  The queue
is bounded, so at most ``depth`` frames wait in memory.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

DEFAULT_DEPTH = 4
_STOP = object()


class BackgroundConsumer:
    """Run ``consume(item)`` for each submitted item, in order, on one worker thread."""

    def __init__(
        self, consume: Callable[[Any], None], depth: int = DEFAULT_DEPTH, name: str = "worker"
    ) -> None:
        self._consume = consume
        self._items: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name=f"facepersona-{name}", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._items.get()
            if item is _STOP:
                self._items.task_done()
                return
            if self._error is None:
                try:
                    self._consume(item)
                except BaseException as error:  # re-raised on the submitting thread
                    self._error = error
            self._items.task_done()

    def submit(self, item: Any) -> None:
        """Queue one item (blocks while ``depth`` items wait); raises the worker's first error."""
        self._raise_pending()
        self._items.put(item)

    def drain(self) -> None:
        """Wait until every item submitted so far is consumed; raises the worker's first error."""
        self._items.join()
        self._raise_pending()

    def close(self) -> None:
        """Wait for every queued item to finish; raises the worker's first error."""
        self._items.put(_STOP)
        self._thread.join()
        self._raise_pending()

    def _raise_pending(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error
