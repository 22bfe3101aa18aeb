"""Perspective camera Phi (paper section 3.3) for square face crops, in torch.

Pinhole intrinsics come from ``ml_backend.model.camera.intrinsics``: focal length
``CROP_FOCAL_PX`` at 224 px (scaled with the image size, so a 128 px render is the 224 px
crop downsampled), principal point at the image center, OpenCV camera frame.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..model.camera import CROP_SIZE, intrinsics

MIN_DEPTH_M = 1e-6
"""Depths are clamped to at least this before dividing (points behind the camera are not drawn)."""


def intrinsics_tensor(
    size_px: int = CROP_SIZE, *, device: torch.device, dtype: torch.dtype, focal_px: float | None = None
) -> torch.Tensor:
    """Intrinsics K (3, 3) of ``ml_backend.model.camera.intrinsics`` as a tensor."""
    return torch.as_tensor(intrinsics(size_px, focal_px), device=device, dtype=dtype)


def project(points_cam_m: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Perspective projection Phi: camera-frame points (B, N, 3) m -> pixels (B, N, 2).

    Pixel coordinates have their origin at the image's top-left corner, x right, y down,
    pixel centers at half-integers.
    """
    if points_cam_m.shape[-1] != 3:
        raise InputError(
            f"project: points must be (..., 3) camera-frame meters, got {tuple(points_cam_m.shape)}"
        )
    depth = points_cam_m[..., 2:3].clamp_min(MIN_DEPTH_M)
    return (points_cam_m[..., :2] / depth) * torch.stack([k[0, 0], k[1, 1]]) + torch.stack([k[0, 2], k[1, 2]])
