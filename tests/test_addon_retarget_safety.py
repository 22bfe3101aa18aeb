"""Retarget adds, never replaces: the artist's animation keeps playing and rotation modes are kept."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from mathutils import Euler, Matrix

from facepersona_addon.blender_io import mesh, shape_keys
from ml_backend.cli.blender_bridge import run_in_blender
from ml_backend.formats import livelink
from ml_backend.formats import motion as motion_format
from ml_backend.model.arkit import ARKIT_52

pytestmark = pytest.mark.blender

FPS = 30.0
FRAMES = 40
CHECK_FRAMES = (1, 4, 9, 17, 26, 40)
"""Scene frames at which the artist's channels are compared before and after."""
ARTIST_KEYS = ["jawOpen", "eyeBlinkLeft", "Wiggle_Ears"]
"""Shape keys of the rig: two the motion drives, one only the artist animates."""
PROP = "swing"
ATOL = 1e-5


def take(rotation: np.ndarray | None = None, frames: int = FRAMES) -> motion_format.Motion:
    rng = np.random.default_rng(11)
    if rotation is None:
        rotation = rng.normal(0, 0.3, (frames, 3))
    zeros = np.zeros((frames, 3), np.float32)
    weights = rng.random((frames, len(ARKIT_52))).astype(np.float32)
    return motion_format.Motion(
        ARKIT_52, weights, rotation.astype(np.float32), zeros, np.zeros((frames, 27), np.float32), FPS
    )


@pytest.fixture
def scene(empty_scene: bpy.types.Scene, installed_extension: str) -> bpy.types.Scene:
    empty_scene.render.fps, empty_scene.render.fps_base = int(FPS), 1.0
    empty_scene.frame_start, empty_scene.frame_end = 1, FRAMES
    return empty_scene


def rig(name: str = "Rig", key_names: list[str] = ARTIST_KEYS) -> bpy.types.Object:
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    obj = bpy.data.objects.new(
        name, mesh.create_mesh(name, verts, np.array([[0, 1, 2], [1, 3, 2]]), verts[:, :2])
    )
    bpy.context.collection.objects.link(obj)
    offsets = np.linspace(0.01, 0.5, len(key_names), dtype=np.float32)[:, None, None]
    shape_keys.add_shape_keys(obj, key_names, verts[None] + offsets)
    return obj


def animate_artist(obj: bpy.types.Object) -> None:
    """Location, quaternion rotation, a custom property and two shape keys keyed by hand (Bezier)."""
    obj.rotation_mode = "QUATERNION"
    obj[PROP] = 0.0
    key = obj.data.shape_keys
    for frame, value in ((1, 0.0), (12, 1.0), (25, -0.5), (40, 2.0)):
        obj.location = (value, 2 * value, -value)
        obj.rotation_quaternion = Euler((value, 0.0, 0.5 * value)).to_quaternion()
        obj[PROP] = 3.0 * value
        key.key_blocks["Wiggle_Ears"].value = abs(value) / 2
        key.key_blocks["jawOpen"].value = 0.25
        for path in ("location", "rotation_quaternion", f'["{PROP}"]'):
            obj.keyframe_insert(path, frame=frame)
        key.key_blocks["Wiggle_Ears"].keyframe_insert("value", frame=frame)
        key.key_blocks["jawOpen"].keyframe_insert("value", frame=frame)


def artist_channels(scene: bpy.types.Scene, obj: bpy.types.Object) -> np.ndarray:
    """(frames, 5) location, custom property and the artist-only shape key, evaluated."""
    rows = []
    for frame in CHECK_FRAMES:
        scene.frame_set(frame)
        rows.append([*obj.location, obj[PROP], obj.data.shape_keys.key_blocks["Wiggle_Ears"].value])
    return np.array(rows)


def expected_matrix(euler: np.ndarray) -> Matrix:
    return Euler(tuple(float(v) for v in euler), "XYZ").to_matrix()


def assert_rotation(actual: Matrix, euler: np.ndarray) -> None:
    np.testing.assert_allclose(np.array(actual), np.array(expected_matrix(euler)), atol=ATOL)


def save(motion: motion_format.Motion, tmp_path) -> str:
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    return str(path)


@pytest.mark.parametrize("operator", ["apply_motion", "retarget"])
def test_head_rotation_joins_the_artists_animation(scene, tmp_path, operator: str) -> None:
    target = rig()
    animate_artist(target)
    artist_action = target.animation_data.action
    artist_key_action = target.data.shape_keys.animation_data.action
    before = artist_channels(scene, target)
    motion = take()
    if operator == "apply_motion":
        assert bpy.ops.facepersona.apply_motion(filepath=save(motion, tmp_path), target_name=target.name) == {
            "FINISHED"
        }
    else:
        source = rig("Persona", list(ARKIT_52))
        bpy.ops.facepersona.apply_motion(filepath=save(motion, tmp_path), target_name=source.name)
        assert bpy.ops.facepersona.retarget(source_name=source.name, target_name=target.name) == {"FINISHED"}
    np.testing.assert_allclose(artist_channels(scene, target), before, atol=ATOL)
    assert target.rotation_mode == "QUATERNION"
    assert target.animation_data.action != artist_action and artist_action.use_fake_user
    assert (
        target.data.shape_keys.animation_data.action != artist_key_action and artist_key_action.use_fake_user
    )
    jaw = ARKIT_52.index("jawOpen")
    for frame in CHECK_FRAMES:
        scene.frame_set(frame)
        assert_rotation(target.matrix_world.to_3x3(), motion.rotation[frame - 1])
        value = target.data.shape_keys.key_blocks["jawOpen"].value
        assert value == pytest.approx(float(motion.weights[frame - 1, jaw]), abs=ATOL)
    target.animation_data.action = artist_action  # the artist's take is still whole
    target.data.shape_keys.animation_data.action = artist_key_action
    np.testing.assert_allclose(artist_channels(scene, target), before, atol=ATOL)


def armature_rig() -> tuple[bpy.types.Object, bpy.types.Object]:
    """An armature with a Head and a Jaw bone (both quaternion) and a rig mesh parented to it."""
    arm = bpy.data.objects.new("Armature", bpy.data.armatures.new("Armature"))
    bpy.context.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for name, head, tail in (("Head", (0, 0, 0), (0, 0, 1)), ("Jaw", (0, 0, 1), (0, 0.5, 1))):
        bone = arm.data.edit_bones.new(name)
        bone.head, bone.tail = head, tail
    bpy.ops.object.mode_set(mode="OBJECT")
    face = rig()
    face.parent = arm
    return arm, face


def test_head_bone_keeps_its_mode_and_the_other_bones_animation(scene, tmp_path) -> None:
    arm, face = armature_rig()
    head, jaw = arm.pose.bones["Head"], arm.pose.bones["Jaw"]
    assert head.rotation_mode == jaw.rotation_mode == "QUATERNION"
    for frame, value in ((1, 0.0), (20, 0.4), (40, -0.3)):
        head.location = (0.0, value, 0.0)
        jaw.rotation_quaternion = Euler((value, 0.0, 0.0)).to_quaternion()
        head.keyframe_insert("location", frame=frame)
        jaw.keyframe_insert("rotation_quaternion", frame=frame)

    def bones() -> np.ndarray:
        rows = []
        for frame in CHECK_FRAMES:
            scene.frame_set(frame)
            rows.append([*head.location, *jaw.rotation_quaternion])
        return np.array(rows)

    before = bones()
    motion = take()
    result = bpy.ops.facepersona.apply_motion(
        filepath=save(motion, tmp_path), target_name=face.name, head_bone="Head"
    )
    assert result == {"FINISHED"}
    np.testing.assert_allclose(bones(), before, atol=ATOL)
    assert head.rotation_mode == "QUATERNION"
    for frame in CHECK_FRAMES:
        scene.frame_set(frame)
        assert_rotation(head.matrix_basis.to_3x3(), motion.rotation[frame - 1])


def spin(frames: int = FRAMES) -> np.ndarray:
    """Head rotation that turns 1.5 times about Z while nodding: quaternion signs must not flip."""
    t = np.linspace(0.0, 1.0, frames)
    return np.stack([0.3 * np.sin(6 * t), 0.1 * t, 3 * np.pi * t], axis=1)


@pytest.mark.parametrize("mode", ["QUATERNION", "AXIS_ANGLE", "ZXY", "YZX", "XYZ"])
def test_every_rotation_mode_is_kept_and_plays_the_head_rotation(scene, tmp_path, mode: str) -> None:
    target = rig()
    target.rotation_mode = mode
    motion = take(spin())
    assert bpy.ops.facepersona.apply_motion(filepath=save(motion, tmp_path), target_name=target.name) == {
        "FINISHED"
    }
    assert target.rotation_mode == mode
    for frame in range(1, FRAMES + 1):
        scene.frame_set(frame)
        assert_rotation(target.matrix_world.to_3x3(), motion.rotation[frame - 1])
    if mode == "QUATERNION":
        anim = target.animation_data
        channelbag = anim.action.layers[0].strips[0].channelbag(anim.action_slot)
        keys = np.array(
            [
                [k.co[1] for k in channelbag.fcurves.find("rotation_quaternion", index=i).keyframe_points]
                for i in range(4)
            ]
        ).T
        assert (np.sum(keys[1:] * keys[:-1], axis=1) > 0).all()  # sign-continuous: no long way round


def test_live_link_export_reads_a_quaternion_head(scene, tmp_path) -> None:
    obj = rig("Persona", list(ARKIT_52))
    obj.rotation_mode = "QUATERNION"
    motion = take()
    bpy.ops.facepersona.apply_motion(filepath=save(motion, tmp_path), target_name=obj.name)
    csv = tmp_path / "take.csv"
    assert bpy.ops.facepersona.export_livelink(filepath=str(csv), source_name=obj.name) == {"FINISHED"}
    back = livelink.read_csv(csv, fps=FPS)
    for frame in range(FRAMES):
        assert_rotation(expected_matrix(back.rotation[frame]), motion.rotation[frame])


def test_batch_retarget_keeps_the_rigs_animation(scene, tmp_path) -> None:
    target = rig()
    animate_artist(target)
    before = artist_channels(scene, target)
    rig_file, out = tmp_path / "rig.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(rig_file))
    motion = take()
    assert (
        run_in_blender(
            "retarget", ["--motion", save(motion, tmp_path), "--rig", str(rig_file), "--out", str(out)]
        )
        == 0
    )
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene, target = bpy.context.scene, bpy.data.objects["Rig"]
    np.testing.assert_allclose(artist_channels(scene, target), before, atol=ATOL)
    assert target.rotation_mode == "QUATERNION"
    for frame in CHECK_FRAMES:
        scene.frame_set(frame)
        assert_rotation(target.matrix_world.to_3x3(), motion.rotation[frame - 1])
