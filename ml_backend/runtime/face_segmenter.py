"""A per-pixel segmentation of the face crops: background, hair, person (MediaPipe, onnxruntime).

Two of MediaPipe's segmenters, converted to ONNX by ``tools/convert_segmentation_models.py``
(``docs/segmentation.md``), each run as MediaPipe's own graph prepares it:

* **hair** (``hair_segmentation``, MediaPipe's hair segmentation; Tkachenka et al. 2019): the
  crop stretched to 512 x 512 (bilinear), RGB in [0, 1] plus a 4th channel holding the previous
  frame's hair mask, zero here as on MediaPipe's first frame; two logits per pixel (background,
  hair), softmax -> ``P(hair)``;
* **person** (``selfie_segmentation``, MediaPipe's general selfie segmenter): the crop
  stretched to 256 x 256, RGB in [0, 1]; ``P(person)`` per pixel (sigmoid in the graph).  The
  person includes the hair.

Both maps are brought back to the crop's size (area averaging) and combined, treating them as
independent, into three class probabilities that sum to 1:

    P(HAIR) = h,   P(PERSON) = (1 - h) s,   P(BACKGROUND) = (1 - h)(1 - s)

and the class id is their argmax.  ``PERSON`` is the person the hair model does not call hair:
in a face crop that is the face's skin, eyes, brows and lips, the ears, the neck and clothes.
Neither model separates skin from the other parts of the person; within the face, combine
``PERSON`` with the landmark regions (``ml_backend.model.regions.Region``) for skin.

Crops are the analysis's ``(N, 224, 224, 3)`` uint8 RGB crops (``Analysis.crops``); any other
square or rectangular size works the same.  Outside the source frame the crops are black, and
the person model may call that black band at the crop's bottom edge ``PERSON``: mask it with
the crop's valid region (the crop matrix and the frame size) where it matters.  Speed
(``docs/segmentation.md``): about 30 ms per crop on one thread, 90 % of it the hair model.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from .face_models import DEFAULT_THREADS, MODELS_DIR, SEGMENTATION_MANIFEST_NAME, OnnxModel

BACKGROUND = 0
"""Class id: neither person nor hair."""
HAIR = 1
"""Class id: hair (head hair; beards and brows are not what the hair model was trained on)."""
PERSON = 2
"""Class id: the person, not hair: face skin, eyes, brows, lips, ears, neck, clothes."""
CLASS_NAMES = ("background", "hair", "person")
"""Names by class id."""
NUM_CLASSES = len(CLASS_NAMES)

HAIR_MODEL = "hair_segmentation"
HAIR_INPUT = 512
"""Side of the hair model's input (its RGB + previous-mask tensor) in pixels."""
PERSON_MODEL = "selfie_segmentation"
PERSON_INPUT = 256
"""Side of the selfie segmenter's input in pixels."""


def hair_input(crop_u8: np.ndarray, prior: np.ndarray | None = None) -> np.ndarray:
    """The hair model's ``(1, 4, 512, 512)`` float32 input: the crop stretched bilinearly,
    RGB / 255, and ``prior`` (``(512, 512)`` in [0, 1], the previous frame's hair mask) or
    zeros as the 4th channel."""
    rgb = cv2.resize(crop_u8, (HAIR_INPUT, HAIR_INPUT), interpolation=cv2.INTER_LINEAR)
    out = np.zeros((1, 4, HAIR_INPUT, HAIR_INPUT), np.float32)
    out[0, :3] = rgb.transpose(2, 0, 1) * np.float32(1.0 / 255.0)
    if prior is not None:
        out[0, 3] = prior
    return out


def person_input(crop_u8: np.ndarray) -> np.ndarray:
    """The selfie segmenter's ``(1, 3, 256, 256)`` float32 input: the crop stretched
    bilinearly, RGB / 255."""
    rgb = cv2.resize(crop_u8, (PERSON_INPUT, PERSON_INPUT), interpolation=cv2.INTER_LINEAR)
    return (rgb.transpose(2, 0, 1)[None] * np.float32(1.0 / 255.0)).astype(np.float32)


def hair_probability(logits: np.ndarray) -> np.ndarray:
    """``P(hair)`` from the hair model's ``(..., 2)`` logits (background, hair): softmax."""
    return (1.0 / (1.0 + np.exp(logits[..., 0] - logits[..., 1]))).astype(np.float32)


def combine(hair: np.ndarray, person: np.ndarray) -> np.ndarray:
    """Class probabilities ``(..., 3)`` float32 (``BACKGROUND``, ``HAIR``, ``PERSON``) from
    ``P(hair)`` and ``P(person)`` maps of the same shape (see the module docstring)."""
    h = np.clip(hair, 0.0, 1.0)
    s = np.clip(person, 0.0, 1.0)
    return np.stack([(1.0 - h) * (1.0 - s), h, (1.0 - h) * s], axis=-1).astype(np.float32)


class FaceSegmenter:
    """Background / hair / person per pixel of face crops (see the module docstring)."""

    def __init__(self, threads: int = DEFAULT_THREADS, models_dir: Path = MODELS_DIR) -> None:
        self.hair_model = OnnxModel(HAIR_MODEL, threads, models_dir, SEGMENTATION_MANIFEST_NAME)
        self.person_model = OnnxModel(PERSON_MODEL, threads, models_dir, SEGMENTATION_MANIFEST_NAME)

    def probabilities(self, crops_u8: np.ndarray) -> np.ndarray:
        """``(N, H, W, 3)`` float32 class probabilities (``BACKGROUND``, ``HAIR``, ``PERSON``;
        they sum to 1) for ``(N, H, W, 3)`` uint8 RGB crops."""
        crops = _check_crops(crops_u8)
        n, height, width, _ = crops.shape
        out = np.empty((n, height, width, NUM_CLASSES), np.float32)
        for i, crop in enumerate(crops):
            (logits,) = self.hair_model.run(hair_input(crop))  # (1, 512, 512, 2)
            (person,) = self.person_model.run(person_input(crop))  # (1, 256, 256, 1)
            hair = cv2.resize(hair_probability(logits[0]), (width, height), interpolation=cv2.INTER_AREA)
            person = cv2.resize(person[0, :, :, 0], (width, height), interpolation=cv2.INTER_AREA)
            out[i] = combine(hair, person)
        return out

    def segment_with_probabilities(self, crops_u8: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(labels (N, H, W) uint8 class ids, probabilities (N, H, W, 3) float32)``."""
        probabilities = self.probabilities(crops_u8)
        return labels_from_probabilities(probabilities), probabilities

    def segment(self, crops_u8: np.ndarray) -> np.ndarray:
        """``(N, H, W)`` uint8 class ids (``BACKGROUND``, ``HAIR``, ``PERSON``) for
        ``(N, H, W, 3)`` uint8 RGB crops (the analysis's are 224 x 224)."""
        return self.segment_with_probabilities(crops_u8)[0]


def labels_from_probabilities(probabilities: np.ndarray) -> np.ndarray:
    """Class ids ``(...)`` uint8: the argmax of ``(..., 3)`` class probabilities."""
    return np.argmax(probabilities, axis=-1).astype(np.uint8)


def _check_crops(crops_u8: np.ndarray) -> np.ndarray:
    crops = np.asarray(crops_u8)
    if crops.dtype != np.uint8 or crops.ndim != 4 or crops.shape[-1] != 3:
        raise InputError(
            f"face crops must be (N, H, W, 3) uint8 RGB, got {crops.shape} {crops.dtype}; "
            "pass Analysis.crops or convert with (image * 255).round().astype(np.uint8)"
        )
    return crops
