# SPDX-License-Identifier: GPL-3.0-or-later
"""Engine ``Motion`` <-> Blender actions, through the bpy-free name matcher."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..blender_io import actions, drivers
from . import head_rotation, timeline

LIVE_LINK_SUFFIX = ".csv"


@dataclass(frozen=True)
class AppliedMotion:
    """What :func:`apply_motion` wrote."""

    shape_action: str
    head_action: str | None
    report: str
    matched: tuple[str, ...]
    unmatched_sources: tuple[str, ...]
    unmatched_targets: tuple[str, ...]
    timeline: str = ""
    """What fitting the take to the timeline changed (:func:`timeline.fit_take`)."""


def load_motion(path: str) -> tuple[object, list[str]]:
    """A Motion from a ``.npz`` motion file or a Live Link Face ``.csv``; returns (motion, warnings)."""
    from ml_backend.errors import InputError
    from ml_backend.formats import livelink, motion

    file = Path(bpy.path.abspath(path))
    if not file.is_file():
        raise InputError(f"motion file {file} does not exist; pick a .npz motion or a Live Link Face .csv")
    warnings: list[str] = []
    if file.suffix.lower() == LIVE_LINK_SUFFIX:
        return livelink.read_csv(file, warnings_out=warnings), warnings
    return motion.load(file), warnings


def shape_key_names(obj: bpy.types.Object) -> list[str]:
    """Names of an object's shape keys, basis excluded."""
    keys = obj.data.shape_keys if obj.type == "MESH" else None
    if keys is None:
        return []
    return [b.name for b in keys.key_blocks if b != keys.reference_key]


def scene_frames(scene: bpy.types.Scene, source_frames: np.ndarray, source_fps: float) -> np.ndarray:
    """Source frame indices at ``source_fps`` -> scene frames, starting at ``scene.frame_start``."""
    scene_fps = scene.render.fps / scene.render.fps_base
    offset = np.asarray(source_frames, dtype=np.float64) - float(source_frames[0])
    return (scene.frame_start + offset * scene_fps / source_fps).astype(np.float32)


def apply_motion(
    context: bpy.types.Context,
    target: bpy.types.Object,
    motion: object,
    action_name: str,
    preset: str | None = None,
    head_bone: str | None = None,
    head: bool = True,
    timeline_fit: str | None = None,
) -> AppliedMotion:
    """Key ``motion`` onto ``target``'s shape keys (matched by name) as new actions.

    Head rotation goes on the object, or on pose bone ``head_bone`` of ``target``'s armature parent,
    in its own rotation mode.  Never overwrites: a new action is created each time, carrying the
    channels of the current one that the motion does not key; the previous one keeps a fake user.
    The take is fitted to the scene's timeline by ``timeline_fit`` (remembered in the scene's
    settings; None: the scene's choice), after every check passed.
    """
    from ml_backend.errors import InputError
    from ml_backend.retarget import match_channels

    targets = shape_key_names(target)
    if not targets:
        raise InputError(f"{target.name!r} has no shape keys; pick a mesh with shape keys to retarget onto")
    result = match_channels(motion.names, targets, preset=bpy.path.abspath(preset) if preset else None)
    if not result.pairs:
        raise InputError(
            f"no channel of the motion matches a shape key of {target.name!r}:\n{result.report()}\n"
            "Add a mapping preset (JSON) to name the pairs"
        )
    owner, bone = head_owner(target, head_bone) if head else (None, None)
    fitted = timeline.fit_take(context.scene, motion, timeline.chosen_fit(context.scene, timeline_fit))
    motion, frames = fitted.motion, fitted.frames
    channels = result.apply(motion.weights)
    shape_action = actions.write_shape_key_action(target.data.shape_keys, channels, frames, action_name)
    head_action = None
    if owner is not None:
        head_action = actions.write_rotation_action(
            owner, np.asarray(motion.rotation), frames, f"{action_name}_head", bone=bone
        ).name
    return AppliedMotion(
        shape_action.name,
        head_action,
        result.report(),
        result.matched_targets,
        result.unmatched_sources,
        result.unmatched_targets,
        fitted.summary,
    )


def head_owner(target: bpy.types.Object, bone: str | None) -> tuple[bpy.types.Object, str | None]:
    """The object that carries head rotation: ``target`` itself, or its armature for a named bone."""
    from ml_backend.errors import InputError

    if not bone:
        return target, None
    armature = target.parent if target.parent is not None and target.parent.type == "ARMATURE" else None
    if armature is None or bone not in armature.pose.bones:
        raise InputError(f"bone {bone!r} not found: {target.name!r} has no armature parent with that bone")
    return armature, bone


def motion_from_object(obj: bpy.types.Object, fps: float | None = None) -> object:
    """Read ``obj``'s active shape-key action (and object rotation) back into a Motion."""
    from ml_backend.errors import InputError
    from ml_backend.formats.motion import SH_COEFFS, Motion

    keys = obj.data.shape_keys if obj.type == "MESH" else None
    anim = keys.animation_data if keys is not None else None
    if anim is None or anim.action is None:
        raise InputError(f"{obj.name!r} has no shape-key animation to read; track or apply a motion first")
    start, end = (round(v) for v in anim.action.frame_range)
    frames = np.arange(start, end + 1)
    names = shape_key_names(obj)
    paths = [drivers.shape_key_path(n) for n in names]
    weights = actions.sample_fcurves(anim.action, anim.action_slot, paths, frames)
    rotation = np.zeros((len(frames), 3), np.float32)
    obj_anim = obj.animation_data
    if obj_anim is not None and obj_anim.action is not None and obj_anim.action_slot is not None:
        rotation = object_rotation(obj, obj_anim.action, obj_anim.action_slot, frames)
    scene = bpy.context.scene
    rate = fps or scene.render.fps / scene.render.fps_base
    return Motion(
        names=tuple(names),
        weights=weights,
        rotation=rotation,
        translation=np.zeros((len(frames), 3), np.float32),
        sh=np.zeros((len(frames), SH_COEFFS), np.float32),
        fps=rate,
        frames=frames - frames[0],
    )


def object_rotation(
    obj: bpy.types.Object, action: bpy.types.Action, slot: bpy.types.ActionSlot, frames: np.ndarray
) -> np.ndarray:
    """(T, 3) Euler XYZ radians of ``obj``'s keyed rotation at ``frames``, read in its rotation mode
    (zeros when the action keys no rotation; components it does not key hold the current value)."""
    mode = obj.rotation_mode
    path = head_rotation.data_path(mode)
    current = np.asarray(getattr(obj, path), dtype=np.float32)
    keyed = [_has_fcurve(action, slot, path, axis) for axis in range(len(current))]
    if not any(keyed):
        return np.zeros((len(frames), 3), np.float32)
    columns = [
        actions.sample_fcurves(action, slot, [path], frames, index=axis)[:, 0]
        if keyed[axis]
        else np.full(len(frames), current[axis], np.float32)
        for axis in range(len(current))
    ]
    return head_rotation.euler_xyz_from_mode(np.stack(columns, axis=1), mode).astype(np.float32)


def _has_fcurve(action: bpy.types.Action, slot: bpy.types.ActionSlot, path: str, index: int) -> bool:
    if not action.layers or not action.layers[0].strips:
        return False
    channelbag = action.layers[0].strips[0].channelbag(slot)
    return channelbag is not None and channelbag.fcurves.find(path, index=index) is not None
