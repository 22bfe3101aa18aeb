"""Polygon filling and blurring on UV maps (build time: parsing map T, albedo, masks)."""

from __future__ import annotations

import numpy as np

from ..model.uvmap import texel_uv

GAUSS_TRUNCATE = 3.0


def polygon_mask(polygon_uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """Texels ``(H, W)`` bool whose centers lie inside a closed UV polygon ``(K, 2)`` (even-odd rule)."""
    grid = texel_uv(height, width)
    u, v = grid[..., 0], grid[..., 1]
    inside = np.zeros((height, width), dtype=bool)
    poly = np.asarray(polygon_uv, dtype=np.float64)
    for (u0, v0), (u1, v1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        crosses = (v0 > v) != (v1 > v)
        with np.errstate(divide="ignore", invalid="ignore"):
            u_at = u0 + (v - v0) * (u1 - u0) / (v1 - v0)
        inside ^= crosses & (u < u_at)
    return inside


def disk_mask(center: tuple[float, float], radius: float, height: int, width: int) -> np.ndarray:
    """Texels ``(H, W)`` bool within ``radius`` (UV units) of ``center``."""
    grid = texel_uv(height, width)
    return np.hypot(grid[..., 0] - center[0], grid[..., 1] - center[1]) <= radius


def soft_disk(
    center: tuple[float, float], radius: float, height: int, width: int, feather_px: float
) -> np.ndarray:
    """Coverage ``(H, W)`` in [0, 1] of a disk with an anti-aliased edge ``feather_px`` texels wide."""
    grid = texel_uv(height, width)
    distance_px = (np.hypot(grid[..., 0] - center[0], grid[..., 1] - center[1]) - radius) * width
    return np.clip(0.5 - distance_px / max(feather_px, 1e-6), 0.0, 1.0)


def gaussian_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Separable Gaussian blur of ``(H, W)`` or ``(H, W, C)`` with edge replication."""
    if sigma_px <= 0:
        return np.asarray(image, dtype=np.float64).copy()
    radius = int(np.ceil(GAUSS_TRUNCATE * sigma_px))
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma_px) ** 2)
    kernel /= kernel.sum()
    out = np.asarray(image, dtype=np.float64)
    for axis in (0, 1):
        pad = [(0, 0)] * out.ndim
        pad[axis] = (radius, radius)
        padded = np.pad(out, pad, mode="edge")
        out = sum(
            k * np.take(padded, np.arange(i, i + out.shape[axis]), axis=axis) for i, k in enumerate(kernel)
        )
    return out
