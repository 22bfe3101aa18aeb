"""Frame sources: seeking and stepping give the same frames as a sequential read."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.video.frames import parse_frame_spec
from ml_backend.video.sources import open_source, prefetch, to_rgb_u8

COUNT = 300


@pytest.fixture(scope="module")
def numbered(tmp_path_factory):
    """A small video whose frame i shows the number i (and a brightness ramp)."""
    path = tmp_path_factory.mktemp("src") / "numbered.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (160, 120))
    for i in range(COUNT):
        frame = np.full((120, 160, 3), i % 256, np.uint8)
        cv2.putText(frame, str(i), (5, 90), cv2.FONT_HERSHEY_SIMPLEX, 1.6, (255, 255, 255), 3)
        writer.write(frame)
    writer.release()
    return path


def test_metadata(numbered):
    source = open_source(numbered)
    assert (source.kind, source.width, source.height, source.frame_count) == ("video", 160, 120, COUNT)
    assert source.fps == pytest.approx(25.0)


@pytest.mark.parametrize("spec", ["5,200,290", "0:300:140", "250:", "7:40:11"])
def test_steps_and_seeks_match_a_sequential_read(numbered, spec):
    source = open_source(numbered)
    sequential = dict(source.frames(parse_frame_spec("all")))
    assert len(sequential) == COUNT
    chosen = list(prefetch(source.frames(parse_frame_spec(spec))))
    assert [i for i, _ in chosen] == parse_frame_spec(spec).indices(COUNT)
    for index, frame in chosen:
        assert np.array_equal(frame, sequential[index]), f"frame {index} differs"
    assert not source.warnings


def test_past_the_end_warns(numbered):
    source = open_source(numbered)
    frames = [i for i, _ in source.frames(parse_frame_spec("295:310"))]
    assert frames == [295, 296, 297, 298, 299]
    assert any("past the video's end" in w for w in source.warnings)


def test_prefetch_reraises_decoder_errors():
    def broken():
        yield 0, np.zeros((2, 2, 3), np.uint8)
        raise InputError("boom at frame 1")

    with pytest.raises(InputError, match="frame 1"):
        list(prefetch(broken()))


def test_to_rgb_u8_handles_gray_16bit_and_alpha():
    gray16 = np.full((4, 5), 65535, np.uint16)
    assert to_rgb_u8(gray16).shape == (4, 5, 3) and to_rgb_u8(gray16).max() == 255
    bgra = np.zeros((3, 3, 4), np.uint8)
    bgra[..., 0] = 200  # blue
    rgb = to_rgb_u8(bgra)
    assert rgb.shape == (3, 3, 3) and rgb[0, 0, 2] == 200 and rgb[0, 0, 0] == 0


def test_missing_path():
    with pytest.raises(InputError, match="no such file"):
        open_source("/nonexistent/clip.mp4")


def test_background_consumer_keeps_order_and_reraises():
    from ml_backend.video.background import BackgroundConsumer

    seen: list[int] = []
    worker = BackgroundConsumer(seen.append, depth=2)
    for i in range(50):
        worker.submit(i)
    worker.close()
    assert seen == list(range(50))

    def fail(item: int) -> None:
        if item == 3:
            raise InputError("bad frame 3")

    worker = BackgroundConsumer(fail, depth=1)
    with pytest.raises(InputError, match="frame 3"):
        for i in range(100):
            worker.submit(i)
        worker.close()


@pytest.mark.parametrize("name", ["clip.mp4", "clip.mov", "photo.png", "noextension"])
def test_an_empty_file_is_called_empty_not_unencodable(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"")
    with pytest.raises(InputError, match=r"is empty \(0 bytes\)") as info:
        open_source(path)
    assert "re-encode" not in str(info.value) and name in str(info.value)


def test_an_empty_image_in_a_folder_is_reported_as_empty(tmp_path):
    frame = np.full((20, 30, 3), 90, np.uint8)
    cv2.imwrite(str(tmp_path / "0001.png"), frame)
    (tmp_path / "0002.png").write_bytes(b"")
    source = open_source(tmp_path)
    frames = list(source.frames(parse_frame_spec("all")))
    assert frames[1] == (1, None)
    assert any("0002.png: the file is empty (0 bytes)" in w for w in source.warnings)
