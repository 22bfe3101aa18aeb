# SPDX-License-Identifier: GPL-3.0-or-later
"""The "FacePersona" tab of the 3D Viewport sidebar, sections in the order of the workflow."""

from __future__ import annotations

import bpy

CATEGORY = "FacePersona"


class FACEPERSONA_PT_main(bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_main"
    bl_label = "FacePersona"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        column = layout.column(align=True)
        column.operator("facepersona.add_template_face", icon="MONKEY")


CLASSES: tuple[type, ...] = (FACEPERSONA_PT_main,)
