"""Attention masks A_i (paper section 3.2): where blendshape i moves, in UV space.

Per the paper: per-vertex Euclidean distance between S_i and S_0, thresholded (below
:data:`MASK_THRESHOLD_M` -> 0), normalized by the maximum, turned into UV space (the inverse
of F, :func:`ml_backend.model.uvmap.vertices_to_uv_map`) and smoothed by a small Gaussian blur.
"""

from __future__ import annotations

import numpy as np

from ..model.uvmap import UVOperator, vertices_to_uv_map
from .uv_raster import gaussian_blur

MASK_THRESHOLD_M = 0.0002
"""The paper's 0.001 in its template's units, read as 1/1000 of a face-sized unit: our face is
0.18 m from chin to forehead, so 0.001 units ~ 0.18 mm; we use 0.2 mm (docs/template.md)."""
MASK_BLUR_SIGMA_PX = 1.0


def attention_mask_vertex(delta: np.ndarray, threshold: float = MASK_THRESHOLD_M) -> np.ndarray:
    """Per-vertex mask ``(V,)`` in [0, 1]: ``|S_i - S_0|`` thresholded and divided by its maximum.

    ``delta (V, 3)`` = S_i - S_0 in meters.  All zeros if nothing moves more than ``threshold``.
    """
    distance = np.linalg.norm(delta, axis=1)
    distance = np.where(distance < threshold, 0.0, distance)
    peak = distance.max()
    return distance / peak if peak > 0 else distance


def attention_mask_uv(
    delta: np.ndarray, operator: UVOperator, blur_sigma_px: float = MASK_BLUR_SIGMA_PX
) -> np.ndarray:
    """A_i ``(H, W)`` float32 in [0, 1]: :func:`attention_mask_vertex` in UV space, blurred."""
    uv_mask = vertices_to_uv_map(attention_mask_vertex(delta), operator)
    return np.clip(gaussian_blur(uv_mask, blur_sigma_px), 0.0, 1.0).astype(np.float32)
