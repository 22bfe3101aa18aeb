"""What makes a persona doubtful, said out loud: frames with small faces, skin barely seen.

The persona is still made (a clip may hold nothing better), but its metadata carries these
warnings and ``personalize`` prints them, so a 16 px face does not silently become a persona.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..video.frames import frame_ranges
from ..video.quality import TINY_FACE_PX

LOW_SKIN_COVERAGE = 0.30
"""Share of the template's skin texels the frames showed fully, under which most of the baked
skin is filled in.  Measured: one frontal photo with the face 50-135 px shows 0.43-0.47, the
20 frames of the sample clip 0.79, the same photo with a 25 px face 0.21."""


def frame_warnings(analysis: Any, positions: np.ndarray) -> list[str]:
    """Warnings about the persona's frames ``positions (K,)`` of ``analysis``: faces too small."""
    extent = np.asarray(analysis.face_extent)[positions]
    small = np.asarray(analysis.frame_indices)[positions][extent < TINY_FACE_PX]
    if not len(small):
        return []
    return [
        f"{len(small)} of the persona's {len(positions)} frames ({frame_ranges(small.tolist())}) show a face "
        f"smaller than {TINY_FACE_PX:.0f} px, where the landmarks are twice as far off: the persona's shape "
        "and skin are doubtful; use frames where the face is larger (move closer or film at a higher resolution)"
    ]


def texture_warnings(texture: dict[str, Any]) -> list[str]:
    """Warnings about a baked texture's report (``metadata["texture"]``): skin barely seen."""
    coverage = texture.get("skin_coverage")
    if coverage is None or coverage >= LOW_SKIN_COVERAGE:
        return []
    return [
        f"the frames showed only {coverage:.0%} of the skin (under {LOW_SKIN_COVERAGE:.0%}): most of the "
        "persona's skin is filled in; use sharper frames with the face larger and turned a little each way"
    ]
