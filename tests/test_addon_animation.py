"""Operators on the installed extension: apply a motion, retarget, Live Link export, nothing overwritten."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from facepersona_addon.blender_io import actions, drivers, mesh, shape_keys
from ml_backend.formats import livelink
from ml_backend.formats import motion as motion_format
from ml_backend.model.arkit import ARKIT_52

pytestmark = pytest.mark.blender

FPS = 30.0


def rig(name: str, key_names: list[str]) -> bpy.types.Object:
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    obj = bpy.data.objects.new(name, mesh.create_mesh(name, verts, faces, verts[:, [0, 2]]))
    bpy.context.collection.objects.link(obj)
    offsets = np.linspace(0.01, 0.5, len(key_names), dtype=np.float32)[:, None, None]
    shape_keys.add_shape_keys(obj, key_names, verts[None] + offsets)
    return obj


def sample_motion(frames: int = 40) -> motion_format.Motion:
    rng = np.random.default_rng(3)
    weights = rng.random((frames, len(ARKIT_52))).astype(np.float32)
    rotation = rng.normal(0, 0.2, (frames, 3)).astype(np.float32)
    return motion_format.Motion(
        names=ARKIT_52,
        weights=weights,
        rotation=rotation,
        translation=np.zeros((frames, 3), np.float32),
        sh=np.zeros((frames, 27), np.float32),
        fps=FPS,
    )


@pytest.fixture
def scene(empty_scene: bpy.types.Scene, installed_extension: str) -> bpy.types.Scene:
    empty_scene.render.fps = int(FPS)
    empty_scene.frame_start = 1
    return empty_scene


def keyed(obj: bpy.types.Object, names: list[str], frames: np.ndarray) -> np.ndarray:
    anim = obj.data.shape_keys.animation_data
    return actions.sample_fcurves(
        anim.action, anim.action_slot, [drivers.shape_key_path(n) for n in names], frames
    )


def test_apply_motion_keys_equal_the_weights(scene: bpy.types.Scene, tmp_path) -> None:
    obj = rig("Persona", list(ARKIT_52))
    motion = sample_motion()
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    assert bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=obj.name) == {"FINISHED"}
    frames = np.arange(1, 41, 5, dtype=np.float32)
    np.testing.assert_allclose(keyed(obj, list(ARKIT_52), frames), motion.weights[::5], atol=1e-6)
    scene.frame_set(11)
    np.testing.assert_allclose(tuple(obj.rotation_euler), motion.rotation[10], atol=1e-6)


def test_retarget_onto_cc4_names_writes_a_new_action_and_keeps_the_old(
    scene: bpy.types.Scene, tmp_path
) -> None:
    source = rig("Persona", list(ARKIT_52))
    target = rig(
        "CC4",
        [
            "Eye_Blink_L",
            "Eye_Blink_R",
            "Jaw_Open",
            "Mouth_Smile_L",
            "Brow_Raise_Inner_L",
            "Brow_Raise_Inner_R",
            "Wiggle_Ears",
        ],
    )
    existing = actions.write_shape_key_action(
        target.data.shape_keys,
        {"Jaw_Open": np.ones(3, np.float32)},
        np.arange(3, dtype=np.float32),
        "ArtistTake",
    )
    motion = sample_motion()
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    assert bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=source.name) == {"FINISHED"}
    result = bpy.ops.facepersona.retarget(source_name=source.name, target_name=target.name, use_head=False)
    assert result == {"FINISHED"}
    new = target.data.shape_keys.animation_data.action
    assert new != existing and existing.name == "ArtistTake" and existing.use_fake_user
    sampled = actions.sample_fcurves(
        existing, existing.slots[0], [drivers.shape_key_path("Jaw_Open")], np.arange(3)
    )
    np.testing.assert_allclose(sampled[:, 0], 1.0)
    frames = np.arange(1, 41, 7, dtype=np.float32)
    got = keyed(target, ["Eye_Blink_L", "Jaw_Open", "Brow_Raise_Inner_R"], frames)
    col = {n: i for i, n in enumerate(ARKIT_52)}
    expected = motion.weights[::7][:, [col["eyeBlinkLeft"], col["jawOpen"], col["browInnerUp"]]]
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_nothing_matches_is_a_clear_error_and_changes_nothing(scene: bpy.types.Scene, tmp_path) -> None:
    target = rig("Odd", ["Wiggle_Ears", "Tail_Up"])
    path = tmp_path / "take.npz"
    motion_format.save(sample_motion(), path)
    with pytest.raises(RuntimeError, match="no channel of the motion matches"):
        bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=target.name)
    assert target.data.shape_keys.animation_data is None
    assert not bpy.data.actions


def test_live_link_export_round_trips(scene: bpy.types.Scene, tmp_path) -> None:
    obj = rig("Persona", list(ARKIT_52))
    motion = sample_motion()
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=obj.name)
    csv = tmp_path / "take.csv"
    assert bpy.ops.facepersona.export_livelink(filepath=str(csv), source_name=obj.name) == {"FINISHED"}
    back = livelink.read_csv(csv, fps=FPS)
    assert back.names == ARKIT_52 and back.num_frames == motion.num_frames
    np.testing.assert_allclose(back.weights, motion.weights, atol=1e-4)
    np.testing.assert_allclose(back.rotation, motion.rotation, atol=1e-4)


@pytest.mark.parametrize("where", ["/sys/out.csv", "/sys/facepersona_test/out.csv", "parent-is-a-file"])
def test_live_link_export_into_an_unwritable_folder_is_a_one_line_error(
    scene: bpy.types.Scene, tmp_path, where: str
) -> None:
    obj = rig("Persona", list(ARKIT_52))
    path = tmp_path / "take.npz"
    motion_format.save(sample_motion(), path)
    bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=obj.name)
    if where == "parent-is-a-file":
        (tmp_path / "plain").write_text("not a folder")
        where = str(tmp_path / "plain" / "out.csv")
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.facepersona.export_livelink(filepath=where, source_name=obj.name)
    message = str(raised.value)
    assert "Traceback" not in message and "cannot write" in message
    assert len(message.strip().splitlines()) == 1
