"""Automatic choice of N diverse frames for personalization.

Features are the crop-space landmarks (rotation, scale and position already normalized by the
crop transform), centered and divided by the crop size: they vary with expression and head
pose only.  Frames below ``MIN_QUALITY`` (blurred or low confidence) are skipped.  Farthest-point
sampling starts from the sharp frame nearest the median shape (usually near neutral) and then
repeatedly adds the frame farthest from everything chosen so far.
"""

from __future__ import annotations

import numpy as np

from ..model.camera import CROP_SIZE

DEFAULT_SELECT = 20
"""Frames chosen for personalization when the user does not say."""
MIN_QUALITY = 0.3
"""Frames below this quality are not chosen (when enough frames pass it)."""


def landmark_features(crop_landmarks: np.ndarray, crop_size: int = CROP_SIZE) -> np.ndarray:
    """(T, 468, 2) crop px -> (T, 936) float32 centered, crop-size-normalized features.

    float32 keeps a 10-minute video's features near 70 MB.
    """
    points = np.array(crop_landmarks, dtype=np.float32)
    points -= points.mean(axis=1, keepdims=True)
    points /= crop_size
    return points.reshape(len(points), -1)


def farthest_point_sampling(features: np.ndarray, count: int, first: int) -> list[int]:
    """Greedy max-min selection of ``count`` rows of ``features`` (N, D), starting at ``first``."""
    chosen = [first]
    distance = np.linalg.norm(features - features[first], axis=1)
    while len(chosen) < min(count, len(features)):
        nxt = int(np.argmax(distance))
        if distance[nxt] <= 0:
            break
        chosen.append(nxt)
        distance = np.minimum(distance, np.linalg.norm(features - features[nxt], axis=1))
    return chosen


def select_frames(
    crop_landmarks: np.ndarray, quality: np.ndarray, found: np.ndarray, count: int = DEFAULT_SELECT
) -> np.ndarray:
    """Positions (K,) into the analyzed frames, K <= count, ascending; diverse and sharp."""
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
    picked = farthest_point_sampling(features, count, first)
    return np.sort(eligible[picked]).astype(np.int64)
