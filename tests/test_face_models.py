"""The converted ONNX face models against the original TFLite models run by LiteRT."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from video_synth import astronaut_rgb, jitter_matrix, render_frame

from ml_backend.errors import FormatError
from ml_backend.runtime.face_detector import (
    FULL_RANGE,
    SHORT_RANGE,
    FaceDetector,
    decode_detections,
    detector_input,
    ssd_anchors,
)
from ml_backend.runtime.face_mesh import (
    FaceMesh,
    decode_mesh,
    mesh_input,
    roi_from_detection,
    roi_from_landmarks,
)
from ml_backend.runtime.face_models import MODELS_DIR, OnnxModel, model_specs

litert = pytest.importorskip("ai_edge_litert.interpreter")
SOURCES = Path(__file__).parent / "data" / "face_models"
PARITY_PX = 0.5
"""Largest allowed ONNX-vs-LiteRT difference of any decoded point, in source pixels."""


def _litert(name: str):
    interpreter = litert.Interpreter(model_path=str(SOURCES / f"{name}.tflite"), num_threads=1)
    interpreter.allocate_tensors()

    def run(batch_nchw: np.ndarray) -> list[np.ndarray]:
        interpreter.set_tensor(
            interpreter.get_input_details()[0]["index"], batch_nchw.transpose(0, 2, 3, 1).copy()
        )
        interpreter.invoke()
        return [interpreter.get_tensor(d["index"]) for d in interpreter.get_output_details()]

    return run


def _test_images() -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    photo = astronaut_rgb()
    jittered = [render_frame(photo, jitter_matrix(rng, 25.0), blur_sigma=s) for s in (0.0, 0.0, 2.0)]
    return [photo, *jittered]


def test_manifest_lists_models_with_matching_hashes():
    specs = model_specs()
    assert set(specs) == {
        "face_detection_short_range",
        "face_detection_full_range",
        "face_landmark",
        "face_landmark_with_attention",
        "iris_landmark",
    }
    manifest = json.loads((MODELS_DIR / "manifest.json").read_text())
    for name, entry in manifest["models"].items():
        source = Path(__file__).parents[1] / entry["source"]["file"]
        assert source.exists(), f"{name}: parity source {source} missing"
        assert "Apache-2.0" in entry["source"]["license"]
    assert specs["face_landmark"].input_shape == (1, 3, 192, 192)
    assert specs["face_landmark"].output_shapes == ((1, 1404, 1, 1), (1, 1, 1, 1))


def test_tampered_manifest_is_rejected(tmp_path):
    for file in MODELS_DIR.iterdir():
        (tmp_path / file.name).write_bytes(file.read_bytes())
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["models"]["face_landmark"]["sha256"] = "0" * 64
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match="sha256"):
        OnnxModel("face_landmark", models_dir=tmp_path)


def test_anchor_counts_match_model_outputs():
    assert ssd_anchors(SHORT_RANGE).shape == (896, 2)
    assert ssd_anchors(FULL_RANGE).shape == (2304, 2)
    anchors = ssd_anchors(SHORT_RANGE)
    # First layer: 16 x 16 cells, 2 anchors each, centers at (x + 0.5) / 16.
    assert np.allclose(anchors[:2], [[0.5 / 16, 0.5 / 16]] * 2)
    assert np.allclose(anchors[512], [0.5 / 8, 0.5 / 8])


@pytest.mark.parametrize("options", [SHORT_RANGE, FULL_RANGE], ids=lambda o: o.model)
def test_detector_onnx_matches_litert(options):
    onnx_model = OnnxModel(options.model)
    reference = _litert(options.model)
    anchors = ssd_anchors(options)
    found = 0
    for image in _test_images():
        batch, matrix = detector_input(image, options)
        ours = decode_detections(*onnx_model.run(batch), anchors, matrix, options)
        theirs = decode_detections(*reference(batch), anchors, matrix, options)
        assert len(ours) == len(theirs)
        for a, b in zip(ours, theirs, strict=True):
            assert np.abs(a.keypoints - b.keypoints).max() < PARITY_PX
            assert np.abs(a.box - b.box).max() < PARITY_PX
            assert abs(a.score - b.score) < 1e-3
        found += len(ours)
    assert found >= 3, "the detector should find the astronaut in most test images"


def test_mesh_onnx_matches_litert_and_tracks_the_face():
    detector = FaceDetector()
    mesh = FaceMesh(model="base")
    reference = _litert("face_landmark")
    for image in _test_images():
        (detection,) = detector.detect(image)
        roi = roi_from_landmarks(mesh.run(image, roi_from_detection(detection)).landmarks)
        batch = mesh_input(image, roi)
        ours = decode_mesh(*mesh.model.run(batch), roi)
        theirs = decode_mesh(*reference(batch), roi)
        assert np.abs(ours.landmarks[:, :2] - theirs.landmarks[:, :2]).max() < PARITY_PX
        assert abs(ours.presence - theirs.presence) < 1e-3 and ours.presence > 0.9
        # The nose tip (landmark 1) lies inside the detector's box.
        x0, y0, x1, y1 = detection.box
        assert x0 < ours.landmarks[1, 0] < x1 and y0 < ours.landmarks[1, 1] < y1


def test_iris_onnx_matches_litert():
    from ml_backend.runtime.face_iris import (
        EYE_CORNERS,
        MIRRORED_EYE,
        IrisModel,
        decode_iris,
        eye_roi,
        iris_input,
    )

    detector, mesh, iris = FaceDetector(), FaceMesh(model="base"), IrisModel()
    reference = _litert("iris_landmark")
    for image in _test_images():
        (detection,) = detector.detect(image)
        roi = roi_from_landmarks(mesh.run(image, roi_from_detection(detection)).landmarks)
        points = mesh.run(image, roi).landmarks
        for corners, mirrored in zip(EYE_CORNERS, MIRRORED_EYE, strict=True):
            batch, matrix = iris_input(image, eye_roi(points, corners), mirrored)
            ours = decode_iris(iris.model.run(batch)[1], matrix)
            theirs = decode_iris(reference(batch)[1], matrix)
            assert np.abs(ours - theirs).max() < PARITY_PX


def test_detection_tiles_overlap_and_cover_the_frame():
    from ml_backend.runtime.face_detector import TILE_OVERLAP, detection_tiles

    tiles = detection_tiles(640, 480)
    assert len(tiles) == 4
    assert min(t[0] for t in tiles) == 0 and max(t[2] for t in tiles) == 640
    assert min(t[1] for t in tiles) == 0 and max(t[3] for t in tiles) == 480
    (x0, _, x1, _), (x2, _, _, _) = tiles[0], tiles[1]
    assert x1 - x2 >= TILE_OVERLAP * (x1 - x0) - 1
    assert detection_tiles(200, 150) == [], "no tiles smaller than the detector input"


def test_no_face_in_noise():
    """Noise may fool the detector (it sees MediaPipe's aliased bilinear letterbox, as MediaPipe
    does), never the front end: the mesh's face presence rejects it."""
    from ml_backend.video.tracking import FaceTracker

    for seed in range(3):
        noise = np.random.default_rng(seed).integers(0, 255, (480, 640, 3), dtype=np.uint8)
        assert all(d.score < 0.7 for d in FaceDetector().detect(noise))
        assert not FaceTracker(FaceDetector(), FaceMesh()).observe(noise).found
