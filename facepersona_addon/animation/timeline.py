# SPDX-License-Identifier: GPL-3.0-or-later
"""The take fits the timeline: keys on whole scene frames, the frame range covering the take.

Two ways, chosen in the scene's FacePersona settings (``timeline_fit``) or per operator:

* ``MATCH_SCENE`` (default): the scene takes the clip's rate (``fps`` + ``fps_base`` for
  fractional rates such as 29.97 = 30 / 1.001) and its frame range becomes the take's
  (``frame_start`` kept, ``frame_end`` at the last key); each source frame is one scene frame.
* ``RESAMPLE``: the scene keeps its rate; the motion is resampled to it (weights, translation
  and lighting linearly, head and eye rotation along the shortest arc between quaternions) and
  the frame range is extended when it ends before the take.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import numpy as np

from . import head_rotation

MATCH_SCENE = "MATCH_SCENE"
RESAMPLE = "RESAMPLE"
FIT_ITEMS = (
    (MATCH_SCENE, "Match Scene to Clip", "Set the scene's frame rate and frame range to the take's"),
    (
        RESAMPLE,
        "Keep Scene Rate",
        "Resample the take to the scene's frame rate; extend the frame range to cover it",
    ),
)
"""``EnumProperty`` items of the timeline choice (scene setting and operator option)."""
DEFAULT_FIT = MATCH_SCENE
SETTING = "timeline_fit"
"""Name of the choice on ``Scene.facepersona`` and on the operators that apply a motion."""

RATE_TOLERANCE = 1e-3
"""Rates closer than this (frames per second) are the same rate; an fps this close to a whole
number is that whole number with ``fps_base`` 1."""
RATE_DECIMALS = 3
"""Decimals of a frame rate in reports (29.97, 23.976)."""


@dataclass(frozen=True)
class FittedTake:
    """A motion placed on the scene's timeline."""

    motion: object
    """The motion whose frames the keys hold (resampled to the scene's rate in RESAMPLE mode)."""
    frames: np.ndarray
    """(T,) float32 whole scene frames, one per motion frame, the first at ``scene.frame_start``."""
    summary: str
    """What was changed, e.g. ``scene set to 25 fps, frames 1-352``."""


def scene_rate(scene: bpy.types.Scene) -> float:
    """The scene's frames per second (``fps / fps_base``)."""
    return scene.render.fps / scene.render.fps_base


def rate_settings(fps: float) -> tuple[int, float]:
    """(``render.fps``, ``render.fps_base``) for ``fps``: (25, 1.0); 29.97 -> (30, 30 / 29.97)."""
    whole = round(fps)
    if whole >= 1 and abs(fps - whole) < RATE_TOLERANCE:
        return whole, 1.0
    ceiling = max(1, math.ceil(fps))
    return ceiling, ceiling / fps


def format_rate(fps: float) -> str:
    """``25.0`` -> ``"25"``, ``29.97002997`` -> ``"29.97"``."""
    return f"{round(fps, RATE_DECIMALS):g}"


def chosen_fit(scene: bpy.types.Scene, requested: str | None = None) -> str:
    """The timeline choice: ``requested`` (remembered in the scene's settings), else the scene's."""
    settings = getattr(scene, "facepersona", None)
    if requested:
        if settings is not None:
            setattr(settings, SETTING, requested)
        return requested
    return getattr(settings, SETTING, DEFAULT_FIT) if settings is not None else DEFAULT_FIT


def fit_property() -> bpy.props.EnumProperty:
    """The operators' timeline option; left unset, the scene's choice holds, set, it is remembered."""
    return bpy.props.EnumProperty(
        name="Timeline",
        description="How the take fits the timeline (default: the scene's FacePersona setting, which "
        "a choice made here replaces)",
        items=FIT_ITEMS,
        default=DEFAULT_FIT,
    )


def operator_fit(op: bpy.types.Operator) -> str | None:
    """The operator's timeline option when the caller set it, else None (the scene's choice holds)."""
    return getattr(op, SETTING) if op.properties.is_property_set(SETTING) else None


def _lerp(times: np.ndarray, values: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    """(N, ...) linear interpolation of ``values`` (T, ...) at ``times`` (T,); held beyond the ends."""
    flat = np.asarray(values, np.float64).reshape(len(times), -1)
    if len(times) == 1:
        out = np.repeat(flat, len(new_times), axis=0)
    else:
        position = np.interp(new_times, times, np.arange(len(times), dtype=np.float64))
        lower = np.clip(np.floor(position).astype(np.int64), 0, len(times) - 2)
        fraction = (position - lower)[:, None]
        out = flat[lower] * (1.0 - fraction) + flat[lower + 1] * fraction
    return out.reshape((len(new_times), *np.shape(values)[1:]))


def resample_motion(motion: object, fps: float) -> object:
    """``motion`` at ``fps`` over the same span: frame k at k / fps seconds after the first frame.

    The last source frame lands on its nearest whole frame at the new rate (later samples hold
    its values).  Rotations go along the shortest arc, everything else linearly."""
    from ml_backend.formats.motion import Motion

    times = (motion.frames - motion.frames[0]) / motion.fps
    count = round(float(times[-1]) * fps) + 1
    new_times = np.arange(count, dtype=np.float64) / fps
    eyes = motion.eye_rotation
    if eyes is not None:
        eyes = np.stack([head_rotation.slerp_euler(times, eyes[:, e], new_times) for e in range(2)], axis=1)
    return Motion(
        names=motion.names,
        weights=_lerp(times, motion.weights, new_times),
        rotation=head_rotation.slerp_euler(times, motion.rotation, new_times),
        translation=_lerp(times, motion.translation, new_times),
        sh=_lerp(times, motion.sh, new_times),
        fps=float(fps),
        frames=np.arange(count, dtype=np.int64),
        eye_rotation=eyes,
    )


def _on_scene(scene: bpy.types.Scene, motion: object) -> np.ndarray:
    """Whole scene frames of ``motion``'s frames, one scene frame per source frame."""
    return (scene.frame_start + (motion.frames - motion.frames[0])).astype(np.float32)


def match_scene(scene: bpy.types.Scene, motion: object) -> FittedTake:
    """Set the scene's rate to the take's and its frame range to the take's frames."""
    scene.render.fps, scene.render.fps_base = rate_settings(motion.fps)
    frames = _on_scene(scene, motion)
    scene.frame_end = int(frames[-1])
    summary = (
        f"scene set to {format_rate(scene_rate(scene))} fps, frames {scene.frame_start}-{scene.frame_end}"
    )
    return FittedTake(motion, frames, summary)


def keep_scene_rate(scene: bpy.types.Scene, motion: object) -> FittedTake:
    """Resample the take to the scene's rate (when it differs); extend the frame range to cover it."""
    rate = scene_rate(scene)
    parts = [f"scene kept at {format_rate(rate)} fps"]
    if abs(rate - motion.fps) >= RATE_TOLERANCE:
        before = motion
        motion = resample_motion(motion, rate)
        parts.append(
            f"motion resampled from {format_rate(before.fps)} fps ({before.num_frames} frames) "
            f"to {motion.num_frames} frames"
        )
    frames = _on_scene(scene, motion)
    if scene.frame_end < frames[-1]:
        scene.frame_end = int(frames[-1])
        parts.append(f"frames extended to {scene.frame_start}-{scene.frame_end}")
    return FittedTake(motion, frames, ", ".join(parts))


def fit_take(scene: bpy.types.Scene, motion: object, mode: str = DEFAULT_FIT) -> FittedTake:
    """Place ``motion`` on ``scene``'s timeline by ``mode`` (MATCH_SCENE or RESAMPLE)."""
    from ml_backend.errors import InputError

    if mode == MATCH_SCENE:
        return match_scene(scene, motion)
    if mode == RESAMPLE:
        return keep_scene_rate(scene, motion)
    raise InputError(f"timeline fit {mode!r} is unknown; choose {MATCH_SCENE} or {RESAMPLE}")
