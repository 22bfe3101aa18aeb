"""A procedural mean albedo R_0 (no scanned data): skin tone with region tints, eyes, mouth.

Colours are sRGB values in [0, 1].  Region tints come from the parsing map's polygons
(lips, brows, nose) and soft blobs around cheek landmarks, blurred so they blend; a little
deterministic low-frequency mottling keeps it from looking flat.  The eyeball UV disks get
sclera, iris and pupil (the iris follows eye rotations); the mouth-interior disks get a dark
red cavity and a pink tongue.
"""

from __future__ import annotations

import numpy as np

from ..model.regions import Region
from ..model.uvmap import texel_uv
from .parsing_uv import PART_DISK_MARGIN, parsing_map
from .parts import (
    CAVITY_UV_CENTER,
    CAVITY_UV_RADIUS,
    EYE_CAP_MAX_POLAR,
    EYE_UV_CENTER_LEFT,
    EYE_UV_CENTER_RIGHT,
    EYE_UV_RADIUS,
    EYEBALL_RADIUS_M,
    TONGUE_UV_CENTER,
    TONGUE_UV_RADIUS,
)
from .uv_raster import disk_mask, gaussian_blur, soft_disk

SKIN_RGB = np.array([0.80, 0.60, 0.50])
LIP_RGB = np.array([0.72, 0.40, 0.40])
BROW_RGB = np.array([0.36, 0.26, 0.20])
NOSE_RGB = np.array([0.82, 0.58, 0.50])
CHEEK_RGB = np.array([0.84, 0.55, 0.50])
EYE_SOCKET_RGB = np.array([0.70, 0.52, 0.46])
SCLERA_RGB = np.array([0.88, 0.86, 0.82])
IRIS_RGB = np.array([0.30, 0.20, 0.12])
PUPIL_RGB = np.array([0.03, 0.03, 0.03])
CAVITY_RGB = np.array([0.30, 0.08, 0.09])
TONGUE_RGB = np.array([0.70, 0.34, 0.36])
IRIS_RADIUS_M = 0.0060
PUPIL_RADIUS_M = 0.0022
IRIS_FEATHER_PX = 1.5
TINT_BLUR_FRACTION = 0.012
"""Blur of region tints, as a fraction of the map size."""
CHEEK_LANDMARKS = (425, 205)
CHEEK_BLOB_UV_RADIUS = 0.07
MOTTLE_AMPLITUDE = 0.025
MOTTLE_SEED = 20200823
MOTTLE_WAVES = 12


def _iris_uv_radius(radius_m: float) -> float:
    """UV radius of a disk of ``radius_m`` on the eyeball around the pupil (polar-angle layout)."""
    return EYE_UV_RADIUS * float(np.arcsin(radius_m / EYEBALL_RADIUS_M)) / EYE_CAP_MAX_POLAR


def _mottle(size: int) -> np.ndarray:
    """Deterministic smooth brightness variation ``(H, W)`` around 1 from a few random waves."""
    rng = np.random.default_rng(MOTTLE_SEED)
    grid = texel_uv(size, size)
    field = np.zeros((size, size))
    for _ in range(MOTTLE_WAVES):
        k = rng.normal(scale=18.0, size=2)
        phase = rng.uniform(0, 2 * np.pi)
        field += np.sin(grid[..., 0] * k[0] + grid[..., 1] * k[1] + phase)
    return 1.0 + MOTTLE_AMPLITUDE * field / np.sqrt(MOTTLE_WAVES)


def mean_albedo(landmark_uv: np.ndarray, size: int) -> np.ndarray:
    """R_0 ``(size, size, 3)`` float32 in [0, 1] from the 468 landmarks' UVs ``(468, 2)``."""
    parsing = parsing_map(landmark_uv, size)
    blur = TINT_BLUR_FRACTION * size
    rgb = np.broadcast_to(SKIN_RGB, (size, size, 3)).astype(np.float64)
    grid = texel_uv(size, size)
    for landmark in CHEEK_LANDMARKS:
        d = np.hypot(*(grid - landmark_uv[landmark]).transpose(2, 0, 1))
        weight = np.exp(-0.5 * (d / CHEEK_BLOB_UV_RADIUS) ** 2)[..., None]
        rgb = rgb * (1 - 0.6 * weight) + CHEEK_RGB * 0.6 * weight
    for region, colour, strength in (
        (Region.NOSE, NOSE_RGB, 0.7),
        (Region.EYES, EYE_SOCKET_RGB, 0.8),
        (Region.BROWS, BROW_RGB, 0.85),
        (Region.UPPER_LIP, LIP_RGB, 1.0),
        (Region.LOWER_LIP, LIP_RGB, 1.0),
    ):
        weight = strength * gaussian_blur((parsing == region).astype(np.float64), blur)[..., None]
        rgb = rgb * (1 - weight) + colour * weight
    rgb = rgb * _mottle(size)[..., None]
    for center in (EYE_UV_CENTER_LEFT, EYE_UV_CENTER_RIGHT):
        rgb[disk_mask(center, EYE_UV_RADIUS * PART_DISK_MARGIN, size, size)] = SCLERA_RGB
        for radius_m, colour in ((IRIS_RADIUS_M, IRIS_RGB), (PUPIL_RADIUS_M, PUPIL_RGB)):
            cover = soft_disk(center, _iris_uv_radius(radius_m), size, size, IRIS_FEATHER_PX)[..., None]
            rgb = rgb * (1.0 - cover) + colour * cover
    rgb[disk_mask(CAVITY_UV_CENTER, CAVITY_UV_RADIUS * PART_DISK_MARGIN, size, size)] = CAVITY_RGB
    rgb[disk_mask(TONGUE_UV_CENTER, TONGUE_UV_RADIUS * PART_DISK_MARGIN, size, size)] = TONGUE_RGB
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)
