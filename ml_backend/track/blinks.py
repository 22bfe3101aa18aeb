"""Both eyes blink together: a weaker lid reading is drawn toward the stronger one.

People blink with both eyes; the detector often reads one lid of a real blink as less closed
(a head turned a little, a glint, glasses).  :func:`couple_blinks` moves each ``eyeBlink``
weight a share :data:`COUPLING` of the way toward the larger of the two, but only where the
smaller one already reads as closing (a smoothstep from :data:`CLOSING` to :data:`CLOSED`), so
open eyes stay open and a wink (the other eye open) stays a wink.
"""

from __future__ import annotations

import numpy as np

BLINK_CHANNELS = ("eyeBlinkLeft", "eyeBlinkRight")
COUPLING = 0.5
"""Share of the gap to the stronger eye's weight that the weaker one closes (docs/tracking.md)."""
CLOSING = 0.3
CLOSED = 0.5
"""The weaker eye's weight from which the coupling starts, and at which it is full."""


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
