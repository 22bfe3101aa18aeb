"""Convert MediaPipe's hair and selfie segmenters from TFLite to ONNX (build time only).

Sources (both Apache-2.0, Google MediaPipe; sha256-checked before conversion):

* ``hair_segmentation.tflite`` (780,588 bytes): committed in the public repository
  ``google-ai-edge/mediapipe`` (formerly ``google/mediapipe``, Apache-2.0) at
  ``mediapipe/models/hair_segmentation.tflite`` from commit d68f5e41 (2019-06-16) to
  63e679d9 (2022-06-29, the last commit holding it; Google moved the models to its own
  storage in 4dc4b19d).  Real-time hair segmentation (Tkachenka et al., "Real-time Hair
  segmentation and recoloring on Mobile GPUs", arXiv:1907.06740): input ``(1, 512, 512, 4)``
  = RGB in [0, 1] plus the previous frame's hair mask as a 4th channel; output ``(1, 512,
  512, 2)`` logits (background, hair).  MediaPipe's own custom operators
  ``MaxPoolingWithArgmax2D``, ``MaxUnpooling2D`` and ``Convolution2DTransposeBias``.
* ``selfie_segmentation.tflite`` (general, 256 x 256) from the ``mediapipe`` 0.10.21 wheel on
  PyPI (``mediapipe/modules/selfie_segmentation/``; the file is extracted, mediapipe is never
  installed or imported): person vs background, input ``(1, 256, 256, 3)`` RGB in [0, 1],
  output ``(1, 256, 256, 1)`` person probability (sigmoid inside the graph).  float16 weights,
  ``Convolution2DTransposeBias``.

Both are converted by ``tools/mediapipe_tflite.py`` with the operators of
``tools/mediapipe_segmentation_ops.py`` and written as ``ml_backend/models/<name>.onnx`` with
their entries in ``ml_backend/models/segmentation_manifest.json`` (the format of the face
models' ``manifest.json``; ``ml_backend.runtime.face_models`` checks each file's sha256 before
a session starts; a manifest of its own keeps the analysis cache key unchanged).  The sources are copied to ``build/segmentation_models/`` for the parity test
(``FACEPERSONA_PARITY=1 pytest tests/test_face_segmenter.py``).  The converter's output is
byte-identical from run to run.

Usage: ``python tools/convert_segmentation_models.py [--hair-tflite FILE | --mediapipe-git DIR]
[--wheel-dir DIR]``: the hair model from a file, from a clone of the repository (its git
directory; the blob at ``HAIR_COMMIT``), or else downloaded from GitHub at that commit; the
selfie model from the mediapipe wheel in DIR, or else ``pip download``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import urllib.request
from pathlib import Path

import onnx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from convert_face_models import (  # beside this script
    MANIFEST_FORMAT,
    MANIFEST_VERSION,
    MEDIAPIPE_PACKAGE,
    MEDIAPIPE_VERSION,
    MEDIAPIPE_WHEEL_TAGS,
    MODELS_DIR,
    REPO_ROOT,
    describe,
    fetch_wheel,
)
from mediapipe_segmentation_ops import SegmentationConverter  # beside this script

SOURCES_DIR = REPO_ROOT / "build" / "segmentation_models"
MANIFEST_NAME = "segmentation_manifest.json"  # ml_backend.runtime.face_models.SEGMENTATION_MANIFEST_NAME
HAIR_REPOSITORY = "google-ai-edge/mediapipe"
HAIR_COMMIT = "63e679d99ca45b30514a9d84c9351a2d77bb9ba0"
HAIR_PATH = "mediapipe/models/hair_segmentation.tflite"
HAIR_SHA256 = "d2c940c4fd80edeaf38f5d7387d1b4235ee320ed120080df67c663e749e77633"
HAIR_URL = f"https://raw.githubusercontent.com/{HAIR_REPOSITORY}/{HAIR_COMMIT}/{HAIR_PATH}"
SELFIE_MEMBER = "mediapipe/modules/selfie_segmentation/selfie_segmentation.tflite"
SELFIE_SHA256 = "9ee168ec7c8f2a16c56fe8e1cfbc514974cbbb7e434051b455635f1bd1462f5c"
LICENSE = "Apache-2.0 (Google MediaPipe)"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def hair_source(args) -> bytes:
    """The hair model's bytes from ``--hair-tflite``, ``--mediapipe-git`` or GitHub."""
    if args.hair_tflite is not None:
        data = args.hair_tflite.read_bytes()
    elif args.mediapipe_git is not None:
        command = ["git", f"--git-dir={args.mediapipe_git}", "show", f"{HAIR_COMMIT}:{HAIR_PATH}"]
        data = subprocess.run(command, check=True, capture_output=True).stdout
    else:
        with urllib.request.urlopen(HAIR_URL, timeout=60) as response:  # a fixed https URL
            data = response.read()
    if sha256_bytes(data) != HAIR_SHA256:
        sys.exit(f"convert_segmentation_models: hair model sha256 {sha256_bytes(data)} != {HAIR_SHA256}")
    return data


def selfie_source(args, tmp: Path) -> bytes:
    import zipfile

    wheel = fetch_wheel(
        args.wheel_dir, tmp, f"{MEDIAPIPE_PACKAGE}=={MEDIAPIPE_VERSION}", MEDIAPIPE_WHEEL_TAGS
    )
    with zipfile.ZipFile(wheel) as archive:
        data = archive.read(SELFIE_MEMBER)
    if sha256_bytes(data) != SELFIE_SHA256:
        sys.exit(f"convert_segmentation_models: selfie model sha256 {sha256_bytes(data)} != {SELFIE_SHA256}")
    return data


def convert(name: str, data: bytes, source: dict[str, str]) -> dict[str, object]:
    """Convert one model, write ``ml_backend/models/<name>.onnx``; its manifest entry."""
    SOURCES_DIR.mkdir(parents=True, exist_ok=True)
    (SOURCES_DIR / f"{name}.tflite").write_bytes(data)
    model = SegmentationConverter(data).convert("input")
    model.doc_string = f"{name}: converted from {source['origin']} by tools/convert_segmentation_models.py"
    onnx.checker.check_model(model)
    target = MODELS_DIR / f"{name}.onnx"
    partial = target.with_suffix(".onnx.tmp")
    onnx.save(model, str(partial))
    os.replace(partial, target)
    return {
        "file": target.name,
        "sha256": sha256_bytes(target.read_bytes()),
        "source": {**source, "sha256": sha256_bytes(data), "license": LICENSE},
        "converter": "tools/mediapipe_tflite.py + tools/mediapipe_segmentation_ops.py",
        "rewrites": ["PRelu(x, a) -> x + (a - 1) * min(x, 0)"],
        "layout": "NCHW input, NHWC output as the TFLite graph",
        "inputs": describe(model.graph.input),
        "outputs": describe(model.graph.output),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hair-tflite", type=Path, default=None)
    parser.add_argument("--mediapipe-git", type=Path, default=None, help="git directory of a mediapipe clone")
    parser.add_argument("--wheel-dir", type=Path, default=None)
    args = parser.parse_args(argv)
    manifest_path = MODELS_DIR / MANIFEST_NAME
    manifest = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION, "models": {}}
    with tempfile.TemporaryDirectory(prefix="facepersona-segmentation-") as tmp_name:
        hair = convert(
            "hair_segmentation",
            hair_source(args),
            {
                "origin": f"github.com/{HAIR_REPOSITORY}",
                "repository": f"https://github.com/{HAIR_REPOSITORY}",
                "commit": HAIR_COMMIT,
                "path": HAIR_PATH,
            },
        )
        selfie = convert(
            "selfie_segmentation",
            selfie_source(args, Path(tmp_name)),
            {
                "origin": f"the PyPI wheel {MEDIAPIPE_PACKAGE}=={MEDIAPIPE_VERSION}",
                "package": f"{MEDIAPIPE_PACKAGE}=={MEDIAPIPE_VERSION} {SELFIE_MEMBER}",
            },
        )
    manifest["models"].update({"hair_segmentation": hair, "selfie_segmentation": selfie})
    partial = manifest_path.with_suffix(".json.tmp")
    partial.write_text(json.dumps(manifest, indent=2) + "\n")
    os.replace(partial, manifest_path)
    for name in ("hair_segmentation", "selfie_segmentation"):
        entry = manifest["models"][name]
        print(f"{name}: {entry['inputs']} -> {entry['outputs']} sha256 {entry['sha256'][:12]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
