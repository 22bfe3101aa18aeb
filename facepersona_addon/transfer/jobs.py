# SPDX-License-Identifier: GPL-3.0-or-later
"""Long engine calls off the main thread: a worker thread on numpy copies, a modal operator polling it.

The pattern of Blender's own extension manager (``bl_pkg``'s ``_is_modal``): when the
operator was invoked from the UI (not in background mode, not called from a script), it
starts a :class:`BackgroundJob`, polls it on a 0.1 s window timer, shows progress in the
status bar and the cursor, and Esc cancels.  Otherwise it runs the same work blocking, so
scripts and tests see the finished result when ``bpy.ops`` returns.

Rules: ``prepare`` checks everything and copies what the worker needs into numpy arrays on the
main thread (it may raise ``FacePersonaError``; nothing has been created yet); the worker never
touches bpy; ``finish`` runs on the main thread, looks datablocks up again by name and writes
the result once.  A worker that cannot be interrupted (xatlas) is abandoned on cancel: its
result is dropped when it arrives.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from typing import Any

import bpy

from ..reporting import run_operator

Work = Callable[[Callable[[float, str], None], threading.Event], Any]
"""``work(progress, cancel) -> result``: bpy-free, called in the worker thread."""

TIMER_INTERVAL_S = 0.1
PROGRESS_STEPS = 1000


class BackgroundJob[T]:
    """Run ``work(progress, cancel)`` in a daemon thread; poll :attr:`done`, then call :meth:`result`."""

    def __init__(self, work: Work, label: str) -> None:
        self.label = label
        self._work = work
        self._cancel = threading.Event()
        self._lock = threading.Lock()
        self._finished = threading.Event()
        self._progress: tuple[float, str] = (0.0, "starting")
        self._result: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"facepersona:{label}", daemon=True)

    def start(self) -> BackgroundJob[T]:
        self._thread.start()
        return self

    def _report(self, fraction: float, message: str) -> None:
        with self._lock:
            self._progress = (min(max(float(fraction), 0.0), 1.0), message)

    def _run(self) -> None:
        try:
            self._result = self._work(self._report, self._cancel)
        except BaseException as error:  # re-raised on the main thread by result()
            self._error = error
        finally:
            self._finished.set()

    @property
    def done(self) -> bool:
        return self._finished.is_set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def progress(self) -> tuple[float, str]:
        """The latest ``(fraction, message)`` the worker reported."""
        with self._lock:
            return self._progress

    def cancel(self) -> None:
        """Ask the worker to stop at its next check; its result will be ignored."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._finished.wait(timeout)

    def result(self) -> T:
        """The worker's return value; re-raises what it raised.  Only call once :attr:`done`."""
        if not self.done:
            raise RuntimeError(f"job {self.label!r} is still running")
        if self._error is not None:
            raise self._error
        return self._result


def run_blocking(work: Work) -> Any:
    """Run ``work`` on the calling thread (background mode, scripts, tests)."""
    return work(lambda _fraction, _message: None, threading.Event())


class ModalJobMixin:
    """Operator mixin: ``prepare(context) -> (work, label)`` and ``finish(context, result) -> warnings``.

    Subclasses of ``bpy.types.Operator`` list this mixin first and implement both hooks.
    """

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for hook in ("prepare", "finish"):
            if not callable(getattr(cls, hook, None)):
                raise TypeError(f"{cls.__name__} must implement {hook}()")

    def prepare(self, context: bpy.types.Context) -> tuple[Work, str]:
        raise NotImplementedError

    def finish(self, context: bpy.types.Context, result: Any) -> Iterable[str] | None:
        raise NotImplementedError

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        self._invoked = True
        return self.execute(context)

    def _is_modal(self, context: bpy.types.Context) -> bool:
        return (
            bool(getattr(self, "_invoked", False)) and not bpy.app.background and context.window is not None
        )

    def execute(self, context: bpy.types.Context) -> set[str]:
        prepared: list[tuple[Work, str]] = []

        def check() -> None:
            prepared.append(self.prepare(context))

        if run_operator(self, check) != {"FINISHED"}:
            return {"CANCELLED"}
        work, label = prepared[0]
        if not self._is_modal(context):
            return run_operator(self, lambda: self.finish(context, run_blocking(work)))
        self._job = BackgroundJob(work, label).start()
        window_manager = context.window_manager
        self._timer = window_manager.event_timer_add(TIMER_INTERVAL_S, window=context.window)
        window_manager.modal_handler_add(self)
        window_manager.progress_begin(0, PROGRESS_STEPS)
        self._status(context, 0.0, "starting")
        return {"RUNNING_MODAL"}

    def _status(self, context: bpy.types.Context, fraction: float, message: str) -> None:
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"{self._job.label}: {fraction * 100:.0f}% {message} (Esc to cancel)"
            )
        context.window_manager.progress_update(int(fraction * PROGRESS_STEPS))

    def _cleanup(self, context: bpy.types.Context) -> None:
        window_manager = context.window_manager
        if getattr(self, "_timer", None) is not None:
            window_manager.event_timer_remove(self._timer)
            self._timer = None
        window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            self._cleanup(context)
            self.report({"WARNING"}, f"{self._job.label}: cancelled, nothing was changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        self._status(context, *self._job.progress())
        if not self._job.done:
            return {"RUNNING_MODAL"}
        self._cleanup(context)
        job = self._job
        return run_operator(self, lambda: self.finish(context, job.result()))

    def cancel(self, context: bpy.types.Context) -> None:
        """Blender calls this when the operator is torn down (file load, window closed)."""
        job = getattr(self, "_job", None)
        if job is not None:
            job.cancel()
        self._cleanup(context)
