# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators that create face objects."""

from __future__ import annotations

import bpy

from ..reporting import run_operator
from . import build


class FACEPERSONA_OT_add_template_face(bpy.types.Operator):
    """Add the generic template face (56 ARKit-style shape keys) as a new object"""

    bl_idname = "facepersona.add_template_face"
    bl_label = "Add Template Face"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        def body() -> None:
            from ml_backend import template

            face = template.load()
            obj = build.build_face_object(
                context, "FaceTemplate", face.neutral, face.faces, face.uv, face.names, face.blendshapes
            )
            for other in context.selected_objects:
                other.select_set(False)
            obj.select_set(True)
            context.view_layer.objects.active = obj
            self.report(
                {"INFO"}, f"Added {obj.name}: {len(face.neutral)} vertices, {len(face.names)} shape keys"
            )

        return run_operator(self, body)


CLASSES: tuple[type, ...] = (FACEPERSONA_OT_add_template_face,)
