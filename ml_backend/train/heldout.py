"""Held-out evaluation sets made outside the training renderer (``facepersona bench table1 --set``).

The training corpus and Table 1's default held-out set are both drawn by our differentiable
renderer.  A held-out set file holds another renderer's frames of known faces -- as the front
end saw them (its crops and landmarks) -- with their ground truth, so Table 1 can be measured
on images the nets never resemble in training.  ``tools/make_heldout_set.py`` writes them from
Blender (Workbench or Cycles) renders of synthetic identities; any other source can write the
same arrays.

File: an ``.npz`` (``np.load(..., allow_pickle=False)``) with

* ``meta``: a JSON string ``{"format": "facepersona-heldout", "version": 1, "template_id",
  "renderer", "landmark_source", "note"}``;
* ``crops (I, N, S, S, 3)`` uint8 RGB: N frames of each of I identities, cropped as the front
  end crops (``ml_backend.model.camera``'s crop camera, S = its ``CROP_SIZE``);
* ``landmarks468 (I, N, 468, 2)`` float32 crop px: what the lift and L_lm see -- FaceMesh's
  (``landmark_source`` "facemesh") or the projected true vertices ("truth");
* ``landmarks68 (I, N, 68, 2)`` float32 crop px: the true iBUG-68 points (for NME);
* ``weights (I, N, K)`` float32: the true expression weights;
* ``vertices (I, N, V, 3)`` float32 m: the true unposed per-frame meshes (template frame);
* ``neutral (I, V, 3)`` and ``blendshapes (I, K, V, 3)`` float32 m: the true personalized model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError

HELDOUT_FORMAT = "facepersona-heldout"
HELDOUT_VERSION = 1
LANDMARK_SOURCES = ("truth", "facemesh")
"""Where ``landmarks468`` come from: the projected true vertices, or the FaceMesh front end."""
_ARRAYS = ("crops", "landmarks468", "landmarks68", "weights", "vertices", "neutral", "blendshapes")


@dataclass(frozen=True)
class HeldoutSet:
    """A loaded held-out set (shapes in the module docstring)."""

    crops: np.ndarray
    landmarks468: np.ndarray
    landmarks68: np.ndarray
    weights: np.ndarray
    vertices: np.ndarray
    neutral: np.ndarray
    blendshapes: np.ndarray
    template_id: str
    renderer: str
    landmark_source: str
    note: str = ""

    @property
    def identities(self) -> int:
        return int(self.crops.shape[0])

    @property
    def frames(self) -> int:
        return int(self.crops.shape[1])

    def describe(self) -> str:
        return (
            f"{self.identities} identities x {self.frames} frames rendered by {self.renderer}, "
            f"{self.landmark_source} landmarks"
        )

    def validate(self, where: str = "held-out set") -> None:
        """Raise :class:`FormatError` naming the first inconsistent array."""
        if self.landmark_source not in LANDMARK_SOURCES:
            raise FormatError(
                f"{where}: landmark_source {self.landmark_source!r} is not one of {LANDMARK_SOURCES}"
            )
        i, n = self.crops.shape[:2] if self.crops.ndim == 5 else (0, 0)
        if self.crops.ndim != 5 or self.crops.shape[-1] != 3 or self.crops.shape[2] != self.crops.shape[3]:
            raise FormatError(f"{where}: crops must be (I, N, S, S, 3), got {self.crops.shape}")
        if self.crops.dtype != np.uint8:
            raise FormatError(f"{where}: crops must be uint8, got {self.crops.dtype}")
        v = self.neutral.shape[1] if self.neutral.ndim == 3 else -1
        k = self.weights.shape[-1] if self.weights.ndim == 3 else -1
        expected = {
            "landmarks468": (i, n, 468, 2),
            "landmarks68": (i, n, 68, 2),
            "weights": (i, n, k),
            "vertices": (i, n, v, 3),
            "neutral": (i, v, 3),
            "blendshapes": (i, k, v, 3),
        }
        for name, shape in expected.items():
            array = getattr(self, name)
            if array.shape != shape or min(shape) < 1:
                raise FormatError(f"{where}: {name} must be {shape} for these crops, got {array.shape}")
            if not np.isfinite(array).all():
                raise FormatError(f"{where}: {name} has NaN or infinite values; regenerate the set")
        if i < 1 or n < 1:
            raise FormatError(f"{where}: the set has no frames")


def save(heldout: HeldoutSet, path: str | Path) -> Path:
    """Validate and write ``heldout`` (compressed npz); returns the path."""
    heldout.validate()
    meta = {
        "format": HELDOUT_FORMAT,
        "version": HELDOUT_VERSION,
        "template_id": heldout.template_id,
        "renderer": heldout.renderer,
        "landmark_source": heldout.landmark_source,
        "note": heldout.note,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {name: getattr(heldout, name) for name in _ARRAYS}
    with path.open("wb") as handle:
        np.savez_compressed(handle, meta=np.array(json.dumps(meta)), **arrays)
    return path


def load(path: str | Path) -> HeldoutSet:
    """Read and validate a held-out set file; :class:`FormatError` names what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"held-out set {path} does not exist; write one with tools/make_heldout_set.py")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: np.asarray(data[name]) for name in _ARRAYS}
    except (KeyError, ValueError, OSError) as error:
        raise FormatError(f"held-out set {path} is not a FacePersona held-out set ({error})") from error
    if meta.get("format") != HELDOUT_FORMAT or meta.get("version") != HELDOUT_VERSION:
        raise FormatError(
            f"held-out set {path}: format {meta.get('format')!r} version {meta.get('version')!r}, this "
            f"FacePersona reads {HELDOUT_FORMAT!r} version {HELDOUT_VERSION}; regenerate it"
        )
    floats = {name: arrays[name].astype(np.float32, copy=False) for name in _ARRAYS if name != "crops"}
    heldout = HeldoutSet(
        crops=arrays["crops"],
        **floats,
        template_id=str(meta.get("template_id", "")),
        renderer=str(meta.get("renderer", "")),
        landmark_source=str(meta.get("landmark_source", "")),
        note=str(meta.get("note", "")),
    )
    heldout.validate(f"held-out set {path}")
    return heldout
