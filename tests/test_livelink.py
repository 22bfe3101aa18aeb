"""Live Link Face CSV: the app's real layout, tolerant import, exact round trip, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ml_backend.errors import FormatError, InputError
from ml_backend.formats import livelink
from ml_backend.formats.motion import Motion
from ml_backend.model.arkit import ARKIT_52, LIVE_LINK_HEAD_EYE_CHANNELS, pascal_case

# The header row of a real capture (note "BlendshapeCount", JawRight before JawLeft and
# MouthRight before MouthLeft), as published byte-for-byte by open importers.
REAL_HEADER = (
    "Timecode,BlendshapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
    "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
    "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
    "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
    "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
    "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
    "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
    "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll"
)


def _real_take(tmp_path: Path) -> Path:
    """Four frames at 60 fps crossing a second boundary, written like the app writes them."""
    columns = REAL_HEADER.split(",")
    rows = []
    for i, timecode in enumerate(
        ["14:03:52:58.207", "14:03:52:59.210", "14:03:53:00.213", "14:03:53:01.216"]
    ):
        values = {name: 0.0 for name in columns[2:]}
        values["JawLeft"] = 0.1 * (i + 1)
        values["JawRight"] = 0.05
        values["EyeBlinkLeft"] = 0.9
        values["HeadYaw"], values["HeadPitch"], values["HeadRoll"] = 0.1, -0.2, 0.05 * i
        values["LeftEyeYaw"], values["RightEyePitch"] = 0.3, -0.1
        rows.append(",".join([timecode, "61", *(f"{values[c]:.6f}" for c in columns[2:])]))
    path = tmp_path / "MySlate_7_iPhone.csv"
    path.write_text(REAL_HEADER + "\n" + "\n".join(rows) + "\n")
    return path


def test_reads_a_real_format_take(tmp_path: Path):
    warnings: list[str] = []
    motion = livelink.read_csv(_real_take(tmp_path), warnings_out=warnings)
    assert warnings == []
    assert motion.fps == 60.0
    np.testing.assert_array_equal(motion.frames, [0, 1, 2, 3])
    assert motion.names == ARKIT_52
    jaw_left = motion.weights[:, ARKIT_52.index("jawLeft")]
    np.testing.assert_allclose(jaw_left, [0.1, 0.2, 0.3, 0.4], atol=1e-6)
    np.testing.assert_allclose(motion.weights[:, ARKIT_52.index("jawRight")], 0.05, atol=1e-6)
    np.testing.assert_allclose(motion.weights[:, ARKIT_52.index("eyeBlinkLeft")], 0.9, atol=1e-6)
    # rx = pitch, ry = -roll, rz = yaw
    np.testing.assert_allclose(motion.rotation[2], [-0.2, -0.1, 0.1], atol=1e-6)
    assert motion.eye_rotation is not None
    np.testing.assert_allclose(motion.eye_rotation[0, 0], [0.0, 0.0, 0.3], atol=1e-6)
    np.testing.assert_allclose(motion.eye_rotation[0, 1], [-0.1, 0.0, 0.0], atol=1e-6)
    assert not motion.translation.any() and not motion.sh.any()


def test_written_header_is_the_app_layout(tmp_path: Path):
    motion = Motion(ARKIT_52, np.zeros((1, 52)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 27)), 60.0)
    path = tmp_path / "out.csv"
    assert livelink.write_csv(motion, path) == []
    header, row = path.read_text().splitlines()
    columns = header.split(",")
    assert len(columns) == 63 and columns[0] == "Timecode" and columns[1].lower() == "blendshapecount"
    assert columns[2:] == REAL_HEADER.split(",")[2:]
    assert row.startswith("00:00:00:00.000,61,")


def test_round_trip_is_exact(tmp_path: Path):
    rng = np.random.default_rng(5)
    frames = 75  # 2.5 s at 30 fps: the rate is inferable from the timecodes
    order = rng.permutation(52)
    names = tuple(pascal_case(ARKIT_52[i]) if i % 3 == 0 else ARKIT_52[i] for i in order)
    motion = Motion(
        names,
        rng.random((frames, 52)).astype(np.float32),
        rng.uniform(-1.2, 1.2, (frames, 3)).astype(np.float32),
        np.zeros((frames, 3)),
        np.zeros((frames, 27)),
        30.0,
        frames=np.arange(frames) + np.arange(frames) // 10,  # a few dropped frames
        eye_rotation=rng.uniform(-0.6, 0.6, (frames, 2, 3)).astype(np.float32),
    )
    path = tmp_path / "rt.csv"
    assert livelink.write_csv(motion, path, start_frame=3600 * 30 * 11) == []
    for fps in (None, 30.0):
        back = livelink.read_csv(path, fps=fps)
        assert back.fps == 30.0 and back.names == ARKIT_52
        np.testing.assert_array_equal(back.frames, motion.frames)
        by_lower = {n.lower(): n for n in names}
        expected = motion.select([by_lower[n.lower()] for n in ARKIT_52]).weights
        np.testing.assert_array_equal(back.weights, expected)
        np.testing.assert_array_equal(back.rotation, motion.rotation)
        np.testing.assert_array_equal(back.eye_rotation, motion.eye_rotation)


def test_rotation_mapping_inverts_exactly():
    rng = np.random.default_rng(0)
    rotation = rng.uniform(-3, 3, (100, 3)).astype(np.float32)
    yaw, pitch, roll = livelink.livelink_from_rotation(rotation)
    np.testing.assert_array_equal(livelink.rotation_from_livelink(yaw, pitch, roll), rotation)


def test_export_drops_and_reports(tmp_path: Path):
    names = ("jawOpen", "viseme_aa", "EyeBlinkLeft")
    motion = Motion(names, np.full((2, 3), 0.5), np.zeros((2, 3)), np.ones((2, 3)), np.zeros((2, 27)), 29.97)
    warnings = livelink.write_csv(motion, tmp_path / "x.csv")
    text = "\n".join(warnings)
    assert "viseme_aa" in text and "50 ARKit channel(s) not in the motion" in text
    assert "translation" in text and "29.97" in text
    back = livelink.read_csv(tmp_path / "x.csv", fps=29.97)
    assert back.fps == pytest.approx(29.97)
    np.testing.assert_array_equal(back.weights[:, ARKIT_52.index("eyeBlinkLeft")], [0.5, 0.5])
    np.testing.assert_array_equal(back.weights[:, ARKIT_52.index("mouthClose")], [0.0, 0.0])


def test_tolerant_import(tmp_path: Path):
    header = ["jawopen", "Foo", "TIMECODE", "HeadPitch", "EyeBlinkRight", "blendshapecount"]
    rows = [
        "0.5,x,00:00:01:02,0.1,0.25,61",
        "0.75,y,00:00:01:03,0.2,0.5,61",
        "",
        "1.0,z,00:00:01:05,0.3,0.0,61",
    ]
    path = tmp_path / "loose.csv"
    path.write_text(",".join(header) + "\n" + "\n".join(rows) + "\n")
    warnings: list[str] = []
    motion = livelink.read_csv(path, fps=30, warnings_out=warnings)
    assert motion.names == ("eyeBlinkRight", "jawOpen")
    np.testing.assert_array_equal(motion.frames, [0, 1, 3])
    np.testing.assert_allclose(motion.weights[:, 1], [0.5, 0.75, 1.0])
    np.testing.assert_allclose(motion.rotation[:, 0], [0.1, 0.2, 0.3], atol=1e-7)
    assert motion.eye_rotation is None
    text = "\n".join(warnings)
    assert "Foo" in text and "50 ARKit column(s) missing" in text and "TongueOut" in text
    assert "HeadYaw" in text and "RightEyeRoll" in text


def test_short_take_assumes_60_fps(tmp_path: Path):
    path = tmp_path / "short.csv"
    path.write_text("Timecode,JawOpen\n10:00:00:05.500,0.1\n10:00:00:06.500,0.2\n")
    warnings: list[str] = []
    motion = livelink.read_csv(path, warnings_out=warnings)
    assert motion.fps == 60.0 and any("less than one timecode second" in w for w in warnings)
    np.testing.assert_array_equal(motion.frames, [0, 1])


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "empty"),
        ("Timecode,JawOpen\n", "no frames"),
        ("JawOpen,EyeBlinkLeft\n0.1,0.2\n", "no 'Timecode'"),
        ("Timecode,JawOpen\n00:00:00:01,abc\n", "not a number"),
        ("Timecode,JawOpen\n00:00:00:01,nan\n", "NaN"),
        ("Timecode,JawOpen\n00:00:00:01,0.1,0.2\n", "cells"),
        ("Timecode,JawOpen\nyesterday,0.1\n", "HH:MM:SS:FF"),
        ("Timecode,JawOpen,jawopen\n00:00:00:01,0.1,0.2\n", "twice"),
        ("Timecode,JawOpen\n00:00:00:01,7.5\n", "outside"),
    ],
)
def test_bad_csv(tmp_path: Path, text: str, fragment: str):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(FormatError) as info:
        livelink.read_csv(path)
    assert fragment in str(info.value)


def test_frame_beyond_rate_and_bad_args(tmp_path: Path):
    path = tmp_path / "fast.csv"
    path.write_text("Timecode,JawOpen\n00:00:00:45.000,0.1\n")
    with pytest.raises(FormatError, match="pass the take's real capture rate"):
        livelink.read_csv(path, fps=30)
    with pytest.raises(InputError):
        livelink.read_csv(path, fps=-1)
    with pytest.raises(InputError, match="does not exist"):
        livelink.read_csv(tmp_path / "missing.csv")


def test_header_constants():
    assert len(livelink.HEADER) == 63 and livelink.CHANNEL_COUNT == 61
    assert set(livelink.LIVE_LINK_BLENDSHAPES) == set(ARKIT_52)
    assert livelink.HEADER[-9:] == LIVE_LINK_HEAD_EYE_CHANNELS


_CELLS = st.sampled_from(
    ["Timecode", "JawOpen", "HeadYaw", "00:00:01:02.5", "1:2:3:4", "0.5", "-3", "nan", "", "x"]
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.lists(_CELLS, min_size=1, max_size=4), min_size=0, max_size=5) | st.text(max_size=200))
def test_fuzzed_csv_raises_only_format_errors(tmp_path: Path, content):
    path = tmp_path / "fuzz.csv"
    if isinstance(content, str):
        path.write_bytes(content.encode("utf-8", errors="surrogatepass"))
    else:
        path.write_text("\n".join(",".join(row) for row in content))
    try:
        motion = livelink.read_csv(path)
    except FormatError as error:
        assert str(error)
    else:
        assert isinstance(motion, Motion) and motion.num_frames >= 1


def _timecode_take(tmp_path: Path, timecodes: list[str]) -> Path:
    path = tmp_path / "take.csv"
    rows = [f"{tc},61,{(i % 10) / 10:.1f}" for i, tc in enumerate(timecodes)]
    path.write_text("Timecode,BlendShapeCount,JawOpen\n" + "\n".join(rows) + "\n")
    return path


def test_text_after_the_dot_never_shifts_frames(tmp_path: Path):
    # Some third-party writers put a running frame count (mod 1000) after the dot.
    timecodes = [f"00:00:{i // 60:02d}:{i % 60:02d}.{i % 1000:03d}" for i in range(700)]
    motion = livelink.read_csv(_timecode_take(tmp_path, timecodes))
    assert motion.fps == 60.0
    np.testing.assert_array_equal(motion.frames, np.arange(700))


def test_subframes_of_a_slower_timecode_give_the_capture_rate(tmp_path: Path):
    # 60 fps capture stamped with a 30 fps timecode: rows alternate sub-frame .000 / .500.
    timecodes = [f"01:02:{3 + i // 60:02d}:{(i // 2) % 30:02d}.{500 * (i % 2):03d}" for i in range(150)]
    warnings: list[str] = []
    motion = livelink.read_csv(_timecode_take(tmp_path, timecodes), warnings_out=warnings)
    assert motion.fps == 60.0
    np.testing.assert_array_equal(motion.frames, np.arange(150))
    assert any("sub-frames" in w for w in warnings)


def test_thousands_of_unknown_columns_are_counted_not_listed(tmp_path: Path, caplog):
    extra = [f"Junk{i}" for i in range(9_937)]
    path = tmp_path / "wide.csv"
    path.write_text(
        ",".join(["Timecode", "JawOpen", *extra]) + "\n" + ",".join(["1", "0.5"] + ["0"] * len(extra)) + "\n"
    )
    warnings: list[str] = []
    livelink.read_csv(path, warnings_out=warnings)
    (unknown,) = [w for w in warnings if "unknown column" in w]
    assert "9,937 unknown column(s), e.g. Junk0, Junk1" in unknown and "Junk9, ..." in unknown
    assert "Junk10," not in unknown and len(unknown) < 300
    with caplog.at_level("WARNING", logger="ml_backend.formats.livelink"):
        livelink.read_csv(path)
    assert sum("unknown column" in r.getMessage() for r in caplog.records) == 1


def test_warnings_are_either_returned_or_logged_never_both(tmp_path: Path, caplog):
    path = tmp_path / "take.csv"
    path.write_text("Timecode,JawOpen\n00:00:00:01,0.1\n")
    warnings: list[str] = []
    with caplog.at_level("WARNING", logger="ml_backend.formats.livelink"):
        livelink.read_csv(path, warnings_out=warnings)
    assert warnings and not caplog.records
    with caplog.at_level("WARNING", logger="ml_backend.formats.livelink"):
        livelink.read_csv(path)
    assert len(caplog.records) == len(warnings)


def test_out_of_range_weights_are_clamped_and_counted(tmp_path: Path):
    path = tmp_path / "take.csv"
    rows = [
        f"00:00:00:{i:02d},{jaw},{blink}"
        for i, (jaw, blink) in enumerate([(-0.2, 0.5), (1.3, 1.0), (0.4, 1.05)])
    ]
    path.write_text("Timecode,JawOpen,EyeBlinkLeft\n" + "\n".join(rows) + "\n")
    warnings: list[str] = []
    motion = livelink.read_csv(path, fps=30, warnings_out=warnings)
    np.testing.assert_allclose(motion.weights[:, list(motion.names).index("jawOpen")], [0.0, 1.0, 0.4])
    np.testing.assert_allclose(motion.weights[:, list(motion.names).index("eyeBlinkLeft")], [0.5, 1.0, 1.0])
    assert "3 value(s) outside 0..1 in take.csv were clamped" in "\n".join(warnings)
    assert "-0.2..1.3" in "\n".join(warnings)
    in_range = tmp_path / "fine.csv"
    in_range.write_text("Timecode,JawOpen\n00:00:00:01,1\n00:00:00:02,0\n")
    warnings.clear()
    livelink.read_csv(in_range, fps=30, warnings_out=warnings)
    assert not any("clamped" in w for w in warnings)


def test_a_last_row_without_line_end_is_reported(tmp_path: Path):
    path = tmp_path / "cut.csv"
    path.write_text("Timecode,JawOpen\n00:00:00:01,0.1\n00:00:00:02,0.2")
    warnings: list[str] = []
    livelink.read_csv(path, fps=30, warnings_out=warnings)
    assert any("row 3) has no line end" in w for w in warnings)
    path.write_text("Timecode,JawOpen\r\n00:00:00:01,0.1\r\n")
    warnings.clear()
    livelink.read_csv(path, fps=30, warnings_out=warnings)
    assert not any("line end" in w for w in warnings)
