"""Eye blendshapes (subject's left; the right ones are mirrored): lids and eyeball rotations.

Lid motions are defined on the lid contours (upper and lower contour have the same number
of vertices, paired inner corner -> outer corner) and spread over the lid skin by a geodesic
falloff from the contour; each lid vertex takes the motion of its nearest contour vertex.
Moved lid skin is then put back at its rest distance from the eye center (:func:`wrap_lids`),
so lids slide over the eyeball instead of cutting through it.
"""

from __future__ import annotations

import numpy as np

from .context import RigContext
from .fields import falloff, rotation_matrix

UPPER_LID_RADIUS_M = 0.011
LOWER_LID_RADIUS_M = 0.008
LID_PLATEAU = 0.25
BLINK_MEET = 0.2
"""Where closed lids meet, as a fraction of the opening above the lower-lid line."""
SQUINT_LOWER_RISE = 0.40
SQUINT_UPPER_DROP = 0.12
SQUINT_CHEEK_RISE_M = 0.002
SQUINT_CHEEK_RADIUS_M = 0.015
WIDE_UPPER_RAISE_M = 0.0028
WIDE_LOWER_DROP_M = 0.0006
WRAP_REACH_M = 0.006
"""Lid vertices up to this far outside the eyeball are kept at their rest distance from its center."""
LOOK_HORIZONTAL_RAD = np.deg2rad(28.0)
LOOK_UP_RAD = np.deg2rad(22.0)
LOOK_DOWN_RAD = np.deg2rad(26.0)
LID_FOLLOW_UPPER = {"up": 0.45, "down": 0.65, "in": 0.15, "out": 0.15}
LID_FOLLOW_LOWER = {"up": 0.25, "down": 0.30, "in": 0.10, "out": 0.10}
CORNER_TAPER_POWER = 0.5
X_AXIS = np.array([1.0, 0.0, 0.0])
Z_AXIS = np.array([0.0, 0.0, 1.0])
SIDE = "L"
EYE_INDEX = 0


class Lids:
    """The left eye's lid contours and lid-skin weights."""

    def __init__(self, ctx: RigContext) -> None:
        self.ctx = ctx
        self.upper = ctx.skin.lids[(SIDE, "upper")]
        self.lower = ctx.skin.lids[(SIDE, "lower")]
        self.center = ctx.geometry.eye_centers[EYE_INDEX]
        distance_up, nearest_up = ctx.geodesic_with_source(self.upper)
        distance_lo, nearest_lo = ctx.geodesic_with_source(self.lower)
        position_up = {int(v): i for i, v in enumerate(self.upper)}
        position_lo = {int(v): i for i, v in enumerate(self.lower)}
        self.on_upper = distance_up <= distance_lo
        self.slot_upper = np.array([position_up[int(v)] for v in nearest_up])
        self.slot_lower = np.array([position_lo[int(v)] for v in nearest_lo])
        self.weight_upper = np.where(
            self.on_upper, falloff(distance_up, UPPER_LID_RADIUS_M, LID_PLATEAU), 0.0
        )
        self.weight_lower = np.where(
            ~self.on_upper, falloff(distance_lo, LOWER_LID_RADIUS_M, LID_PLATEAU), 0.0
        )

    def spread(self, upper_motion: np.ndarray, lower_motion: np.ndarray) -> np.ndarray:
        """Skin displacement ``(Vs, 3)`` from contour displacements ``(n, 3)`` of both lids."""
        return (
            self.weight_upper[:, None] * upper_motion[self.slot_upper]
            + self.weight_lower[:, None] * lower_motion[self.slot_lower]
        )

    def wrap_lids(self, displacement: np.ndarray) -> np.ndarray:
        """Keep moved lid vertices at their rest distance from the eye center (blended by lid weight)."""
        p = self.ctx.skin_positions
        rest = np.linalg.norm(p - self.center, axis=1)
        moved = p + displacement
        offset = moved - self.center
        radius = np.linalg.norm(offset, axis=1)
        wrapped = self.center + offset * (rest / np.maximum(radius, 1e-9))[:, None]
        near = rest < (rest[self.upper].min() + WRAP_REACH_M)
        weight = np.maximum(self.weight_upper, self.weight_lower) * near
        return displacement + weight[:, None] * (wrapped - moved)

    def close_toward(self, upper_fraction: float, lower_fraction: float) -> tuple[np.ndarray, np.ndarray]:
        """Contour motions moving the upper lid down and the lower lid up by fractions of the opening."""
        gap = self.ctx.skin_positions[self.lower] - self.ctx.skin_positions[self.upper]
        return upper_fraction * gap, -lower_fraction * gap

    def rotate_contours(
        self, axis: np.ndarray, angle: float, follow_upper: float, follow_lower: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Contour motions rotating the lid margins about the eye center by a fraction of ``angle``."""
        p = self.ctx.skin_positions
        motions = []
        for contour, follow in ((self.upper, follow_upper), (self.lower, follow_lower)):
            rot = rotation_matrix(axis, follow * angle)
            offset = p[contour] - self.center
            # The lid corners are anchored: the motion tapers to zero toward them.
            taper = np.sin(np.linspace(0.0, np.pi, len(contour))) ** CORNER_TAPER_POWER
            motions.append(taper[:, None] * (offset @ rot.T - offset))
        return motions[0], motions[1]


def eye_blink(ctx: RigContext) -> np.ndarray:
    """eyeBlinkLeft: the upper lid closes onto the lower-lid line; lids meet with no gap."""
    lids = Lids(ctx)
    upper, lower = lids.close_toward(1.0 - BLINK_MEET, BLINK_MEET)
    skin = lids.wrap_lids(lids.spread(upper, lower))
    # Wrapping keeps each margin at its own rest radius; seal the paired margins at their mean.
    p = ctx.skin_positions
    meet = 0.5 * (p[lids.upper] + skin[lids.upper] + p[lids.lower] + skin[lids.lower])
    skin[lids.upper] = meet - p[lids.upper]
    skin[lids.lower] = meet - p[lids.lower]
    return ctx.full(skin)


def eye_squint(ctx: RigContext) -> np.ndarray:
    """eyeSquintLeft: the lower lid rises, the upper lid drops a little, the cheek under the eye lifts."""
    lids = Lids(ctx)
    upper, lower = lids.close_toward(SQUINT_UPPER_DROP, SQUINT_LOWER_RISE)
    skin = lids.wrap_lids(lids.spread(upper, lower))
    cheek = ctx.region(lids.lower, SQUINT_CHEEK_RADIUS_M) * (1.0 - lids.weight_lower) * ~lids.on_upper
    skin[:, 2] += SQUINT_CHEEK_RISE_M * cheek * ctx.left_side()
    return ctx.full(skin)


def eye_wide(ctx: RigContext) -> np.ndarray:
    """eyeWideLeft: the upper lid retracts up over the eyeball, the lower lid drops slightly."""
    lids = Lids(ctx)
    n = len(lids.upper)
    profile = np.sin(np.linspace(0.0, np.pi, n))[:, None]
    upper = profile * np.array([0.0, 0.0, WIDE_UPPER_RAISE_M])
    lower = profile * np.array([0.0, 0.0, -WIDE_LOWER_DROP_M])
    return ctx.full(lids.wrap_lids(lids.spread(upper, lower)))


def _eye_look(ctx: RigContext, axis: np.ndarray, angle: float, direction: str) -> np.ndarray:
    lids = Lids(ctx)
    eye = ctx.geometry.eye_vertices[SIDE]
    rot = rotation_matrix(axis, angle)
    offset = ctx.positions[eye] - lids.center
    eyeball = offset @ rot.T - offset
    upper, lower = lids.rotate_contours(axis, angle, LID_FOLLOW_UPPER[direction], LID_FOLLOW_LOWER[direction])
    return ctx.full(lids.wrap_lids(lids.spread(upper, lower)), eyes={SIDE: eyeball})


def eye_look_up(ctx: RigContext) -> np.ndarray:
    """eyeLookUpLeft: the eyeball pitches up about its center; the upper lid follows partly."""
    return _eye_look(ctx, X_AXIS, -LOOK_UP_RAD, "up")


def eye_look_down(ctx: RigContext) -> np.ndarray:
    """eyeLookDownLeft: the eyeball pitches down; the upper lid follows it down."""
    return _eye_look(ctx, X_AXIS, LOOK_DOWN_RAD, "down")


def eye_look_in(ctx: RigContext) -> np.ndarray:
    """eyeLookInLeft: the left eye turns toward the nose (pupil toward -X)."""
    return _eye_look(ctx, Z_AXIS, -LOOK_HORIZONTAL_RAD, "in")


def eye_look_out(ctx: RigContext) -> np.ndarray:
    """eyeLookOutLeft: the left eye turns away from the nose (pupil toward +X)."""
    return _eye_look(ctx, Z_AXIS, LOOK_HORIZONTAL_RAD, "out")
