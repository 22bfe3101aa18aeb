"""Frames whose tracking is doubtful, flagged one by one with the reason.

The front end returns landmarks on almost any face it finds, so a frame can be tracked and
still be wrong.  :func:`frame_flags` names what the image or the track says about each frame:

* ``no face``: the front end found none (profiles past its range, the face out of frame); the
  motion holds the last tracked pose and weights there;
* ``dark``: the face crop's mean gray level is below :data:`DARK_LEVEL` (a real clip filmed
  indoors in dim light sits at 0.25-0.35; at 0.12 x its brightness Katie Hill's speech read
  jawOpen 0.04 instead of 0.25-0.38 and her blinks stayed under 0.62);
* ``turned``: the head's yaw exceeds :data:`TURNED_DEG` (the far side of the face is guessed);
* ``small face``: the face spans less than :data:`~ml_backend.video.quality.TINY_FACE_PX`,
  where the landmark error is at least twice that of a well-resolved face.

Not flagged, because nothing measured here tells them apart from good frames:

* a hand or an object over the mouth: the landmark model draws a closed mouth under it and the
  solve fits it about as well (landmark NME 0.021 against 0.017 on the same clip);
* motion blur: the crop's detail outside the eyes falls as much from a grin to a neutral face
  (0.28-0.32 of the clip's median on two sharp real clips) as under a 25 px blur (0.42).  The
  photometric blink still skips its worst frames (:data:`.gaze.BLUR_GUARD`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..video.frames import frame_ranges
from ..video.quality import TINY_FACE_PX

NO_FACE = "no face"
DARK = "dark"
TURNED = "turned"
SMALL = "small face"
DARK_LEVEL = 0.15
"""Mean gray level (0-1) of the crop's central face region under which a frame is dark."""
TURNED_DEG = 45.0
"""|yaw| in degrees past which the far half of the face is out of view."""
MAX_HELD_LISTED = 8
"""Gaps of faceless frames listed one by one in describe_held's note."""
FACE_REGION = (slice(60, 170), slice(50, 174))
"""Rows and columns of the 224 px crop that hold the eyes, nose and mouth."""


def crop_level(crop_u8: np.ndarray) -> float:
    """Mean gray level in [0, 1] of a crop's :data:`FACE_REGION`."""
    return float(np.asarray(crop_u8)[FACE_REGION].mean() / 255.0)


def frame_flags(
    analysis: Any, positions: np.ndarray, yaw_rad: np.ndarray, skipped: list[int]
) -> dict[int, tuple[str, ...]]:
    """Source frame -> reasons, for every doubtful frame.

    Args:
        analysis: the loaded analysis (crops, face extents, frame indices).
        positions: (T,) analysis positions tracked; yaw_rad: (T,) their head yaw.
        skipped: source frames without a face.
    """
    flags: dict[int, list[str]] = {int(f): [NO_FACE] for f in skipped}
    for i, position in enumerate(positions):
        reasons = []
        if crop_level(analysis.crops[position]) < DARK_LEVEL:
            reasons.append(DARK)
        if abs(float(np.degrees(yaw_rad[i]))) > TURNED_DEG:
            reasons.append(TURNED)
        if analysis.face_extent[position] < TINY_FACE_PX:
            reasons.append(SMALL)
        if reasons:
            flags[int(analysis.frame_indices[position])] = reasons
    return {f: tuple(flags[f]) for f in sorted(flags)}


def describe(flags: dict[int, tuple[str, ...]]) -> list[str]:
    """One note per image reason (``no face`` has its own note): how many frames, and which."""
    notes = []
    for reason in (DARK, TURNED, SMALL):
        frames = [f for f, reasons in flags.items() if reason in reasons]
        if frames:
            notes.append(
                f"{len(frames)} {reason} frames ({frame_ranges(frames)}): their expressions are doubtful"
            )
    return notes


def describe_held(tracked: np.ndarray, all_frames: np.ndarray) -> str:
    """Which faceless frames took which tracked frame's values (pipeline.hold_missing_frames):
    those before the first face take the first tracked frame's, the others the last one before.

    ``tracked`` (T,), ``all_frames`` (N,): sorted source frame numbers."""
    tracked = np.asarray(tracked, np.int64)
    missing = np.setdiff1d(np.asarray(all_frames, np.int64), tracked)
    before = missing[missing < tracked[0]]
    parts = []
    if len(before):
        parts.append(
            f"{frame_ranges(before.tolist())} (before the first face) take frame {int(tracked[0])}'s"
        )
    later = missing[missing > tracked[0]]
    if len(later):
        sources = tracked[np.searchsorted(tracked, later, side="right") - 1]
        held = [
            f"{frame_ranges(later[sources == s].tolist())} hold frame {int(s)}'s" for s in np.unique(sources)
        ]
        shown = held[:MAX_HELD_LISTED] + (
            [f"{len(held) - MAX_HELD_LISTED} more gaps"] if len(held) > MAX_HELD_LISTED else []
        )
        parts.append(", ".join(shown))
    return f"{len(missing)} frames without a face take the pose and weights of a tracked one: " + "; ".join(
        parts
    )
