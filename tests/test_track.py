"""Tracking: One-Euro smoothing, calibration, landmark refinement, pose conversion, gaze, pipeline."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from video_synth import jittered_video

from ml_backend.errors import CancelledError, InputError
from ml_backend.geometry import fitting as refine
from ml_backend.model.camera import CROP_SIZE
from ml_backend.template import load as load_template
from ml_backend.track import (
    OneEuroSettings,
    TrackOptions,
    calibration,
    gaze,
    pose,
    smoothing,
    track,
    track_with_report,
)

NO_MODELS = Path("/nonexistent-facepersona-models")


@pytest.fixture(scope="module")
def astronaut_workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from ml_backend.video import analyze

    root = tmp_path_factory.mktemp("astro")
    video, _ = jittered_video(root / "astro.mp4", 16, seed=5)
    analyze(video, root / "work", select=6)
    return root / "work"


def test_one_euro_removes_jitter_and_follows_steps() -> None:
    rng = np.random.default_rng(0)
    times = np.arange(120) / 30.0
    clean = np.where(times < 2.0, 0.2, 0.8)[:, None]
    noisy = clean + rng.normal(0.0, 0.03, size=clean.shape)
    out = smoothing.one_euro(noisy, times, OneEuroSettings())
    assert smoothing.jitter(out) < 0.4 * smoothing.jitter(noisy)  # the defaults keep fast blinks too
    assert abs(out[-1, 0] - 0.8) < 0.03  # settles after the step
    assert abs(out[75, 0] - 0.8) < 0.1  # 0.5 s after the step it has (nearly) caught up
    with pytest.raises(InputError):
        OneEuroSettings(min_cutoff_hz=0.0)


def test_calibration_makes_the_neutral_frame_zero() -> None:
    weights = np.array([[0.1, 0.3], [0.6, 0.3], [1.0, 1.0]])
    pos = calibration.neutral_position(weights, np.array([4, 5, 6]), "auto")
    assert pos == 0
    out = calibration.calibrate_weights(weights, weights[pos])
    np.testing.assert_allclose(out[0], 0.0)
    np.testing.assert_allclose(out[2], 1.0)
    assert calibration.neutral_position(weights, np.array([4, 5, 6]), 5) == 1
    with pytest.raises(InputError, match="no tracked face"):
        calibration.neutral_position(weights, np.array([4, 5, 6]), 99)


def test_refine_recovers_pose_and_expression() -> None:
    template = load_template()
    model = refine.FitModel.from_persona(
        template.neutral, template.blendshapes, template.landmarks468, template.names
    )
    truth_w = np.zeros(template.num_blendshapes)
    truth_w[template.index("jawOpen")] = 0.6
    truth_w[template.index("mouthSmileLeft")] = 0.5
    truth_e = np.radians([8.0, -5.0, 15.0])
    truth_t = np.array([0.01, -0.005, 1.25])
    target = refine.project_landmarks(model, truth_w, truth_e, truth_t)
    start = refine.project_landmarks(model, np.zeros_like(truth_w), np.zeros(3), np.array([0, 0, 1.2]))
    assert refine.nme(start, target) > 0.05
    fit = refine.fit_frame(
        model, target, np.zeros_like(truth_w), np.zeros(3), np.array([0.0, 0.0, 1.2]), iterations=15
    )
    assert fit.nme < 0.01
    np.testing.assert_allclose(fit.euler, truth_e, atol=np.radians(2.0))
    assert abs(fit.weights[template.index("jawOpen")] - 0.6) < 0.15
    assert np.all((fit.weights >= 0) & (fit.weights <= 1))


def test_pose_round_trip_through_a_real_crop() -> None:
    """A face posed in the source camera, cropped as the front end does, fitted, brought back."""
    from ml_backend.video.crops import crop_transform, transform_points

    template = load_template()
    model = refine.FitModel.from_persona(
        template.neutral, template.blendshapes, template.landmarks468, template.names
    )
    points = model.neutral
    size = (640, 480)
    for truth_rot, truth_loc in (
        (np.radians([5.0, 12.0, -20.0]), np.array([0.15, 0.3, -0.05])),
        (np.radians([-10.0, -4.0, 25.0]), np.array([-0.2, 0.1, 0.1])),
    ):
        source_px = pose.project_source(points, truth_rot, truth_loc, size)
        matrix = crop_transform(source_px)
        crop_px = transform_points(source_px, matrix)
        zero = np.zeros(template.num_blendshapes)
        fit = refine.fit_frame(model, crop_px, zero, np.zeros(3), np.array([0.0, 0.0, 1.2]), iterations=20)
        rot, loc = pose.to_source(fit.euler, fit.translation, matrix, size, points.mean(0))
        back = pose.project_source(points, rot, loc, size)
        assert refine.nme(back, source_px) < 0.03
        np.testing.assert_allclose(rot, truth_rot, atol=np.radians(3.0))


def _eye_crop(shift_px: float) -> tuple[np.ndarray, np.ndarray]:
    template = load_template()
    model = refine.FitModel.from_persona(
        template.neutral, template.blendshapes, template.landmarks468, template.names
    )
    landmarks = refine.project_landmarks(
        model, np.zeros(template.num_blendshapes), np.zeros(3), np.array([0, 0, 1.2])
    )
    image = np.full((CROP_SIZE, CROP_SIZE, 3), 200, np.uint8)
    for side in (0, 1):
        outer, inner = (landmarks[i] for i in gaze.EYE_CORNERS[side])
        center = 0.5 * (outer + inner) + np.array([shift_px, 0.0])
        cv2.circle(image, (int(center[0]), int(center[1])), 4, (30, 30, 30), -1)
    return image, landmarks


def test_gaze_sign_follows_the_iris() -> None:
    left_image, lm = _eye_crop(+4.0)  # iris toward the image's right = the subject's left
    right_image, _ = _eye_crop(-4.0)
    a = gaze.gaze_angles(left_image, lm)
    b = gaze.gaze_angles(right_image, lm)
    assert np.all(a[:, 1] > 0.1) and np.all(b[:, 1] < -0.1)
    looks = gaze.look_channels(a[None])
    assert looks["eyeLookOutLeft"][0] > 0.2 and looks["eyeLookInRight"][0] > 0.2
    assert looks["eyeLookInLeft"][0] == 0.0


def test_gaze_from_iris_landmarks_matches_the_image_estimate() -> None:
    image, lm = _eye_crop(+4.0)
    centers = np.stack([0.5 * (lm[a] + lm[b]) + np.array([4.0, 0.0]) for a, b in gaze.EYE_CORNERS])
    from_iris = gaze.gaze_from_iris(centers, lm)
    np.testing.assert_allclose(from_iris, gaze.gaze_angles(image, lm), atol=0.08)
    assert np.isnan(gaze.gaze_from_iris(np.full((2, 2), np.nan), lm)).all()


def test_photometric_blink_reads_dips_but_not_blur() -> None:
    contrast = np.full((10, 2), 100.0)
    contrast[4] = 50.0  # eyes closed
    contrast[7] = 45.0  # a blurred frame
    sharpness = np.full(10, 120.0)
    sharpness[7] = 15.0
    blink = gaze.blink_from_contrast(contrast, sharpness)
    np.testing.assert_allclose(blink[4], 1.0)
    assert blink[7].max() == 0.0 and blink[[0, 1, 2, 3, 5, 6, 8, 9]].max() == 0.0
    image, lm = _eye_crop(0.0)
    assert gaze.eye_contrast(image, lm).min() > 50  # dark iris on bright sclera
    closed = image.copy()
    closed[:] = 180
    assert gaze.eye_contrast(closed, lm).max() < 5


def test_track_astronaut_landmarks_stay_close(astronaut_workdir: Path) -> None:
    motion, report = track_with_report(astronaut_workdir, options=TrackOptions(models_dir=NO_MODELS))
    assert motion.num_frames == 16 and motion.fps == pytest.approx(30.0)
    np.testing.assert_array_equal(motion.frames, np.arange(16))
    assert report.refined.all()
    assert float(report.nme_source.mean()) < 0.08, report.nme_source
    assert motion.eye_rotation is not None and np.isfinite(motion.eye_rotation).all()
    assert np.all((motion.weights >= 0) & (motion.weights <= 1))
    blinks = [motion.names.index(n) for n in ("eyeBlinkLeft", "eyeBlinkRight")]
    assert motion.weights[:, blinks].max() < 0.2  # open eyes; the blurred frames are no blinks
    calibrated = track(astronaut_workdir, options=TrackOptions(models_dir=NO_MODELS, neutral_frame="auto"))
    assert float(calibrated.weights.sum(1).min()) < 1e-6


def test_track_cancel_raises(astronaut_workdir: Path) -> None:
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(CancelledError):
        track(astronaut_workdir, options=TrackOptions(models_dir=NO_MODELS), cancel=cancel)
