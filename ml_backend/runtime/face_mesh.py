"""MediaPipe's face landmark model (468 landmarks, irises, face presence) on onnxruntime.

The default model is MediaPipe's attention mesh (``face_landmark_with_attention``: lips, both
lids and irises refined on their own crops, :mod:`.attention_mesh`); ``model="base"`` runs the
base FaceMesh (no irises).  The model sees a rotated square region of interest (ROI) resized to
192 x 192 RGB in [0, 1] (border pixels replicated), sampled as MediaPipe's
``ImageToTensorCalculator`` samples it: the ROI's corners map to the tensor's corners in
OpenCV's integer pixel coordinates (:func:`mesh_input`; the half-pixel-exact crop put every
landmark ~0.3 px off MediaPipe's own output).  ROIs come from a
detection (``face_detection_front_detection_to_roi``: box center, eye keypoints for the
rotation, 1.5 x the long side) or from the previous frame's landmarks
(``face_landmark_landmarks_to_roi``: landmark bounding box, eye corners 33 -> 263, 1.5 x).
Outputs are mapped back to source pixels; z uses the same pixel scale (relative depth,
smaller = closer to the camera, as MediaPipe).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..video.crops import invert_crop, transform_points
from . import attention_mesh
from .face_detector import Detection
from .face_models import DEFAULT_MESH_MODEL, DEFAULT_THREADS, MESH_MODELS, OnnxModel

MESH_INPUT = 192
"""Side of the FaceMesh input tensor in pixels."""
NUM_MESH_LANDMARKS = 468
ROI_SCALE = 1.5
"""ROI side per face-box long side (MediaPipe's RectTransformation scale)."""
ROI_EYE_KEYPOINTS = (0, 1)
"""Detector keypoints whose line gives the ROI rotation (right eye -> left eye)."""
ROI_EYE_LANDMARKS = (33, 263)
"""Mesh landmarks whose line gives the ROI rotation (right eye outer -> left eye outer corner)."""


@dataclass(frozen=True)
class Roi:
    """A rotated square: center (2,) px, side px, unit x-axis direction (2,) in the image."""

    center: np.ndarray
    size: float
    direction: np.ndarray

    def matrix(self, out_size: int = MESH_INPUT) -> np.ndarray:
        """(2, 3) source px -> ROI tensor px."""
        cos, sin = self.direction
        scale = out_size / self.size
        linear = scale * np.array([[cos, sin], [-sin, cos]])
        half = np.array([out_size / 2.0, out_size / 2.0])
        return np.hstack([linear, (half - linear @ self.center)[:, None]])


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = float(np.hypot(*vector))
    return vector / norm if norm > 1e-9 else np.array([1.0, 0.0])


def roi_from_detection(detection: Detection) -> Roi:
    """The mesh ROI for a fresh detection (box center, 1.5 x long side, eye-line rotation)."""
    box = detection.box
    center = np.array([(box[0] + box[2]) / 2.0, (box[1] + box[3]) / 2.0])
    size = ROI_SCALE * max(box[2] - box[0], box[3] - box[1])
    a, b = ROI_EYE_KEYPOINTS
    return Roi(center, float(size), _unit(detection.keypoints[b] - detection.keypoints[a]))


def roi_from_landmarks(landmarks_px: np.ndarray) -> Roi:
    """The next frame's ROI from landmarks (468, 2+) px (bounding box, 1.5 x, eye-corner rotation)."""
    points = np.asarray(landmarks_px)[:, :2]
    low, high = points.min(axis=0), points.max(axis=0)
    a, b = ROI_EYE_LANDMARKS
    size = ROI_SCALE * float(max(high - low))
    return Roi((low + high) / 2.0, size, _unit(points[b] - points[a]))


@dataclass(frozen=True)
class MeshResult:
    """Landmarks (468, 3) in source px (x, y, relative z), the face-presence score in [0, 1], and
    the irises (2, 5, 2) source px (subject's right, left; center, then 4 contour points) or None
    (base model)."""

    landmarks: np.ndarray
    presence: float
    iris: np.ndarray | None = None


class FaceMesh:
    """The landmark model on one ROI at a time (``model``: a key of :data:`MESH_MODELS`)."""

    def __init__(self, threads: int = DEFAULT_THREADS, model: str = DEFAULT_MESH_MODEL) -> None:
        if model not in MESH_MODELS:
            raise ValueError(f"model must be one of {sorted(MESH_MODELS)}, got {model!r}")
        self.kind = model
        self.model = OnnxModel(MESH_MODELS[model], threads)
        self.runs = 0
        """How many times the model ran (for statistics)."""

    def run(self, image_u8: np.ndarray, roi: Roi) -> MeshResult:
        """Landmarks of the face in ``roi`` of an RGB uint8 image (H, W, 3)."""
        outputs = self.model.run(mesh_input(image_u8, roi))
        self.runs += 1
        if self.kind == "base":
            return decode_mesh(outputs[0], outputs[1], roi)
        mesh, iris = attention_mesh.refine_mesh(outputs)
        return decode_mesh(mesh, outputs[-1], roi, iris)


def mesh_input(image_u8: np.ndarray, roi: Roi) -> np.ndarray:
    """The model input: ``roi`` of an RGB uint8 image as float32 NCHW (1, 3, 192, 192) in [0, 1].

    The ROI matrix is given to OpenCV as it is (MediaPipe's convention: ROI corners to tensor
    corners in integer pixel coordinates), not through :func:`to_cv2_matrix`."""
    patch = cv2.warpAffine(
        image_u8,
        roi.matrix(MESH_INPUT),
        (MESH_INPUT, MESH_INPUT),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.ascontiguousarray((patch.astype(np.float32) * (1.0 / 255.0)).transpose(2, 0, 1)[None])


def decode_mesh(
    raw_landmarks: np.ndarray, raw_presence: np.ndarray, roi: Roi, iris_input_px: np.ndarray | None = None
) -> MeshResult:
    """Raw outputs (1404 values in 192-px input space, one presence logit; the irises (2, 5, 2)
    in input px when the model gives them) -> source px and score."""
    back = invert_crop(roi.matrix(MESH_INPUT))
    local = np.asarray(raw_landmarks).reshape(NUM_MESH_LANDMARKS, 3).astype(np.float64)
    xy = transform_points(local[:, :2], back)
    z = local[:, 2:3] * (roi.size / MESH_INPUT)
    presence = float(1.0 / (1.0 + np.exp(-float(np.asarray(raw_presence).reshape(-1)[0]))))
    iris = (
        None
        if iris_input_px is None
        else transform_points(iris_input_px.reshape(-1, 2), back).reshape(2, -1, 2)
    )
    return MeshResult(np.hstack([xy, z]), presence, iris)
