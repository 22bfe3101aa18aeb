"""The 68 iBUG / 300-W landmarks as template vertices (a MediaPipe-468 -> iBUG-68 correspondence).

Points 17..67 (brows, nose, eyes, lips) use the MediaPipe landmarks commonly paired with them.
Left-side points are the mirror images of the right-side ones, so the set is exactly
symmetric.  The jaw line (0..16) is resampled: nine points evenly spaced by arc length along
MediaPipe's face oval from the subject's right ear-level point (127) to the chin (152), and
their mirror images for 9..16.  iBUG numbers from the image's left, i.e. the subject's right.
"""

from __future__ import annotations

import numpy as np

from ..errors import FormatError

JAW_START = 127
CHIN = 152
JAW_POINTS_PER_SIDE = 9
"""iBUG 0..8: ear level to chin on the subject's right."""
RIGHT_BROW = (70, 63, 105, 66, 107)
"""iBUG 17..21, outer to inner (the subject's right brow)."""
NOSE_BRIDGE = (168, 197, 5, 4)
"""iBUG 27..30, nasion to tip."""
NOSE_BASE_RIGHT = (75, 97)
"""iBUG 31, 32; 33 is subnasale 2; 34, 35 mirror them."""
SUBNASALE = 2
RIGHT_EYE = (33, 160, 158, 133, 153, 144)
"""iBUG 36..41: outer corner, two upper-lid points, inner corner, two lower-lid points."""
OUTER_LIP_UPPER_RIGHT = (61, 39, 37)
"""iBUG 48, 49, 50; 51 is the upper lip top 0; 52..54 mirror 50..48."""
UPPER_LIP_TOP = 0
OUTER_LIP_LOWER_RIGHT = (84, 181)
"""iBUG 58, 59; 57 is the lower lip bottom 17; 55, 56 mirror 59, 58."""
LOWER_LIP_BOTTOM = 17
INNER_UPPER_RIGHT = (78, 82)
"""iBUG 60, 61; 62 is 13; 63, 64 mirror 61, 60."""
INNER_UPPER_MID = 13
INNER_LOWER_RIGHT = 87
"""iBUG 67; 66 is 14; 65 mirrors 67."""
INNER_LOWER_MID = 14


def jaw_right(outline: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """iBUG 0..8: vertices of the face ``outline`` loop evenly spaced by arc length from 127 to 152."""
    loop = np.asarray(outline)
    if JAW_START not in loop or CHIN not in loop:
        raise FormatError("landmarks68: the face outline lacks landmark 127 or 152; rebuild the template.")
    i0 = int(np.flatnonzero(loop == JAW_START)[0])
    rolled = np.roll(loop, -i0)
    i1 = int(np.flatnonzero(rolled == CHIN)[0])
    forward = rolled[: i1 + 1]
    backward = np.concatenate([rolled[:1], rolled[i1:][::-1]])
    path = min((forward, backward), key=len)
    steps = np.linalg.norm(np.diff(positions[path], axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    targets = np.linspace(0.0, arc[-1], JAW_POINTS_PER_SIDE)
    return path[np.abs(arc[None, :] - targets[:, None]).argmin(axis=1)]


def ibug68(outline: np.ndarray, positions: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The 68 template vertex indices ``(68,)`` int64 in iBUG order."""
    m = np.asarray(mirror)
    jaw = jaw_right(outline, positions)
    right_brow = np.array(RIGHT_BROW)
    eye_r = np.array(RIGHT_EYE)
    # The left eye (iBUG 42..47) starts at the inner corner: mirror of 39, 38, 37, 36, 41, 40.
    eye_l = m[eye_r[[3, 2, 1, 0, 5, 4]]]
    points = np.concatenate(
        [
            jaw,
            m[jaw[-2::-1]],
            right_brow,
            m[right_brow[::-1]],
            NOSE_BRIDGE,
            NOSE_BASE_RIGHT,
            [SUBNASALE],
            m[np.array(NOSE_BASE_RIGHT[::-1])],
            eye_r,
            eye_l,
            OUTER_LIP_UPPER_RIGHT,
            [UPPER_LIP_TOP],
            m[np.array(OUTER_LIP_UPPER_RIGHT[::-1])],
            m[np.array(OUTER_LIP_LOWER_RIGHT[::-1])],
            [LOWER_LIP_BOTTOM],
            OUTER_LIP_LOWER_RIGHT,
            INNER_UPPER_RIGHT,
            [INNER_UPPER_MID],
            m[np.array(INNER_UPPER_RIGHT[::-1])],
            [m[INNER_LOWER_RIGHT], INNER_LOWER_MID, INNER_LOWER_RIGHT],
        ]
    ).astype(np.int64)
    if len(points) != 68:
        raise FormatError(f"landmarks68: built {len(points)} points instead of 68.")
    return points
