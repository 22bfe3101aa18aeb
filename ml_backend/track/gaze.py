"""Eye gaze from the crop image: the dark iris inside the FaceMesh eyelid contour.

When the analysis has FaceMesh iris landmarks (``analyze --iris``) their centers are used;
otherwise (the 468 points have no iris, and the lids follow gaze only vertically) the iris is
located in the (224 px, eye line horizontal) crop itself: inside each eye's lid polygon, the
pixels darker than the midpoint of the iris (10th percentile) and sclera (90th) brightness are
weighted by how much darker they are, and their centroid is the iris center.  Its offset from the eye center, in units of
half the eye width, becomes yaw (along the eye line) and pitch (across it) through
``RAD_PER_HALF_WIDTH``.  Closed eyes (lid opening below ``MIN_OPENNESS`` of the eye width)
give NaN, which the pipeline fills from neighbouring frames.

Channels: ARKit ``eyeLook{In,Out,Up,Down}{Left,Right}`` (Left = the subject's left eye,
MediaPipe's 263/362 side) and ``Motion.eye_rotation`` (Blender 'XYZ': rx > 0 looks down,
rz > 0 looks toward the subject's left, as for the head).
"""

from __future__ import annotations

import cv2
import numpy as np

RIGHT_EYE_CONTOUR = (33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7)
"""The subject's right eye lid contour (MediaPipe indices), outer corner first."""
LEFT_EYE_CONTOUR = (263, 466, 388, 387, 386, 385, 384, 398, 362, 382, 381, 380, 374, 373, 390, 249)
"""The subject's left eye lid contour."""
EYE_CORNERS = ((33, 133), (263, 362))
"""(outer, inner) corners, right eye then left eye."""
EYE_LIDS = ((159, 145), (386, 374))
"""(upper, lower) lid midpoints, right eye then left eye."""
DARK_PERCENTILE = 10.0
BRIGHT_PERCENTILE = 90.0
"""Iris and sclera brightness inside the opening; pixels darker than their midpoint are iris."""
MIN_CONTRAST = 12.0
"""Gray levels between iris and sclera below which the eye is not measured (too dark, blurred)."""
MIN_OPENNESS = 0.12
"""Lid opening / eye width below which the iris is not measured (blink)."""
RAD_PER_HALF_WIDTH = 0.9
"""Gaze angle for an iris offset of half the eye width (the iris reaches about 0.6 of it at
the comfortable limit of ~30 degrees)."""
PITCH_GAIN = 1.5
"""Vertical offsets are smaller than horizontal ones for the same angle (the opening is
narrower than the width), so pitch gets this extra gain."""
FULL_LOOK_RAD = 0.6
"""Gaze angle at which an eyeLook channel reaches 1 (about 35 degrees)."""
EYE_SIDES = ("Left", "Right")


def _eye_gaze(gray: np.ndarray, landmarks: np.ndarray, side: int) -> tuple[float, float]:
    contour = (RIGHT_EYE_CONTOUR, LEFT_EYE_CONTOUR)[side]
    outer, inner = (landmarks[i] for i in EYE_CORNERS[side])
    upper, lower = (landmarks[i] for i in EYE_LIDS[side])
    width = float(np.linalg.norm(inner - outer))
    if not np.isfinite(width) or width < 2.0:
        return np.nan, np.nan
    if float(np.linalg.norm(upper - lower)) / width < MIN_OPENNESS:
        return np.nan, np.nan
    polygon = np.round(landmarks[list(contour)] - 0.5).astype(np.int32)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillPoly(mask, [polygon], 1)
    ys, xs = np.nonzero(mask)
    if xs.size < 6:
        return np.nan, np.nan
    values = gray[ys, xs]
    dark, bright = np.percentile(values, [DARK_PERCENTILE, BRIGHT_PERCENTILE])
    if bright - dark < MIN_CONTRAST:
        return np.nan, np.nan
    weight = np.clip(0.5 * (dark + bright) - values, 0.0, None)
    if weight.sum() <= 0:
        return np.nan, np.nan
    center = np.array([(xs + 0.5) @ weight, (ys + 0.5) @ weight]) / weight.sum()
    return _angles(center, landmarks, side)


def _angles(center: np.ndarray, landmarks: np.ndarray, side: int) -> tuple[float, float]:
    """(pitch down, yaw toward the subject's left) of an iris center, both crop pixels."""
    outer, inner = (landmarks[i] for i in EYE_CORNERS[side])
    width = float(np.linalg.norm(inner - outer))
    eye_center = 0.5 * (outer + inner)
    axis = (inner - outer) / width if side == 0 else (outer - inner) / width  # toward the subject's left
    normal = np.array([-axis[1], axis[0]])  # image "down" when the eye line is horizontal
    offset = center - eye_center
    yaw = float(offset @ axis) / (0.5 * width) * RAD_PER_HALF_WIDTH
    pitch = float(offset @ normal) / (0.5 * width) * RAD_PER_HALF_WIDTH * PITCH_GAIN
    return pitch, yaw


def gaze_from_iris(iris_centers: np.ndarray, crop_landmarks: np.ndarray) -> np.ndarray:
    """Eye angles ``(2, 2)`` (as :func:`gaze_angles`) from FaceMesh iris centers.

    ``iris_centers``: (2, 2) crop pixels, [subject's right, left eye] (the analysis's order);
    NaN rows give NaN angles.  Closed eyes give NaN as in :func:`gaze_angles`.
    """
    out = np.full((2, 2), np.nan)
    for side, row in ((0, 1), (1, 0)):  # output rows: left eye first
        center = np.asarray(iris_centers[side], np.float64)
        upper, lower = (crop_landmarks[i] for i in EYE_LIDS[side])
        outer, inner = (crop_landmarks[i] for i in EYE_CORNERS[side])
        width = float(np.linalg.norm(inner - outer))
        if not np.all(np.isfinite(center)) or width < 2.0:
            continue
        if float(np.linalg.norm(upper - lower)) / width < MIN_OPENNESS:
            continue
        out[row] = _angles(center, crop_landmarks, side)
    return out


def gaze_angles(crop_u8: np.ndarray, crop_landmarks: np.ndarray) -> np.ndarray:
    """Eye angles ``(2, 2)`` rad: rows (subject's left eye, right eye), columns (pitch down, yaw left).

    Args:
        crop_u8: (224, 224, 3) uint8 RGB analysis crop.
        crop_landmarks: (468, 2) FaceMesh landmarks in crop pixels.
    NaN where the eye is closed or not measurable.
    """
    gray = cv2.cvtColor(np.ascontiguousarray(crop_u8), cv2.COLOR_RGB2GRAY).astype(np.float32)
    right = _eye_gaze(gray, crop_landmarks, 0)
    left = _eye_gaze(gray, crop_landmarks, 1)
    return np.array([left, right], dtype=np.float64)


def fill_gaps(angles: np.ndarray) -> np.ndarray:
    """``(T, ...)`` angles with NaN frames filled by linear interpolation (0 when all are NaN)."""
    flat = np.array(angles, dtype=np.float64).reshape(len(angles), -1)
    index = np.arange(len(flat))
    for c in range(flat.shape[1]):
        good = np.isfinite(flat[:, c])
        flat[:, c] = np.interp(index, index[good], flat[good, c]) if good.any() else 0.0
    return flat.reshape(np.shape(angles))


def look_channels(angles: np.ndarray) -> dict[str, np.ndarray]:
    """ARKit eyeLook weights in [0, 1] from ``angles (T, 2, 2)`` (see :func:`gaze_angles`)."""
    out: dict[str, np.ndarray] = {}
    for eye, side in enumerate(EYE_SIDES):
        pitch, yaw = angles[:, eye, 0], angles[:, eye, 1]
        toward_left = np.clip(yaw / FULL_LOOK_RAD, 0.0, 1.0)
        toward_right = np.clip(-yaw / FULL_LOOK_RAD, 0.0, 1.0)
        # The subject's left eye looks "out" toward the subject's left; the right eye "in".
        out[f"eyeLookOut{side}"] = toward_left if side == "Left" else toward_right
        out[f"eyeLookIn{side}"] = toward_right if side == "Left" else toward_left
        out[f"eyeLookDown{side}"] = np.clip(pitch / FULL_LOOK_RAD, 0.0, 1.0)
        out[f"eyeLookUp{side}"] = np.clip(-pitch / FULL_LOOK_RAD, 0.0, 1.0)
    return out


def eye_rotation(angles: np.ndarray) -> np.ndarray:
    """``Motion.eye_rotation (T, 2, 3)`` Blender 'XYZ' Euler from ``angles (T, 2, 2)``."""
    out = np.zeros((len(angles), 2, 3), np.float32)
    out[:, :, 0] = angles[:, :, 0]
    out[:, :, 2] = angles[:, :, 1]
    return out


OPEN_PERCENTILE = 50.0
"""The video's open-eye contrast: this percentile of each eye's contrast over the tracked frames
(the median: eyes are open in most frames).  The 90th percentile let a few wide-eyed frames set
the level, and a heavy-lidded open look then read as closing (LivePortrait d10: 53 -> 23 % of
open frames under 0.2 once the image confirmed blinks; with the median 53 %, as without it)."""
BLINK_START = 0.75
"""Contrast / open contrast at which a blink starts to count (head turns and light vary it ~20 %)."""
BLINK_FULL = 0.5
"""Contrast / open contrast of a closed eye (the lash line and lid crease keep about half)."""


def eye_contrast(crop_u8: np.ndarray, crop_landmarks: np.ndarray) -> np.ndarray:
    """Brightness spread (90th - 10th percentile, gray levels) inside each lid contour, (2,):
    subject's left eye, right eye.  An open eye shows sclera and iris (high), a closed one lid
    skin (low).  NaN when the contour holds too few pixels."""
    gray = cv2.cvtColor(np.ascontiguousarray(crop_u8), cv2.COLOR_RGB2GRAY).astype(np.float32)
    out = np.full(2, np.nan)
    for row, contour in ((0, LEFT_EYE_CONTOUR), (1, RIGHT_EYE_CONTOUR)):
        points = crop_landmarks[list(contour)]
        if not np.all(np.isfinite(points)):
            continue
        mask = np.zeros(gray.shape, np.uint8)
        cv2.fillPoly(mask, [np.round(points - 0.5).astype(np.int32)], 1)
        values = gray[mask > 0]
        if values.size >= 6:
            low, high = np.percentile(values, [DARK_PERCENTILE, BRIGHT_PERCENTILE])
            out[row] = high - low
    return out


BLUR_GUARD = 0.25
"""Frames whose sharpness outside the eyes is below this fraction of the video's median are
not read photometrically (blur lowers the eye's contrast like a blink).  Measured: the blurred
frames of the jittered astronaut are at 0.12, the sample video's softest frames at 0.41."""
EYE_MARGIN_PX = 9
"""Erosion (px) of the outside-the-eyes mask, so lashes and lid creases do not count."""


def sharpness_outside_eyes(crop_u8: np.ndarray, crop_landmarks: np.ndarray) -> float:
    """Laplacian variance of the gray crop outside both lid contours (a blur measure blinks do not move)."""
    gray = cv2.cvtColor(np.ascontiguousarray(crop_u8), cv2.COLOR_RGB2GRAY).astype(np.float32)
    laplacian = cv2.Laplacian(gray, cv2.CV_32F)
    mask = np.ones(gray.shape, np.uint8)
    for contour in (LEFT_EYE_CONTOUR, RIGHT_EYE_CONTOUR):
        points = crop_landmarks[list(contour)]
        if np.all(np.isfinite(points)):
            cv2.fillPoly(mask, [np.round(points - 0.5).astype(np.int32)], 0)
    mask = cv2.erode(mask, np.ones((EYE_MARGIN_PX, EYE_MARGIN_PX), np.uint8))
    return float(laplacian[mask > 0].var())


def blink_from_contrast(contrast: np.ndarray, sharpness: np.ndarray | None = None) -> np.ndarray:
    """Photometric blink weights ``(T, 2)`` in [0, 1] from :func:`eye_contrast` over a video.

    Each eye's contrast is divided by its open-eye level (:data:`OPEN_PERCENTILE` over the
    video), then mapped linearly from :data:`BLINK_START` (0) to :data:`BLINK_FULL` (1).  This
    complements the landmark fit: FaceMesh's lids often stay open on closed eyes.  With
    ``sharpness (T,)`` (:func:`sharpness_outside_eyes`), blurred frames read 0.
    """
    c = np.array(contrast, np.float64)
    if sharpness is not None:
        sharp = np.asarray(sharpness, np.float64)
        c[sharp < BLUR_GUARD * np.nanmedian(sharp)] = np.nan
    out = np.zeros_like(c)
    for eye in range(c.shape[1]):
        good = np.isfinite(c[:, eye])
        if good.sum() < 3:
            continue
        ratio = c[good, eye] / max(float(np.percentile(c[good, eye], OPEN_PERCENTILE)), 1e-6)
        out[good, eye] = np.clip((BLINK_START - ratio) / (BLINK_START - BLINK_FULL), 0.0, 1.0)
    return out
