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
