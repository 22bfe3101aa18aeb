# SPDX-License-Identifier: GPL-3.0-or-later
"""All scene-level FacePersona settings hang on one pointer: ``Scene.facepersona``."""

from __future__ import annotations

import bpy


class FacePersonaScenePropertyGroup(bpy.types.PropertyGroup):
    persona_path: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Persona",
        description="A persona file (.fpersona) to build into the scene",
        subtype="FILE_PATH",
        default="",
    )
