"""facepersona clean: a work folder's size by part, and what a finished take can lose."""

from __future__ import annotations

import numpy as np
import pytest
from video_synth import jittered_video

import ml_backend.cli as cli
from ml_backend.errors import InputError
from ml_backend.video import analyze, load_analysis
from ml_backend.video.cache import BUILDING_NAME, DATA_PREFIX
from ml_backend.video.clean import clean_workdir, folder_usage


@pytest.fixture
def workdir(tmp_path):
    video, _ = jittered_video(tmp_path / "clip.mp4", 8, seed=2)
    analyze(video, tmp_path / "work", select=2)
    return video, tmp_path / "work"


def test_clean_removes_leftovers_and_keeps_the_analysis(workdir):
    _, work = workdir
    (work / BUILDING_NAME).mkdir()
    (work / BUILDING_NAME / "landmarks.npy.partial").write_bytes(b"x" * 1000)
    (work / f"{DATA_PREFIX}deadbeef0000").mkdir()
    (work / "motion.npz.partial").write_bytes(b"x" * 500)
    (work / "take.csv").write_text("kept")
    before = folder_usage(work)
    assert before.interrupted == 1000 and before.leftovers >= 500 and before.crops > 0
    report = clean_workdir(work)
    assert {p.name for p in report.removed} == {
        BUILDING_NAME,
        f"{DATA_PREFIX}deadbeef0000",
        "motion.npz.partial",
    }
    assert report.after.interrupted == 0 and report.after.leftovers == 0
    assert (work / "take.csv").exists()
    assert load_analysis(work).crops[0].shape == (224, 224, 3)


def test_clean_crops_then_tracking_asks_for_the_analysis_again(workdir, capsys):
    video, work = workdir
    kept = load_analysis(work)
    assert cli.main(["clean", str(work), "--crops"]) == 0
    assert "crops" in capsys.readouterr().out
    cleaned = load_analysis(work)
    assert folder_usage(work).crops == 0
    np.testing.assert_array_equal(cleaned.landmarks, kept.landmarks)
    with pytest.raises(InputError, match=r"removed by `facepersona clean --crops`"):
        cleaned.crops[0]
    assert cli.main(["track", str(work)]) == cli.EXIT_USER_ERROR
    assert "clean --crops" in capsys.readouterr().err
    again = analyze(video, work, select=2)
    assert again.crops[0].mean() > 10 and not again.manifest.get("crops_removed")


def test_clean_refuses_a_missing_folder(tmp_path, capsys):
    with pytest.raises(InputError, match="no such work folder"):
        clean_workdir(tmp_path / "nothing")
    assert cli.main(["clean", str(tmp_path / "nothing"), "--dry-run"]) == cli.EXIT_USER_ERROR
