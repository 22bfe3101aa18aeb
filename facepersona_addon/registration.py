# SPDX-License-Identifier: GPL-3.0-or-later
"""One ordered list of classes; PropertyGroups before the classes that point at them."""

from __future__ import annotations

import logging

import bpy

from . import preferences, props
from .animation import ops as animation_ops
from .persona import ops as persona_ops
from .ui import panel

log = logging.getLogger(__name__)

CLASSES: tuple[type, ...] = (
    preferences.FacePersonaPreferences,
    props.FacePersonaScenePropertyGroup,
    *persona_ops.CLASSES,
    *animation_ops.CLASSES,
    *panel.CLASSES,
)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.facepersona = bpy.props.PointerProperty(type=props.FacePersonaScenePropertyGroup)


def unregister() -> None:
    if hasattr(bpy.types.Scene, "facepersona"):
        del bpy.types.Scene.facepersona
    for cls in reversed(CLASSES):
        try:
            bpy.utils.unregister_class(cls)
        except RuntimeError:
            log.exception("could not unregister %s", cls.__name__)
