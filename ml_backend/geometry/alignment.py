"""Rigid (Kabsch) alignment of two point sets and the mean distance left after it."""

from __future__ import annotations

import numpy as np

MM_PER_M = 1000.0


def rigid_align(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch: rotation R (3, 3) and translation t (3,) minimising ||R source + t - target||."""
    mu_s, mu_t = source.mean(0), target.mean(0)
    h = (source - mu_s).T @ (target - mu_t)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, mu_t - rotation @ mu_s


def aligned_error_mm(pred: np.ndarray, truth: np.ndarray, skin: np.ndarray) -> float:
    """Mean per-vertex distance (mm) on ``skin`` vertices after rigid alignment of pred (V, 3) m."""
    rotation, shift = rigid_align(pred[skin], truth[skin])
    return float(np.linalg.norm(pred[skin] @ rotation.T + shift - truth[skin], axis=1).mean() * MM_PER_M)
