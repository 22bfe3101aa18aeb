"""One writer at a time in a work folder: ``WORKDIR/.facepersona.lock``.

The lock is an exclusive ``flock`` on the lock file, which the kernel releases when its holder
exits in any way (Ctrl-C, a crash, ``kill -9``), so a stale lock is taken over simply by the
next run.  The holder writes its pid, host, verb and start time into the file; a second run
that finds the lock held reads them and refuses with an error that says who holds the folder.
Where ``fcntl`` is missing (Windows) the file is created exclusively instead and a lock whose
pid no longer runs on this host is taken over.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..outputs import check_output_dir, describe_os_error

try:
    import fcntl
except ImportError:  # pragma: no cover (Windows)
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".facepersona.lock"
"""The lock file inside a work folder."""


def _holder_text(verb: str) -> str:
    return json.dumps(
        {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "verb": verb,
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
    )


def read_holder(workdir: Path) -> dict[str, Any] | None:
    """Who wrote the lock file (pid, host, verb, started), or None when it says nothing readable."""
    try:
        data = json.loads((Path(workdir) / LOCK_NAME).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _busy_error(workdir: Path) -> InputError:
    holder = read_holder(workdir) or {}
    who = f"`facepersona {holder.get('verb', '?')}` (pid {holder.get('pid', '?')}"
    if holder.get("host") not in (None, socket.gethostname()):
        who += f" on {holder['host']}"
    who += f", since {holder.get('started', '?')})"
    return InputError(
        f"{workdir} is in use by {who}; wait for it to finish or stop it, "
        "or give this run another work folder"
    )


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def _flock(path: Path, verb: str) -> Iterator[None]:
    handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _busy_error(path.parent) from None
        os.ftruncate(handle, 0)
        os.pwrite(handle, _holder_text(verb).encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(handle, 0)
    finally:
        os.close(handle)  # releases the flock


@contextlib.contextmanager
def _exclusive_file(path: Path, verb: str) -> Iterator[None]:  # pragma: no cover (Windows)
    for _ in range(2):
        try:
            handle = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            break
        except FileExistsError:
            holder = read_holder(path.parent) or {}
            pid = holder.get("pid")
            if holder.get("host") == socket.gethostname() and isinstance(pid, int) and not _pid_running(pid):
                path.unlink(missing_ok=True)  # stale: its owner is gone
                continue
            raise _busy_error(path.parent) from None
    else:
        raise _busy_error(path.parent)
    try:
        os.write(handle, _holder_text(verb).encode())
        os.close(handle)
        yield
    finally:
        path.unlink(missing_ok=True)


@contextlib.contextmanager
def workdir_lock(workdir: str | os.PathLike[str], verb: str) -> Iterator[Path]:
    """Hold ``WORKDIR``'s lock while the block runs (the folder is created if missing).

    Raises InputError naming the holder when another run holds it, or naming the fix when the
    folder cannot be created or written.  Yields the folder.
    """
    folder = check_output_dir(workdir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(describe_os_error(error, "cannot create the work folder")) from None
    lock = folder / LOCK_NAME
    holder = _flock(lock, verb) if fcntl is not None else _exclusive_file(lock, verb)
    with holder:
        yield folder
