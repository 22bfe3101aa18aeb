"""Automatic choice of N diverse frames for personalization.

Features are the crop-space landmarks (rotation, scale and position already normalized by the
crop transform), centered and divided by the crop size: they vary with expression and head
pose only.  Frames below ``MIN_QUALITY`` (blurred or low confidence) are skipped.  Farthest-point
sampling starts from the sharp frame nearest the median shape (usually near neutral) and, when
the frames' view angles are given (``head_pose.view_angles``), from the frames nearest the
ends of the clip's yaw and pitch range, so the persona sees the face from the widest views the
clip holds; then it repeatedly adds the frame farthest from everything chosen so far.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.camera import CROP_SIZE

DEFAULT_SELECT = 20
"""Frames chosen for personalization when the user does not say."""
MIN_QUALITY = 0.3
"""Frames below this quality are not chosen (when enough frames pass it)."""
VIEW_END_PERCENTILE = 5.0
"""The ends of the yaw / pitch range the view seeds aim at (robust to a few stray poses)."""
MIN_VIEW_OFFSET_DEG = 5.0
"""A view seed is used only when it turns at least this far from the clip's median view."""


def landmark_features(crop_landmarks: np.ndarray, crop_size: int = CROP_SIZE) -> np.ndarray:
    """(T, 468, 2) crop px -> (T, 936) float32 centered, crop-size-normalized features.

    float32 keeps a 10-minute video's features near 70 MB.
    """
    points = np.array(crop_landmarks, dtype=np.float32)
    points -= points.mean(axis=1, keepdims=True)
    points /= crop_size
    return points.reshape(len(points), -1)


def view_seeds(angles: np.ndarray) -> list[int]:
    """Rows of ``angles`` (N, 2) [yaw, pitch] degrees nearest the ends of the yaw and the pitch
    range (VIEW_END_PERCENTILE), those at least MIN_VIEW_OFFSET_DEG from the median view."""
    angles = np.asarray(angles, np.float64)
    seeds: list[int] = []
    for column in range(2):
        values = angles[:, column]
        valid = np.isfinite(values)
        if not valid.any():
            continue
        median = float(np.median(values[valid]))
        for end in np.percentile(values[valid], [VIEW_END_PERCENTILE, 100 - VIEW_END_PERCENTILE]):
            if abs(end - median) < MIN_VIEW_OFFSET_DEG:
                continue
            row = int(np.nanargmin(np.where(valid, np.abs(values - end), np.nan)))
            if row not in seeds:
                seeds.append(row)
    return seeds


def farthest_point_sampling(features: np.ndarray, count: int, first: int | Sequence[int]) -> list[int]:
    """Greedy max-min selection of ``count`` rows of ``features`` (N, D), starting from row
    ``first`` (or the rows it lists, in order)."""
    chosen = list(dict.fromkeys([first] if isinstance(first, int | np.integer) else first))[: max(count, 1)]
    distance = np.min([np.linalg.norm(features - features[c], axis=1) for c in chosen], axis=0)
    while len(chosen) < min(count, len(features)):
        nxt = int(np.argmax(distance))
        if distance[nxt] <= 0:
            break
        chosen.append(nxt)
        distance = np.minimum(distance, np.linalg.norm(features - features[nxt], axis=1))
    return chosen


def select_frames(
    crop_landmarks: np.ndarray,
    quality: np.ndarray,
    found: np.ndarray,
    count: int = DEFAULT_SELECT,
    view_angles: np.ndarray | None = None,
) -> np.ndarray:
    """Positions (K,) into the analyzed frames, K <= count, ascending; diverse and sharp, and
    spanning the clip's views when ``view_angles`` (T, 2) degrees are given."""
    found = np.asarray(found, dtype=bool)
    quality = np.asarray(quality, dtype=np.float64)
    eligible = np.flatnonzero(found & (quality >= MIN_QUALITY))
    if len(eligible) < min(count, int(found.sum())):
        # Too few good frames: fall back to the best of what was found.
        ranked = np.flatnonzero(found)[np.argsort(-quality[found], kind="stable")]
        eligible = np.sort(ranked[: max(count, len(eligible))])
    if len(eligible) == 0 or count <= 0:
        return np.zeros(0, dtype=np.int64)
    features = landmark_features(np.asarray(crop_landmarks)[eligible])
    median = np.median(features, axis=0)
    first = int(np.argmin(np.linalg.norm(features - median, axis=1)))
    seeds = [first] + (view_seeds(np.asarray(view_angles)[eligible]) if view_angles is not None else [])
    picked = farthest_point_sampling(features, count, seeds)
    return np.sort(eligible[picked]).astype(np.int64)
