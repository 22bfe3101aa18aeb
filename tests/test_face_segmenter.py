"""The face-crop segmenter (``ml_backend/runtime/face_segmenter.py``) on a real photo.

Default suite: the astronaut photo (a real person), analyzed with the project's own crop, gets
hair over the top of her head and ``PERSON`` on both cheeks, background in the crop's top
corners (each region placed from the crop's landmarks), at a bounded cost per crop; the
segmenters' manifest covers both ONNX files with their sources and sha256s.

Outside it (``FACEPERSONA_PARITY=1``; needs ``.venv-mediapipe`` from
``tools/setup_mediapipe_reference.sh`` and the sources that ``tools/convert_segmentation_models.py``
leaves in ``build/segmentation_models/``): the ONNX models against MediaPipe 0.10.21 running the
original .tflite files with its own custom-operator kernels, and the converter reproducing the
committed files byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from video_synth import astronaut_rgb, jitter_matrix, render_frame

from ml_backend.errors import FormatError, InputError
from ml_backend.runtime.face_models import MODELS_DIR, SEGMENTATION_MANIFEST_NAME, OnnxModel, model_specs
from ml_backend.runtime.face_segmenter import (
    BACKGROUND,
    HAIR,
    HAIR_MODEL,
    PERSON,
    PERSON_MODEL,
    FaceSegmenter,
    hair_input,
    hair_probability,
    person_input,
)

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "build" / "segmentation_models"
REFERENCE_PYTHON = ROOT / ".venv-mediapipe" / "bin" / "python"
PATCH_RADIUS = 6
"""Half side (px) of the square patches the region checks read."""
MAX_MS_PER_CROP = 400.0
"""Bound on one crop's segmentation on one thread (about 30 ms measured on a 2-core CPU; room for a busy one)."""


@pytest.fixture(scope="module")
def astronaut(tmp_path_factory):
    """The astronaut analyzed as a single image: ``(crop (224, 224, 3) uint8, landmarks (468, 2) crop px)``."""
    import cv2

    from ml_backend.video import analyze, load_analysis

    folder = tmp_path_factory.mktemp("astronaut")
    cv2.imwrite(str(folder / "astronaut.png"), astronaut_rgb()[:, :, ::-1])
    analyze(folder / "astronaut.png", folder / "work")
    analysis = load_analysis(folder / "work")
    return np.asarray(analysis.crops[0]), np.asarray(analysis.crop_landmarks[0], np.float64)


@pytest.fixture(scope="module")
def segmenter():
    return FaceSegmenter(threads=1)


def _patch_fraction(labels: np.ndarray, point: np.ndarray, cls: int) -> float:
    x, y = (int(np.rint(v)) for v in point)
    r = PATCH_RADIUS
    patch = labels[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
    assert patch.size, f"patch at {point} is outside the crop"
    return float(np.mean(patch == cls))


def test_astronaut_hair_over_the_head_and_skin_on_the_cheeks(astronaut, segmenter):
    crop, landmarks = astronaut
    labels, probabilities = segmenter.segment_with_probabilities(crop[None])
    assert labels.shape == (1, 224, 224) and labels.dtype == np.uint8
    assert probabilities.shape == (1, 224, 224, 3) and probabilities.dtype == np.float32
    np.testing.assert_allclose(probabilities.sum(-1), 1.0, atol=1e-5)
    labels = labels[0]
    top, chin = landmarks[10], landmarks[152]  # forehead top of the face oval, chin
    up = (top - chin) / np.linalg.norm(top - chin)
    head_top = top + 0.15 * np.linalg.norm(top - chin) * up  # above the oval: the top of the head
    brows = landmarks[[105, 334]].mean(0)
    assert head_top[1] < brows[1] - 20, "the head-top point lies above the brows"
    assert _patch_fraction(labels, head_top, HAIR) >= 0.9
    for cheek in (50, 280):  # subject's right and left cheek
        assert _patch_fraction(labels, landmarks[cheek], PERSON) >= 0.95, f"cheek {cheek}"
    for corner in ((6.0, 6.0), (217.0, 6.0)):  # the wall behind her
        assert _patch_fraction(labels, np.array(corner), BACKGROUND) >= 0.9
    counts = np.bincount(labels.ravel(), minlength=3) / labels.size
    assert counts.min() > 0.1, f"each class covers part of the crop: {counts}"


def test_segmentation_speed_per_crop(astronaut, segmenter):
    crop = astronaut[0][None]
    segmenter.segment(crop)  # warm-up
    times = []
    for _ in range(3):
        start = time.perf_counter()
        segmenter.segment(crop)
        times.append(time.perf_counter() - start)
    ms = 1000.0 * float(np.median(times))
    print(f"face segmenter: {ms:.1f} ms per 224 x 224 crop, one thread")
    assert ms < MAX_MS_PER_CROP


def test_batches_empty_and_bad_input(segmenter):
    rng = np.random.default_rng(3)
    crops = rng.integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)
    labels = segmenter.segment(crops)
    assert labels.shape == (2, 224, 224) and labels.max() <= PERSON
    assert np.array_equal(segmenter.segment(crops[1:]), labels[1:])
    assert segmenter.segment(np.zeros((0, 224, 224, 3), np.uint8)).shape == (0, 224, 224)
    with pytest.raises(InputError, match="uint8"):
        segmenter.segment(crops.astype(np.float32) / 255.0)
    with pytest.raises(InputError, match="uint8"):
        segmenter.segment(crops[0])


def test_manifest_covers_the_segmenters(tmp_path):
    specs = model_specs(MODELS_DIR, SEGMENTATION_MANIFEST_NAME)
    assert set(specs) == {HAIR_MODEL, PERSON_MODEL}
    assert specs[HAIR_MODEL].input_shape == (1, 4, 512, 512)
    assert specs[HAIR_MODEL].output_shapes == ((1, 512, 512, 2),)
    assert specs[PERSON_MODEL].input_shape == (1, 3, 256, 256)
    assert specs[PERSON_MODEL].output_shapes == ((1, 256, 256, 1),)
    manifest = json.loads((MODELS_DIR / SEGMENTATION_MANIFEST_NAME).read_text())
    for name, entry in manifest["models"].items():
        assert hashlib.sha256((MODELS_DIR / entry["file"]).read_bytes()).hexdigest() == entry["sha256"]
        assert "Apache-2.0" in entry["source"]["license"], name
        assert len(entry["source"]["sha256"]) == 64, name
    hair_source = manifest["models"][HAIR_MODEL]["source"]
    assert hair_source["repository"].endswith("google-ai-edge/mediapipe") and len(hair_source["commit"]) == 40
    for file in MODELS_DIR.iterdir():
        if file.name == SEGMENTATION_MANIFEST_NAME or file.stem in (HAIR_MODEL, PERSON_MODEL):
            (tmp_path / file.name).write_bytes(file.read_bytes())
    manifest["models"][HAIR_MODEL]["sha256"] = "0" * 64
    (tmp_path / SEGMENTATION_MANIFEST_NAME).write_text(json.dumps(manifest))
    with pytest.raises(FormatError, match=r"sha256.*convert_segmentation_models"):
        OnnxModel(HAIR_MODEL, models_dir=tmp_path, manifest_name=SEGMENTATION_MANIFEST_NAME)


# -- parity with MediaPipe (outside the default suite) ---------------------------------------

parity = pytest.mark.skipif(
    os.environ.get("FACEPERSONA_PARITY") != "1"
    or not REFERENCE_PYTHON.exists()
    or not (SOURCES / f"{HAIR_MODEL}.tflite").exists(),
    reason="FACEPERSONA_PARITY=1, .venv-mediapipe (tools/setup_mediapipe_reference.sh) and "
    "build/segmentation_models/ (tools/convert_segmentation_models.py) are needed",
)


def _parity_crops(astronaut) -> np.ndarray:
    """The astronaut's crop and three re-framed, one blurred, copies of the photo at crop size."""
    import cv2

    rng = np.random.default_rng(11)
    photo = astronaut_rgb()
    frames = [render_frame(photo, jitter_matrix(rng, 20.0), blur_sigma=s) for s in (0.0, 0.0, 1.5)]
    return np.stack(
        [astronaut[0], *(cv2.resize(f, (224, 224), interpolation=cv2.INTER_AREA) for f in frames)]
    )


def _mediapipe(name: str, images_u8: np.ndarray, tmp_path: Path) -> np.ndarray:
    source, target = tmp_path / f"{name}_in.npy", tmp_path / f"{name}_out.npy"
    np.save(source, images_u8)
    command = [
        str(REFERENCE_PYTHON),
        str(ROOT / "tools" / "mediapipe_segmentation_reference.py"),
        str(SOURCES / f"{name}.tflite"),
        str(source),
        str(target),
    ]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    return np.load(target)


def _to_u8(batch_nchw: np.ndarray) -> np.ndarray:
    return np.round(batch_nchw[0].transpose(1, 2, 0) * 255.0).astype(np.uint8)


@parity
def test_onnx_matches_mediapipe(astronaut, tmp_path):
    crops = _parity_crops(astronaut)
    person_model = OnnxModel(PERSON_MODEL, manifest_name=SEGMENTATION_MANIFEST_NAME)
    hair_model = OnnxModel(HAIR_MODEL, manifest_name=SEGMENTATION_MANIFEST_NAME)
    person_in = np.stack([_to_u8(person_input(c)) for c in crops])
    hair_in = np.stack([_to_u8(hair_input(c)) for c in crops])  # 4th channel zero
    theirs = _mediapipe(PERSON_MODEL, person_in, tmp_path)
    ours = np.concatenate(
        [
            person_model.run(person_in[i : i + 1].transpose(0, 3, 1, 2) / np.float32(255))[0]
            for i in range(len(crops))
        ]
    )
    assert np.abs(ours - theirs).max() < 1e-3
    theirs = hair_probability(_mediapipe(HAIR_MODEL, hair_in, tmp_path))
    ours = hair_probability(
        np.concatenate(
            [
                hair_model.run(hair_in[i : i + 1].transpose(0, 3, 1, 2) / np.float32(255))[0]
                for i in range(len(crops))
            ]
        )
    )
    difference = np.abs(ours - theirs)
    # Near-ties of MaxPoolingWithArgmax2D can flip with float rounding: a few pixels differ.
    assert np.percentile(difference, 99.9) < 1e-3 and difference.max() < 0.05
    assert np.mean((ours > 0.5) != (theirs > 0.5)) < 1e-4


@parity
def test_converter_reproduces_the_committed_models(tmp_path):
    import onnx

    sys.path.insert(0, str(ROOT / "tools"))
    try:
        from mediapipe_segmentation_ops import SegmentationConverter
    finally:
        sys.path.remove(str(ROOT / "tools"))
    manifest = json.loads((MODELS_DIR / SEGMENTATION_MANIFEST_NAME).read_text())
    for name, entry in manifest["models"].items():
        data = (SOURCES / f"{name}.tflite").read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["source"]["sha256"]
        model = SegmentationConverter(data).convert("input")
        model.doc_string = (
            f"{name}: converted from {entry['source']['origin']} by tools/convert_segmentation_models.py"
        )
        onnx.save(model, str(tmp_path / f"{name}.onnx"))
        assert hashlib.sha256((tmp_path / f"{name}.onnx").read_bytes()).hexdigest() == entry["sha256"], name
