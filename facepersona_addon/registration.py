# SPDX-License-Identifier: GPL-3.0-or-later
"""One ordered list of classes; PropertyGroups before the classes that point at them."""

from __future__ import annotations

import logging

import bpy

from . import preferences, props
from .animation import ops as animation_ops
from .capture import ops as capture_ops
from .persona import ops as persona_ops
from .transfer import ops as transfer_ops
from .transfer import shape_keys_ops
from .ui import panel

log = logging.getLogger(__name__)

CLI_COMMAND = "facepersona"
"""``blender -b -c facepersona <verb> ...``"""

CLASSES: tuple[type, ...] = (
    preferences.FacePersonaPreferences,
    props.FacePersonaScenePropertyGroup,
    *capture_ops.CLASSES,
    *persona_ops.CLASSES,
    *animation_ops.CLASSES,
    *transfer_ops.CLASSES,
    *shape_keys_ops.CLASSES,
    *panel.CLASSES,
)


_cli_handles: list[object] = []


def register() -> None:
    from . import batch

    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.facepersona = bpy.props.PointerProperty(type=props.FacePersonaScenePropertyGroup)
    _cli_handles.append(bpy.utils.register_cli_command(CLI_COMMAND, batch.cli_command))


def unregister() -> None:
    while _cli_handles:
        bpy.utils.unregister_cli_command(_cli_handles.pop())
    if hasattr(bpy.types.Scene, "facepersona"):
        del bpy.types.Scene.facepersona
    for cls in reversed(CLASSES):
        try:
            bpy.utils.unregister_class(cls)
        except RuntimeError:
            log.exception("could not unregister %s", cls.__name__)
