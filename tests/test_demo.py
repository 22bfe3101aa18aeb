"""The demo's sample and pieces (fast), and the whole demo end to end (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from ml_backend.cli import demo, preview
from ml_backend.formats.motion import Motion
from ml_backend.template import load as load_template
from ml_backend.video import SAMPLE_VIDEO


def test_sample_video_is_small_and_scripted() -> None:
    assert SAMPLE_VIDEO.stat().st_size < 2_000_000
    capture = cv2.VideoCapture(str(SAMPLE_VIDEO))
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(24.0)
    assert (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (480, 480)
    count = 0
    while capture.read()[0]:
        count += 1
    assert 3 * 24 <= count <= 5 * 24
    truth = json.loads(SAMPLE_VIDEO.with_suffix(".json").read_text())
    names = set(load_template().names)
    assert set(truth["weights"]) <= names
    for needed in ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "browInnerUp", "mouthPucker"):
        assert max(truth["weights"][needed]) > 0.5
    assert len(truth["rotation_rad"]) == count


def test_truth_comparison_and_preview(tmp_path: Path) -> None:
    truth = json.loads(SAMPLE_VIDEO.with_suffix(".json").read_text())
    names = tuple(truth["weights"])
    weights = np.stack([truth["weights"][n] for n in names], axis=1)
    t = len(weights)
    perfect = Motion(names, weights, np.zeros((t, 3)), np.zeros((t, 3)), np.zeros((t, 27)), fps=24.0)
    assert all(v == pytest.approx(1.0) for v in demo._compare_with_truth(perfect).values())
    panel = np.full((preview.PANEL_PX, preview.PANEL_PX, 3), 128, np.uint8)
    path = preview.write_preview(tmp_path / "p.mp4", [[panel] * 4, [panel] * 4], ["a", "b"], 12.0)
    capture = cv2.VideoCapture(str(path))
    assert capture.get(cv2.CAP_PROP_FRAME_WIDTH) == 2 * preview.PANEL_PX
    assert not list(tmp_path.glob("*.tmp.mp4"))


@pytest.mark.slow
def test_demo_end_to_end(tmp_path: Path) -> None:
    report = demo.run_demo(tmp_path / "demo", finetune_seconds=40, preview_step=8)
    for key in (
        "persona",
        "motion",
        "livelink_csv",
        "persona_blend",
        "retargeted_rig",
        "preview",
        "astronaut_blend",
    ):
        assert Path(report["files"][key]).is_file(), key
    assert report["nme"] < 0.1
    assert report["times"]["total_s"] < 600
    assert any(line.startswith("nets:") for line in report["said"])
