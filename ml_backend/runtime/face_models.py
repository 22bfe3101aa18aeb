"""The converted MediaPipe face models (``ml_backend/models/``) and their onnxruntime sessions.

``tools/convert_face_models.py`` writes the ONNX files and ``manifest.json``; this module
validates the manifest (format, version, file hashes, input/output names) before it creates a
session, so a stale or corrupt model fails with a message rather than wrong landmarks.
``tools/convert_segmentation_models.py`` writes the segmenters (``face_segmenter.py``) and their
entries in ``segmentation_manifest.json``, same format, checked the same way; it is kept apart
so that the analysis cache key (``models_fingerprint``, the front end's models) does not change
with models the analysis does not run.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..errors import FormatError, MissingDependencyError

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
MANIFEST_NAME = "manifest.json"
SEGMENTATION_MANIFEST_NAME = "segmentation_manifest.json"
"""The segmenters' manifest (``hair_segmentation``, ``selfie_segmentation``)."""
MANIFEST_FORMAT = "facepersona.face_models"
MANIFEST_VERSION = 1
DEFAULT_THREADS = 1
"""intra-op threads per session: on a 2-core CPU one thread was faster than two (1.8 vs 2.8 ms)."""
MESH_MODELS = {"attention": "face_landmark_with_attention", "base": "face_landmark"}
"""Landmark models by kind: MediaPipe's attention mesh (default) and the base FaceMesh."""
DEFAULT_MESH_MODEL = "attention"
REBUILD_HINT = "rebuild the models with `python tools/convert_face_models.py`"
SEGMENTATION_REBUILD_HINT = "rebuild the segmenters with `python tools/convert_segmentation_models.py`"


def _rebuild_hint(manifest_name: str) -> str:
    return SEGMENTATION_REBUILD_HINT if manifest_name == SEGMENTATION_MANIFEST_NAME else REBUILD_HINT


@dataclass(frozen=True)
class ModelSpec:
    """One model's manifest entry: file, sha256 and tensor names/shapes."""

    name: str
    path: Path
    sha256: str
    input_name: str
    input_shape: tuple[int, ...]
    output_names: tuple[str, ...]
    output_shapes: tuple[tuple[int, ...], ...]


@cache
def model_specs(models_dir: Path = MODELS_DIR, manifest_name: str = MANIFEST_NAME) -> dict[str, ModelSpec]:
    """Read and validate ``manifest.json`` (or ``manifest_name``); returns ``{name: ModelSpec}``."""
    manifest_path = models_dir / manifest_name
    hint = _rebuild_hint(manifest_name)
    try:
        data = json.loads(manifest_path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise FormatError(
            f"{manifest_path}: cannot read the face-model manifest ({error}); {hint}"
        ) from error
    if data.get("format") != MANIFEST_FORMAT or data.get("version") != MANIFEST_VERSION:
        raise FormatError(f"{manifest_path}: expected {MANIFEST_FORMAT} v{MANIFEST_VERSION}; {hint}")
    specs: dict[str, ModelSpec] = {}
    for name, entry in data["models"].items():
        (inp,) = entry["inputs"]
        specs[name] = ModelSpec(
            name=name,
            path=models_dir / entry["file"],
            sha256=entry["sha256"],
            input_name=inp["name"],
            input_shape=tuple(inp["shape"]),
            output_names=tuple(o["name"] for o in entry["outputs"]),
            output_shapes=tuple(tuple(o["shape"]) for o in entry["outputs"]),
        )
    return specs


def models_fingerprint(models_dir: Path = MODELS_DIR) -> str:
    """A short hash of all model hashes (part of the analysis cache key)."""
    joined = "".join(sorted(spec.sha256 for spec in model_specs(models_dir).values()))
    return hashlib.sha256(joined.encode()).hexdigest()[:16]


class OnnxModel:
    """A validated onnxruntime session for one manifest entry; ``run(x)`` returns the outputs."""

    def __init__(
        self,
        name: str,
        threads: int = DEFAULT_THREADS,
        models_dir: Path = MODELS_DIR,
        manifest_name: str = MANIFEST_NAME,
    ) -> None:
        try:
            import onnxruntime as ort
        except ImportError as error:
            raise MissingDependencyError(
                "onnxruntime is missing; install it with `pip install onnxruntime`"
            ) from error
        specs = model_specs(models_dir, manifest_name)
        hint = _rebuild_hint(manifest_name)
        if name not in specs:
            raise FormatError(f"{models_dir / manifest_name}: no model named {name!r}; {hint}")
        spec = specs[name]
        try:
            payload = spec.path.read_bytes()
        except OSError as error:
            raise FormatError(f"{spec.path}: missing face model ({error}); {hint}") from error
        if hashlib.sha256(payload).hexdigest() != spec.sha256:
            raise FormatError(f"{spec.path}: sha256 differs from {manifest_name}; {hint}")
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(payload, options, providers=["CPUExecutionProvider"])
        self.spec = spec
        inputs = self.session.get_inputs()
        outputs = [o.name for o in self.session.get_outputs()]
        if len(inputs) != 1 or inputs[0].name != spec.input_name or tuple(outputs) != spec.output_names:
            raise FormatError(f"{spec.path}: tensor names differ from {manifest_name}; {hint}")

    def run(self, batch_nchw: np.ndarray) -> list[np.ndarray]:
        """Run on one float32 NCHW batch shaped like the manifest's input; outputs as listed."""
        return self.session.run(None, {self.spec.input_name: batch_nchw})
