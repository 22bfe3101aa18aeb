"""Close the canonical mesh's parted lips, so the template's neutral S_0 has a closed mouth.

MediaPipe's canonical face has its inner lips about 5.5 mm apart on the midline; a neutral
prior should have them touching (most neutral frames do, and the mouth interior should not
show).  Each inner-lip vertex pair (upper contour vertex i, lower contour vertex i; both
contours run corner to corner with the same vertex count) moves to the pair's midpoint plus
:data:`SEAL_GAP_M`/2 apart; the lip skin follows by a geodesic falloff from the contour,
each vertex taking the motion of its nearest contour vertex.  Build time only.
"""

from __future__ import annotations

import numpy as np

from ..errors import FormatError
from .rig.fields import EdgeGraph, falloff

SEAL_GAP_M = 0.0003
"""Residual gap between the sealed lips (a hair apart, so the two surfaces never cross)."""
SEAL_RADIUS_M = 0.014
SEAL_PLATEAU = 0.2


def seal_lips(positions: np.ndarray, faces: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """Skin positions ``(V, 3)`` meters with the inner lips closed (``upper``/``lower``: corner to corner)."""
    if len(upper) != len(lower):
        raise FormatError(
            "lip seal: upper and lower inner-lip contours differ in length; rebuild the template."
        )
    p = np.asarray(positions, dtype=np.float64)
    gap = p[upper] - p[lower]
    length = np.linalg.norm(gap, axis=1, keepdims=True)
    direction = gap / np.maximum(length, 1e-12)
    middle = 0.5 * (p[upper] + p[lower])
    target_upper = middle + 0.5 * np.minimum(length, SEAL_GAP_M) * direction
    target_lower = middle - 0.5 * np.minimum(length, SEAL_GAP_M) * direction
    graph = EdgeGraph(p, faces)
    out = p.copy()
    d_up, near_up = graph.geodesic(upper[1:-1])
    d_lo, near_lo = graph.geodesic(lower[1:-1])
    slot_up = {int(v): i + 1 for i, v in enumerate(upper[1:-1])}
    slot_lo = {int(v): i + 1 for i, v in enumerate(lower[1:-1])}
    motion_up = target_upper - p[upper]
    motion_lo = target_lower - p[lower]
    on_upper = d_up <= d_lo
    for mask, distance, nearest, slots, motion in (
        (on_upper, d_up, near_up, slot_up, motion_up),
        (~on_upper, d_lo, near_lo, slot_lo, motion_lo),
    ):
        reached = mask & np.isfinite(distance)
        index = np.array([slots[int(v)] for v in nearest[reached]], dtype=np.int64)
        out[reached] += falloff(distance[reached], SEAL_RADIUS_M, SEAL_PLATEAU)[:, None] * motion[index]
    return out
