"""The template's 56 blendshapes: names, mirror pairs, locality, and that they do what they say."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.model.arkit import ARKIT_52, mirror_name
from ml_backend.template import EYEBALL, MOUTH_INTERIOR, SKIN, load
from ml_backend.template.topology import boundary_loops, loop_path

FLIP_X = np.array([-1.0, 1.0, 1.0])
MIRROR_TOLERANCE_M = 1e-6
BLINK_MAX_GAP_M = 0.0005
JAW_OPEN_MIN_M, JAW_OPEN_MAX_M = 0.015, 0.025
MOVES_M = 1e-4
"""A vertex 'moves' in a shape if it travels more than this."""
MIDLINE_BAND_M = 0.015
MIN_RELATIVE_RESIDUAL = 0.03
"""An exact linear combination leaves ~1e-7; jawLeft/mouthLeft are the lowest (~0.05) because
Left + Right of a sideways shift is small and symmetric."""
MIN_EXTRA_RESIDUAL = 0.15
"""The four extras must be far from the span of the 52 ARKit shapes and each other."""
UPPER_INNER_LIP, LOWER_INNER_LIP = 13, 14
NOSE_TIP, LOWER_LID_LEFT = 1, 374
EXTRAS = 4
WHOLE_MOUTH_SHIFTS = ("jawLeft", "mouthLeft")
"""Left shapes that move the whole jaw / mouth sideways (not one side of the face)."""


@pytest.fixture(scope="module")
def tpl():
    return load()


def test_names_are_arkit_52_then_four_extras(tpl):
    assert tpl.names[:52] == ARKIT_52
    assert len(tpl.names) == 52 + EXTRAS == len(set(tpl.names))
    assert tpl.blendshapes.shape == (56, tpl.num_vertices, 3)
    np.testing.assert_allclose(tpl.blendshapes - tpl.neutral, tpl.deltas, atol=1e-7)


def test_left_right_pairs_are_exact_mirror_images(tpl):
    pairs = 0
    for name in tpl.names:
        other = mirror_name(name)
        if other == name or not name.endswith("Left"):
            continue
        left, right = tpl.deltas[tpl.index(name)], tpl.deltas[tpl.index(other)]
        assert np.abs(right - left[tpl.mirror] * FLIP_X).max() < MIRROR_TOLERANCE_M, name
        pairs += 1
    assert pairs == 20, "18 sided shapes plus jawLeft/Right and mouthLeft/Right"
    for name in tpl.names:
        if mirror_name(name) == name:
            d = tpl.deltas[tpl.index(name)]
            assert np.abs(d - d[tpl.mirror] * FLIP_X).max() < MIRROR_TOLERANCE_M, f"{name} is not symmetric"


def _moved(tpl, name: str) -> np.ndarray:
    return np.linalg.norm(tpl.deltas[tpl.index(name)], axis=1) > MOVES_M


@pytest.mark.parametrize("name", (*ARKIT_52, "browSqueeze", "cheekSuck", "noseNostrilDilate", "lipsPart"))
def test_support_stays_in_its_region(tpl, name):
    moved = _moved(tpl, name)
    assert moved.any(), f"{name} moves nothing"
    skin = moved & (tpl.vertex_part == SKIN)
    p = tpl.neutral[skin]
    if name.endswith("Left") and name not in WHOLE_MOUTH_SHIFTS:
        assert p[:, 0].min() > -MIDLINE_BAND_M, f"{name} reaches the subject's right side"
    if name.startswith(("eye", "brow")):
        assert p[:, 2].min() > tpl.neutral[NOSE_TIP, 2], f"{name} moves skin below the nose tip"
    if name.startswith(("jaw", "mouth", "lips", "tongue")):
        assert p[:, 2].max() < tpl.neutral[LOWER_LID_LEFT, 2], f"{name} moves skin up at the eyes"
    if not name.startswith("eyeLook"):
        assert not (moved & (tpl.vertex_part == EYEBALL)).any(), f"{name} moves an eyeball"
    if not name.startswith(("jaw", "mouth", "lips", "tongue", "cheek")):
        assert not (moved & (tpl.vertex_part == MOUTH_INTERIOR)).any(), f"{name} moves the mouth interior"


def _lids(tpl, side_landmarks):
    inner, outer, upper_mid = side_landmarks
    loop = next(lp for lp in boundary_loops(tpl.faces[tpl.face_part == SKIN]) if inner in lp)
    a, b = loop_path(loop, inner, outer), loop_path(loop[::-1], inner, outer)
    return (a, b) if upper_mid in a else (b, a)


@pytest.mark.parametrize(
    ("name", "landmarks"), [("eyeBlinkLeft", (362, 263, 386)), ("eyeBlinkRight", (133, 33, 159))]
)
def test_blink_closes_the_lids(tpl, name, landmarks):
    upper, lower = _lids(tpl, landmarks)
    closed = tpl.blendshapes[tpl.index(name)]
    lower_points = closed[lower]
    gaps = [np.linalg.norm(lower_points - closed[v], axis=1).min() for v in upper]
    assert max(gaps) <= BLINK_MAX_GAP_M
    neutral_gap = np.linalg.norm(tpl.neutral[landmarks[2]] - tpl.neutral[lower], axis=1).min()
    assert neutral_gap > 5 * BLINK_MAX_GAP_M, "the neutral eye is open"


def test_jaw_open_parts_the_lips_by_a_rotation_about_the_hinge(tpl):
    opened = tpl.blendshapes[tpl.index("jawOpen")]
    before = np.linalg.norm(tpl.neutral[UPPER_INNER_LIP] - tpl.neutral[LOWER_INNER_LIP])
    after = np.linalg.norm(opened[UPPER_INNER_LIP] - opened[LOWER_INNER_LIP])
    assert JAW_OPEN_MIN_M <= after - before <= JAW_OPEN_MAX_M
    chin = 152
    assert opened[chin, 2] < tpl.neutral[chin, 2] and opened[chin, 1] > tpl.neutral[chin, 1], (
        "chin down and back"
    )
    # Rigidly moved vertices (chin, lower lip, tongue) keep their mutual distances.
    tongue = np.flatnonzero(tpl.vertex_part == MOUTH_INTERIOR)[-5:]
    rigid = np.concatenate([[chin], tongue])
    d0 = np.linalg.norm(tpl.neutral[rigid][:, None] - tpl.neutral[rigid][None], axis=2)
    d1 = np.linalg.norm(opened[rigid][:, None] - opened[rigid][None], axis=2)
    assert np.abs(d1 - d0).max() < 1e-6


@pytest.mark.parametrize(
    ("name", "axis", "sign"),
    [("eyeLookUpLeft", 2, 1), ("eyeLookDownLeft", 2, -1), ("eyeLookOutLeft", 0, 1), ("eyeLookInLeft", 0, -1)],
)
def test_eye_look_rotates_the_eyeball_about_its_center(tpl, name, axis, sign):
    eye = tpl.eye_vertex_side == 0
    center = tpl.eye_centers[0]
    moved = tpl.blendshapes[tpl.index(name)][eye]
    radius0 = np.linalg.norm(tpl.neutral[eye] - center, axis=1)
    np.testing.assert_allclose(np.linalg.norm(moved - center, axis=1), radius0, atol=1e-6)
    pupil = np.argmin(tpl.neutral[eye][:, 1])
    assert sign * (moved[pupil, axis] - tpl.neutral[eye][pupil, axis]) > 0.003, (
        "the pupil moves the named way"
    )


def test_smile_pulls_the_corner_up_and_back_pucker_pushes_lips_forward(tpl):
    corner_left = 291
    smile = tpl.deltas[tpl.index("mouthSmileLeft")][corner_left]
    assert smile[2] > 0.004 and smile[1] > 0.002 and smile[0] > 0
    pucker = tpl.deltas[tpl.index("mouthPucker")]
    assert pucker[UPPER_INNER_LIP, 1] < -0.005 and pucker[LOWER_INNER_LIP, 1] < -0.005
    assert pucker[corner_left, 0] < -0.004, "corners gather toward the midline"


def test_no_shape_is_a_linear_combination_of_the_others(tpl):
    basis = tpl.deltas.reshape(len(tpl.names), -1).astype(np.float64)
    assert np.linalg.matrix_rank(basis) == len(tpl.names)
    # Least-squares residual of shape i on all the others, from the Gram matrix G = B B^T:
    # |r_i|^2 = 1 / (G^-1)_ii, so the relative residual is 1 / sqrt(G_ii (G^-1)_ii).
    gram = basis @ basis.T
    relative = 1.0 / np.sqrt(np.diag(gram) * np.diag(np.linalg.inv(gram)))
    i = tpl.index("mouthLeft")
    others = np.delete(basis, i, axis=0)
    coef, *_ = np.linalg.lstsq(others.T, basis[i], rcond=None)
    direct = np.linalg.norm(others.T @ coef - basis[i]) / np.linalg.norm(basis[i])
    assert np.isclose(direct, relative[i], rtol=1e-6), "the Gram formula agrees with an explicit lstsq"
    for name, residual in zip(tpl.names, relative, strict=True):
        bound = MIN_EXTRA_RESIDUAL if name not in ARKIT_52 else MIN_RELATIVE_RESIDUAL
        assert residual > bound, f"{name} is nearly a combination of the others ({residual:.3f})"
