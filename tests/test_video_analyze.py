"""End to end: analyze() on jittered astronaut footage, the cache, mirroring and bad input."""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from video_synth import HEIGHT, WIDTH, astronaut_rgb, jitter_matrix, jittered_video, render_frame, write_video

import ml_backend.cli as cli
import ml_backend.video.sources as sources
from ml_backend.errors import CancelledError, FormatError, InputError, NoFaceError
from ml_backend.model.regions import Region
from ml_backend.video import analyze, load_analysis
from ml_backend.video.cache import ANALYSIS_VERSION, BUILDING_NAME
from ml_backend.video.crop_store import CROPS_NAME, JpegCrops
from ml_backend.video.crops import invert_crop, transform_points
from ml_backend.video.selection import MIN_QUALITY

FRAMES = 30
BLUR_EVERY = 5


@pytest.fixture(scope="module")
def jittered(tmp_path_factory) -> tuple[Path, np.ndarray]:
    return jittered_video(
        tmp_path_factory.mktemp("video") / "jitter.mp4", FRAMES, seed=1, blur_every=BLUR_EVERY
    )


@pytest.fixture(scope="module")
def analysis(jittered, tmp_path_factory):
    return analyze(jittered[0], tmp_path_factory.mktemp("work"), select=6)


def _photo_space(analysis, matrices) -> np.ndarray:
    """Landmarks mapped back into the astronaut photo through the known jitter (T, 468, 2)."""
    return np.stack(
        [transform_points(analysis.landmarks[i], invert_crop(matrices[i])) for i in range(len(matrices))]
    )


def test_landmarks_follow_the_jittered_face(analysis, jittered):
    _, matrices = jittered
    assert analysis.found.all() and analysis.frame_indices.tolist() == list(range(FRAMES))
    back = _photo_space(analysis, matrices)
    error = np.linalg.norm(back - np.median(back, axis=0), axis=2)
    sharp = np.arange(FRAMES) % BLUR_EVERY != BLUR_EVERY - 1
    assert np.median(error[sharp]) < 1.5, np.median(error[sharp], axis=1)
    assert np.percentile(np.median(error, axis=1), 90) < 4.0
    # The nose tip sits on the astronaut's nose (about x 225, y 135 in the photo).
    assert np.allclose(np.median(back[:, 1], axis=0), [225, 140], atol=12)


def test_crops_parsing_and_crop_landmarks_agree(analysis):
    assert analysis.crops.shape == (FRAMES, 224, 224, 3) and analysis.crops.dtype == np.uint8
    assert analysis.parsing.shape == (FRAMES, 224, 224)
    assert analysis.crop_matrices.shape == (FRAMES, 2, 3) and analysis.crop_landmarks.shape == (
        FRAMES,
        468,
        2,
    )
    for t in range(FRAMES):
        mapped = transform_points(analysis.landmarks[t], analysis.crop_matrices[t])
        assert np.abs(mapped - analysis.crop_landmarks[t]).max() < 1e-2
    counts = np.bincount(np.asarray(analysis.parsing).reshape(-1), minlength=len(Region)) / FRAMES
    for region in (Region.SKIN, Region.BROWS, Region.EYES, Region.NOSE, Region.UPPER_LIP, Region.LOWER_LIP):
        assert counts[region] > 50, region
    assert counts[Region.SKIN] > counts[Region.NOSE] > counts[Region.EYES]
    # Skin pixels of the crop are brighter than the background of the parsing map's hair area.
    skin = np.asarray(analysis.crops)[np.asarray(analysis.parsing) == Region.SKIN].mean(axis=0)
    assert skin[0] > skin[2], "skin is reddish"


def test_blurred_frames_score_lower_and_are_not_selected(analysis):
    blurred = np.arange(FRAMES) % BLUR_EVERY == BLUR_EVERY - 1
    assert analysis.quality[blurred].max() < analysis.quality[~blurred].min()
    assert analysis.quality[blurred].max() < MIN_QUALITY
    assert len(analysis.selected) == 6
    assert not set(analysis.selected.tolist()) & set(np.flatnonzero(blurred).tolist())
    assert analysis.fps == pytest.approx(30.0) and analysis.source_size == (WIDTH, HEIGHT)


def test_cache_is_reused_and_invalidated(jittered, tmp_path):
    first = analyze(jittered[0], tmp_path, frames="0:12:3", select=2)
    stamp = (tmp_path / "analysis.json").stat().st_mtime_ns
    again = analyze(jittered[0], tmp_path, frames="0:12:3", select=2)
    assert (tmp_path / "analysis.json").stat().st_mtime_ns == stamp
    assert np.array_equal(first.landmarks, again.landmarks, equal_nan=True)
    assert again.frame_indices.tolist() == [0, 3, 6, 9]
    assert isinstance(again.crops, JpegCrops) and again.data_dir == first.data_dir
    other = analyze(jittered[0], tmp_path, frames="0:12:4", select=2)
    assert other.frame_indices.tolist() == [0, 4, 8]
    os.utime(jittered[0])
    analyze(jittered[0], tmp_path, frames="0:12:4", select=2)
    assert (tmp_path / "analysis.json").stat().st_mtime_ns != stamp


def test_mirrored_input_reports_file_pixels_and_unmirrored_crops(jittered, analysis, tmp_path):
    capture = cv2.VideoCapture(str(jittered[0]))
    frames = []
    for _ in range(6):
        _, bgr = capture.read()
        frames.append(cv2.flip(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), 1))
    capture.release()
    path = write_video(tmp_path / "mirrored.mp4", frames)
    mirrored = analyze(path, tmp_path / "work", mirrored=True, select=2)
    assert mirrored.mirrored and mirrored.found.all()
    expected = analysis.landmarks[:6].copy()
    expected[..., 0] = WIDTH - expected[..., 0]
    assert np.median(np.abs(mirrored.landmarks - expected)) < 1.5
    # The subject's left eye (263) shows on the image's left in a mirrored view.
    assert (mirrored.landmarks[:, 263, 0] < mirrored.landmarks[:, 33, 0]).all()
    diff = np.abs(mirrored.crops.astype(int) - analysis.crops[:6].astype(int))
    assert np.median(diff) < 12
    assert np.linalg.det(mirrored.crop_matrices[0, :, :2]) < 0


def test_face_lost_mid_video_is_marked(tmp_path):
    rng = np.random.default_rng(5)
    photo = astronaut_rgb()
    frames = [render_frame(photo, jitter_matrix(rng, 5.0)) for _ in range(16)]
    for t in range(6, 10):
        frames[t] = np.full_like(frames[t], 90)
    path = write_video(tmp_path / "lost.mp4", frames)
    result = analyze(path, tmp_path / "work", select=3)
    assert result.found.tolist() == [t not in range(6, 10) for t in range(16)]
    assert np.isnan(result.landmarks[6:10]).all() and (result.crops[6:10] == 0).all()
    assert np.isnan(result.iris[6:10]).all(), "no iris without a face"
    assert np.isfinite(result.iris[:6]).all(), "the attention mesh gives the irises"
    centers, eyes = result.iris[:6, :, 0], result.landmarks[:6][:, [33, 263]]
    assert (
        np.linalg.norm(centers - eyes, axis=-1)
        < np.linalg.norm(eyes[:, 0] - eyes[:, 1], axis=-1)[:, None] / 2
    ).all()
    assert any("no face in 4 of 16 frames: 6-9" in w for w in result.warnings)
    assert set(result.selected.tolist()).isdisjoint(range(6, 10))


def test_several_faces_take_the_largest_and_warn(tmp_path):
    photo = astronaut_rgb()
    canvas = np.full((480, 900, 3), 90, np.uint8)
    canvas[0:480, 0:480] = cv2.resize(photo, (480, 480))
    canvas[80:480, 480:880] = cv2.resize(photo, (400, 400))
    cv2.imwrite(str(tmp_path / "two.png"), cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR))
    result = analyze(tmp_path / "two.png", tmp_path / "work", select=1)
    assert any("several faces" in w and "largest" in w for w in result.warnings)
    assert result.landmarks[0, 1, 0] < 480, "the larger (left) face was used"


def test_image_folder_with_gray_and_corrupt_images(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    photo = astronaut_rgb()
    cv2.imwrite(str(folder / "frame_2.png"), cv2.cvtColor(photo, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(folder / "frame_10.png"), cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY))
    (folder / "frame_3.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    result = analyze(folder, tmp_path / "work", select=2)
    assert result.found.tolist() == [True, False, True], "natural order: 2, 3, 10"
    assert any("frame_3.jpg" in w and "frame 1" in w for w in result.warnings)
    assert result.crops[2].std(axis=2).max() == 0, "the gray image stays gray"
    cv2.imwrite(str(folder / "frame_11.png"), cv2.cvtColor(photo[:400], cv2.COLOR_RGB2BGR))
    mixed = analyze(folder, tmp_path / "work2", select=2)
    assert mixed.found.sum() == 3 and any("frame_11.png: 512 x 400 differs" in w for w in mixed.warnings)
    assert result.fps == 0.0


def test_bad_inputs_raise_clear_errors(tmp_path):
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(os.urandom(4096))
    with pytest.raises(InputError, match=r"corrupt\.mp4"):
        analyze(corrupt, tmp_path / "w1")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no images"):
        analyze(empty, tmp_path / "w2")
    noise = np.random.default_rng(0).integers(0, 255, (4, 240, 320, 3), dtype=np.uint8)
    no_face = write_video(tmp_path / "noface.mp4", list(noise))
    with pytest.raises(NoFaceError, match=r"noface.mp4.*0-3"):
        analyze(no_face, tmp_path / "w3")
    assert not (tmp_path / "w3" / "analysis.json").exists()
    assert not (tmp_path / "w3" / BUILDING_NAME).exists()
    image = tmp_path / "astro.png"
    cv2.imwrite(str(image), cv2.cvtColor(astronaut_rgb(), cv2.COLOR_RGB2BGR))
    with pytest.raises(InputError, match="no frames"):
        analyze(image, tmp_path / "w4", frames="5:9")


def test_cli_exit_codes(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "VERBS", tuple(v for v in cli.VERBS if v.name == "analyze"))
    image = tmp_path / "astro.png"
    cv2.imwrite(str(image), cv2.cvtColor(astronaut_rgb(), cv2.COLOR_RGB2BGR))
    assert cli.main(["analyze", str(image), "--out", str(tmp_path / "ok"), "--progress-json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[-1]["progress"] == 1.0
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((200, 200, 3), 128, np.uint8))
    assert cli.main(["analyze", str(blank), "--out", str(tmp_path / "no")]) == cli.EXIT_USER_ERROR
    assert "no face found" in capsys.readouterr().err


def test_cancel_leaves_no_manifest(jittered, tmp_path):
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(CancelledError):
        analyze(jittered[0], tmp_path, cancel=cancel)
    assert not (tmp_path / "analysis.json").exists() and not list(tmp_path.glob("*.partial"))


def test_load_analysis_validates(analysis, tmp_path):
    with pytest.raises(FormatError, match="run `facepersona analyze` first"):
        load_analysis(tmp_path)
    shutil.copytree(analysis.workdir, tmp_path, dirs_exist_ok=True)
    assert load_analysis(tmp_path).found.all()
    manifest = json.loads((tmp_path / "analysis.json").read_text())
    manifest["version"] = 99
    (tmp_path / "analysis.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match="v99"):
        load_analysis(tmp_path)
    manifest["version"] = ANALYSIS_VERSION
    (tmp_path / "analysis.json").write_text(json.dumps(manifest))
    crops = tmp_path / analysis.data_dir.name / CROPS_NAME
    crops.write_bytes(crops.read_bytes()[:5000])
    with pytest.raises(FormatError, match=r"crops\.jpgs"):
        load_analysis(tmp_path)


def test_tiny_and_huge_frames(tmp_path, monkeypatch):
    photo = astronaut_rgb()
    scale = 0.3  # face extent about 26 px: found only by the tiled second look
    tiny = render_frame(photo, np.array([[scale, 0, 320 - 225 * scale], [0, scale, 240 - 135 * scale]]))
    cv2.imwrite(str(tmp_path / "tiny.png"), cv2.cvtColor(tiny, cv2.COLOR_RGB2BGR))
    result = analyze(tmp_path / "tiny.png", tmp_path / "w_tiny", select=1)
    assert result.found.all() and any("smaller than 64 px" in w for w in result.warnings)
    big = cv2.resize(photo, (3000, 3000), interpolation=cv2.INTER_CUBIC)
    cv2.imwrite(str(tmp_path / "big.jpg"), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
    result = analyze(tmp_path / "big.jpg", tmp_path / "w_big", select=1)
    assert result.found.all() and result.source_size == (3000, 3000)
    assert np.allclose(result.landmarks[0, 1] / (3000 / 512), [225, 140], atol=12)
    monkeypatch.setattr(sources, "MAX_FRAME_PIXELS", 1000 * 1000)
    with pytest.raises(InputError, match=r"big\.jpg.*too large.*downscale"):
        analyze(tmp_path / "big.jpg", tmp_path / "w_huge")


def test_truncated_video_keeps_the_decodable_frames(tmp_path):
    rng = np.random.default_rng(0)
    photo = astronaut_rgb()
    path = tmp_path / "full.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (WIDTH, HEIGHT))
    for _ in range(16):
        writer.write(cv2.cvtColor(render_frame(photo, jitter_matrix(rng, 3.0)), cv2.COLOR_RGB2BGR))
    writer.release()
    truncated = tmp_path / "cut.avi"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    result = analyze(truncated, tmp_path / "work", select=2)
    assert 4 <= len(result.found) < 16 and result.found.all()
    assert any("cut.avi: decoding stopped" in w and "truncated" in w for w in result.warnings)


def test_tracking_follows_a_full_roll(tmp_path):
    """The face turns 360 degrees in the image plane, 6 degrees a frame: tracked, never lost."""
    photo = astronaut_rgb()
    frames, matrices = [], []
    for t in range(60):
        angle = np.radians(6.0 * t)
        linear = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        offset = np.array([WIDTH / 2, HEIGHT / 2]) - linear @ np.array([225.0, 135.0])
        matrices.append(np.hstack([linear, offset[:, None]]))
        frames.append(render_frame(photo, matrices[-1]))
    result = analyze(write_video(tmp_path / "roll.mp4", frames), tmp_path / "work", select=4)
    assert result.found.all() and result.manifest["stats"]["detector_runs"] == 1
    back = np.stack([transform_points(result.landmarks[t], invert_crop(matrices[t])) for t in range(60)])
    assert np.median(np.linalg.norm(back - np.median(back, axis=0), axis=2), axis=1).max() < 2.0
    # Crops stay upright: the eye line is horizontal in every crop.
    eyes = result.crop_landmarks[:, [33, 263]]
    assert np.abs(eyes[:, 1, 1] - eyes[:, 0, 1]).max() < 3.0 and (eyes[:, 1, 0] > eyes[:, 0, 0]).all()


def test_user_chosen_personalization_frames(jittered, tmp_path, monkeypatch, capsys):
    result = analyze(jittered[0], tmp_path / "api", frames="0:12:3", select=[9, 3, 100])
    assert result.selected.tolist() == [3, 9] and result.selected_positions.tolist() == [1, 3]
    assert any("requested frames 100" in w for w in result.warnings)
    with pytest.raises(InputError, match="none of the requested"):
        analyze(jittered[0], tmp_path / "none", frames="0:12:3", select=[1, 2])
    monkeypatch.setattr(cli, "VERBS", tuple(v for v in cli.VERBS if v.name == "analyze"))
    args = [
        "analyze",
        str(jittered[0]),
        "--out",
        str(tmp_path / "cli"),
        "--frames",
        "0:12:3",
        "--select",
        "0,6",
    ]
    assert cli.main(args) == 0
    assert "selected 2 frames: [0, 6]" in capsys.readouterr().out
    assert cli.main([*args[:-1], "six"]) == cli.EXIT_USER_ERROR


def test_iris_follows_the_eyes(jittered, tmp_path):
    _, matrices = jittered
    result = analyze(jittered[0], tmp_path, frames="0:30:3", select=2, iris=True)
    assert np.isfinite(result.iris).all()
    for t, frame in enumerate(result.frame_indices):
        back = transform_points(result.iris[t], invert_crop(matrices[frame]))
        # Through every jitter the irises land on the photo's pupils, about (203.7, 101.3) for the
        # subject's right eye and (246.6, 103.5) for the left; the contour points ring them.
        assert np.allclose(back[:, 0], [[203.7, 101.3], [246.6, 103.5]], atol=2.0)
        radii = np.linalg.norm(back[:, 1:] - back[:, :1], axis=2)
        assert ((radii > 2.5) & (radii < 6.0)).all()


TEN_MINUTES_AT_30_FPS = 18_000
ONE_GB = 1_000_000_000


def test_a_ten_minute_take_fits_in_a_gigabyte(analysis):
    """The work folder per frame, times a 10-minute take at 30 fps, stays under 1 GB."""
    from ml_backend.video.clean import folder_usage

    usage = folder_usage(analysis.workdir)
    per_frame = (usage.analysis + usage.crops) / len(analysis.frame_indices)
    assert per_frame * TEN_MINUTES_AT_30_FPS < ONE_GB, per_frame


def test_nan_landmarks_on_a_face_frame_are_a_load_error(analysis, tmp_path):
    shutil.copytree(analysis.workdir, tmp_path, dirs_exist_ok=True)
    path = tmp_path / analysis.data_dir.name / "landmarks.npy"
    landmarks = np.load(path)
    landmarks[3, 10] = np.nan
    np.save(path, landmarks)
    with pytest.raises(
        FormatError, match=r"landmarks are NaN or infinite on 1 frames with a face \(first: frame 3\)"
    ):
        load_analysis(tmp_path)
