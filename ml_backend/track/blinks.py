"""Blinks the landmarks begin and the image confirms; both eyes blink together.

:func:`confirm_blinks`: on real footage the attention mesh often keeps a closed lid partly open
(Katie Hill's blinks read 0.25-0.60), while the eye's image contrast (sclera and iris against
lid skin, :func:`.gaze.blink_from_contrast`) drops clearly.  Where the landmark solve already
reads the lid as closing, the photometric reading may raise it; where the landmarks see an open
eye it is ignored (a squint, glasses or a downward look also lower the contrast).

:func:`couple_blinks`: people blink with both eyes; the detector often reads one lid of a real blink as less closed
(a head turned a little, a glint, glasses).  :func:`couple_blinks` moves each ``eyeBlink``
weight a share :data:`COUPLING` of the way toward the larger of the two, but only where the
smaller one already reads as closing (a smoothstep from :data:`CLOSING` to :data:`CLOSED`), so
open eyes stay open and a wink (the other eye open) stays a wink.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import gaze

BLINK_CHANNELS = ("eyeBlinkLeft", "eyeBlinkRight")
COUPLING = 0.5
"""Share of the gap to the stronger eye's weight that the weaker one closes (docs/tracking.md)."""
CLOSING = 0.3
CLOSED = 0.5
"""The weaker eye's weight from which the coupling starts, and at which it is full."""
CONFIRM_START = 0.15
CONFIRM_FULL = 0.35
"""Landmark eyeBlink weight from which the photometric blink may raise it, and at which it may
raise it fully (linear between).  Labelled real blinks reaching 0.7 (``bench real``): Katie
Hill 56 -> 89 %, AOC 86 -> 100 %, the others unchanged, every labelled open-eye frame still
<= 0.2; the same with 0.10-0.30 and 0.20-0.40.  Ungated, open eyes fell to 78-95 % on three
clips."""


def confirm_blinks(landmark_blink: np.ndarray, photometric_blink: np.ndarray) -> np.ndarray:
    """``(T, 2)`` eyeBlink weights: the landmark solve's ``landmark_blink (T, 2)``, raised toward
    ``photometric_blink (T, 2)`` in proportion to how closed the landmarks already read the lid
    (:data:`CONFIRM_START` to :data:`CONFIRM_FULL`)."""
    landmark = np.asarray(landmark_blink, np.float64)
    gate = np.clip((landmark - CONFIRM_START) / (CONFIRM_FULL - CONFIRM_START), 0.0, 1.0)
    return np.maximum(landmark, gate * np.asarray(photometric_blink, np.float64))


def confirm_with_image(
    analysis: Any, positions: np.ndarray, targets: np.ndarray, weights: np.ndarray, names: tuple[str, ...]
) -> None:
    """Raise the eyeBlink columns of ``weights (T, K)`` where the eyes' image contrast
    (:func:`.gaze.blink_from_contrast`) confirms a closure the landmarks began
    (:func:`confirm_blinks`), in place.  ``analysis`` holds the crops at ``positions (T,)``,
    ``targets (T, 468, 2)`` the crops' landmarks."""
    if not all(name in names for name in BLINK_CHANNELS):
        return
    sharpness = np.empty(len(positions))
    contrast = []
    for j, position in enumerate(positions):  # one crop decoded at a time: flat memory on long takes
        crop = np.asarray(analysis.crops[position])
        sharpness[j] = gaze.sharpness_outside_eyes(crop, targets[j])
        contrast.append(gaze.eye_contrast(crop, targets[j]))
    contrast = np.stack(contrast)
    columns = [names.index(name) for name in BLINK_CHANNELS]
    weights[:, columns] = confirm_blinks(weights[:, columns], gaze.blink_from_contrast(contrast, sharpness))


def _smoothstep(low: float, high: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - low) / (high - low), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def couple_blinks(weights: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """``weights (T, K)`` with the two eyeBlink columns coupled (unchanged without both)."""
    if not all(n in names for n in BLINK_CHANNELS):
        return weights
    left, right = (names.index(n) for n in BLINK_CHANNELS)
    out = np.array(weights, np.float64)
    pair = out[:, [left, right]]
    stronger = pair.max(axis=1, keepdims=True)
    share = COUPLING * _smoothstep(CLOSING, CLOSED, pair.min(axis=1, keepdims=True))
    out[:, [left, right]] = pair + share * (stronger - pair)
    return out
