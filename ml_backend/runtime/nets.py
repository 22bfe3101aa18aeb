"""onnxruntime sessions for ModelNet (encoder, decoder) and TrackNet (no torch).

The ONNX files and their ``facepersona_nets.json`` come from ``ml_backend.nets.export``
(contract in that module's docstring): images ``(F, 3, P, P)`` float32 in [0, 1]; encoder ->
``feature0 .. featureL``; decoder (on frame-averaged features) -> UV maps; TrackNet ->
``weights (F, K)``, ``euler_rad (F, 3)`` (Blender 'XYZ'), ``translation_m (F, 3)`` (OpenCV
camera frame), ``sh (F, 27)``.  The JSON is read (``ml_backend.formats.nets_info``) and the
file hashes checked before a session is created.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import InputError, MissingDependencyError
from ..formats.nets_info import (
    DECODER_KEY,
    DECODER_OUTPUTS,
    ENCODER_KEY,
    MODELS_DIR,
    TRACK_OUTPUTS,
    TRACKNET_KEY,
    read_info,
)

DEFAULT_THREADS = 1
"""intra-op threads per session (one each leaves a 2-core CPU room for the rest of the pipeline)."""
DEFAULT_BATCH = 16
"""Frames per TrackNet / encoder call: bounds memory on long videos."""


def _session(path: Path, threads: int) -> Any:
    try:
        import onnxruntime as ort
    except ImportError as error:  # pragma: no cover - onnxruntime is a hard dependency
        raise MissingDependencyError(
            "onnxruntime is missing; reinstall FacePersona's requirements"
        ) from error
    options = ort.SessionOptions()
    options.intra_op_num_threads = max(1, int(threads))
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def prepare_images(crops_u8: np.ndarray, image_px: int) -> np.ndarray:
    """Analysis crops ``(F, 224, 224, 3)`` uint8 -> net input ``(F, 3, P, P)`` float32 in [0, 1]."""
    crops = np.asarray(crops_u8)
    if crops.ndim != 4 or crops.shape[-1] != 3:
        raise InputError(f"crops must be (F, H, W, 3) RGB, got {crops.shape}")
    out = np.empty((crops.shape[0], 3, image_px, image_px), np.float32)
    for i, crop in enumerate(crops):
        if crop.shape[0] != image_px:
            crop = cv2.resize(np.ascontiguousarray(crop), (image_px, image_px), interpolation=cv2.INTER_AREA)
        out[i] = crop.transpose(2, 0, 1).astype(np.float32) / 255.0
    return out


@dataclass(frozen=True)
class TrackOutput:
    """TrackNet outputs for F frames (units in the module docstring)."""

    weights: np.ndarray
    euler_rad: np.ndarray
    translation_m: np.ndarray
    sh: np.ndarray


@dataclass(frozen=True)
class ModelOutput:
    """ModelNet's decoder outputs for one person, channel-last UV maps (row 0 at v = 1).

    shape_identity: (U, U, 3) Delta_0^S m; shape_blendshapes: (K, U, U, 3) A_i Delta_i^S m;
    albedo: (U, U, 3) R_0^t + Delta_0^R; albedo_dynamic: (K, U, U, 3) A_i Delta_i^R.
    """

    shape_identity: np.ndarray
    shape_blendshapes: np.ndarray
    albedo: np.ndarray
    albedo_dynamic: np.ndarray


class FaceNets:
    """Lazily created sessions for the three nets of one models folder."""

    def __init__(self, models_dir: Path | str = MODELS_DIR, threads: int = DEFAULT_THREADS) -> None:
        self.info = read_info(models_dir)
        self.threads = threads
        self._sessions: dict[str, Any] = {}

    def _get(self, key: str) -> Any:
        if key not in self._sessions:
            self._sessions[key] = _session(self.info.models_dir / self.info.files[key], self.threads)
        return self._sessions[key]

    def _check(self, images: np.ndarray) -> None:
        p = self.info.image_px
        if images.ndim != 4 or images.shape[1:] != (3, p, p) or images.dtype != np.float32:
            raise InputError(f"net input must be (F, 3, {p}, {p}) float32, got {images.shape} {images.dtype}")

    def track(self, images: np.ndarray, batch: int = DEFAULT_BATCH) -> TrackOutput:
        """TrackNet on ``images (F, 3, P, P)``; outputs stacked over batches of ``batch`` frames."""
        self._check(images)
        session = self._get(TRACKNET_KEY)
        parts = [
            session.run(list(TRACK_OUTPUTS), {"images": images[i : i + batch]})
            for i in range(0, len(images), batch)
        ]
        stacked = [
            np.concatenate([p[j] for p in parts]).astype(np.float32) for j in range(len(TRACK_OUTPUTS))
        ]
        return TrackOutput(*stacked)

    def encode_mean(self, images: np.ndarray, batch: int = DEFAULT_BATCH) -> list[np.ndarray]:
        """E^model per frame, then the mean over frames of each level: ``[(1, C_l, h_l, w_l)]``."""
        self._check(images)
        if len(images) < 1:
            raise InputError("ModelNet needs at least one frame")
        session = self._get(ENCODER_KEY)
        sums: list[np.ndarray] | None = None
        for i in range(0, len(images), batch):
            out = session.run(list(self.info.feature_names), {"images": images[i : i + batch]})
            part = [o.astype(np.float64).sum(0, keepdims=True) for o in out]
            sums = part if sums is None else [s + p for s, p in zip(sums, part, strict=True)]
        assert sums is not None
        return [(s / len(images)).astype(np.float32) for s in sums]

    def decode(self, features: list[np.ndarray]) -> ModelOutput:
        """D_S and D_R on one person's averaged features -> :class:`ModelOutput`."""
        session = self._get(DECODER_KEY)
        out = session.run(list(DECODER_OUTPUTS), dict(zip(self.info.feature_names, features, strict=True)))
        shape0, shapes, albedo, dynamic = (o[0].astype(np.float32) for o in out)
        return ModelOutput(
            shape_identity=shape0.transpose(1, 2, 0),
            shape_blendshapes=shapes.transpose(0, 2, 3, 1),
            albedo=albedo.transpose(1, 2, 0),
            albedo_dynamic=dynamic.transpose(0, 2, 3, 1),
        )
