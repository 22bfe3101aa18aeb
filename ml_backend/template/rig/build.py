"""Build the 56 template blendshapes: ARKit's 52 (``ml_backend.model.arkit.ARKIT_52`` order) + 4 extras.

Each name maps to a builder that returns the displacement ``(V, 3)`` of every vertex.
Left/Right pairs: only the Left shape is built; the Right one is its exact mirror image
through the vertex mirror map (:func:`mirror_displacement`).  Central shapes are
symmetrized.  ``jawLeft``/``mouthLeft`` are built and mirrored into ``jawRight``/``mouthRight``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ...errors import FormatError
from ...model.arkit import ARKIT_52, mirror_name
from ..geometry import TemplateGeometry
from . import eyes, mouth, upper_face
from .context import RigContext

EXTRA_SHAPES: tuple[str, ...] = ("browSqueeze", "cheekSuck", "noseNostrilDilate", "lipsPart")
"""Shapes real rigs carry and ARKit lacks (docs/template.md)."""
BLENDSHAPE_NAMES: tuple[str, ...] = ARKIT_52 + EXTRA_SHAPES
FLIP_X = np.array([-1.0, 1.0, 1.0])
Builder = Callable[[RigContext], np.ndarray]

SIDED: dict[str, Builder] = {
    "eyeBlinkLeft": eyes.eye_blink,
    "eyeLookDownLeft": eyes.eye_look_down,
    "eyeLookInLeft": eyes.eye_look_in,
    "eyeLookOutLeft": eyes.eye_look_out,
    "eyeLookUpLeft": eyes.eye_look_up,
    "eyeSquintLeft": eyes.eye_squint,
    "eyeWideLeft": eyes.eye_wide,
    "jawLeft": mouth.jaw_left,
    "mouthLeft": mouth.mouth_left,
    "mouthSmileLeft": mouth.mouth_smile,
    "mouthFrownLeft": mouth.mouth_frown,
    "mouthDimpleLeft": mouth.mouth_dimple,
    "mouthStretchLeft": mouth.mouth_stretch,
    "mouthPressLeft": mouth.mouth_press,
    "mouthLowerDownLeft": mouth.mouth_lower_down,
    "mouthUpperUpLeft": mouth.mouth_upper_up,
    "browDownLeft": upper_face.brow_down,
    "browOuterUpLeft": upper_face.brow_outer_up,
    "cheekSquintLeft": upper_face.cheek_squint,
    "noseSneerLeft": upper_face.nose_sneer,
}
"""Builders of the subject's-left member of each Left/Right pair."""

CENTRAL: dict[str, Builder] = {
    "jawForward": mouth.jaw_forward,
    "jawOpen": mouth.jaw_open,
    "mouthClose": mouth.mouth_close,
    "mouthFunnel": mouth.mouth_funnel,
    "mouthPucker": mouth.mouth_pucker,
    "mouthRollLower": mouth.mouth_roll_lower,
    "mouthRollUpper": mouth.mouth_roll_upper,
    "mouthShrugLower": mouth.mouth_shrug_lower,
    "mouthShrugUpper": mouth.mouth_shrug_upper,
    "browInnerUp": upper_face.brow_inner_up,
    "cheekPuff": upper_face.cheek_puff,
    "tongueOut": mouth.tongue_out,
    "browSqueeze": upper_face.brow_squeeze,
    "cheekSuck": upper_face.cheek_suck,
    "noseNostrilDilate": upper_face.nose_nostril_dilate,
    "lipsPart": mouth.lips_part,
}
"""Builders of symmetric shapes."""


def mirror_displacement(displacement: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The mirror image ``(V, 3)`` of a displacement field through X = 0."""
    return displacement[mirror] * FLIP_X


def symmetrize_displacement(displacement: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """The symmetric part ``(V, 3)`` of a displacement field."""
    return 0.5 * (displacement + mirror_displacement(displacement, mirror))


def build_blendshapes(geometry: TemplateGeometry) -> tuple[tuple[str, ...], np.ndarray]:
    """All 56 blendshape displacements ``(56, V, 3)`` meters, in :data:`BLENDSHAPE_NAMES` order."""
    ctx = RigContext(geometry)
    mirror = geometry.mirror
    built: dict[str, np.ndarray] = {}
    for name, builder in SIDED.items():
        left = builder(ctx)
        built[name] = left
        built[mirror_name(name)] = mirror_displacement(left, mirror)
    for name, builder in CENTRAL.items():
        built[name] = symmetrize_displacement(builder(ctx), mirror)
    missing = [n for n in BLENDSHAPE_NAMES if n not in built]
    if missing:
        raise FormatError(f"rig: no builder for {missing}; add one to ml_backend/template/rig/build.py.")
    return BLENDSHAPE_NAMES, np.stack([built[n] for n in BLENDSHAPE_NAMES])
