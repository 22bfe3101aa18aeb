"""Capture operators on the installed extension: Analyze runs the real front end, errors are reported."""

from __future__ import annotations

import bpy
import cv2
import numpy as np
import pytest
from skimage import data

from ml_backend import video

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
