"""Doubtful results are said out loud: a persona from a tiny face warns, a good one does not."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from video_synth import astronaut_rgb, render_frame

from ml_backend.personalize.feedforward import personalize
from ml_backend.video import analyze


def _photo(tmp_path, scale: float):
    photo = astronaut_rgb()
    matrix = np.array([[scale, 0, 320 - 225 * scale], [0, scale, 240 - 135 * scale]])
    path = tmp_path / f"astronaut_{scale}.png"
    cv2.imwrite(str(path), cv2.cvtColor(render_frame(photo, matrix), cv2.COLOR_RGB2BGR))
    return path


@pytest.mark.parametrize(("scale", "doubtful"), [(0.3, True), (1.6, False)])
def test_a_persona_from_a_tiny_face_warns(tmp_path, scale, doubtful):
    work = tmp_path / "work"
    analysis = analyze(_photo(tmp_path, scale), work, select=1)
    persona = personalize(work)
    warnings = persona.metadata["warnings"]
    assert any("smaller than 64 px" in w for w in warnings) == doubtful, (analysis.face_extent, warnings)
    assert any("of the skin" in w for w in warnings) == doubtful, (persona.metadata["texture"], warnings)
