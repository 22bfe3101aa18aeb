"""The landmark expression solve: openings, closed lids, the neutral taken from the video, and
the benchmarks that measure it (``bench expressions``, ``bench real``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import FormatError, InputError
from ml_backend.geometry import fitting
from ml_backend.template import load

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def template_model():
    template = load()
    model = fitting.FitModel.from_persona(
        template.neutral, template.blendshapes, template.landmarks468, template.names
    )
    return template, model


def _frontal_pose():
    return np.zeros(3), np.array([0.0, 0.0, 1.2])


def test_opening_rows_are_pair_differences(template_model):
    template, model = template_model
    euler, translation = _frontal_pose()
    target = fitting.project_landmarks(model, np.zeros(len(template.names)), euler, translation) + 0.5
    residual, jac = fitting._residual_and_jacobian(
        model, np.zeros(len(template.names)), euler, translation, target
    )
    pairs = len(fitting.OPENING_PAIRS)
    assert residual.shape == (2 * 468 + 2 * pairs,) and jac.shape[0] == residual.shape[0]
    # A uniform shift of every landmark moves no opening.
    np.testing.assert_allclose(residual[2 * 468 :], 0.0, atol=1e-9)


def test_closed_lids_meet_at_full_blink(template_model):
    template, model = template_model
    shifted = fitting.FitModel(model.neutral * np.array([1.0, 1.0, 1.08]), model.deltas, model.fitted)
    closed = shifted.with_closed_lids(template.names)
    for name, pairs in fitting.BLINK_PAIRS.items():
        k = template.names.index(name)
        shape = closed.neutral + closed.deltas[k]
        np.testing.assert_allclose(shape[pairs[:, 0]], shape[pairs[:, 1]], atol=1e-12)
        before = shifted.neutral + shifted.deltas[k]
        assert np.linalg.norm(before[pairs[:, 0]] - before[pairs[:, 1]], axis=1).max() > 1e-4


def test_neutral_residual_recovers_a_landmark_offset(template_model):
    template, model = template_model
    rng = np.random.default_rng(3)
    offset = rng.normal(0.0, 0.0015, model.neutral.shape)
    offset[:, 1] = 0.0  # depth (template -Y) is not observable from one view
    truth = fitting.FitModel(model.neutral + offset, model.deltas, model.fitted)
    eulers = np.radians([[0.0, 0.0, 10.0], [5.0, 0.0, -15.0]])
    translations = np.array([[0.0, 0.0, 1.2], [0.01, -0.01, 1.25]])
    targets = np.stack(
        [
            fitting.project_landmarks(truth, np.zeros(len(template.names)), e, t)
            for e, t in zip(eulers, translations, strict=True)
        ]
    )
    recovered = fitting.neutral_residual(model, targets, eulers, translations)
    error = np.linalg.norm(recovered - offset, axis=1).mean()
    assert error < 0.35 * np.linalg.norm(offset, axis=1).mean()


def test_solve_reads_a_blink_and_an_open_jaw(template_model):
    """Rendered-free check of the per-frame solve: landmarks of the template at known weights."""
    template, model = template_model
    names = template.names
    euler, translation = np.radians([4.0, 0.0, 12.0]), np.array([0.0, 0.0, 1.2])
    from ml_backend.track.solve import prior_strengths

    strength = prior_strengths(names, fitting.WEIGHT_PRIOR)
    for channel, value in (("eyeBlinkLeft", 0.9), ("jawOpen", 0.6)):
        weights = np.zeros(len(names))
        weights[names.index(channel)] = value
        target = fitting.project_landmarks(model, weights, euler, translation)
        fit = fitting.fit_frame(
            model,
            target,
            np.zeros(len(names)),
            *_frontal_pose(),
            np.zeros(len(names)),
            prior_strength=strength,
        )
        assert abs(fit.weights[names.index(channel)] - value) < 0.15, channel
        others = np.delete(fit.weights, names.index(channel))
        assert others.max() < 0.15, names[int(np.argmax(fit.weights))]


def test_real_clip_labels_are_validated(tmp_path):
    from ml_backend.bench import real_clips as real_clip_bench

    shipped = real_clip_bench.load_labels(REPO / "docs" / "real_clip_labels.json")
    assert len(shipped["clips"]) >= 4
    for entry in shipped["clips"].values():
        assert entry["blink"] and entry["open"]
        assert not set(entry["blink"]) & set(entry["open"])
    bad = tmp_path / "labels.json"
    bad.write_text(json.dumps({"format": "something else", "version": 1}))
    with pytest.raises(FormatError):
        real_clip_bench.load_labels(bad)
    with pytest.raises(InputError, match="none of the labelled clips"):
        real_clip_bench.run(tmp_path, REPO / "docs" / "real_clip_labels.json", tmp_path / "work")


def test_expression_set_is_validated(tmp_path):
    from ml_backend.bench import expressions as expression_bench

    with pytest.raises(InputError, match="make_expression_set"):
        expression_bench.load_set(tmp_path)
    (tmp_path / "expression_set.json").write_text(json.dumps({"format": "x", "version": 1}))
    with pytest.raises(FormatError):
        expression_bench.load_set(tmp_path)


@pytest.mark.slow
def test_bench_expressions_on_fresh_cycles_renders(tmp_path):
    """Two unseen identities rendered by Cycles, through the real front end: the solve reads the
    expressions (the full set's figures are in docs/tracking.md)."""
    from ml_backend.bench import expressions as expression_bench

    subprocess.run(
        [
            sys.executable,
            str(REPO / "tools" / "make_expression_set.py"),
            str(tmp_path / "set"),
            "--identities",
            "2",
        ],
        check=True,
    )
    results, summary = expression_bench.run(tmp_path / "set")
    rows = {(r.row, r.source): r for r in results}
    assert summary["frames"] == 20
    truth = rows[("final", "truth")]
    assert truth.r["jawOpen"] > 0.8
    assert truth.expression_mm < truth.zero_motion_mm
    assert rows[("final", "front end")].r["jawOpen"] > 0.5


def test_frames_without_a_face_hold_the_last_tracked_values_and_say_which(tmp_path):
    from video_synth import astronaut_rgb, jitter_matrix, render_frame, write_video

    from ml_backend.track import track_with_report
    from ml_backend.video import analyze

    rng = np.random.default_rng(5)
    photo = astronaut_rgb()
    frames = [render_frame(photo, jitter_matrix(rng, 5.0)) for _ in range(10)]
    for t in (0, 4, 5):
        frames[t] = np.full_like(frames[t], 90)
    analyze(write_video(tmp_path / "lost.mp4", frames), tmp_path / "work", select=3)
    motion, report = track_with_report(tmp_path / "work")
    assert report.skipped == [0, 4, 5]
    assert any(
        "0 (before the first face) take frame 1's; 4-5 hold frame 3's" in note for note in report.notes
    ), report.notes
    assert motion.frames.tolist() == list(range(10))
    for held, source in ((0, 1), (4, 3), (5, 3)):
        np.testing.assert_array_equal(motion.weights[held], motion.weights[source])
        np.testing.assert_array_equal(motion.rotation[held], motion.rotation[source])


def test_dark_and_faceless_frames_are_flagged_one_by_one(tmp_path):
    from video_synth import astronaut_rgb, jitter_matrix, render_frame, write_video

    from ml_backend.cli import preview
    from ml_backend.track import frame_flags, track_with_report
    from ml_backend.video import analyze, load_analysis

    rng = np.random.default_rng(6)
    photo = astronaut_rgb()
    frames = [render_frame(photo, jitter_matrix(rng, 5.0)) for _ in range(10)]
    frames[2] = np.full_like(frames[2], 90)
    for t in (6, 7):
        frames[t] = (frames[t].astype(np.float32) * 0.1).astype(np.uint8)
    analyze(write_video(tmp_path / "dim.mp4", frames), tmp_path / "work", select=3)
    motion, report = track_with_report(tmp_path / "work")
    assert report.flags == {2: (frame_flags.NO_FACE,), 6: (frame_flags.DARK,), 7: (frame_flags.DARK,)}
    assert preview.motion_flags(load_analysis(tmp_path / "work"), motion) == report.flags
    assert any("2 dark frames (6-7)" in w for w in report.frame_warnings)
    assert any("2 hold frame 1's" in w for w in report.frame_warnings)
    assert set(report.frame_warnings) <= set(report.notes)


def test_frame_flags_read_the_crop_the_yaw_and_the_face_size():
    from types import SimpleNamespace

    from ml_backend.track import frame_flags
    from ml_backend.video.quality import TINY_FACE_PX

    crops = np.full((4, 224, 224, 3), 120, np.uint8)
    crops[1] = 20
    extent = np.array([200.0, 200.0, 200.0, TINY_FACE_PX - 1])
    analysis = SimpleNamespace(crops=crops, frame_indices=np.array([10, 11, 12, 14]), face_extent=extent)
    yaw = np.radians([0.0, 10.0, frame_flags.TURNED_DEG + 5.0, 0.0])
    flags = frame_flags.frame_flags(analysis, np.arange(4), yaw, [13])
    assert flags == {
        11: (frame_flags.DARK,),
        12: (frame_flags.TURNED,),
        13: (frame_flags.NO_FACE,),
        14: (frame_flags.SMALL,),
    }
    assert frame_flags.describe(flags) == [
        "1 dark frames (11): their expressions are doubtful",
        "1 turned frames (12): their expressions are doubtful",
        "1 small face frames (14): their expressions are doubtful",
    ]
