"""Jaw, mouth and tongue blendshapes.

Jaw shapes move the skin by the mandible's rigid motion weighted by
:attr:`RigContext.jaw_weight`.  Lip shapes use geodesic falloffs from the mouth corners and
the inner-lip contours; the geodesic lip ratio keeps upper-lip motions off the lower lip.
Builders of "Left" shapes return the subject's left version (mirrored for the right).
"""

from __future__ import annotations

import numpy as np

from .context import (
    CHIN_BOSS,
    LOWER_LIP_OUTER_L,
    MOUTH_CORNER_INNER_L,
    MOUTH_CORNER_INNER_R,
    MOUTH_CORNER_OUTER_L,
    MOUTH_CORNER_OUTER_R,
    UPPER_LIP_OUTER_L,
    RigContext,
)
from .fields import falloff, smoothstep

JAW_OPEN_LIP_GAP_M = 0.020
"""How much jawOpen at weight 1 widens the gap between the inner lips on the midline."""
JAW_SIDE_SHIFT_M = 0.008
"""Chin travel of jawLeft."""
JAW_FORWARD_M = 0.006
TONGUE_OUT_JAW_FRACTION = 0.5
TONGUE_OUT_TRAVEL = np.array([0.0, -0.032, 0.005])
"""Forward, and up onto the lower lip (the tongue rests below the slit)."""
LIP_SELECT_LOW, LIP_SELECT_HIGH = 0.40, 0.60
CORNER_SMILE_RADIUS_M = 0.032
SMILE_CORNER = np.array([0.005, 0.005, 0.008])
SMILE_CHEEK = np.array([0.0, -0.0015, 0.0035])
SMILE_CHEEK_RADIUS_M = 0.017
CHEEK_APPLE_L = (330, 347, 280, 425, 266)
FROWN_RADIUS_M = 0.026
FROWN_CORNER = np.array([0.0015, 0.0005, -0.0065])
DIMPLE_RADIUS_M = 0.020
DIMPLE_CORNER = np.array([0.0025, 0.0045, 0.0005])
STRETCH_RADIUS_M = 0.030
STRETCH_CORNER = np.array([0.0075, 0.0015, -0.004])
LIP_RED_RADIUS_M = 0.010
LIP_ZONE_RADIUS_M = 0.024
PRESS_LIP = 0.0018
PRESS_BACK = 0.0012
PRESS_SLIT_BAND_M = 0.004
"""The lips thin toward the slit; the slit itself (lips already touching) stays."""
LOWER_DOWN = np.array([0.0005, -0.001, -0.0055])
UPPER_UP = np.array([0.0, -0.001, 0.0055])
LIP_PART_RADIUS_M = 0.020
MOUTH_SIDE_SHIFT = np.array([0.008, 0.0015, 0.0])
MOUTH_SHIFT_RADIUS_M = 0.036
"""mouthLeft carries the philtrum and chin skin along, not just the lips."""
FUNNEL_FORWARD_M = 0.007
FUNNEL_OPEN_M = 0.0035
FUNNEL_NARROW_M = 0.004
PUCKER_FORWARD_M = 0.011
PUCKER_NARROW_M = 0.009
CORNER_NARROW_RADIUS_M = 0.025
ROLL_BACK_M = 0.0045
ROLL_TURN_M = 0.0025
SHRUG_LOWER = np.array([0.0, -0.0015, 0.0045])
SHRUG_LOWER_RADIUS_M = 0.032
SHRUG_CARRY_RADIUS_M = 0.008
CHIN_AND_LOWER_LIP = (CHIN_BOSS, 18, 200, 17, 16, 175)
SHRUG_UPPER = np.array([0.0, -0.002, 0.0035])
UPPER_LIP_CENTER = (0, 37, 267, 164, 11)
LIPS_PART_M = 0.003


def lip_select(ctx: RigContext) -> tuple[np.ndarray, np.ndarray]:
    """(upper-lip side, lower-lip side) selectors ``(Vs,)`` from the geodesic lip ratio."""
    lower = smoothstep(LIP_SELECT_LOW, LIP_SELECT_HIGH, ctx.lip_ratio)
    return 1.0 - lower, lower


def corner_region(ctx: RigContext, radius: float, plateau: float = 0.1) -> np.ndarray:
    """Falloff ``(Vs,)`` around the subject's left mouth corner (outer and inner landmark)."""
    return ctx.region((MOUTH_CORNER_OUTER_L, MOUTH_CORNER_INNER_L), radius, plateau)


def midline_profile(ctx: RigContext) -> np.ndarray:
    """``(Vs,)``: 1 on the midline, falling to 0 at the mouth corners (cosine in X)."""
    half_width = abs(ctx.point(MOUTH_CORNER_OUTER_L)[0])
    t = np.clip(np.abs(ctx.skin_positions[:, 0]) / half_width, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * t))


def toward_midline(ctx: RigContext, amount: float) -> np.ndarray:
    """``(Vs, 3)``: a displacement of ``amount`` meters toward X = 0 (zero on the midline)."""
    out = np.zeros((ctx.num_skin, 3))
    out[:, 0] = -amount * np.tanh(ctx.skin_positions[:, 0] / 0.006)
    return out


def jaw_open_angle(ctx: RigContext) -> float:
    """Hinge angle (radians) that widens the midline inner-lip gap by :data:`JAW_OPEN_LIP_GAP_M`."""
    upper, lower = 13, 14
    points = ctx.skin_positions[[upper, lower]]
    weight = ctx.jaw_weight[[upper, lower]]

    def gap(angle: float) -> float:
        moved = points + weight[:, None] * ctx.jaw_motion(points, open_angle=angle)
        return float(np.linalg.norm(moved[0] - moved[1]) - np.linalg.norm(points[0] - points[1]))

    lo, hi = 0.0, 0.6
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) < JAW_OPEN_LIP_GAP_M else (lo, mid)
    return 0.5 * (lo + hi)


def _jaw(ctx: RigContext, **motion: float) -> np.ndarray:
    skin = ctx.jaw_weight[:, None] * ctx.jaw_motion(ctx.skin_positions, **motion)
    return ctx.full(skin, jaw=motion)


def jaw_open(ctx: RigContext) -> np.ndarray:
    """jawOpen: the mandible rotates about the hinge axis; the lips part by 20 mm."""
    return _jaw(ctx, open_angle=jaw_open_angle(ctx))


def jaw_forward(ctx: RigContext) -> np.ndarray:
    """jawForward: the mandible slides forward."""
    return _jaw(ctx, forward=JAW_FORWARD_M)


def jaw_left(ctx: RigContext) -> np.ndarray:
    """jawLeft: the mandible swings toward the subject's left (+X) about a vertical axis."""
    chin_lever = float(ctx.jaw_motion(ctx.skin_positions[[152]], yaw=1e-3)[0, 0] / 1e-3)
    return _jaw(ctx, yaw=JAW_SIDE_SHIFT_M / chin_lever)


def mouth_close(ctx: RigContext) -> np.ndarray:
    """mouthClose: the lips close against an open jaw (undoes jawOpen on the lips).

    ARKit's mouthClose is "lips closed independent of jaw position": jawOpen + mouthClose at
    weight 1 is an open jaw with closed lips.  Alone, it pushes the lower lip up into the upper.
    """
    _upper_side, lower_side = lip_select(ctx)
    open_skin = ctx.jaw_weight[:, None] * ctx.jaw_motion(ctx.skin_positions, open_angle=jaw_open_angle(ctx))
    lips = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_ZONE_RADIUS_M, plateau=0.3)
    skin = -(lips * lower_side)[:, None] * open_skin
    return ctx.full(skin)


def mouth_funnel(ctx: RigContext) -> np.ndarray:
    """mouthFunnel: lips flare forward into an open O, corners drawn in."""
    upper_side, lower_side = lip_select(ctx)
    lips = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_ZONE_RADIUS_M, plateau=0.35)
    red = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_RED_RADIUS_M, plateau=0.3)
    skin = np.zeros((ctx.num_skin, 3))
    skin[:, 1] -= FUNNEL_FORWARD_M * lips
    skin[:, 2] += FUNNEL_OPEN_M * red * midline_profile(ctx) * (upper_side - lower_side)
    corners = np.maximum(
        corner_region(ctx, CORNER_NARROW_RADIUS_M),
        ctx.region((MOUTH_CORNER_OUTER_R, MOUTH_CORNER_INNER_R), CORNER_NARROW_RADIUS_M, 0.1),
    )
    skin += corners[:, None] * toward_midline(ctx, FUNNEL_NARROW_M)
    return ctx.full(skin)


def mouth_pucker(ctx: RigContext) -> np.ndarray:
    """mouthPucker: lips pushed forward and gathered narrow, closed (a kiss)."""
    lips = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_ZONE_RADIUS_M, plateau=0.35)
    red = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_RED_RADIUS_M, plateau=0.3)
    skin = np.zeros((ctx.num_skin, 3))
    skin[:, 1] -= PUCKER_FORWARD_M * lips * (0.6 + 0.4 * red)
    corners = np.maximum(
        corner_region(ctx, CORNER_NARROW_RADIUS_M),
        ctx.region((MOUTH_CORNER_OUTER_R, MOUTH_CORNER_INNER_R), CORNER_NARROW_RADIUS_M, 0.1),
    )
    skin += corners[:, None] * toward_midline(ctx, PUCKER_NARROW_M)
    return ctx.full(skin)


def mouth_left(ctx: RigContext) -> np.ndarray:
    """mouthLeft: the whole mouth shifts toward the subject's left."""
    lips = ctx.region(
        np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_ZONE_RADIUS_M * 1.2, plateau=0.35
    )
    return ctx.full(lips[:, None] * MOUTH_SIDE_SHIFT)


def mouth_smile(ctx: RigContext) -> np.ndarray:
    """mouthSmileLeft: the left corner pulls up and back, the cheek apple lifts."""
    skin = corner_region(ctx, CORNER_SMILE_RADIUS_M)[:, None] * SMILE_CORNER
    skin += ctx.region(CHEEK_APPLE_L, SMILE_CHEEK_RADIUS_M, 0.2)[:, None] * SMILE_CHEEK
    return ctx.full(skin * ctx.left_side()[:, None])


def mouth_frown(ctx: RigContext) -> np.ndarray:
    """mouthFrownLeft: the left corner pulls down."""
    return ctx.full(corner_region(ctx, FROWN_RADIUS_M)[:, None] * FROWN_CORNER * ctx.left_side()[:, None])


def mouth_dimple(ctx: RigContext) -> np.ndarray:
    """mouthDimpleLeft: the left corner pulls back and out (buccinator)."""
    return ctx.full(corner_region(ctx, DIMPLE_RADIUS_M)[:, None] * DIMPLE_CORNER * ctx.left_side()[:, None])


def mouth_stretch(ctx: RigContext) -> np.ndarray:
    """mouthStretchLeft: the left corner pulls out sideways and down (risorius/platysma)."""
    return ctx.full(
        corner_region(ctx, STRETCH_RADIUS_M, 0.15)[:, None] * STRETCH_CORNER * ctx.left_side()[:, None]
    )


def mouth_press(ctx: RigContext) -> np.ndarray:
    """mouthPressLeft: the left halves of the lips press together and back."""
    upper_side, lower_side = lip_select(ctx)
    distance = ctx.geodesic(np.concatenate([ctx.inner_upper, ctx.inner_lower]))
    red = falloff(distance, LIP_RED_RADIUS_M, plateau=0.3)
    band = red * smoothstep(0.0, PRESS_SLIT_BAND_M, distance)
    skin = np.zeros((ctx.num_skin, 3))
    skin[:, 2] = PRESS_LIP * band * (lower_side - upper_side)
    skin[:, 1] = PRESS_BACK * red
    return ctx.full(skin * ctx.left_side()[:, None])


def mouth_lower_down(ctx: RigContext) -> np.ndarray:
    """mouthLowerDownLeft: the left part of the lower lip pulls down, baring the teeth."""
    _, lower_side = lip_select(ctx)
    region = ctx.region((*LOWER_LIP_OUTER_L, MOUTH_CORNER_INNER_L), LIP_PART_RADIUS_M, 0.2)
    return ctx.full((region * lower_side * ctx.left_side())[:, None] * LOWER_DOWN)


def mouth_upper_up(ctx: RigContext) -> np.ndarray:
    """mouthUpperUpLeft: the left part of the upper lip lifts."""
    upper_side, _ = lip_select(ctx)
    region = ctx.region(UPPER_LIP_OUTER_L, LIP_PART_RADIUS_M, 0.2)
    return ctx.full((region * upper_side * ctx.left_side())[:, None] * UPPER_UP)


def _roll(ctx: RigContext, lower: bool) -> np.ndarray:
    upper_side, lower_side = lip_select(ctx)
    chain = ctx.inner_lower if lower else ctx.inner_upper
    red = ctx.region(chain, LIP_RED_RADIUS_M, plateau=0.2) * (lower_side if lower else upper_side)
    turn = ROLL_TURN_M if lower else -ROLL_TURN_M
    return ctx.full((red * midline_profile(ctx) ** 0.5)[:, None] * np.array([0.0, ROLL_BACK_M, turn]))


def mouth_roll_lower(ctx: RigContext) -> np.ndarray:
    """mouthRollLower: the lower lip rolls in over the teeth."""
    return _roll(ctx, lower=True)


def mouth_roll_upper(ctx: RigContext) -> np.ndarray:
    """mouthRollUpper: the upper lip rolls in."""
    return _roll(ctx, lower=False)


def mouth_shrug_lower(ctx: RigContext) -> np.ndarray:
    """mouthShrugLower: the chin boss and lower lip push up (mentalis)."""
    upper_side, lower_side = lip_select(ctx)
    region = ctx.region(CHIN_AND_LOWER_LIP, SHRUG_LOWER_RADIUS_M, 0.3) * lower_side
    skin = region[:, None] * SHRUG_LOWER
    # The closed lips touch: the upper lip's margin is pushed up with the lower lip.
    slit_lift = float(region[ctx.inner_lower].max())
    carried = ctx.region(ctx.inner_upper, SHRUG_CARRY_RADIUS_M, 0.2) * upper_side * midline_profile(ctx)
    skin += (slit_lift * carried)[:, None] * SHRUG_LOWER
    return ctx.full(skin)


def mouth_shrug_upper(ctx: RigContext) -> np.ndarray:
    """mouthShrugUpper: the upper lip pushes up and forward."""
    upper_side, _ = lip_select(ctx)
    region = ctx.region(UPPER_LIP_CENTER, LIP_PART_RADIUS_M, 0.3) * upper_side
    return ctx.full(region[:, None] * SHRUG_UPPER)


def lips_part(ctx: RigContext) -> np.ndarray:
    """lipsPart (FACS AU25): the lips part at the middle, the jaw stays still."""
    upper_side, lower_side = lip_select(ctx)
    red = ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_RED_RADIUS_M, plateau=0.3)
    skin = np.zeros((ctx.num_skin, 3))
    skin[:, 2] = LIPS_PART_M * red * midline_profile(ctx) * (upper_side - lower_side)
    return ctx.full(skin)


def tongue_out(ctx: RigContext) -> np.ndarray:
    """tongueOut: the jaw drops part way and the tongue slides out past the lips."""
    angle = TONGUE_OUT_JAW_FRACTION * jaw_open_angle(ctx)
    skin = ctx.jaw_weight[:, None] * ctx.jaw_motion(ctx.skin_positions, open_angle=angle)
    tongue = np.broadcast_to(TONGUE_OUT_TRAVEL, (len(ctx.geometry.tongue_vertices), 3))
    return ctx.full(skin, jaw={"open_angle": angle}, tongue=np.array(tongue))


def lip_zone(ctx: RigContext) -> np.ndarray:
    """Falloff ``(Vs,)`` over both lips and a band of skin around them."""
    return ctx.region(np.concatenate([ctx.inner_upper, ctx.inner_lower]), LIP_ZONE_RADIUS_M, plateau=0.35)
