"""Both eyes blink together (ml_backend.track.blinks): partial blinks meet, winks and open eyes stay."""

from __future__ import annotations

import numpy as np

from ml_backend.track.blinks import couple_blinks

NAMES = ("eyeBlinkLeft", "eyeBlinkRight", "jawOpen")


def test_a_weak_lid_in_a_blink_is_drawn_toward_the_strong_one() -> None:
    out = couple_blinks(np.array([[0.9, 0.55, 0.3]]), NAMES)
    assert 0.55 < out[0, 1] <= 0.9 and out[0, 0] == 0.9 and out[0, 2] == 0.3


def test_open_eyes_and_winks_are_left_alone() -> None:
    weights = np.array([[0.1, 0.15, 0.0], [1.0, 0.1, 0.0], [0.05, 0.95, 0.5]])
    np.testing.assert_array_equal(couple_blinks(weights, NAMES), weights)


def test_channels_without_both_eyes_are_unchanged() -> None:
    weights = np.array([[0.6, 0.9]])
    np.testing.assert_array_equal(couple_blinks(weights, ("eyeBlinkLeft", "jawOpen")), weights)


def test_the_image_finishes_blinks_the_landmarks_began_and_nothing_else() -> None:
    from ml_backend.track.blinks import CONFIRM_FULL, CONFIRM_START, confirm_blinks

    landmark = np.array([[0.0, 0.05], [0.5, 0.45], [0.9, 0.2], [CONFIRM_START, CONFIRM_FULL]])
    photometric = np.array([[1.0, 1.0], [1.0, 0.9], [0.0, 0.0], [1.0, 1.0]])
    out = confirm_blinks(landmark, photometric)
    np.testing.assert_allclose(out[0], [0.0, 0.05])  # open eyes stay open, however dark the eye
    np.testing.assert_allclose(out[1], [1.0, 0.9])  # a closing lid the image shows closed
    np.testing.assert_allclose(out[2], [0.9, 0.2])  # never lowered
    np.testing.assert_allclose(out[3], [CONFIRM_START, 1.0])
    halfway = confirm_blinks(np.array([[0.5 * (CONFIRM_START + CONFIRM_FULL)] * 2]), np.ones((1, 2)))
    np.testing.assert_allclose(halfway, 0.5)
