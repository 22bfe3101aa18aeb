"""Camera and frame conventions, in one place.

Frames
------
* **Blender / template frame** (meters): X toward the subject's left, Y back
  (the face looks toward -Y), Z up.  MediaPipe's "Left" is the subject's left,
  i.e. +X here.
* **Camera frame** (OpenCV): x right, y down, z forward (into the scene), in
  meters.  The default camera sits in front of the face on the -Y side,
  looking toward +Y.
* **Image pixels**: origin at the top-left corner of the top-left pixel, x to
  the right, y down; pixel centers at half-integers.

A non-mirrored photo shows the subject's left (+X) on the image's right.

Crops are ``CROP_SIZE`` square with a pinhole camera of focal length
``CROP_FOCAL_PX`` and the principal point at the crop center.  The video front
end cuts crops with a similarity transform, so any face scale is absorbed by
the translation's depth.
"""

from __future__ import annotations

import math

import numpy as np

CROP_SIZE = 224
"""Side of the square face crops fed to ModelNet and TrackNet, in pixels."""

CROP_FOV_DEG = 14.0
"""Vertical (= horizontal) field of view of the crop camera."""

CROP_FOCAL_PX = CROP_SIZE / (2.0 * math.tan(math.radians(CROP_FOV_DEG) / 2.0))
"""Focal length of the crop camera in pixels (about 912 px for 224 px)."""

DEFAULT_DISTANCE_M = 1.2
"""Camera-to-face distance at which the template face fills a crop as the front end frames it."""

# Blender (X, Y, Z) -> camera (x, y, z) = (X, -Z, Y): a rotation, det = +1.
BLENDER_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def intrinsics(size: int = CROP_SIZE, focal_px: float | None = None) -> np.ndarray:
    """Pinhole intrinsics K (3,3) for a square image of ``size`` pixels."""
    focal = CROP_FOCAL_PX * size / CROP_SIZE if focal_px is None else focal_px
    half = size / 2.0
    return np.array([[focal, 0.0, half], [0.0, focal, half], [0.0, 0.0, 1.0]])


def blender_to_camera(points: np.ndarray, distance_m: float = DEFAULT_DISTANCE_M) -> np.ndarray:
    """Blender-frame points (..., 3) in meters -> camera-frame points (..., 3).

    The camera looks at the origin from ``distance_m`` in front of the face.
    """
    cam = np.asarray(points, dtype=np.float64) @ BLENDER_TO_CAMERA.T
    cam[..., 2] += distance_m
    return cam


def camera_to_blender(points: np.ndarray, distance_m: float = DEFAULT_DISTANCE_M) -> np.ndarray:
    """Inverse of :func:`blender_to_camera`."""
    cam = np.array(points, dtype=np.float64, copy=True)
    cam[..., 2] -= distance_m
    return cam @ BLENDER_TO_CAMERA


def project(points_cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Perspective projection Phi: camera-frame points (..., 3) -> pixels (..., 2)."""
    homog = points_cam @ k.T
    return homog[..., :2] / homog[..., 2:3]


def projection_jacobian(points_cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """d pixel / d point of :func:`project` at camera-frame points (..., 3): (..., 2, 3)."""
    x, y, z = points_cam[..., 0], points_cam[..., 1], points_cam[..., 2]
    fx, fy = k[0, 0], k[1, 1]
    out = np.zeros((*z.shape, 2, 3))
    out[..., 0, 0] = fx / z
    out[..., 1, 1] = fy / z
    out[..., 0, 2] = -fx * x / (z * z)
    out[..., 1, 2] = -fy * y / (z * z)
    return out
