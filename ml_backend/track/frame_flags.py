"""Frames whose tracking is doubtful, flagged one by one with the reason.

The front end returns landmarks on almost any face it finds, so a frame can be tracked and
still be wrong.  :func:`frame_flags` names what the image or the track says about each frame:

* ``no face``: the front end found none (profiles past its range, the face out of frame); the
  motion holds the last tracked pose and weights there;
* ``dark``: the face crop's mean gray level is below :data:`DARK_LEVEL` (a real clip filmed
  indoors in dim light sits at 0.25-0.35; at 0.12 x its brightness Katie Hill's speech read
  jawOpen 0.04 instead of 0.25-0.38 and her blinks stayed under 0.62);
* ``turned``: the head's yaw exceeds :data:`TURNED_DEG` (the far side of the face is guessed).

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

NO_FACE = "no face"
DARK = "dark"
TURNED = "turned"
DARK_LEVEL = 0.15
"""Mean gray level (0-1) of the crop's central face region under which a frame is dark."""
TURNED_DEG = 45.0
"""|yaw| in degrees past which the far half of the face is out of view."""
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
        analysis: the loaded analysis (crops, frame indices).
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
        if reasons:
            flags[int(analysis.frame_indices[position])] = reasons
    return {f: tuple(flags[f]) for f in sorted(flags)}


def describe(flags: dict[int, tuple[str, ...]]) -> list[str]:
    """One note per image reason (``no face`` has its own note): how many frames, and which."""
    notes = []
    for reason in (DARK, TURNED):
        frames = [f for f, reasons in flags.items() if reason in reasons]
        if frames:
            notes.append(
                f"{len(frames)} {reason} frames ({frame_ranges(frames)}): their expressions are doubtful"
            )
    return notes
