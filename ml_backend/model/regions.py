"""Face-parsing regions shared by the template's UV parsing map T and the image parsing maps.

Both sides use these ids, so the rendered parsing map R(S, n, T) and the
landmark-derived image parsing map are directly comparable (paper eq. 5).
"""

from __future__ import annotations

from enum import IntEnum


class Region(IntEnum):
    """Parsing label ids (uint8 in maps)."""

    BACKGROUND = 0
    SKIN = 1
    BROWS = 2
    EYES = 3
    NOSE = 4
    UPPER_LIP = 5
    LOWER_LIP = 6
    MOUTH_INTERIOR = 7


NUM_REGIONS = len(Region)
