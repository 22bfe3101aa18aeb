# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender 5 slotted actions written in bulk (``keyframe_points.add`` + ``foreach_set``).

A new action is always created (never an existing one overwritten): one layer (Blender 5.2
allows no second one), one keyframe strip, one slot for the animated ID, one channelbag.  When
the ID already plays an action, the new action starts as a copy of that action's slot (every
F-curve, with its keys, handles, modifiers and groups) minus the channels being written, so
the artist's other animation keeps playing; the artist's action itself is left untouched and
keeps a fake user.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence

import bpy
import numpy as np

from ..animation import head_rotation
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


def _channelbag(action: bpy.types.Action, slot: bpy.types.ActionSlot) -> bpy.types.ActionChannelbag:
    """The channelbag of ``slot`` in the action's one keyframe strip (layer and strip made if missing)."""
    layer = action.layers[0] if action.layers else action.layers.new(LAYER_NAME)
    strip = layer.strips[0] if layer.strips else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def derived_action(
    id_block: bpy.types.ID, name: str, id_type: str, slot_name: str, replaced: Collection[tuple[str, int]]
) -> tuple[bpy.types.Action, bpy.types.ActionSlot, bpy.types.ActionChannelbag]:
    """A new action for ``id_block`` that keeps what it plays now.

    With no active action: a fresh one (:func:`new_action`).  Otherwise a copy of the active action
    holding only the ID's slot, with the F-curves ``replaced`` ((data path, array index) pairs)
    removed so the caller can write them; the active action is not modified.
    """
    anim = id_block.animation_data
    previous = anim.action if anim is not None else None
    if previous is None:
        return new_action(name, id_type, slot_name)
    unique = unique_action_name(name)
    action = previous.copy()
    action.name = unique
    action.use_fake_user = False
    identifier = anim.action_slot.identifier if anim.action_slot is not None else None
    slot = next((s for s in action.slots if s.identifier == identifier), None)
    for other in [s for s in action.slots if s != slot]:
        action.slots.remove(other)
    if slot is None:
        slot = action.slots.new(id_type=id_type, name=slot_name)
    channelbag = _channelbag(action, slot)
    for fcurve in [f for f in channelbag.fcurves if (f.data_path, f.array_index) in replaced]:
        channelbag.fcurves.remove(fcurve)
    return action, slot, channelbag


def write_shape_key_action(
    key: bpy.types.Key, channels: Mapping[str, np.ndarray], frames: np.ndarray, name: str
) -> bpy.types.Action:
    """A new action on a Key datablock: shape key name -> (T,) values at the given (T,) frames.

    Shape keys the Key's current action animates and ``channels`` does not keep their F-curves."""
    missing = [n for n in channels if n not in key.key_blocks]
    if missing:
        raise ValueError(f"shape keys not found on {key.user.name!r}: {missing}")
    paths = {drivers.shape_key_path(n): n for n in channels}
    action, slot, channelbag = derived_action(key, name, "KEY", key.user.name, {(p, 0) for p in paths})
    for path, shape_name in paths.items():
        write_fcurve(channelbag, path, frames, channels[shape_name], group="Shape Keys")
    assign(key, action, slot)
    return action


def write_rotation_action(
    target: bpy.types.Object,
    rotation: np.ndarray,
    frames: np.ndarray,
    name: str,
    bone: str | None = None,
) -> bpy.types.Action:
    """A new action with head rotation (T, 3) Euler XYZ radians on an object or one of its pose bones.

    The keys are written in the object's (or bone's) own ``rotation_mode``, which is left as it
    is; every other F-curve of the object's current action (location, other bones, custom
    properties) is carried into the new action.
    """
    owner = target if bone is None else target.pose.bones[bone]
    mode = owner.rotation_mode
    values = head_rotation.mode_values(rotation, mode)
    prefix = "" if bone is None else f'pose.bones["{bone}"].'
    path = prefix + head_rotation.data_path(mode)
    replaced = {(path, axis) for axis in range(values.shape[1])}
    action, slot, channelbag = derived_action(target, name, "OBJECT", target.name, replaced)
    for axis in range(values.shape[1]):
        write_fcurve(channelbag, path, frames, values[:, axis], index=axis, group="Head")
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
