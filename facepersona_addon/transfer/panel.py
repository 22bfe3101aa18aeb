# SPDX-License-Identifier: GPL-3.0-or-later
"""Generate Shape Keys and the albedo-transfer options, drawn inside the Retarget panel."""

from __future__ import annotations

import bpy


def draw_transfer(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    """ "Carry Albedo" checkbox; when ticked, the transfer options and the Transfer Albedo button."""
    scene = context.scene
    settings = getattr(scene, "facepersona_transfer", None)
    if settings is None:
        return
    props = scene.facepersona
    target = props.retarget_target
    keys = layout.row()
    keys.enabled = target is not None
    keys_op = keys.operator("facepersona.generate_shape_keys", icon="SHAPEKEY_DATA")
    keys_op.target_name = target.name if target is not None else ""
    keys_op.source_name = props.retarget_source.name if props.retarget_source is not None else ""
    keys_op.persona_path = "" if props.retarget_source is not None else props.persona_path
    layout.prop(settings, "carry_albedo")
    if not settings.carry_albedo:
        return
    column = layout.column()
    column.prop(settings, "uv_mode")
    column.prop(settings, "resolution")
    column.prop(settings, "replace_material")
    row = column.row()
    row.enabled = target is not None and (props.retarget_source is not None or bool(props.persona_path))
    op = row.operator("facepersona.transfer_albedo", icon="TEXTURE")
    op.source_name = props.retarget_source.name if props.retarget_source is not None else ""
    op.persona_path = "" if props.retarget_source is not None else props.persona_path
    op.target_name = target.name if target is not None else ""
    op.preset_path = props.preset_path
    op.uv_mode = settings.uv_mode
    op.resolution = settings.resolution
    op.replace_material = settings.replace_material
    atlas = column.row()
    atlas.enabled = target is not None
    atlas_op = atlas.operator("facepersona.generate_uv_atlas", icon="UV")
    atlas_op.target_name = target.name if target is not None else ""
