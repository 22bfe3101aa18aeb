"""The UV parsing map T (paper eq. 5): ``ml_backend.model.regions.Region`` ids over the template's UVs.

The skin regions rasterize the very landmark polygons of :mod:`ml_backend.model.parsing_regions`
that the video front end rasterizes over detected landmarks, here at the landmarks' template
UVs, in the same paint order, so T and the image parsing maps agree.  The eyeball and
mouth-interior UV disks (see :mod:`.parts`) are labeled EYES and MOUTH_INTERIOR: rendered
eyeballs and mouth interior then parse as eyes and mouth interior.
"""

from __future__ import annotations

import numpy as np

from ..model.parsing_regions import region_polygons
from ..model.regions import Region
from .parts import (
    CAVITY_UV_CENTER,
    CAVITY_UV_RADIUS,
    EYE_UV_CENTER_LEFT,
    EYE_UV_CENTER_RIGHT,
    EYE_UV_RADIUS,
    TONGUE_UV_CENTER,
    TONGUE_UV_RADIUS,
)
from .uv_raster import disk_mask, polygon_mask

PART_DISK_MARGIN = 1.15
"""Label the part disks a little wider than their UV extent, so border texels agree."""
PART_DISKS = (
    (EYE_UV_CENTER_LEFT, EYE_UV_RADIUS),
    (EYE_UV_CENTER_RIGHT, EYE_UV_RADIUS),
    (CAVITY_UV_CENTER, CAVITY_UV_RADIUS),
    (TONGUE_UV_CENTER, TONGUE_UV_RADIUS),
)
"""UV disks (center, radius) of the non-skin parts, in :data:`PART_REGIONS` order."""
PART_REGIONS = (Region.EYES, Region.EYES, Region.MOUTH_INTERIOR, Region.MOUTH_INTERIOR)


def parsing_map(landmark_uv: np.ndarray, size: int) -> np.ndarray:
    """T ``(size, size)`` uint8 from the 468 landmarks' UVs ``(468, 2)``."""
    out = np.full((size, size), Region.BACKGROUND, dtype=np.uint8)
    for region, polygons in region_polygons().items():
        for polygon in polygons:
            out[polygon_mask(landmark_uv[polygon], size, size)] = region
    for (center, radius), region in zip(PART_DISKS, PART_REGIONS, strict=True):
        out[disk_mask(center, radius * PART_DISK_MARGIN, size, size)] = region
    return out
