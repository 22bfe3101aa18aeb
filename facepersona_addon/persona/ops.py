# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators that create face objects."""

from __future__ import annotations

import bpy

from ..reporting import invoke_file_browser, run_operator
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


class FACEPERSONA_OT_build_persona(bpy.types.Operator):
    """Build a persona file into a new object: personalized shape keys, UVs and the dynamic-albedo material"""

    bl_idname = "facepersona.build_persona"
    bl_label = "Build Persona"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Persona", subtype="FILE_PATH")  # type: ignore[valid-type]
    filter_glob: bpy.props.StringProperty(default="*.persona;*.fpersona;*.zip", options={"HIDDEN"})  # type: ignore[valid-type]
    object_name: bpy.props.StringProperty(name="Name", default="Persona")  # type: ignore[valid-type]

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return invoke_file_browser(self, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        def body() -> None:
            from ml_backend.formats import persona as persona_format

            persona = persona_format.load(bpy.path.abspath(self.filepath))
            obj = build.build_persona_object(context, persona, self.object_name)
            for other in context.selected_objects:
                other.select_set(False)
            obj.select_set(True)
            context.view_layer.objects.active = obj
            self.report(
                {"INFO"},
                f"Built {obj.name}: {persona.num_vertices} vertices, {persona.num_blendshapes} shape keys, "
                f"{len(persona.albedo_dynamic.items())} dynamic albedo maps",
            )

        return run_operator(self, body)


CLASSES: tuple[type, ...] = (FACEPERSONA_OT_add_template_face, FACEPERSONA_OT_build_persona)
