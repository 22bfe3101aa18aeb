"""Motion: validation, Euler convention, select/resample, npz round trip and fuzzed loading."""

from __future__ import annotations

import math
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from damage import Damage, problem_with
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ml_backend.errors import FormatError, InputError
from ml_backend.formats import motion as M

NAMES = ("jawOpen", "eyeBlinkLeft", "eyeBlinkRight")


def make_motion(
    count: int = 20, fps: float = 30.0, seed: int = 0, eyes: bool = True, **overrides
) -> M.Motion:
    rng = np.random.default_rng(seed)
    fields = {
        "names": NAMES,
        "weights": rng.random((count, len(NAMES))).astype(np.float32),
        "rotation": rng.uniform(-0.5, 0.5, (count, 3)).astype(np.float32),
        "translation": rng.normal(0, 0.01, (count, 3)).astype(np.float32),
        "sh": rng.normal(0, 0.3, (count, 27)).astype(np.float32),
        "fps": fps,
        "frames": np.arange(count) * 2 + 5,
        "eye_rotation": rng.uniform(-0.3, 0.3, (count, 2, 3)).astype(np.float32) if eyes else None,
    }
    fields.update(overrides)
    return M.Motion(**fields)


def _rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def test_euler_is_blender_xyz():
    angles = np.array([0.3, -0.7, 1.1])
    expected = _rz(angles[2]) @ _ry(angles[1]) @ _rx(angles[0])
    np.testing.assert_allclose(M.euler_xyz_to_matrix(angles), expected, atol=1e-12)
    np.testing.assert_allclose(M.matrix_to_euler_xyz(expected), angles, atol=1e-12)


@pytest.mark.blender
def test_euler_matches_blender_object_rotation():
    bpy = pytest.importorskip("bpy")
    rng = np.random.default_rng(11)
    obj = bpy.data.objects.new("euler_probe", None)
    try:
        obj.rotation_mode = "XYZ"
        for angles in rng.uniform(-3.0, 3.0, (20, 3)):
            obj.rotation_euler = tuple(angles)
            blender = np.array(obj.matrix_basis)[:3, :3]
            np.testing.assert_allclose(M.euler_xyz_to_matrix(angles), blender, atol=1e-6)
    finally:
        bpy.data.objects.remove(obj)


def test_euler_axes_in_template_frame():
    forward, up = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    pitch = M.euler_xyz_to_matrix(np.array([0.2, 0, 0])) @ forward
    yaw = M.euler_xyz_to_matrix(np.array([0, 0, 0.2])) @ forward
    roll = M.euler_xyz_to_matrix(np.array([0, 0.2, 0])) @ up
    assert pitch[2] < 0  # positive rx: the face looks down
    assert yaw[0] > 0  # positive rz: the face turns toward the subject's left (+X)
    assert roll[0] > 0  # positive ry: top of the head tilts toward +X


def test_euler_round_trip_batch():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-1.4, 1.4, (50, 3))
    np.testing.assert_allclose(M.matrix_to_euler_xyz(M.euler_xyz_to_matrix(angles)), angles, atol=1e-9)


def test_defaults_and_read_only():
    motion = make_motion(count=4, frames=None, eye_rotation=None)
    np.testing.assert_array_equal(motion.frames, np.arange(4))
    assert motion.frames.dtype == np.int64 and motion.weights.dtype == np.float32
    with pytest.raises(ValueError):
        motion.weights[0, 0] = 0.5
    np.testing.assert_allclose(motion.times, np.arange(4) / 30.0)


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"weights": np.full((20, 3), np.nan)}, "NaN"),
        ({"weights": np.full((20, 3), 5.0)}, "outside"),
        ({"weights": np.zeros((20, 2))}, "weights"),
        ({"rotation": np.zeros((19, 3))}, "rotation"),
        ({"sh": np.zeros((20, 9))}, "sh"),
        ({"fps": 0.0}, "fps"),
        ({"fps": float("inf")}, "fps"),
        ({"fps": "30"}, "fps"),
        ({"frames": np.zeros(20, int)}, "increasing"),
        ({"frames": np.arange(20) + 0.5}, "integers"),
        ({"names": ("a", "a", "b")}, "unique"),
        ({"names": "abc"}, "sequence"),
        ({"eye_rotation": np.zeros((20, 3))}, "eye_rotation"),
        (
            {
                "weights": np.zeros((0, 3)),
                "rotation": np.zeros((0, 3)),
                "translation": np.zeros((0, 3)),
                "sh": np.zeros((0, 27)),
                "frames": None,
                "eye_rotation": None,
            },
            "at least one frame",
        ),
    ],
)
def test_invalid_motion(overrides, fragment):
    with pytest.raises(InputError) as info:
        make_motion(**overrides)
    assert fragment in str(info.value)


def test_slightly_out_of_range_weights_are_kept_and_clipped_on_request():
    weights = np.array([[-0.05, 1.05, 0.5]], np.float32)
    motion = make_motion(count=1, weights=weights, frames=None)
    np.testing.assert_array_equal(motion.weights, weights)
    np.testing.assert_array_equal(motion.clipped().weights, [[0.0, 1.0, 0.5]])


def test_select_reorders_and_rejects_unknown():
    motion = make_motion()
    picked = motion.select(["eyeBlinkRight", "jawOpen"])
    assert picked.names == ("eyeBlinkRight", "jawOpen")
    np.testing.assert_array_equal(picked.weights, motion.weights[:, [2, 0]])
    np.testing.assert_array_equal(picked.rotation, motion.rotation)
    with pytest.raises(InputError, match="no channel"):
        motion.select(["nope"])


def test_resample_linear_and_span():
    frames = 11
    t = np.arange(frames) / 10.0
    weights = np.stack([t / t[-1], 1 - t / t[-1], np.full(frames, 0.25)], axis=1)
    rotation = np.stack([t, -t, 2 * t], axis=1)
    motion = make_motion(
        count=frames, fps=10.0, frames=None, weights=weights, rotation=rotation, eye_rotation=None
    )
    up = motion.resample(40.0)
    assert up.fps == 40.0 and up.num_frames == 41
    np.testing.assert_array_equal(up.frames, np.arange(41))
    np.testing.assert_allclose(up.weights[:, 0], np.linspace(0, 1, 41), atol=1e-6)
    np.testing.assert_allclose(up.rotation[:, 2], 2 * np.arange(41) / 40.0, atol=1e-6)
    down = motion.resample(5.0)
    assert down.num_frames == 6
    np.testing.assert_allclose(down.weights, motion.weights[::2], atol=1e-6)


def test_resample_unwraps_euler():
    rotation = np.array([[0, 0, math.pi - 0.05], [0, 0, -math.pi + 0.05]], np.float32)
    motion = make_motion(count=2, fps=1.0, frames=None, rotation=rotation, eye_rotation=None)
    mid = motion.resample(2.0).rotation[1, 2]
    assert abs(abs(mid) - math.pi) < 1e-5  # through pi, not through 0


def test_round_trip(tmp_path: Path):
    for motion in (make_motion(), make_motion(eyes=False)):
        loaded = M.load(M.save(motion, tmp_path / "m.npz"))
        assert loaded.names == motion.names and loaded.fps == motion.fps
        for key in ("weights", "rotation", "translation", "sh", "frames"):
            np.testing.assert_array_equal(getattr(loaded, key), getattr(motion, key))
        if motion.eye_rotation is None:
            assert loaded.eye_rotation is None
        else:
            np.testing.assert_array_equal(loaded.eye_rotation, motion.eye_rotation)
    with np.load(tmp_path / "m.npz", allow_pickle=False) as plain:
        assert str(plain["format"]) == M.MOTION_FORMAT and int(plain["version"]) == M.MOTION_VERSION


def test_load_errors(tmp_path: Path):
    good = M.save(make_motion(), tmp_path / "good.npz")
    with zipfile.ZipFile(good) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}

    def variant(name: str, **changes: bytes | None) -> Path:
        path = tmp_path / name
        with zipfile.ZipFile(path, "w") as archive:
            for member, data in {**members, **changes}.items():
                if data is not None:
                    archive.writestr(member, data)
        return path

    np.save(tmp_path / "v.npy", np.array(2, np.int64))
    version2 = (tmp_path / "v.npy").read_bytes()
    cases = {
        variant("v2.npz", **{"version.npy": version2}): "version 2 is not supported",
        variant("nofmt.npz", **{"format.npy": None}): "not a FacePersona motion",
        variant("nosh.npz", **{"sh.npy": None}): "missing",
    }
    for path, fragment in cases.items():
        with pytest.raises(FormatError, match=fragment):
            M.load(path)
    np.savez(tmp_path / "other.npz", format=np.array("x"), version=np.array(1))
    with pytest.raises(FormatError, match=r"expected 'facepersona\.motion'"):
        M.load(tmp_path / "other.npz")


_WORK = Path(tempfile.mkdtemp(prefix="motion-fuzz-"))
_GOOD = M.save(make_motion(count=5), _WORK / "good.npz").read_bytes()
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _load_bytes(data: bytes) -> None:
    """M.load on ``data`` returns a Motion or raises a one-line error naming the file
    (truncations and bit flips: test_damaged_inputs.py)."""
    path = _WORK / "fuzz.npz"
    path.write_bytes(data)
    damage = Damage("fuzz", 0, data)
    problem = problem_with(
        lambda: M.load(path), damage, path.name, lambda _d, result: isinstance(result, M.Motion)
    )
    assert problem is None, problem


@FUZZ
@given(st.binary(max_size=1024))
def test_fuzz_random_bytes(data: bytes):
    _load_bytes(data)


@FUZZ
@given(st.lists(st.tuples(st.integers(0, len(_GOOD) - 1), st.integers(0, 255)), min_size=1, max_size=6))
def test_fuzz_byte_mutations(edits):
    data = bytearray(_GOOD)
    for position, value in edits:
        data[position] = value
    _load_bytes(bytes(data))


@FUZZ
@given(
    st.sampled_from(["format", "version", "names", "fps", "weights", "frames", "eye_rotation"]),
    st.one_of(
        st.builds(np.array, st.text(max_size=5)),
        st.builds(np.array, st.integers(-5, 5)),
        st.builds(np.array, st.floats()),
        st.builds(lambda n: np.zeros(n, np.float32), st.integers(0, 7)),
        st.builds(lambda n: np.arange(n)[::-1].copy(), st.integers(0, 7)),
    ),
)
def test_fuzz_replaced_arrays(key: str, value: np.ndarray):
    with np.load(_WORK / "good.npz", allow_pickle=False) as good:
        arrays = {k: good[k] for k in good.files}
    arrays[key] = value
    path = _WORK / "replaced.npz"
    np.savez(path, **arrays)
    _load_bytes(path.read_bytes())
