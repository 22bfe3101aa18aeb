"""Image face-parsing maps from dense landmarks: the shared region polygons, rasterized.

The polygons are :func:`ml_backend.model.parsing_regions.region_polygons` (the same ones the template
rasterizes in UV space for T), painted in their documented order over landmarks given in crop
(or any image) pixels.  A pixel gets a region when its center (half-integer coordinates) lies
inside the polygon.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ..model.camera import CROP_SIZE
from ..model.parsing_regions import region_polygons
from ..model.regions import Region

SUBPIXEL_BITS = 4
"""Fixed-point fraction bits passed to cv2.fillPoly (1/16 px vertex precision)."""


def parsing_map(landmarks_px: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """Region ids (size, size) uint8 from landmarks (468, 2) px; all BACKGROUND when any is NaN."""
    out = np.full((size, size), Region.BACKGROUND, dtype=np.uint8)
    points = np.asarray(landmarks_px, dtype=np.float64)
    if points.shape[0] < 468 or points.shape[-1] != 2:
        raise InputError(f"parsing_map needs landmarks (468, 2); got {points.shape}")
    if not np.isfinite(points[:468]).all():
        return out
    # cv2 puts pixel centers on integers; ours are at half-integers.
    fixed = np.round((points - 0.5) * (1 << SUBPIXEL_BITS)).astype(np.int32)
    for region, polygons in region_polygons().items():
        rings = [fixed[ring] for ring in polygons]
        cv2.fillPoly(out, rings, int(region), lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return out
