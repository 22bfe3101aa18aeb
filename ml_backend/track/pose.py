"""Head pose from the crop camera to the source video's camera, in the Motion's conventions.

TrackNet and the landmark fit see a crop: the source frame rotated (eye line horizontal),
scaled and shifted (``ml_backend.video.crops``).  The crop is modelled as a virtual
camera at the source camera's center whose optical axis is the ray through the crop's center
(``L``: optical axis to that ray) and is rolled by the crop's in-image rotation theta, so
``R_src = C^T L Rz(-theta) C R_crop`` (C = ``ml_backend.model.camera.BLENDER_TO_CAMERA``; Rz about the
camera's z axis), returned as Blender 'XYZ' Euler angles (``ml_backend.formats.motion``); an off-center
face is seen from the side, as it is in the video.  For the
translation, the source camera is assumed to have a horizontal field of view of
``SOURCE_FOV_DEG`` (a typical phone / webcam): the face's depth scales with the crop's zoom,
its lateral position follows its center in the source image.  Translation is returned as the
Motion stores it: meters in the template/Blender frame, relative to the default camera
(``ml_backend.model.camera.camera_to_blender``).  Mirrored footage has a reflection in its crop
matrices; the rotation is read from the un-mirrored part.
"""

from __future__ import annotations

import math

import numpy as np

from ..formats.motion import euler_xyz_to_matrix, matrix_to_euler_xyz
from ..model.camera import BLENDER_TO_CAMERA, CROP_SIZE, camera_to_blender, intrinsics

SOURCE_FOV_DEG = 60.0
"""Assumed horizontal field of view of the source camera."""


def crop_rotation_angle(matrix: np.ndarray) -> float:
    """In-image rotation theta (rad, image y down) of a (2, 3) source -> crop similarity."""
    linear = np.asarray(matrix, np.float64)[:, :2]
    if np.linalg.det(linear) < 0:
        linear = linear @ np.diag([-1.0, 1.0])
    return math.atan2(linear[1, 0], linear[0, 0])


def source_focal_px(width: int) -> float:
    """Focal length in pixels of the assumed source camera for a frame ``width`` pixels wide."""
    return 0.5 * width / math.tan(math.radians(SOURCE_FOV_DEG) / 2.0)


def to_source(
    euler_crop: np.ndarray,
    translation_crop: np.ndarray,
    crop_matrix: np.ndarray,
    source_size: tuple[int, int],
    anchor_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Crop-camera pose -> (Euler (3,) rad, translation (3,) m Blender frame) in the source camera.

    Args:
        euler_crop: (3,) Blender 'XYZ' Euler in the crop camera.
        translation_crop: (3,) OpenCV camera-frame translation in the crop camera, meters.
        crop_matrix: (2, 3) source px -> crop px.
        source_size: (width, height) of the source frames.
        anchor_m: (3,) template-frame point that is carried exactly from the crop to the source
            (use the face's landmark centroid; default the origin).
    """
    theta = crop_rotation_angle(crop_matrix)
    cos, sin = math.cos(-theta), math.sin(-theta)
    rz = np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])
    k = intrinsics(CROP_SIZE)
    anchor = np.zeros(3) if anchor_m is None else np.asarray(anchor_m, np.float64)
    crop_rotation = BLENDER_TO_CAMERA @ euler_xyz_to_matrix(euler_crop)
    t = crop_rotation @ anchor + np.asarray(translation_crop, np.float64)  # the anchor in the crop camera
    linear = np.asarray(crop_matrix, np.float64)[:, :2]
    scale = math.sqrt(abs(np.linalg.det(linear)))  # crop px per source px
    center_src = np.linalg.solve(linear, k[:2, 2] - np.asarray(crop_matrix)[:, 2])  # the crop's optical axis
    width, height = source_size
    focal = source_focal_px(width)
    ray = np.array([(center_src[0] - width / 2.0) / focal, (center_src[1] - height / 2.0) / focal, 1.0])
    look = _look_rotation(ray / np.linalg.norm(ray))
    camera_rotation = look @ rz  # crop camera -> source camera
    distance = float(np.linalg.norm(t)) * focal * scale / k[0, 0]
    rotation = BLENDER_TO_CAMERA.T @ camera_rotation @ crop_rotation
    camera = camera_rotation @ (t / np.linalg.norm(t)) * distance - BLENDER_TO_CAMERA @ rotation @ anchor
    return matrix_to_euler_xyz(rotation), camera_to_blender(camera)


def _look_rotation(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking the optical axis (0, 0, 1) to unit ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    sin = float(np.linalg.norm(axis))
    cos = float(direction @ z)
    if sin < 1e-12:
        return np.eye(3)
    axis /= sin
    skew = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + sin * skew + (1.0 - cos) * skew @ skew


def project_source(
    points_m: np.ndarray, euler: np.ndarray, location_m: np.ndarray, source_size: tuple[int, int]
) -> np.ndarray:
    """Template-frame points (N, 3) posed by a Motion frame -> source pixels (N, 2)."""
    from ..model.camera import blender_to_camera

    posed = np.asarray(points_m, np.float64) @ euler_xyz_to_matrix(euler).T + location_m
    cam = blender_to_camera(posed)
    width, height = source_size
    focal = source_focal_px(width)
    return cam[:, :2] / cam[:, 2:3] * focal + np.array([width / 2.0, height / 2.0])
