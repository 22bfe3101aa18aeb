"""The --frames mini-language."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ml_backend.errors import InputError
from ml_backend.video.frames import parse_frame_spec


@pytest.mark.parametrize(
    ("text", "count", "expected"),
    [
        ("all", 5, [0, 1, 2, 3, 4]),
        ("ALL", 3, [0, 1, 2]),
        ("0:10:3", 100, [0, 3, 6, 9]),
        ("5,10,20", 15, [5, 10]),
        ("2:", 5, [2, 3, 4]),
        (":3", 10, [0, 1, 2]),
        ("0:4, 2, 8:12:2", 100, [0, 1, 2, 3, 8, 10]),
        ("3::2", 9, [3, 5, 7]),
    ],
)
def test_spec_indices(text, count, expected):
    assert parse_frame_spec(text).indices(count) == expected


def test_last_index_and_membership():
    spec = parse_frame_spec("0:300:2")
    assert spec.last == 298 and 298 in spec and 299 not in spec and 300 not in spec
    assert parse_frame_spec("5,10,20").last == 20
    assert parse_frame_spec("100:").last is None and 10_000 in parse_frame_spec("100:")


def test_explicit_marker_list():
    spec = parse_frame_spec([40, 3, 40, 17])
    assert spec.indices(1000) == [3, 17, 40]


@pytest.mark.parametrize("bad", ["", "x", "1:2:3:4", "5:5", "-1", "0:10:0", "3,,4"])
def test_bad_specs_name_the_problem(bad):
    with pytest.raises(InputError, match=r"--frames|frame"):
        parse_frame_spec(bad)
    with pytest.raises(InputError):
        parse_frame_spec([])


@given(st.integers(0, 50), st.integers(1, 60), st.integers(1, 7), st.integers(0, 120))
def test_range_matches_python_slices(start, length, step, count):
    spec = parse_frame_spec(f"{start}:{start + length}:{step}")
    assert spec.indices(count) == list(range(count))[start : start + length : step]
    assert all(i in spec for i in spec.indices(count))


def test_timeline_markers_to_video_frames():
    from ml_backend.video.frames import marker_frames_to_indices

    assert marker_frames_to_indices([1, 25, 101, 0], clip_start_frame=1, scene_fps=24, video_fps=24) == [
        0,
        24,
        100,
    ]
    assert marker_frames_to_indices([11, 21], clip_start_frame=1, scene_fps=25, video_fps=50) == [20, 40]
    with pytest.raises(InputError, match="frame rates"):
        marker_frames_to_indices([1], 1, 0, 30)
