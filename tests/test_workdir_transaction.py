"""A work folder is a transaction: one writer, a re-analysis swapped in whole, resumable."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from video_synth import jittered_video

import ml_backend.video.building as building
from ml_backend.errors import CancelledError, InputError
from ml_backend.video import analyze, load_analysis
from ml_backend.video.cache import BUILDING_NAME, DATA_PREFIX
from ml_backend.video.workdir_lock import LOCK_NAME, workdir_lock

FRAMES = 30
EVERY = 8
"""Checkpoint interval for these tests (the product's is building.CHECKPOINT_FRAMES)."""
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def two_videos(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("videos")
    first, _ = jittered_video(folder / "first.mp4", FRAMES, seed=3)
    second, _ = jittered_video(folder / "second.mp4", FRAMES, seed=4)
    return first, second


@pytest.fixture
def small_checkpoints(monkeypatch) -> None:
    monkeypatch.setattr(building, "CHECKPOINT_FRAMES", EVERY)


def _stop_after(frame: int, error: BaseException | None = None):
    """A progress callback that cancels (or raises ``error``) once frame ``frame`` is reported."""
    cancel = threading.Event()

    def progress(fraction: float, message: str) -> None:
        if message.startswith("frame ") and int(message.split()[1]) >= frame:
            if error is not None:
                raise error
            cancel.set()

    return progress, cancel


def _same_analysis(a, b) -> None:
    for name in (
        "frame_indices",
        "found",
        "landmarks",
        "crop_landmarks",
        "crop_matrices",
        "quality",
        "selected",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(np.asarray(a.crops), np.asarray(b.crops))


def test_interrupted_reanalysis_keeps_the_previous_one_and_resumes(two_videos, tmp_path, small_checkpoints):
    first, second = two_videos
    work = tmp_path / "work"
    good = analyze(first, work, select=4)
    progress, cancel = _stop_after(20)
    with pytest.raises(CancelledError):
        analyze(second, work, select=4, progress=progress, cancel=cancel)
    kept = load_analysis(work)
    assert kept.manifest["source"]["path"] == str(first.resolve())
    _same_analysis(kept, good)
    assert (work / BUILDING_NAME / building.CHECKPOINT_NAME).exists()
    messages: list[str] = []
    resumed = analyze(second, work, select=4, progress=lambda f, m: messages.append(m))
    assert any(m.startswith("resuming after frame 23 (24 frames kept)") for m in messages), messages[:3]
    reference = analyze(second, tmp_path / "reference", select=4)
    _same_analysis(resumed, reference)
    assert resumed.manifest["source"]["path"] == str(second.resolve())
    assert not (work / BUILDING_NAME).exists()
    assert [p.name for p in work.glob(f"{DATA_PREFIX}*")] == [resumed.data_dir.name]


def test_a_crash_mid_analysis_resumes_from_its_checkpoint(two_videos, tmp_path, small_checkpoints):
    progress, _ = _stop_after(12, RuntimeError("simulated crash"))
    with pytest.raises(RuntimeError, match="simulated crash"):
        analyze(two_videos[0], tmp_path / "work", select=4, progress=progress)
    assert not (tmp_path / "work" / "analysis.json").exists()
    resumed = analyze(two_videos[0], tmp_path / "work", select=4)
    _same_analysis(resumed, analyze(two_videos[0], tmp_path / "reference", select=4))


def test_another_input_starts_over_instead_of_resuming(two_videos, tmp_path, small_checkpoints):
    progress, cancel = _stop_after(20)
    with pytest.raises(CancelledError):
        analyze(two_videos[0], tmp_path, select=4, progress=progress, cancel=cancel)
    messages: list[str] = []
    other = analyze(two_videos[1], tmp_path, select=4, progress=lambda f, m: messages.append(m))
    assert not any("resuming" in m for m in messages)
    _same_analysis(other, analyze(two_videos[1], tmp_path / "reference", select=4))


def test_a_second_writer_is_refused_with_the_holder(two_videos, tmp_path):
    with (
        workdir_lock(tmp_path, "analyze"),
        pytest.raises(InputError, match=rf"in use by `facepersona analyze` \(pid {os.getpid()}"),
    ):
        analyze(two_videos[0], tmp_path)
    assert not (tmp_path / "analysis.json").exists()


def test_a_lock_held_by_another_process_and_a_stale_one(two_videos, tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from ml_backend.video.workdir_lock import workdir_lock\n"
            "with workdir_lock(sys.argv[1], 'track'):\n    print('held', flush=True); time.sleep(60)",
            str(tmp_path),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(InputError, match=rf"`facepersona track` \(pid {holder.pid}"):
            analyze(two_videos[0], tmp_path, frames="0:4")
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / LOCK_NAME).exists()  # a kill -9 leaves the file; its lock is gone with the process
    assert analyze(two_videos[0], tmp_path, frames="0:4").found.all()


def test_a_half_finished_swap_is_cleaned_and_the_old_analysis_kept(two_videos, tmp_path):
    good = analyze(two_videos[0], tmp_path, frames="0:6", select=2)
    stray = tmp_path / f"{DATA_PREFIX}0123456789ab"
    stray.mkdir()
    (stray / "landmarks.npy").write_bytes(b"partial")
    _same_analysis(load_analysis(tmp_path), good)
    analyze(two_videos[0], tmp_path, frames="0:6", select=2, force=True)
    assert not stray.exists()


def test_an_unwritable_work_folder_fails_before_the_work(two_videos, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    started = time.perf_counter()
    with pytest.raises(InputError, match="file"):
        analyze(two_videos[0], blocker / "work")
    assert time.perf_counter() - started < 5
