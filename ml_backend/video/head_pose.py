"""How far each analyzed frame shows the face turned: yaw and pitch in the crop camera.

A face's shape shows in how its outline and features move as it turns, so the persona needs
frames across a range of views.  Each frame's crop landmarks are fitted with the template's
rigid landmark layout by a perspective-n-point solve in the crop camera
(``ml_backend.model.camera``: the ray through the face's center is its optical axis, so the
angles are the face's turn away from the line of sight, whatever its place in the frame).

Angles in degrees: ``yaw`` > 0 when the face turns toward the image's right, ``pitch`` > 0 when
it tilts up.  :func:`coverage` summarizes a clip (robust percentiles) and
:func:`coverage_warning` says when the views are too narrow for a shape, and what to do.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..model.camera import BLENDER_TO_CAMERA, intrinsics

RIGID_LANDMARKS = (
    # eye corners, brows' inner ends, nose bridge / tip / wings, forehead, cheeks, temples,
    # chin: points an expression moves little
    33, 133, 362, 263, 55, 285, 168, 6, 197, 195, 5, 4, 1, 98, 327, 10, 151, 9,
    234, 454, 93, 323, 127, 356, 116, 345, 50, 280, 152,
)  # fmt: skip
"""MediaPipe landmark indices fitted rigidly (a rotation and a translation per frame)."""
EXTREME_PERCENTILE = 5.0
"""The coverage's ends are the 5th and 95th percentiles of the frames' angles (a few badly
tracked frames do not make a range)."""
MIN_SHAPE_TURN_DEG = 20.0
"""Yaw each way (from the clip's middle view) under which its frames carry little shape."""


def _object_points() -> np.ndarray:
    from ..template import load as load_template

    template = load_template()
    points = np.asarray(template.neutral, np.float64)[template.landmarks468[list(RIGID_LANDMARKS)]]
    return points @ BLENDER_TO_CAMERA.T


def view_angles(crop_landmarks: np.ndarray, found: np.ndarray) -> np.ndarray:
    """(T, 2) float32 [yaw, pitch] degrees from crop landmarks (T, 468, 2) px; NaN where not
    ``found`` (T,) or where the fit fails."""
    objects = _object_points()
    camera = intrinsics()
    out = np.full((len(found), 2), np.nan, np.float32)
    for t in np.flatnonzero(np.asarray(found, bool)):
        image = np.asarray(crop_landmarks[t], np.float64)[list(RIGID_LANDMARKS)]
        if not np.isfinite(image).all():
            continue
        ok, rvec, _ = cv2.solvePnP(objects, image, camera, None, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            continue
        rotation, _ = cv2.Rodrigues(rvec)
        forward = rotation @ np.array([0.0, 0.0, -1.0])  # the face's outward normal, camera axes
        yaw = math.degrees(math.atan2(forward[0], -forward[2]))
        pitch = math.degrees(math.atan2(-forward[1], math.hypot(forward[0], forward[2])))
        out[t] = (yaw, pitch)
    return out


def coverage(angles: np.ndarray) -> dict[str, list[float]]:
    """``{"yaw": [low, high], "pitch": [low, high]}`` degrees over frames with a pose (robust ends);
    empty lists when no frame has one."""
    result: dict[str, list[float]] = {}
    for column, name in enumerate(("yaw", "pitch")):
        values = np.asarray(angles, np.float64)[:, column]
        values = values[np.isfinite(values)]
        ends = np.percentile(values, [EXTREME_PERCENTILE, 100 - EXTREME_PERCENTILE]) if len(values) else []
        result[name] = [round(float(v), 1) for v in ends]
    return result


def coverage_warning(span: dict[str, list[float]]) -> str | None:
    """A warning when the frames turn less than MIN_SHAPE_TURN_DEG each way, else None."""
    yaw = span.get("yaw") or []
    if len(yaw) != 2:
        return None
    middle = 0.5 * (yaw[0] + yaw[1])
    each_way = 0.5 * (yaw[1] - yaw[0])
    if each_way >= MIN_SHAPE_TURN_DEG:
        return None
    pitch = span.get("pitch") or [float("nan")] * 2
    return (
        f"the head turns only {yaw[0]:+.0f} to {yaw[1]:+.0f} degrees (pitch {pitch[0]:+.0f} to "
        f"{pitch[1]:+.0f}): about {each_way:.0f} each way around {middle:+.0f}, under the "
        f"{MIN_SHAPE_TURN_DEG:.0f} that show the face's shape; the persona keeps the skin but its shape "
        "stays close to the template. For a personal shape, film the head turning slowly left and "
        "right (and a little up and down)"
    )
