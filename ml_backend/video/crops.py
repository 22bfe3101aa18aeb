"""The face-crop convention shared by video analysis and synthetic training renders.

:func:`crop_transform` maps 468 MediaPipe landmarks (or the template's projected vertices with
the same indices) to a similarity transform, source pixels -> crop pixels, for a square crop of
``ml_backend.model.camera.CROP_SIZE``:

* **Rotation**: the eye line (right-eye center -> left-eye center) becomes horizontal, pointing
  to +x.  Eye centers are the midpoints of the eye corners (33/133 right, 362/263 left), which
  blinking does not move.
* **Scale**: the face extent ``E = max(EYE_FACTOR * |e2e|, MOUTH_FACTOR * |e2m|)`` (e2e: eye
  center to eye center; e2m: eyes' midpoint to mouth center, the midpoint of the mouth corners
  61/291), as in FFHQ's alignment: yaw shortens e2e, pitch shortens e2m, rarely both, and
  neither depends much on expression.  ``E`` becomes ``FACE_EXTENT_FRACTION * CROP_SIZE`` px.
* **Center**: the anchor ``eyes' midpoint + ANCHOR_EYE_TO_MOUTH * e2m`` goes to the crop center.

Landmarks must come from a non-mirrored view (the subject's left eye on the image's right); a
mirrored frame is flipped first (:func:`mirror_matrix`), see docs/video.md.

Pixel convention (docs/architecture.md): origin at the top-left *corner*, pixel centers at
half-integers, for both source and crop.  Matrices are float64 (2, 3): ``crop = M @ [x, y, 1]``.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import InputError
from ..model.camera import CROP_SIZE

RIGHT_EYE_CORNERS = (33, 133)
"""Subject's right eye: outer, inner corner (MediaPipe indices)."""
LEFT_EYE_CORNERS = (362, 263)
"""Subject's left eye: inner, outer corner."""
MOUTH_CORNERS = (61, 291)
"""Subject's right, left mouth corner."""
EYE_FACTOR = 2.0
"""Face extent per eye-to-eye distance (FFHQ's 2.0)."""
MOUTH_FACTOR = 1.8
"""Face extent per eyes-to-mouth distance (FFHQ's 1.8)."""
FACE_EXTENT_FRACTION = 0.45
"""Face extent E as a fraction of the crop side (about the framing of the template at
``camera.DEFAULT_DISTANCE_M``: the face oval spans about 62 % of the crop's height)."""
ANCHOR_EYE_TO_MOUTH = 0.4
"""The crop center lies this fraction of the way from the eyes' midpoint to the mouth center."""
ANTIALIAS_BELOW_SCALE = 0.5
"""apply_crop pre-shrinks the source (area averaging) when the crop scale is below this."""
MIN_EXTENT_PX = 1e-3
"""Below this face extent (pixels) the landmarks are degenerate."""


def face_frame(landmarks_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(anchor (2,), unit eye-line direction (2,), face extent E in px) from landmarks (468, 2)."""
    points = np.asarray(landmarks_px, dtype=np.float64)
    if points.ndim != 2 or points.shape[0] < 468 or points.shape[1] != 2 or not np.isfinite(points).all():
        raise InputError(f"crop_transform needs finite landmarks (468, 2); got shape {points.shape}")
    right_eye = points[list(RIGHT_EYE_CORNERS)].mean(axis=0)
    left_eye = points[list(LEFT_EYE_CORNERS)].mean(axis=0)
    mouth = points[list(MOUTH_CORNERS)].mean(axis=0)
    eye_mid = 0.5 * (right_eye + left_eye)
    eye_to_eye = left_eye - right_eye
    eye_to_mouth = mouth - eye_mid
    extent = max(EYE_FACTOR * float(np.hypot(*eye_to_eye)), MOUTH_FACTOR * float(np.hypot(*eye_to_mouth)))
    if extent < MIN_EXTENT_PX:
        raise InputError("crop_transform: the landmarks collapse to a point (eyes and mouth coincide)")
    norm = float(np.hypot(*eye_to_eye))
    direction = eye_to_eye / norm if norm > 0 else np.array([1.0, 0.0])
    anchor = eye_mid + ANCHOR_EYE_TO_MOUTH * eye_to_mouth
    return anchor, direction, extent


def crop_transform(landmarks468_px: np.ndarray, crop_size: int = CROP_SIZE) -> np.ndarray:
    """Similarity transform (2, 3) float64, source px -> crop px, from landmarks (468, 2) in px.

    See the module docstring for the definition.  Works on any points with MediaPipe's index
    semantics, e.g. the template's vertices projected by the crop camera.
    """
    anchor, direction, extent = face_frame(landmarks468_px)
    scale = FACE_EXTENT_FRACTION * crop_size / extent
    cos, sin = direction
    # Rotate by -angle(direction): the eye line maps onto +x.
    linear = scale * np.array([[cos, sin], [-sin, cos]])
    center = np.array([crop_size / 2.0, crop_size / 2.0])
    return np.hstack([linear, (center - linear @ anchor)[:, None]])


def transform_points(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a (2, 3) affine matrix to points (..., 2); NaNs stay NaN."""
    matrix = np.asarray(matrix, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ matrix[:, :2].T + matrix[:, 2]


def invert_crop(matrix: np.ndarray) -> np.ndarray:
    """Inverse (2, 3) of an invertible affine (2, 3): crop px -> source px."""
    matrix = np.asarray(matrix, dtype=np.float64)
    inverse_linear = np.linalg.inv(matrix[:, :2])
    return np.hstack([inverse_linear, (-inverse_linear @ matrix[:, 2])[:, None]])


def compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """The (2, 3) affine ``outer ∘ inner`` (apply ``inner`` first)."""
    outer = np.asarray(outer, dtype=np.float64)
    inner = np.asarray(inner, dtype=np.float64)
    return np.hstack([outer[:, :2] @ inner[:, :2], (outer[:, :2] @ inner[:, 2] + outer[:, 2])[:, None]])


def mirror_matrix(width: int) -> np.ndarray:
    """The (2, 3) horizontal flip of an image ``width`` px wide: x -> width - x."""
    return np.array([[-1.0, 0.0, float(width)], [0.0, 1.0, 0.0]])


def to_cv2_matrix(matrix: np.ndarray) -> np.ndarray:
    """Our corner-origin matrix as OpenCV's center-origin one (cv2 puts pixel centers on integers)."""
    shift_in = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]])
    shift_out = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5]])
    return compose(shift_out, compose(matrix, shift_in))


def matrix_scale(matrix: np.ndarray) -> float:
    """Isotropic scale of a similarity (2, 3) (sqrt of |det|)."""
    return float(np.sqrt(abs(np.linalg.det(np.asarray(matrix, dtype=np.float64)[:, :2]))))


def _preshrink(image: np.ndarray, matrix: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-average the part of ``image`` the crop sees by an integer factor; returns (image, matrix)."""
    factor = int(1.0 / matrix_scale(matrix))
    corners = transform_points(
        np.array([[0, 0], [size, 0], [0, size], [size, size]], float), invert_crop(matrix)
    )
    height, width = image.shape[:2]
    x0 = max(int(np.floor(corners[:, 0].min())) - factor, 0)
    y0 = max(int(np.floor(corners[:, 1].min())) - factor, 0)
    x1 = min(int(np.ceil(corners[:, 0].max())) + factor, width)
    y1 = min(int(np.ceil(corners[:, 1].max())) + factor, height)
    x1 = x0 + (x1 - x0) // factor * factor
    y1 = y0 + (y1 - y0) // factor * factor
    if x1 <= x0 or y1 <= y0:
        return image, matrix
    region = image[y0:y1, x0:x1]
    small = cv2.resize(region, ((x1 - x0) // factor, (y1 - y0) // factor), interpolation=cv2.INTER_AREA)
    to_source = np.array([[factor, 0.0, x0], [0.0, factor, y0]], dtype=np.float64)
    return small, compose(matrix, to_source)


def apply_crop(image: np.ndarray, matrix: np.ndarray, size: int = CROP_SIZE) -> np.ndarray:
    """Warp ``image`` (H, W[, C]) into a (size, size[, C]) crop with ``matrix`` (source -> crop px).

    Bilinear; pixels the source does not cover are 0.  When the crop shrinks the face by more
    than ``1 / ANTIALIAS_BELOW_SCALE`` the source is area-averaged first, so huge frames do not
    alias.  Keeps the dtype.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (2, 3) or not np.isfinite(matrix).all():
        raise InputError(f"apply_crop needs a finite (2, 3) matrix; got {matrix.shape}")
    if matrix_scale(matrix) < ANTIALIAS_BELOW_SCALE:
        image, matrix = _preshrink(image, matrix, size)
    return cv2.warpAffine(
        image,
        to_cv2_matrix(matrix),
        (size, size),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
