# SPDX-License-Identifier: GPL-3.0-or-later
"""Long jobs off Blender's main thread: a worker thread or a backend-Python subprocess.

The worker never touches bpy.  It posts ``(fraction, message)`` progress into a
queue; a modal operator drains it on a timer, shows it in the status bar, sets
the cancel event on Esc and applies the result to bpy once, on the main thread
(the pattern of Blender's own extension manager, bl_pkg).  In background mode,
or when an operator is executed rather than invoked, the same job runs blocking,
so scripts and tests get identical behaviour.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import bpy

TIMER_INTERVAL_S = 0.1
CANCEL_GRACE_S = 10.0
"""How long a cancelled subprocess gets to save its last good result before it is killed."""


class Job(ABC):
    """Base: a unit of work with progress, cancel and a result or an error."""

    def __init__(self, label: str, abandon_on_cancel: bool = False) -> None:
        self.label = label
        self.abandon_on_cancel = abandon_on_cancel
        """Esc ends the operator at once and the result is dropped when it comes (work that cannot stop)."""
        self.cancel_event = threading.Event()
        self.messages: queue.Queue[tuple[float, str]] = queue.Queue()
        self.result: Any = None
        self.error: BaseException | None = None
        self.fraction = 0.0
        self.message = ""
        self._done = threading.Event()

    def progress(self, fraction: float, message: str) -> None:
        self.messages.put((fraction, message))

    def start(self) -> None:
        threading.Thread(target=self._run_and_mark, name=f"facepersona-{self.label}", daemon=True).start()

    def run_blocking(self) -> None:
        self._run_and_mark()
        self.drain()

    def _run_and_mark(self) -> None:
        try:
            self.result = self.run()
        except BaseException as error:  # handed to the main thread, which reports it
            self.error = error
        finally:
            self._done.set()

    @abstractmethod
    def run(self) -> Any:
        """The work itself, in the worker thread; returns the result."""

    def cancel(self) -> None:
        self.cancel_event.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def drain(self) -> list[tuple[float, str]]:
        items = []
        while True:
            try:
                items.append(self.messages.get_nowait())
            except queue.Empty:
                break
        if items:
            self.fraction, self.message = items[-1]
        return items


Work = Callable[[Callable[[float, str], None], threading.Event], Any]
"""``work(progress, cancel) -> result``: bpy-free, called in the worker thread."""


class ThreadJob(Job):
    """``work(progress, cancel)`` in a worker thread (numpy / onnxruntime work releases the GIL)."""

    def __init__(self, label: str, work: Work, abandon_on_cancel: bool = False) -> None:
        super().__init__(label, abandon_on_cancel)
        self.work = work

    def run(self) -> Any:
        return self.work(self.progress, self.cancel_event)


class ProcessJob(Job):
    """A backend-Python command that prints JSON lines ``{"progress", "message", ...}``.

    The result is the last JSON object printed (the engine's verbs end with one that names
    their outputs); a line with ``"cancelled": true`` or a cancel request ends in CancelledError.
    """

    def __init__(self, label: str, command: Sequence[str], env: dict[str, str] | None = None) -> None:
        super().__init__(label)
        self.command = list(command)
        self.env = env
        self.stderr_tail: list[str] = []

    def run(self) -> Any:
        from ml_backend.errors import CancelledError, FacePersonaError

        process = subprocess.Popen(
            self.command,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **(self.env or {})},
        )
        stderr_reader = threading.Thread(target=self._read_stderr, args=(process,), daemon=True)
        stderr_reader.start()
        watcher = threading.Thread(target=self._watch_cancel, args=(process,), daemon=True)
        watcher.start()
        result = None
        assert process.stdout is not None
        for line in process.stdout:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(record, dict):
                continue
            if "progress" in record:
                self.progress(float(record["progress"]), str(record.get("message", "")))
            result = record
        code = process.wait()
        stderr_reader.join(timeout=1.0)
        if self.cancel_event.is_set() or (result or {}).get("cancelled"):
            raise CancelledError(f"{self.label} cancelled; the last good result was kept")
        if code != 0:
            detail = "\n".join(self.stderr_tail[-5:])
            raise FacePersonaError(f"{self.label} failed (exit {code}): {detail}")
        return result

    def _read_stderr(self, process: subprocess.Popen[str]) -> None:
        assert process.stderr is not None
        for line in process.stderr:
            self.stderr_tail = [*self.stderr_tail[-50:], line.rstrip()]

    def _watch_cancel(self, process: subprocess.Popen[str]) -> None:
        while process.poll() is None:
            if self.cancel_event.wait(TIMER_INTERVAL_S):
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=CANCEL_GRACE_S)
                except subprocess.TimeoutExpired:
                    process.kill()
                return


def is_modal(op: bpy.types.Operator, context: bpy.types.Context) -> bool:
    """Modal (non-blocking) only when invoked from the UI of an interactive Blender (bl_pkg's rule)."""
    return not bpy.app.background and op.options.is_invoke and context.window is not None


class BackgroundJobOperator:
    """Mix-in for operators whose work is a :class:`Job`.

    Subclasses implement ``make_job(context) -> Job`` (check inputs there and raise
    FacePersonaError) and ``finish(context, result) -> list[str]`` (apply the result to
    bpy on the main thread; returns warnings).
    """

    _jobs: dict[int, tuple[Job, Any]] = {}
    REQUIRED_HOOKS = ("make_job", "finish")

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        missing = [
            hook for hook in BackgroundJobOperator.REQUIRED_HOOKS if not callable(getattr(cls, hook, None))
        ]
        if missing:
            raise TypeError(f"{cls.__name__} must define {', '.join(missing)}")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ml_backend.errors import FacePersonaError

        try:
            job = self.make_job(context)  # type: ignore[attr-defined]
        except FacePersonaError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        if not is_modal(self, context):
            job.run_blocking()
            return self._complete(context, job)
        job.start()
        timer = context.window_manager.event_timer_add(TIMER_INTERVAL_S, window=context.window)
        BackgroundJobOperator._jobs[id(self)] = (job, timer)
        context.window_manager.modal_handler_add(self)
        context.window_manager.progress_begin(0, 1)
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        job, timer = BackgroundJobOperator._jobs[id(self)]
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
            if job.abandon_on_cancel:
                self._end_modal(context, job, timer)
                self.report({"WARNING"}, f"{job.label}: cancelled, nothing was changed")
                return {"CANCELLED"}
            context.workspace.status_text_set(f"FacePersona: cancelling {job.label}...")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if job.drain():
            context.workspace.status_text_set(
                f"FacePersona {job.label}: {job.fraction * 100:.0f}% {job.message}  (Esc to cancel)"
            )
            context.window_manager.progress_update(job.fraction)
        if not job.done:
            return {"RUNNING_MODAL"}
        self._end_modal(context, job, timer)
        return self._complete(context, job)

    def _end_modal(self, context: bpy.types.Context, job: Job, timer: Any) -> None:
        context.window_manager.event_timer_remove(timer)
        context.window_manager.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        BackgroundJobOperator._jobs.pop(id(self), None)

    def cancel(self, context: bpy.types.Context) -> None:
        entry = BackgroundJobOperator._jobs.pop(id(self), None)
        if entry is not None:
            entry[0].cancel()
            context.window_manager.event_timer_remove(entry[1])

    def _complete(self, context: bpy.types.Context, job: Job) -> set[str]:
        from ml_backend.errors import FacePersonaError

        if job.error is not None:
            if isinstance(job.error, FacePersonaError):
                self.report({"ERROR"}, str(job.error))
                return {"CANCELLED"}
            raise job.error
        try:
            warnings = self.finish(context, job.result)  # type: ignore[attr-defined]
        except FacePersonaError as error:
            self.report({"ERROR"}, str(error))
            return {"CANCELLED"}
        for message in warnings:
            self.report({"WARNING"}, message)
        return {"FINISHED"}
