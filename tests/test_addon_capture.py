"""Capture operators on the installed extension: Analyze runs the real front end, errors are reported."""

from __future__ import annotations

import sys
from pathlib import Path

import bpy
import cv2
import numpy as np
import pytest
from skimage import data

from facepersona_addon.blender_io import actions, drivers
from ml_backend import video
from ml_backend.formats import motion as motion_format

pytestmark = pytest.mark.blender


@pytest.fixture
def scene(empty_scene: bpy.types.Scene, installed_extension: str) -> bpy.types.Scene:
    return empty_scene


def test_analyze_finds_the_astronaut(scene: bpy.types.Scene, tmp_path) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    props = scene.facepersona
    props.source_kind = "FILE"
    props.source_path = str(image)
    props.workdir = str(tmp_path / "work")
    assert bpy.ops.facepersona.analyze() == {"FINISHED"}
    analysis = video.load_analysis(tmp_path / "work")
    assert analysis.found.tolist() == [True]
    assert np.isfinite(analysis.landmarks).all() and analysis.landmarks.shape == (1, 468, 2)
    # One photo shows one view: the panel says so and what to do.
    assert props.analysis_summary.startswith("1/1 frames with a face; views: yaw ")
    assert props.analysis_views_narrow


def test_analyze_without_a_source_says_what_to_do(scene: bpy.types.Scene) -> None:
    with pytest.raises(RuntimeError, match="no source"):
        bpy.ops.facepersona.analyze()


def test_analyze_markers_without_markers_is_an_error(scene: bpy.types.Scene, tmp_path) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    scene.facepersona.source_path = str(image)
    scene.facepersona.frame_mode = "MARKERS"
    with pytest.raises(RuntimeError, match="no timeline markers"):
        bpy.ops.facepersona.analyze()


def test_personalize_before_analyze_is_an_error(scene: bpy.types.Scene, tmp_path) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    scene.facepersona.source_path = str(image)
    scene.facepersona.workdir = str(tmp_path / "never")
    with pytest.raises(RuntimeError, match="run Analyze first"):
        bpy.ops.facepersona.personalize()
    assert not bpy.data.objects


def test_a_changed_source_needs_a_new_analysis(scene: bpy.types.Scene, tmp_path) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    scene.facepersona.source_path = str(image)
    scene.facepersona.workdir = str(tmp_path / "work")
    assert bpy.ops.facepersona.analyze() == {"FINISHED"}
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut()[::-1].copy(), cv2.COLOR_RGB2BGR))
    with pytest.raises(RuntimeError, match="run Analyze again"):
        bpy.ops.facepersona.personalize()
    assert not bpy.data.objects


def test_training_with_a_backend_without_torch_says_how_to_set_it_up(scene, tmp_path, monkeypatch) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    scene.facepersona.source_path = str(image)
    scene.facepersona.workdir = str(tmp_path / "work")
    assert bpy.ops.facepersona.analyze() == {"FINISHED"}
    monkeypatch.setenv("FACEPERSONA_BACKEND_PYTHON", "/usr/bin/python3")
    with pytest.raises(RuntimeError, match=r"cannot train.*make setup"):
        bpy.ops.facepersona.train_personalization()
    assert not bpy.data.objects


SAMPLE = Path(__file__).resolve().parents[1] / "ml_backend" / "assets" / "sample" / "sample_expressions.mp4"


def analyze_sample(scene: bpy.types.Scene, tmp_path, end: int = 24) -> None:
    props = scene.facepersona
    props.source_path = str(SAMPLE)
    props.workdir = str(tmp_path / "work")
    props.frame_mode = "RANGE"
    props.frame_start, props.frame_end, props.frame_step = 0, end, 1
    props.frame_count = 6
    assert bpy.ops.facepersona.analyze() == {"FINISHED"}


def test_sample_video_to_an_animated_persona(scene: bpy.types.Scene, tmp_path) -> None:
    """Analyze -> Personalize -> Track from the UI operators, on the embedded sample video."""
    analyze_sample(scene, tmp_path)
    assert bpy.ops.facepersona.personalize() == {"FINISHED"}
    persona_obj = bpy.context.active_object
    assert len(persona_obj.data.shape_keys.key_blocks) == 57
    assert persona_obj.data.materials[0].node_tree.nodes.get("fp_albedo_static") is not None
    assert bpy.ops.facepersona.track() == {"FINISHED"}
    anim = persona_obj.data.shape_keys.animation_data
    assert anim is not None and anim.action is not None
    motion = motion_format.load(tmp_path / "work" / "motion.npz")
    assert motion.num_frames == 24
    frames = np.arange(1, 25, 5, dtype=np.float32)
    paths = [drivers.shape_key_path(n) for n in motion.names]
    keyed = actions.sample_fcurves(anim.action, anim.action_slot, paths, frames)
    np.testing.assert_allclose(keyed, motion.weights[::5], atol=1e-5)
    assert bpy.ops.facepersona.track(video_neutral=False, action_name="KeepPersonaNeutral") == {"FINISHED"}
    kept = motion_format.load(tmp_path / "work" / "motion.npz")
    assert anim.action.name == "KeepPersonaNeutral"
    assert not np.allclose(kept.weights, motion.weights, atol=1e-3)  # the persona's own neutral


@pytest.mark.slow
def test_train_personalization_runs_in_the_backend_python(
    scene: bpy.types.Scene, tmp_path, monkeypatch
) -> None:
    """The torch fine-tuning runs as a subprocess of the project's .venv and its persona is built."""
    analyze_sample(scene, tmp_path)
    monkeypatch.setenv("FACEPERSONA_BACKEND_PYTHON", sys.executable)
    assert bpy.ops.facepersona.train_personalization(max_seconds=20) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj["facepersona_models_dir"].endswith("models")
    assert (tmp_path / "work" / "finetune").is_dir()


def test_doubtful_frames_become_timeline_markers_that_analyze_ignores(
    scene: bpy.types.Scene, tmp_path
) -> None:
    from facepersona_addon.animation import markers

    scene.frame_start = 1
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.timeline_markers.new("artist", frame=40)
    flags = {3: ("dark",), 4: ("dark",), 5: ("no face",), 9: ("turned",), 10: ("dark", "turned")}
    assert markers.mark_doubtful_frames(scene, flags, first_frame=0, fps=24.0) == 4
    assert markers.mark_doubtful_frames(scene, flags, first_frame=0, fps=24.0) == 4  # replaced, not doubled
    placed = {m.name: m.frame for m in scene.timeline_markers}
    assert placed == {
        "artist": 40,
        "FP doubtful: dark": 4,
        "FP doubtful: no face": 6,
        "FP doubtful: turned": 10,
        "FP doubtful: dark, turned": 11,
    }
    from facepersona_addon.capture import sources

    scene.facepersona.frame_mode = "MARKERS"
    assert sources.frame_selection(bpy.context) == [39]  # only the artist's marker chooses frames
    assert markers.mark_doubtful_frames(scene, {}, first_frame=0, fps=24.0) == 0
    assert [m.name for m in scene.timeline_markers] == ["artist"]


@pytest.mark.parametrize("workdir", ["/sys/facepersona_test/work", "/sys"])
def test_analyze_into_an_unwritable_folder_is_a_one_line_error(
    scene: bpy.types.Scene, tmp_path, workdir: str
) -> None:
    image = tmp_path / "astronaut.png"
    cv2.imwrite(str(image), cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    scene.facepersona.source_path = str(image)
    scene.facepersona.workdir = workdir
    with pytest.raises(RuntimeError) as raised:
        bpy.ops.facepersona.analyze()
    message = str(raised.value)
    assert "Traceback" not in message and "cannot" in message and "/sys" in message
    assert len(message.strip().splitlines()) == 1
