"""The take fits the timeline: a 25 fps take in a 24 fps scene keys whole frames and fills the range."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from mathutils import Euler

from facepersona_addon.animation import motion_io
from facepersona_addon.blender_io import drivers, mesh, shape_keys
from ml_backend.formats import motion as motion_format
from ml_backend.model.arkit import ARKIT_52

pytestmark = pytest.mark.blender

CLIP_FPS = 25.0
SCENE_FPS = 24
FRAMES = 60
DEFAULT_END = 250
"""A fresh scene's frame_end."""
JAW = ARKIT_52.index("jawOpen")
TURN_RATE = 0.5
"""Head yaw of the test take, radians per second."""


def take(fps: float = CLIP_FPS, frames: int = FRAMES) -> motion_format.Motion:
    seconds = np.arange(frames) / fps
    weights = np.zeros((frames, len(ARKIT_52)), np.float32)
    weights[:, JAW] = seconds / seconds[-1]  # a ramp: linear in time
    rotation = np.stack([np.zeros(frames), np.zeros(frames), TURN_RATE * seconds], axis=1)
    zeros = np.zeros((frames, 3), np.float32)
    return motion_format.Motion(
        ARKIT_52, weights, rotation.astype(np.float32), zeros, np.zeros((frames, 27), np.float32), fps
    )


@pytest.fixture
def scene(empty_scene: bpy.types.Scene, installed_extension: str) -> bpy.types.Scene:
    empty_scene.render.fps, empty_scene.render.fps_base = SCENE_FPS, 1.0
    empty_scene.frame_start, empty_scene.frame_end = 1, DEFAULT_END
    return empty_scene


def face() -> bpy.types.Object:
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    obj = bpy.data.objects.new(
        "Face", mesh.create_mesh("Face", verts, np.array([[0, 1, 2], [1, 3, 2]]), verts[:, :2])
    )
    bpy.context.collection.objects.link(obj)
    shape_keys.add_shape_keys(obj, ["jawOpen"], verts[None] + 0.1)
    return obj


def key_frames(obj: bpy.types.Object) -> np.ndarray:
    anim = obj.data.shape_keys.animation_data
    channelbag = anim.action.layers[0].strips[0].channelbag(anim.action_slot)
    fcurve = channelbag.fcurves.find(drivers.shape_key_path("jawOpen"))
    return np.array([k.co[0] for k in fcurve.keyframe_points])


def apply(obj: bpy.types.Object, motion: motion_format.Motion, tmp_path, **options: str) -> None:
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    assert bpy.ops.facepersona.apply_motion(filepath=str(path), target_name=obj.name, **options) == {
        "FINISHED"
    }


def test_match_scene_to_clip_sets_rate_and_range(scene: bpy.types.Scene, tmp_path) -> None:
    obj = face()
    apply(obj, take(), tmp_path)
    assert (scene.render.fps, scene.render.fps_base) == (25, 1.0)
    assert (scene.frame_start, scene.frame_end) == (1, FRAMES)
    frames = key_frames(obj)
    np.testing.assert_array_equal(frames, np.arange(1, FRAMES + 1))
    scene.frame_set(FRAMES)
    assert obj.data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(1.0, abs=1e-6)
    assert scene.facepersona.timeline_fit == "MATCH_SCENE"


def test_keep_scene_rate_resamples_onto_whole_frames_and_is_remembered(
    scene: bpy.types.Scene, tmp_path
) -> None:
    obj = face()
    scene.frame_end = 20
    apply(obj, take(), tmp_path, timeline_fit="RESAMPLE")
    assert scene.facepersona.timeline_fit == "RESAMPLE"
    assert (scene.render.fps, scene.render.fps_base) == (SCENE_FPS, 1.0)
    last = 1 + round((FRAMES - 1) / CLIP_FPS * SCENE_FPS)  # the last source frame's nearest scene frame
    frames = key_frames(obj)
    np.testing.assert_array_equal(frames, np.arange(1, last + 1))
    assert (scene.frame_start, scene.frame_end) == (1, last)
    duration = (FRAMES - 1) / CLIP_FPS
    for frame in (1, 13, 30, last - 1):
        scene.frame_set(frame)
        seconds = (frame - 1) / SCENE_FPS
        value = obj.data.shape_keys.key_blocks["jawOpen"].value
        assert value == pytest.approx(min(seconds / duration, 1.0), abs=1e-5)
        turned = Euler((0.0, 0.0, TURN_RATE * min(seconds, duration))).to_matrix()
        np.testing.assert_allclose(np.array(obj.matrix_world.to_3x3()), np.array(turned), atol=1e-5)
    apply(obj, take(), tmp_path)  # no option given: the remembered choice holds
    assert (scene.render.fps, scene.render.fps_base) == (SCENE_FPS, 1.0)
    np.testing.assert_array_equal(key_frames(obj), np.arange(1, last + 1))


def test_keep_scene_rate_never_shortens_the_range(scene: bpy.types.Scene, tmp_path) -> None:
    obj = face()
    apply(obj, take(), tmp_path, timeline_fit="RESAMPLE")
    assert (scene.frame_start, scene.frame_end) == (1, DEFAULT_END)


def test_fractional_clip_rate_uses_fps_base(scene: bpy.types.Scene, tmp_path) -> None:
    obj = face()
    apply(obj, take(fps=29.97), tmp_path, timeline_fit="MATCH_SCENE")
    assert scene.render.fps == 30
    assert scene.render.fps / scene.render.fps_base == pytest.approx(29.97, abs=1e-4)
    np.testing.assert_array_equal(key_frames(obj), np.arange(1, FRAMES + 1))


def test_the_report_says_what_changed(scene: bpy.types.Scene) -> None:
    obj = face()
    applied = motion_io.apply_motion(bpy.context, obj, take(frames=352), "Take", timeline_fit="MATCH_SCENE")
    assert applied.timeline == "scene set to 25 fps, frames 1-352"
    scene.render.fps = SCENE_FPS
    applied = motion_io.apply_motion(bpy.context, obj, take(frames=352), "Take", timeline_fit="RESAMPLE")
    assert applied.timeline == "scene kept at 24 fps, motion resampled from 25 fps (352 frames) to 338 frames"
