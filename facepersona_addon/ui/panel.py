# SPDX-License-Identifier: GPL-3.0-or-later
"""The "FacePersona" tab of the 3D Viewport sidebar, sections in the order of the workflow."""

from __future__ import annotations

import bpy

from ..transfer.panel import draw_transfer

CATEGORY = "FacePersona"


def settings(context: bpy.types.Context) -> bpy.types.PropertyGroup:
    return context.scene.facepersona


class _Section:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY


class FACEPERSONA_PT_main(_Section, bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_main"
    bl_label = "FacePersona"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.operator("facepersona.add_template_face", icon="MONKEY")


class FACEPERSONA_PT_source(_Section, bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_source"
    bl_label = "Source"
    bl_parent_id = "FACEPERSONA_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        props = settings(context)
        layout = self.layout
        layout.prop(props, "source_kind", expand=True)
        if props.source_kind == "FILE":
            layout.prop(props, "source_path")
        elif props.source_kind == "FOLDER":
            layout.prop(props, "source_folder")
        else:
            layout.prop(props, "source_clip")
        layout.prop(props, "frame_mode")
        if props.frame_mode == "AUTO":
            layout.prop(props, "frame_count")
        elif props.frame_mode == "RANGE":
            row = layout.row(align=True)
            row.prop(props, "frame_start")
            row.prop(props, "frame_end")
            row.prop(props, "frame_step")
        layout.prop(props, "mirrored")
        layout.prop(props, "workdir")
        layout.operator("facepersona.analyze", icon="VIEWZOOM")
        if props.analysis_summary:
            layout.label(text=props.analysis_summary, icon="INFO")
        if props.analysis_views_narrow:
            layout.label(text="Turn the head slowly left and right for a personal shape", icon="ERROR")


class FACEPERSONA_PT_persona(_Section, bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_persona"
    bl_label = "Persona"
    bl_parent_id = "FACEPERSONA_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        props = settings(context)
        layout = self.layout
        row = layout.row(align=True)
        row.operator("facepersona.personalize", icon="USER")
        row.operator("facepersona.train_personalization", icon="MOD_DYNAMICPAINT")
        layout.separator()
        layout.prop(props, "persona_path")
        op = layout.operator("facepersona.build_persona", icon="IMPORT")
        op.filepath = props.persona_path


class FACEPERSONA_PT_animation(_Section, bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_animation"
    bl_label = "Animation"
    bl_parent_id = "FACEPERSONA_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        props = settings(context)
        layout = self.layout
        layout.prop(props, "video_neutral")
        layout.prop(props, "timeline_fit")
        op = layout.operator("facepersona.track", icon="TRACKER")
        op.head_bone = props.head_bone
        op.video_neutral = props.video_neutral
        layout.operator("facepersona.preview_tracking", icon="SEQUENCE")
        layout.separator()
        layout.prop(props, "motion_path")
        layout.prop(props, "head_bone")
        op = layout.operator("facepersona.apply_motion", icon="ACTION")
        op.filepath = props.motion_path
        op.head_bone = props.head_bone
        op.preset_path = props.preset_path
        layout.operator("facepersona.export_livelink", icon="EXPORT")


class FACEPERSONA_PT_retarget(_Section, bpy.types.Panel):
    bl_idname = "FACEPERSONA_PT_retarget"
    bl_label = "Retarget"
    bl_parent_id = "FACEPERSONA_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        props = settings(context)
        layout = self.layout
        layout.prop(props, "retarget_source")
        layout.prop(props, "retarget_target")
        layout.prop(props, "preset_path")
        row = layout.row()
        row.enabled = props.retarget_source is not None and props.retarget_target is not None
        op = row.operator("facepersona.retarget", icon="ARROW_LEFTRIGHT")
        if props.retarget_source is not None:
            op.source_name = props.retarget_source.name
        if props.retarget_target is not None:
            op.target_name = props.retarget_target.name
        op.preset_path = props.preset_path
        op.head_bone = props.head_bone
        draw_transfer(layout, context)


CLASSES: tuple[type, ...] = (
    FACEPERSONA_PT_main,
    FACEPERSONA_PT_source,
    FACEPERSONA_PT_persona,
    FACEPERSONA_PT_animation,
    FACEPERSONA_PT_retarget,
)
