# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender 5 slotted actions written in bulk (``keyframe_points.add`` + ``foreach_set``).

A new action is always created (never an existing one overwritten): one
layer, one keyframe strip, one slot for the animated ID, one channelbag.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import bpy
import numpy as np

from . import drivers

INTERPOLATION_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value
LAYER_NAME = "FacePersona"


def unique_action_name(base: str) -> str:
    if bpy.data.actions.get(base) is None:
        return base
    index = 1
    while bpy.data.actions.get(f"{base}.{index:03d}") is not None:
        index += 1
    return f"{base}.{index:03d}"


def new_action(
    name: str, id_type: str, slot_name: str
) -> tuple[bpy.types.Action, bpy.types.ActionSlot, bpy.types.ActionChannelbag]:
    """A fresh action with one slot of ``id_type`` ('KEY', 'OBJECT') and its channelbag."""
    action = bpy.data.actions.new(unique_action_name(name))
    slot = action.slots.new(id_type=id_type, name=slot_name)
    layer = action.layers.new(LAYER_NAME)
    strip = layer.strips.new(type="KEYFRAME")
    channelbag = strip.channelbag(slot, ensure=True)
    return action, slot, channelbag


def write_fcurve(
    channelbag: bpy.types.ActionChannelbag,
    data_path: str,
    frames: np.ndarray,
    values: np.ndarray,
    index: int = 0,
    group: str | None = None,
) -> bpy.types.FCurve:
    """One F-curve with a key per frame, linear interpolation. frames, values: (T,)."""
    fcurve = channelbag.fcurves.new(data_path, index=index)
    if group:
        fcurve.group = channelbag.groups.get(group) or channelbag.groups.new(group)
    count = len(frames)
    fcurve.keyframe_points.add(count)
    co = np.empty(2 * count, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    fcurve.keyframe_points.foreach_set("co", co)
    fcurve.keyframe_points.foreach_set("interpolation", np.full(count, INTERPOLATION_LINEAR, dtype=np.int32))
    fcurve.update()
    return fcurve


def assign(id_block: bpy.types.ID, action: bpy.types.Action, slot: bpy.types.ActionSlot) -> None:
    """Make ``action``/``slot`` the active animation of ``id_block`` (the previous action stays in the file)."""
    if id_block.animation_data is None:
        id_block.animation_data_create()
    previous = id_block.animation_data.action
    if previous is not None:
        previous.use_fake_user = True  # the artist's action survives save even with no user left
    id_block.animation_data.action = action
    id_block.animation_data.action_slot = slot


def write_shape_key_action(
    key: bpy.types.Key, channels: Mapping[str, np.ndarray], frames: np.ndarray, name: str
) -> bpy.types.Action:
    """A new action on a Key datablock: shape key name -> (T,) values at the given (T,) frames."""
    missing = [n for n in channels if n not in key.key_blocks]
    if missing:
        raise ValueError(f"shape keys not found on {key.user.name!r}: {missing}")
    action, slot, channelbag = new_action(name, "KEY", key.user.name)
    for shape_name, values in channels.items():
        write_fcurve(channelbag, drivers.shape_key_path(shape_name), frames, values, group="Shape Keys")
    assign(key, action, slot)
    return action


def write_rotation_action(
    target: bpy.types.Object,
    rotation: np.ndarray,
    frames: np.ndarray,
    name: str,
    bone: str | None = None,
    translation: np.ndarray | None = None,
) -> bpy.types.Action:
    """A new action with head rotation (T, 3) Euler XYZ radians on an object or one of its pose bones.

    ``translation`` (T, 3) meters, when given, keys the location the same way.
    """
    action, slot, channelbag = new_action(name, "OBJECT", target.name)
    prefix = "" if bone is None else f'pose.bones["{bone}"].'
    if bone is not None:
        target.pose.bones[bone].rotation_mode = "XYZ"
    else:
        target.rotation_mode = "XYZ"
    for axis in range(3):
        write_fcurve(
            channelbag, prefix + "rotation_euler", frames, rotation[:, axis], index=axis, group="Head"
        )
        if translation is not None:
            write_fcurve(
                channelbag, prefix + "location", frames, translation[:, axis], index=axis, group="Head"
            )
    assign(target, action, slot)
    return action


def fcurve_values(fcurve: bpy.types.FCurve, frames: np.ndarray) -> np.ndarray:
    """(T,) values of an F-curve at ``frames``: read straight from the keys when they sit on those frames."""
    count = len(fcurve.keyframe_points)
    if count == len(frames):
        co = np.empty(2 * count, dtype=np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        if np.array_equal(co[0::2], np.asarray(frames, dtype=np.float32)):
            return co[1::2]
    return np.array([fcurve.evaluate(float(f)) for f in frames], dtype=np.float32)


def sample_fcurves(
    action: bpy.types.Action,
    slot: bpy.types.ActionSlot,
    data_paths: Sequence[str],
    frames: np.ndarray,
    index: int = 0,
) -> np.ndarray:
    """(T, len(data_paths)) values of the action's F-curves evaluated at ``frames`` (0 where absent)."""
    channelbag = (
        action.layers[0].strips[0].channelbag(slot) if action.layers and action.layers[0].strips else None
    )
    out = np.zeros((len(frames), len(data_paths)), dtype=np.float32)
    if channelbag is None:
        return out
    for column, path in enumerate(data_paths):
        fcurve = channelbag.fcurves.find(path, index=index)
        if fcurve is not None:
            out[:, column] = fcurve_values(fcurve, frames)
    return out
