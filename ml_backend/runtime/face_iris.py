"""MediaPipe's iris landmark model on onnxruntime: iris center and contour for each eye.

As MediaPipe's ``iris_landmark_left_and_right`` graph: each eye's region of interest is a
square centered between its two corners, rotated so the corner line is horizontal, 2.3 x the
corner distance wide (MediaPipe uses the corners' axis-aligned box, equal for an upright eye),
resized to 64 x 64 RGB in [0, 1].  The model was trained on the eye that appears on the image's
left in a camera view (the subject's right eye); the other eye's crop is mirrored first and its
outputs mirrored back.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..video.crops import invert_crop, to_cv2_matrix, transform_points
from .face_mesh import Roi
from .face_models import DEFAULT_THREADS, OnnxModel

IRIS_MODEL = "iris_landmark"
IRIS_INPUT = 64
"""Side of the iris model's input in pixels."""
EYE_ROI_SCALE = 2.3
"""Eye ROI side per eye-corner distance (MediaPipe's RectTransformation scale)."""
EYE_CORNERS = ((33, 133), (362, 263))
"""(start, end) corner landmarks of the subject's right eye and left eye; the ROI's x axis runs
start -> end (both point to the image's right in a camera view)."""
MIRRORED_EYE = (False, True)
"""Whether each eye's crop is mirrored for the model (the subject's left eye is)."""
IRIS_POINTS = 5
"""Iris outputs per eye: center, then four points on the iris contour."""
MIN_CORNER_DISTANCE_PX = 1.0
"""Eyes narrower than this get NaN irises."""


def eye_roi(landmarks_px: np.ndarray, corners: tuple[int, int]) -> Roi | None:
    """The iris model's ROI for one eye from FaceMesh landmarks (468, 2+) px, or None if degenerate."""
    start, end = np.asarray(landmarks_px)[list(corners), :2]
    vector = end - start
    distance = float(np.hypot(*vector))
    if not np.isfinite(distance) or distance < MIN_CORNER_DISTANCE_PX:
        return None
    return Roi((start + end) / 2.0, EYE_ROI_SCALE * distance, vector / distance)


class IrisModel:
    """Iris centers and contours of both eyes, in source pixels."""

    def __init__(self, threads: int = DEFAULT_THREADS) -> None:
        self.model = OnnxModel(IRIS_MODEL, threads)

    def run(self, image_u8: np.ndarray, landmarks_px: np.ndarray) -> np.ndarray:
        """(2, 5, 2) float64 px: [subject's right, left eye] x [center, 4 contour points]; NaN if degenerate."""
        out = np.full((2, IRIS_POINTS, 2), np.nan)
        for eye, (corners, mirrored) in enumerate(zip(EYE_CORNERS, MIRRORED_EYE, strict=True)):
            roi = eye_roi(landmarks_px, corners)
            if roi is not None:
                out[eye] = self._one_eye(image_u8, roi, mirrored)
        return out

    def _one_eye(self, image_u8: np.ndarray, roi: Roi, mirrored: bool) -> np.ndarray:
        batch, matrix = iris_input(image_u8, roi, mirrored)
        _, raw_iris = self.model.run(batch)
        return decode_iris(raw_iris, matrix)


def iris_input(image_u8: np.ndarray, roi: Roi, mirrored: bool) -> tuple[np.ndarray, np.ndarray]:
    """Float32 NCHW (1, 3, 64, 64) in [0, 1] and the (2, 3) source -> model-input matrix."""
    matrix = roi.matrix(IRIS_INPUT)
    if mirrored:
        matrix = np.array([[-1.0, 0.0, float(IRIS_INPUT)], [0.0, 1.0, 0.0]]) @ np.vstack([matrix, [0, 0, 1]])
    patch = cv2.warpAffine(
        image_u8,
        to_cv2_matrix(matrix),
        (IRIS_INPUT, IRIS_INPUT),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    batch = (patch.astype(np.float32) * (1.0 / 255.0)).transpose(2, 0, 1)[None]
    return np.ascontiguousarray(batch), matrix


def decode_iris(raw_iris: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Raw iris output (15 values, model-input px) -> (5, 2) source px (``matrix`` holds any mirror)."""
    local = np.asarray(raw_iris, dtype=np.float64).reshape(IRIS_POINTS, 3)[:, :2]
    return transform_points(local, invert_crop(matrix))
