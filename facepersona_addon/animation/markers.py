# SPDX-License-Identifier: GPL-3.0-or-later
"""Timeline markers where the tracking is doubtful, so an artist scrubbing the take sees why.

One marker at the first scene frame of each run of consecutive source frames that share their
reasons (``ml_backend.track.frame_flags``: no face, dark, turned).  Markers are named with
:data:`MARKER_PREFIX`; a new take replaces FacePersona's earlier markers and never touches any
other marker of the scene, and *Analyze* with Frames set to markers ignores them.
"""

from __future__ import annotations

import bpy
import numpy as np

from .motion_io import scene_frames

MARKER_PREFIX = "FP doubtful: "


def flag_runs(flags: dict[int, tuple[str, ...]]) -> list[tuple[int, tuple[str, ...]]]:
    """(first source frame, reasons) of each run of consecutive frames with the same reasons."""
    runs: list[tuple[int, tuple[str, ...]]] = []
    previous: tuple[int, tuple[str, ...]] | None = None
    for frame in sorted(flags):
        reasons = tuple(flags[frame])
        if previous is None or frame != previous[0] + 1 or reasons != previous[1]:
            runs.append((frame, reasons))
        previous = (frame, reasons)
    return runs


def mark_doubtful_frames(
    scene: bpy.types.Scene, flags: dict[int, tuple[str, ...]], first_frame: int, fps: float
) -> int:
    """Replace FacePersona's doubtful-frame markers of ``scene`` with those of ``flags`` (source
    frame -> reasons; the take's first source frame ``first_frame`` lands on the scene's start
    frame, at the take's ``fps``).  Returns how many markers were added."""
    for marker in [m for m in scene.timeline_markers if m.name.startswith(MARKER_PREFIX)]:
        scene.timeline_markers.remove(marker)
    runs = flag_runs(flags)
    frames = scene_frames(scene, np.array([first_frame, *(f for f, _ in runs)]), fps)[1:]
    for (_, reasons), frame in zip(runs, frames, strict=True):
        scene.timeline_markers.new(MARKER_PREFIX + ", ".join(reasons), frame=round(float(frame)))
    return len(runs)
