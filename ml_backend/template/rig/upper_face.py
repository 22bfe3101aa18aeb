"""Brow, cheek and nose blendshapes (subject's left for Left shapes)."""

from __future__ import annotations

import numpy as np

from .context import (
    BROW_INNER_L,
    BROW_L,
    BROW_OUTER_L,
    BUCCAL_L,
    CHEEK_L,
    CHEEK_UPPER_L,
    GLABELLA,
    NASOLABIAL_L,
    NOSE_ALA_L,
    NOSE_SIDE_L,
    RigContext,
)
from .fields import falloff
from .mouth import lip_select, lip_zone, toward_midline

FLIP_X = np.array([-1.0, 1.0, 1.0])
HEAD_AXIS_Y_M = 0.030
"""The head's vertical axis (X = 0, this Y): cheeks inflate away from it."""
BROW_DOWN = np.array([-0.0015, -0.001, -0.0048])
BROW_RADIUS_M = 0.020
BROW_INNER_UP = np.array([0.0, -0.0008, 0.0075])
BROW_INNER_RADIUS_M = 0.024
BROW_OUTER_UP = np.array([0.0, 0.0, 0.0065])
BROW_OUTER_RADIUS_M = 0.022
BROW_SQUEEZE_M = 0.0035
BROW_SQUEEZE_DOWN_M = 0.0015
BROW_SQUEEZE_RADIUS_M = 0.018
CHEEK_PUFF_M = 0.009
CHEEK_PUFF_RADIUS_M = 0.032
CHEEK_PUFF_LIPS_FORWARD_M = 0.002
CHEEK_SUCK_M = 0.006
CHEEK_SUCK_RADIUS_M = 0.026
CHEEK_SUCK_LIPS_FORWARD_M = 0.0025
CHEEK_SQUINT = np.array([0.0, -0.001, 0.0045])
CHEEK_SQUINT_RADIUS_M = 0.022
CHEEK_SQUINT_LID_SHARE = 0.35
"""The lower lid rises with the cheek, but by only this share of the cheek's lift."""
SNEER_ALA = np.array([0.0008, -0.0005, 0.0042])
SNEER_RADIUS_M = 0.016
SNEER_LIP_UP_M = 0.0018
SNEER_LIP_RADIUS_M = 0.012
NOSTRIL_DILATE_M = 0.0028
NOSTRIL_RADIUS_M = 0.009


def _both(ctx: RigContext, landmarks: tuple[int, ...]) -> tuple[int, ...]:
    """Landmarks plus their mirror images."""
    mirror = ctx.geometry.mirror
    return tuple(landmarks) + tuple(int(mirror[i]) for i in landmarks)


def _away_from_both_lids(ctx: RigContext) -> np.ndarray:
    return ctx.away_from_lids("L") * ctx.away_from_lids("R")


def brow_down(ctx: RigContext) -> np.ndarray:
    """browDownLeft: the left brow lowers and draws in."""
    region = ctx.region(BROW_L, BROW_RADIUS_M, 0.35) * ctx.left_side() * ctx.away_from_lids("L")
    return ctx.full(region[:, None] * BROW_DOWN)


def brow_inner_up(ctx: RigContext) -> np.ndarray:
    """browInnerUp: the inner ends of both brows rise (frontalis, medial)."""
    region = ctx.region(_both(ctx, BROW_INNER_L), BROW_INNER_RADIUS_M, 0.3) * _away_from_both_lids(ctx)
    return ctx.full(region[:, None] * BROW_INNER_UP)


def brow_outer_up(ctx: RigContext) -> np.ndarray:
    """browOuterUpLeft: the outer end of the left brow rises."""
    region = ctx.region(BROW_OUTER_L, BROW_OUTER_RADIUS_M, 0.3) * ctx.left_side() * ctx.away_from_lids("L")
    return ctx.full(region[:, None] * BROW_OUTER_UP)


def brow_squeeze(ctx: RigContext) -> np.ndarray:
    """browSqueeze (extra; corrugator, FACS AU4 medial part): inner brows pull together and a little down."""
    region = ctx.region(
        _both(ctx, BROW_INNER_L) + GLABELLA, BROW_SQUEEZE_RADIUS_M, 0.3
    ) * _away_from_both_lids(ctx)
    skin = region[:, None] * toward_midline(ctx, BROW_SQUEEZE_M)
    skin[:, 2] -= BROW_SQUEEZE_DOWN_M * region
    return ctx.full(skin)


def cheek_field(ctx: RigContext, landmarks: tuple[int, ...], radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth cheek weight ``(Vs,)`` (Euclidean falloff from the landmarks' mean, each side)
    and the outward direction ``(Vs, 3)`` (horizontal, away from the head's vertical axis)."""
    p = ctx.skin_positions
    center = ctx.point(*landmarks)
    weight = np.zeros(ctx.num_skin)
    for c in (center, center * FLIP_X):
        weight = np.maximum(weight, falloff(np.linalg.norm(p - c, axis=1), radius, 0.2))
    outward = p - np.array([0.0, HEAD_AXIS_Y_M, 0.0])
    outward[:, 2] = 0.0
    return weight, outward / np.maximum(np.linalg.norm(outward, axis=1, keepdims=True), 1e-9)


def cheek_puff(ctx: RigContext) -> np.ndarray:
    """cheekPuff: both cheeks inflate outward; the lips push forward slightly."""
    region, outward = cheek_field(ctx, CHEEK_L + BUCCAL_L, CHEEK_PUFF_RADIUS_M)
    skin = (CHEEK_PUFF_M * region)[:, None] * outward
    skin[:, 1] -= CHEEK_PUFF_LIPS_FORWARD_M * lip_zone(ctx)
    return ctx.full(skin)


def cheek_suck(ctx: RigContext) -> np.ndarray:
    """cheekSuck (extra; FACS AD35): the cheeks below the cheekbones suck in, lips purse slightly."""
    region, outward = cheek_field(ctx, BUCCAL_L, CHEEK_SUCK_RADIUS_M)
    skin = (-CHEEK_SUCK_M * region)[:, None] * outward
    skin[:, 1] -= CHEEK_SUCK_LIPS_FORWARD_M * lip_zone(ctx)
    return ctx.full(skin)


def cheek_squint(ctx: RigContext) -> np.ndarray:
    """cheekSquintLeft: the left cheek below the eye lifts (orbicularis oculi, outer part)."""
    region = ctx.region(CHEEK_UPPER_L, CHEEK_SQUINT_RADIUS_M, 0.25) * ctx.left_side()
    region = region * np.maximum(ctx.away_from_lids("L"), CHEEK_SQUINT_LID_SHARE)
    return ctx.full(region[:, None] * CHEEK_SQUINT)


def nose_sneer(ctx: RigContext) -> np.ndarray:
    """noseSneerLeft: the left nostril wing and nose side lift; the upper lip beside the nose follows."""
    upper_side, _ = lip_select(ctx)
    skin = ctx.region(NOSE_ALA_L + NOSE_SIDE_L, SNEER_RADIUS_M, 0.3)[:, None] * SNEER_ALA
    skin[:, 2] += SNEER_LIP_UP_M * ctx.region(NASOLABIAL_L, SNEER_LIP_RADIUS_M, 0.2) * upper_side
    return ctx.full(skin * ctx.left_side()[:, None])


def nose_nostril_dilate(ctx: RigContext) -> np.ndarray:
    """noseNostrilDilate (extra; FACS AU38): both nostril wings flare outward."""
    region = ctx.region(_both(ctx, NOSE_ALA_L), NOSTRIL_RADIUS_M, 0.3)
    return ctx.full(region[:, None] * -toward_midline(ctx, NOSTRIL_DILATE_M))
