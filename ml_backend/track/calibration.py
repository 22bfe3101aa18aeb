"""Neutral calibration: make a chosen neutral frame read as weight 0 (and, optionally, as the rest pose).

Trackers read a relaxed face as a little smile or squint; ARKit apps and MediaPipe users
calibrate against a neutral frame.  With neutral weights ``n``, each channel is remapped as
``w' = clip((w - n) / (1 - n), 0, 1)``: the neutral frame reads 0 and a full expression still
reaches 1.  The neutral frame is user-picked (a source frame index) or ``"auto"``: the frame
whose weights sum lowest (the most relaxed face the tracker saw).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

FULL_RANGE_FLOOR = 0.05
"""Keep ``1 - n`` at least this large, so a channel stuck high in the neutral frame cannot blow up."""


def neutral_position(weights: np.ndarray, frames: np.ndarray, neutral: int | str) -> int:
    """Position in ``frames (T,)`` of the neutral frame (``"auto"`` or a source frame index)."""
    if isinstance(neutral, str):
        if neutral != "auto":
            raise InputError(f"neutral frame must be 'auto' or a frame number, got {neutral!r}")
        return int(np.argmin(np.asarray(weights).sum(axis=1)))
    hits = np.flatnonzero(np.asarray(frames) == int(neutral))
    if hits.size == 0:
        raise InputError(
            f"neutral frame {neutral} has no tracked face; pick a frame where the face is visible "
            f"(tracked frames: {int(frames[0])}..{int(frames[-1])}) or use 'auto'"
        )
    return int(hits[0])


def calibrate_weights(weights: np.ndarray, neutral_weights: np.ndarray) -> np.ndarray:
    """``(T, K)`` weights remapped so ``neutral_weights (K,)`` reads 0 (module docstring)."""
    w = np.asarray(weights, dtype=np.float64)
    n = np.clip(np.asarray(neutral_weights, dtype=np.float64), 0.0, 1.0 - FULL_RANGE_FLOOR)
    return np.clip((w - n) / (1.0 - n), 0.0, 1.0)
