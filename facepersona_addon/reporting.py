# SPDX-License-Identifier: GPL-3.0-or-later
"""Turn engine errors and warnings into operator reports (the only place ``report`` is called from)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any

import bpy

log = logging.getLogger(__name__)


def run_operator(op: bpy.types.Operator, body: Callable[[], Iterable[str] | None]) -> set[str]:
    """Run ``body``; report its warnings, or the FacePersonaError it raised, and return the operator result."""
    from ml_backend.errors import FacePersonaError

    try:
        warnings = body() or ()
    except FacePersonaError as error:
        op.report({"ERROR"}, str(error))
        return {"CANCELLED"}
    for message in warnings:
        op.report({"WARNING"}, message)
    return {"FINISHED"}


def lookup(collection: Any, name: str, kind: str) -> Any:
    """Find a datablock by name again (never keep Python references across undo)."""
    from ml_backend.errors import InputError

    item = collection.get(name)
    if item is None:
        raise InputError(f"{kind} {name!r} no longer exists; pick it again")
    return item


def invoke_file_browser(
    op: bpy.types.Operator, context: bpy.types.Context, default_name: str = ""
) -> set[str]:
    """Open the file browser for ``op.filepath`` unless it is set already (then just execute)."""
    if op.filepath:
        return op.execute(context)
    if default_name:
        op.filepath = default_name
    context.window_manager.fileselect_add(op)
    return {"RUNNING_MODAL"}
