"""MediaPipe BlazeFace (short and full range) on onnxruntime, decoded as MediaPipe does.

Anchors follow MediaPipe's ``SsdAnchorsCalculator``; box and keypoint decoding its
``TensorsToDetectionsCalculator`` (``reverse_output_order``, sigmoid scores clipped at 100);
overlapping boxes merge with its weighted non-maximum suppression.  The options are those of
``face_detection_short_range.pbtxt`` / ``face_detection_full_range.pbtxt``.

Detections are in source-image pixels (origin at the top-left corner).  Keypoints: 0 right
eye, 1 left eye, 2 nose tip, 3 mouth center, 4 right ear tragion, 5 left ear tragion
(the subject's sides in a non-mirrored image).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .face_models import DEFAULT_THREADS, OnnxModel


@dataclass(frozen=True)
class DetectorOptions:
    """One BlazeFace variant: model name, input size, anchor layout and thresholds."""

    model: str
    input_size: int
    strides: tuple[int, ...]
    interpolated_scale_aspect_ratio: float
    min_score: float
    min_scale: float = 0.1484375
    max_scale: float = 0.75
    anchor_offset: float = 0.5
    num_keypoints: int = 6
    score_clip: float = 100.0
    nms_iou: float = 0.3


SHORT_RANGE = DetectorOptions(
    model="face_detection_short_range",
    input_size=128,
    strides=(8, 16, 16, 16),
    interpolated_scale_aspect_ratio=1.0,
    min_score=0.5,
)
"""Faces within about 2 m of the camera (896 anchors)."""

FULL_RANGE = DetectorOptions(
    model="face_detection_full_range",
    input_size=192,
    strides=(4,),
    interpolated_scale_aspect_ratio=0.0,
    min_score=0.6,
)
"""Small and distant faces, up to about 5 m (2304 anchors)."""


@dataclass(frozen=True)
class Detection:
    """A face box (x0, y0, x1, y1) px, six keypoints (6, 2) px and a score in [0, 1]."""

    box: np.ndarray
    keypoints: np.ndarray
    score: float

    @property
    def area(self) -> float:
        return float(max(self.box[2] - self.box[0], 0.0) * max(self.box[3] - self.box[1], 0.0))


def _anchor_scale(options: DetectorOptions, index: int) -> float:
    layers = len(options.strides)
    if layers == 1:
        return (options.min_scale + options.max_scale) * 0.5
    return options.min_scale + (options.max_scale - options.min_scale) * index / (layers - 1)


def ssd_anchors(options: DetectorOptions) -> np.ndarray:
    """Anchor centers (N, 2) in [0, 1] (x, y), as SsdAnchorsCalculator with fixed anchor size.

    Consecutive layers with equal stride share one feature map; each contributes one anchor per
    aspect ratio (here 1.0) plus one interpolated-scale anchor when that ratio is > 0.
    """
    strides = options.strides
    centers: list[np.ndarray] = []
    layer = 0
    while layer < len(strides):
        per_cell = 0
        last = layer
        while last < len(strides) and strides[last] == strides[layer]:
            per_cell += 1 + (options.interpolated_scale_aspect_ratio > 0)
            last += 1
        cells = math.ceil(options.input_size / strides[layer])
        ys, xs = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
        grid = np.stack([(xs + options.anchor_offset) / cells, (ys + options.anchor_offset) / cells], axis=-1)
        centers.append(np.repeat(grid.reshape(-1, 2), per_cell, axis=0))
        layer = last
    return np.concatenate(centers).astype(np.float64)


def decode_boxes(
    raw_boxes: np.ndarray, raw_scores: np.ndarray, anchors: np.ndarray, options: DetectorOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw outputs (N, 16), (N,) -> boxes (N, 4) xyxy, keypoints (N, K, 2) in [0, 1], scores (N,)."""
    size = float(options.input_size)
    raw = raw_boxes.astype(np.float64)
    center = raw[:, 0:2] / size + anchors
    half = raw[:, 2:4] / size / 2.0
    boxes = np.concatenate([center - half, center + half], axis=1)
    kp = raw[:, 4 : 4 + 2 * options.num_keypoints].reshape(-1, options.num_keypoints, 2) / size
    keypoints = kp + anchors[:, None, :]
    logits = np.clip(raw_scores.astype(np.float64), -options.score_clip, options.score_clip)
    scores = 1.0 / (1.0 + np.exp(-logits))
    return boxes, keypoints, scores


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-12)


def weighted_nms(
    boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray, iou_threshold: float
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """MediaPipe's WEIGHTED suppression: each cluster's score-weighted mean box/keypoints, top score."""
    order = np.argsort(-scores, kind="stable")
    boxes, keypoints, scores = boxes[order], keypoints[order], scores[order]
    remaining = np.ones(len(scores), dtype=bool)
    merged: list[tuple[np.ndarray, np.ndarray, float]] = []
    for i in range(len(scores)):
        if not remaining[i]:
            continue
        cluster = remaining & (_iou(boxes[i], boxes) > iou_threshold)
        cluster[i] = True
        weights = scores[cluster] / scores[cluster].sum()
        box = (boxes[cluster] * weights[:, None]).sum(axis=0)
        kps = (keypoints[cluster] * weights[:, None, None]).sum(axis=0)
        merged.append((box, kps, float(scores[i])))
        remaining &= ~cluster
    return merged


def letterbox_matrix(width: int, height: int, size: int) -> np.ndarray:
    """(2, 3) source px -> tensor px: the image centered in a size x size square (its long side
    spans the square), as MediaPipe's ``keep_aspect_ratio`` ImageToTensor."""
    scale = size / max(width, height)
    return np.array([[scale, 0.0, (size - scale * width) / 2.0], [0.0, scale, (size - scale * height) / 2.0]])


def letterbox(image_u8: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 (H, W, 3) -> (size, size, 3) uint8 letterboxed with zeros, and its matrix.

    Sampled as MediaPipe's ``ImageToTensorCalculator`` samples (bilinear, the matrix given to
    OpenCV as it is: image corners to tensor corners in integer pixel coordinates), so the
    detector sees the input it was trained and calibrated on."""
    height, width = image_u8.shape[:2]
    matrix = letterbox_matrix(width, height, size)
    out = cv2.warpAffine(
        image_u8, matrix, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
    )
    return out, matrix


class FaceDetector:
    """BlazeFace short and full range together (the detector runs only when tracking is lost)."""

    def __init__(
        self, threads: int = DEFAULT_THREADS, use_full_range: bool = True, tile: bool = True
    ) -> None:
        self.variants = [SHORT_RANGE, FULL_RANGE] if use_full_range else [SHORT_RANGE]
        self.models = {v.model: OnnxModel(v.model, threads) for v in self.variants}
        self.anchors = {v.model: ssd_anchors(v) for v in self.variants}
        self.tile = tile

    def detect_with(self, image_u8: np.ndarray, options: DetectorOptions) -> list[Detection]:
        """Faces found by one variant in an RGB uint8 image (H, W, 3), best first."""
        batch, matrix = detector_input(image_u8, options)
        raw_boxes, raw_scores = self.models[options.model].run(batch)
        return decode_detections(raw_boxes, raw_scores, self.anchors[options.model], matrix, options)

    def detect(self, image_u8: np.ndarray) -> list[Detection]:
        """Faces in an RGB uint8 image (H, W, 3), best first.

        Runs every variant (short range, then full range for small and distant faces) and keeps
        a later variant's face only where no earlier one overlaps it (IoU <= nms_iou).  When
        none is found and ``tile`` is on, the last variant looks again at overlapping tiles
        (:func:`detection_tiles`), which finds faces down to about half the size.
        """
        found: list[Detection] = []
        for options in self.variants:
            _merge(found, self.detect_with(image_u8, options), options.nms_iou)
        if not found and self.tile:
            options = self.variants[-1]
            for x0, y0, x1, y1 in detection_tiles(image_u8.shape[1], image_u8.shape[0]):
                tile = np.ascontiguousarray(image_u8[y0:y1, x0:x1])
                shifted = [_shift(d, x0, y0) for d in self.detect_with(tile, options)]
                _merge(found, shifted, options.nms_iou)
        return sorted(found, key=lambda d: -d.score)


TILE_GRID = 2
"""Tiles per side when looking again for small faces."""
TILE_OVERLAP = 0.25
"""Fraction of a tile shared with its neighbour, so a face on a seam is whole in one tile."""
MIN_TILE_PX = 192
"""No tiling for frames whose tiles would be smaller than the full-range input."""


def detection_tiles(width: int, height: int) -> list[tuple[int, int, int, int]]:
    """Overlapping (x0, y0, x1, y1) tiles covering a width x height frame, TILE_GRID per side."""
    tile_w = int(np.ceil(width / (TILE_GRID - (TILE_GRID - 1) * TILE_OVERLAP)))
    tile_h = int(np.ceil(height / (TILE_GRID - (TILE_GRID - 1) * TILE_OVERLAP)))
    if min(tile_w, tile_h) < MIN_TILE_PX:
        return []
    xs = np.linspace(0, width - tile_w, TILE_GRID).round().astype(int)
    ys = np.linspace(0, height - tile_h, TILE_GRID).round().astype(int)
    return [(int(x), int(y), int(x) + tile_w, int(y) + tile_h) for y in ys for x in xs]


def _shift(detection: Detection, dx: float, dy: float) -> Detection:
    offset = np.array([dx, dy])
    return Detection(detection.box + np.tile(offset, 2), detection.keypoints + offset, detection.score)


def _merge(found: list[Detection], new: list[Detection], iou_threshold: float) -> None:
    """Append each new detection that overlaps none already found (IoU <= threshold)."""
    for detection in new:
        boxes = np.array([d.box for d in found]).reshape(-1, 4)
        if not found or _iou(detection.box, boxes).max() <= iou_threshold:
            found.append(detection)


def detector_input(image_u8: np.ndarray, options: DetectorOptions) -> tuple[np.ndarray, np.ndarray]:
    """Letterboxed float32 NCHW batch (1, 3, S, S) in [-1, 1] and its (2, 3) source -> tensor matrix."""
    tensor_img, matrix = letterbox(image_u8, options.input_size)
    batch = (tensor_img.astype(np.float32) * (2.0 / 255.0) - 1.0).transpose(2, 0, 1)[None]
    return np.ascontiguousarray(batch), matrix


def decode_detections(
    raw_boxes: np.ndarray,
    raw_scores: np.ndarray,
    anchors: np.ndarray,
    matrix: np.ndarray,
    options: DetectorOptions,
) -> list[Detection]:
    """Raw outputs (1, N, 16), (1, N, 1) -> merged detections in source px, best first."""
    boxes, keypoints, scores = decode_boxes(
        np.asarray(raw_boxes).reshape(len(anchors), -1), np.asarray(raw_scores).reshape(-1), anchors, options
    )
    keep = scores >= options.min_score
    merged = weighted_nms(boxes[keep], keypoints[keep], scores[keep], options.nms_iou)
    # Tensor [0, 1] -> tensor px -> source px (undo the letterbox).
    scale = np.array([matrix[0, 0], matrix[1, 1]])
    offset = matrix[:, 2]
    out = []
    for box, kps, score in merged:
        corners = (box.reshape(2, 2) * options.input_size - offset) / scale
        points = (kps * options.input_size - offset) / scale
        out.append(Detection(box=corners.reshape(4), keypoints=points, score=score))
    return out
