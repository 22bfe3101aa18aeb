"""The shared crop convention: crop_transform, apply_crop, invert_crop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ml_backend.errors import InputError
from ml_backend.model.camera import CROP_SIZE
from ml_backend.video.crops import (
    ANCHOR_EYE_TO_MOUTH,
    FACE_EXTENT_FRACTION,
    LEFT_EYE_CORNERS,
    MOUTH_CORNERS,
    RIGHT_EYE_CORNERS,
    apply_crop,
    compose,
    crop_transform,
    face_frame,
    invert_crop,
    mirror_matrix,
    transform_points,
)


def _face(eye_distance: float = 60.0, mouth_drop: float = 70.0) -> np.ndarray:
    """A synthetic upright frontal face (468, 2) px: eyes, mouth, rest on an ellipse."""
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(240, 400, 468), rng.uniform(150, 350, 468)])
    half = eye_distance / 2
    points[list(RIGHT_EYE_CORNERS)] = [[320 - half - 12, 220], [320 - half + 12, 220]]
    points[list(LEFT_EYE_CORNERS)] = [[320 + half - 12, 220], [320 + half + 12, 220]]
    points[list(MOUTH_CORNERS)] = [[300, 220 + mouth_drop], [340, 220 + mouth_drop]]
    return points


def _similarity(angle: float, scale: float, shift: tuple[float, float]) -> np.ndarray:
    c, s = scale * np.cos(angle), scale * np.sin(angle)
    return np.array([[c, -s, shift[0]], [s, c, shift[1]]])


def test_eye_line_horizontal_extent_and_anchor():
    face = _face()
    matrix = crop_transform(face)
    assert matrix.shape == (2, 3) and matrix.dtype == np.float64
    crop = transform_points(face, matrix)
    right = crop[list(RIGHT_EYE_CORNERS)].mean(0)
    left = crop[list(LEFT_EYE_CORNERS)].mean(0)
    assert abs(right[1] - left[1]) < 1e-9 and left[0] > right[0]
    _, _, extent = face_frame(crop)
    assert extent == pytest.approx(FACE_EXTENT_FRACTION * CROP_SIZE)
    mouth = crop[list(MOUTH_CORNERS)].mean(0)
    anchor = (left + right) / 2 + ANCHOR_EYE_TO_MOUTH * (mouth - (left + right) / 2)
    assert np.allclose(anchor, [CROP_SIZE / 2, CROP_SIZE / 2])


def test_extent_uses_the_larger_of_eye_and_mouth_distance():
    # Yaw shortens the eye distance: the eye-mouth distance then sets the scale.
    frontal = face_frame(_face(eye_distance=60, mouth_drop=70))[2]
    turned = face_frame(_face(eye_distance=30, mouth_drop=70))[2]
    assert turned == pytest.approx(1.8 * 70) and frontal == pytest.approx(max(2.0 * 60, 1.8 * 70))


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-np.pi * 0.9, np.pi * 0.9),
    st.floats(0.2, 5.0),
    st.tuples(st.floats(-500, 500), st.floats(-500, 500)),
)
def test_crop_is_invariant_to_similarity_of_the_source(angle, scale, shift):
    face = _face()
    moved = transform_points(face, _similarity(angle, scale, shift))
    assert np.allclose(
        transform_points(moved, crop_transform(moved)), transform_points(face, crop_transform(face))
    )


@settings(max_examples=30, deadline=None)
@given(st.floats(-3, 3), st.floats(0.1, 10), st.floats(-100, 100), st.floats(-100, 100))
def test_invert_crop_roundtrip(angle, scale, tx, ty):
    matrix = _similarity(angle, scale, (tx, ty))
    points = np.random.default_rng(1).uniform(-50, 50, (20, 2))
    back = transform_points(transform_points(points, matrix), invert_crop(matrix))
    assert np.allclose(back, points, atol=1e-8)
    assert np.allclose(compose(matrix, invert_crop(matrix)), [[1, 0, 0], [0, 1, 0]], atol=1e-9)


def test_apply_crop_follows_the_pixel_center_convention():
    # A single bright pixel at source (col 100, row 50) has its center at (100.5, 50.5).
    image = np.zeros((120, 200), np.uint8)
    image[50, 100] = 255
    matrix = _similarity(0.3, 1.0, (0, 0))
    matrix[:, 2] = np.array([112.5, 112.5]) - matrix[:, :2] @ [100.5, 50.5]  # center of pixel 112
    crop = apply_crop(image, matrix)
    assert crop.shape == (CROP_SIZE, CROP_SIZE)
    row, col = np.unravel_index(np.argmax(crop), crop.shape)
    assert (row, col) == (112, 112) and crop[112, 112] == 255


def test_apply_crop_antialiases_large_downscales():
    # A fine checkerboard shrunk 8x must average to gray, not alias.
    board = ((np.indices((1600, 1600)).sum(0) % 2) * 255).astype(np.uint8)
    matrix = np.array([[1 / 8, 0, 12.0], [0, 1 / 8, 12.0]])
    crop = apply_crop(board, matrix).astype(float)
    inner = crop[20:200, 20:200]
    assert abs(inner.mean() - 127.5) < 3 and inner.std() < 3


def test_mirror_matrix_flips_and_composes():
    flip = mirror_matrix(640)
    assert np.allclose(transform_points(np.array([[0.0, 5.0], [640.0, 7.0]]), flip), [[640, 5], [0, 7]])
    assert np.allclose(compose(flip, flip), [[1, 0, 0], [0, 1, 0]])


def test_bad_landmarks_raise_input_error():
    with pytest.raises(InputError):
        crop_transform(np.zeros((10, 2)))
    face = _face()
    face[33] = np.nan
    with pytest.raises(InputError):
        crop_transform(face)
    with pytest.raises(InputError):
        crop_transform(np.zeros((468, 2)))
