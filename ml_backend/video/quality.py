"""Per-frame quality: face confidence times sharpness of the aligned crop.

Sharpness is the variance of the Laplacian of the grayscale 224 px crop.  Crops share one
scale (``crops.FACE_EXTENT_FRACTION``), so the measure compares frames of different face sizes
fairly; an upsampled tiny face scores as blurred, which it is.
"""

from __future__ import annotations

import cv2
import numpy as np

SHARPNESS_HALF = 60.0
"""Laplacian variance (8-bit gray levels squared) at which sharpness is 0.5."""

TINY_FACE_PX = 64.0
"""Face extent (crops.face_frame, px) under which the landmark error is at least twice that of
a face the mesh model sees at its own resolution (128 px): measured on real clips shrunk step by
step, 2.4x at 64 px, 1.8x at 80 px (tools/measure_small_faces.py, docs/video.md).  Such frames
are warned about by analyze and flagged ``small face`` when tracked."""


def laplacian_variance(crop_u8: np.ndarray) -> float:
    """Variance of the 3x3 Laplacian of an RGB uint8 crop (H, W, 3); higher = sharper."""
    gray = cv2.cvtColor(crop_u8, cv2.COLOR_RGB2GRAY)
    return float(cv2.Laplacian(gray, cv2.CV_32F, ksize=1).var())


def sharpness(blur_variance: np.ndarray | float) -> np.ndarray:
    """Laplacian variance -> sharpness in [0, 1): v / (v + SHARPNESS_HALF)."""
    value = np.asarray(blur_variance, dtype=np.float64)
    return value / (value + SHARPNESS_HALF)


def quality_score(presence: np.ndarray | float, blur_variance: np.ndarray | float) -> np.ndarray:
    """Quality in [0, 1]: FaceMesh presence x sharpness (0 where no face: presence 0 or NaN)."""
    score = np.asarray(presence, dtype=np.float64) * sharpness(blur_variance)
    return np.nan_to_num(score, nan=0.0)
