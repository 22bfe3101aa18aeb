"""The analysis's view angles: yaw and pitch of the face in the crop camera, and their coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ml_backend.model.camera import BLENDER_TO_CAMERA, DEFAULT_DISTANCE_M, intrinsics, project
from ml_backend.template import load as load_template
from ml_backend.video.head_pose import MIN_SHAPE_TURN_DEG, coverage, coverage_warning, view_angles
from ml_backend.video.selection import select_frames, view_seeds


def _turned_landmarks(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """The template's 468 landmarks seen by the crop camera, the head turned (468, 2) px."""
    template = load_template()
    points = np.asarray(template.neutral, np.float64)[template.landmarks468] @ BLENDER_TO_CAMERA.T
    yaw, pitch = math.radians(yaw_deg), -math.radians(pitch_deg)
    # Camera axes: x right, y down, z away; the face looks toward -z.  A positive yaw turns the
    # face toward +x (the image's right): rotate about y; a positive pitch tilts it up, toward
    # -y: a rotation about x by -pitch.
    turn = np.array([[math.cos(yaw), 0, -math.sin(yaw)], [0, 1, 0], [math.sin(yaw), 0, math.cos(yaw)]])
    tilt = np.array(
        [[1, 0, 0], [0, math.cos(pitch), -math.sin(pitch)], [0, math.sin(pitch), math.cos(pitch)]]
    )
    camera = points @ (turn @ tilt).T + np.array([0.0, 0.0, DEFAULT_DISTANCE_M])
    return project(camera, intrinsics())


@pytest.mark.parametrize(("yaw", "pitch"), [(0.0, 0.0), (30.0, 0.0), (-25.0, 10.0), (10.0, -15.0)])
def test_view_angles_recover_a_known_turn(yaw, pitch):
    angles = view_angles(_turned_landmarks(yaw, pitch)[None], np.array([True]))
    np.testing.assert_allclose(angles[0], [yaw, pitch], atol=0.5)


def test_frames_without_a_face_have_no_angles_and_coverage_is_robust():
    turns = [(-30.0 + 3 * i, 0.0) for i in range(21)]
    landmarks = np.stack([_turned_landmarks(*t) for t in turns] + [np.full((468, 2), np.nan)])
    found = np.array([True] * 21 + [False])
    angles = view_angles(landmarks, found)
    assert np.isnan(angles[-1]).all() and np.isfinite(angles[:-1]).all()
    span = coverage(angles)
    assert span["yaw"][0] == pytest.approx(-27, abs=1) and span["yaw"][1] == pytest.approx(27, abs=1)
    assert coverage_warning(span) is None


def test_a_clip_that_barely_turns_is_told_what_to_do():
    span = {"yaw": [-8.0, 12.0], "pitch": [-3.0, 4.0]}
    message = coverage_warning(span)
    assert message is not None and f"under the {MIN_SHAPE_TURN_DEG:.0f}" in message
    assert "-8 to +12" in message and "turning slowly left and right" in message
    assert coverage_warning({"yaw": [], "pitch": []}) is None


def test_frame_choice_reaches_the_ends_of_the_views():
    yaws = np.linspace(-30, 30, 61)
    landmarks = np.stack([_turned_landmarks(y, 0.0) for y in yaws])
    angles = np.stack([yaws, np.zeros_like(yaws)], axis=1)
    seeds = view_seeds(angles)
    assert sorted(np.round(yaws[seeds])) == [-27.0, 27.0]
    chosen = select_frames(landmarks, np.ones(61), np.ones(61, bool), count=4, view_angles=angles)
    assert yaws[chosen].min() <= -27 and yaws[chosen].max() >= 27
    still = np.zeros((61, 2))
    assert view_seeds(still) == []


def test_analyze_reports_the_views_and_a_narrow_range(tmp_path, capsys):
    from video_synth import jittered_video

    import ml_backend.cli as cli

    video, _ = jittered_video(tmp_path / "still.mp4", 6, seed=1)
    assert cli.main(["analyze", str(video), "--out", str(tmp_path / "work")]) == 0
    out = capsys.readouterr().out
    assert "views: yaw " in out and "pitch " in out
    assert "turning slowly left and right" in out  # a photo moved in the image plane never turns
