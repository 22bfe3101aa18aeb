"""Which pixels of a frame may colour the skin: the person's own face, not hair or background.

The bake's geometry decides which texel a pixel belongs to; this decides whether the pixel shows
the person at all.  Each frame's face crop is segmented (``ml_backend.runtime.face_segmenter``:
background / hair / person) and the probability of ``PERSON`` is warped back into the frame's
pixels.  A sample's weight is multiplied by it (:func:`.bake.view_samples`), so a fringe over
the forehead or strands at the temples never enter the static albedo, and the texels only hair
covered fall back to the tinted template skin.  Outside the crop the mask is 1: no evidence
there, and no face texel projects that far.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

OUTSIDE_CROP = 1.0
"""Mask value where the crop does not reach (no evidence against the pixel)."""


def person_masks(analysis: Any, positions: np.ndarray, threads: int = 1) -> list[np.ndarray]:
    """Per position of ``analysis`` (K,), the ``(H, W)`` float32 probability in source pixels that
    a pixel is the person's face or skin (not hair, not background)."""
    from ..runtime.face_segmenter import PERSON, FaceSegmenter
    from ..video.crops import invert_crop, to_cv2_matrix

    positions = np.asarray(positions, np.int64)
    if not len(positions):
        return []
    crops = np.asarray(analysis.crops[positions])
    probability = FaceSegmenter(threads).probabilities(crops)[..., PERSON]
    width, height = analysis.source_size
    masks = []
    for p, position in zip(probability, positions, strict=True):
        back = to_cv2_matrix(invert_crop(analysis.crop_matrices[position]))
        masks.append(
            cv2.warpAffine(p, back, (width, height), flags=cv2.INTER_LINEAR, borderValue=OUTSIDE_CROP).astype(
                np.float32
            )
        )
    return masks
