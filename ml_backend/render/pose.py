"""Head pose in torch: Euler rotation in the Blender frame and translation in the camera frame.

Rotation: Euler angles (rx, ry, rz) in radians, Blender's ``rotation_mode = 'XYZ'``
applied in the Blender / template frame, i.e. ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` acting on
column vectors (X first, then Y, then Z, about the fixed axes).

Translation: ``t`` is in the OpenCV camera frame (meters).  A template point ``p`` (Blender
frame) lands in the camera frame at ``BLENDER_TO_CAMERA @ (R @ p) + t``.  An object at
Blender location ``L`` seen by the default camera (``ml_backend.model.camera``: at -Y, distance
``DEFAULT_DISTANCE_M``, looking +Y) has ``t = ml_backend.model.camera.blender_to_camera(L)``;
:func:`translation_from_blender_location` is that same conversion in torch.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..model.camera import BLENDER_TO_CAMERA, DEFAULT_DISTANCE_M


def euler_xyz_to_matrix(angles_rad: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from Blender 'XYZ' Euler angles.

    Args:
        angles_rad: (B, 3) rotations about X, Y, Z in radians.

    Returns:
        (B, 3, 3) matrices ``Rz @ Ry @ Rx`` acting on column vectors (Blender frame).
    """
    if angles_rad.ndim != 2 or angles_rad.shape[1] != 3:
        raise InputError(f"euler angles must be (B, 3) radians, got {tuple(angles_rad.shape)}")
    cos, sin = torch.cos(angles_rad), torch.sin(angles_rad)
    cx, cy, cz = cos.unbind(1)
    sx, sy, sz = sin.unbind(1)
    # Rz @ Ry @ Rx written out.
    rows = [
        cz * cy,
        cz * sy * sx - sz * cx,
        cz * sy * cx + sz * sx,
        sz * cy,
        sz * sy * sx + cz * cx,
        sz * sy * cx - cz * sx,
        -sy,
        cy * sx,
        cy * cx,
    ]
    return torch.stack(rows, dim=1).reshape(-1, 3, 3)


def blender_to_camera_matrix(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """``ml_backend.model.camera.BLENDER_TO_CAMERA`` (3, 3) as a tensor."""
    return torch.as_tensor(BLENDER_TO_CAMERA, device=device, dtype=dtype)


def translation_from_blender_location(
    location_m: torch.Tensor, distance_m: float = DEFAULT_DISTANCE_M
) -> torch.Tensor:
    """Camera-frame translation (B, 3) m of an object at Blender location (B, 3) m.

    Torch twin of ``ml_backend.model.camera.blender_to_camera`` (the one frame conversion).
    """
    b2c = blender_to_camera_matrix(location_m.device, location_m.dtype)
    offset = torch.tensor([0.0, 0.0, distance_m], device=location_m.device, dtype=location_m.dtype)
    return location_m @ b2c.T + offset


def pose_to_camera(
    vertices_m: torch.Tensor, euler_rad: torch.Tensor, translation_cam_m: torch.Tensor
) -> torch.Tensor:
    """Posed shape ``S~ = R S + t`` of section 3.3, expressed in the camera frame.

    Args:
        vertices_m: (B, V, 3) or (V, 3) Blender-frame vertices in meters.
        euler_rad: (B, 3) Blender 'XYZ' Euler angles in radians (see module docstring).
        translation_cam_m: (B, 3) translation in the OpenCV camera frame, meters.

    Returns:
        (B, V, 3) camera-frame vertices in meters (a new tensor).
    """
    if translation_cam_m.shape != euler_rad.shape:
        raise InputError(
            f"translation must be (B, 3) like the Euler angles {tuple(euler_rad.shape)}, "
            f"got {tuple(translation_cam_m.shape)}"
        )
    if vertices_m.shape[-1] != 3 or vertices_m.ndim not in (2, 3):
        raise InputError(f"vertices must be (B, V, 3) or (V, 3) meters, got {tuple(vertices_m.shape)}")
    rotation = blender_to_camera_matrix(euler_rad.device, euler_rad.dtype) @ euler_xyz_to_matrix(euler_rad)
    if vertices_m.ndim == 2:
        vertices_m = vertices_m.unsqueeze(0)
    return vertices_m @ rotation.transpose(1, 2) + translation_cam_m.unsqueeze(1)
