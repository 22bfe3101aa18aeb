"""Per-frame results of the analysis loop, streamed into the analysis being built.

The loop hands each frame's observation here (on the background worker): frames with a face
are cropped (``crops.crop_transform``), their landmarks, iris points and crop streamed, the
crop appended as a JPEG (``crop_store``); frames without one are written as NaN rows.
"""

from __future__ import annotations

import numpy as np

from ..runtime.face_iris import IrisModel
from . import cache
from .building import Building
from .crops import apply_crop, compose, crop_transform, mirror_matrix, transform_points
from .quality import laplacian_variance
from .tracking import Observation


class Collector:
    """Per-frame results streamed into the analysis being built (building.Building)."""

    def __init__(self, building: Building, iris: IrisModel | None = None) -> None:
        self.building = building
        self.iris = iris
        self.missing_items = {name: np.zeros(shape, dtype) for name, (shape, dtype) in cache.STREAMED.items()}
        for name in ("landmarks", "landmarks_z", "crop_landmarks", "iris"):
            self.missing_items[name][:] = np.nan

    def add(
        self, index: int, observation: Observation, frame: np.ndarray | None, extent: float, mirrored: bool
    ) -> None:
        """Store one frame: with a face (of ``extent`` px) when ``frame`` is given, else marked missing."""
        if frame is None:
            self.add_missing(index, observation)
        else:
            self.add_found(index, observation, frame, extent, mirrored)

    def add_missing(self, index: int, observation: Observation) -> None:
        self._add(index, False, observation, np.full((2, 3), np.nan), 0.0, np.nan)
        streams = self.building.streams
        for name in ("landmarks", "landmarks_z", "crop_landmarks", "iris"):
            streams[name].append(self.missing_items[name])
        streams["crop_ends"].append(np.int64(self.building.crops.end))

    def add_found(
        self, index: int, observation: Observation, frame: np.ndarray, extent: float, mirrored: bool
    ) -> None:
        """Crop and store one frame with a face."""
        points = observation.landmarks
        matrix = crop_transform(points[:, :2])
        crop = apply_crop(frame, matrix)
        crop_points = transform_points(points[:, :2], matrix)
        if self.iris is not None:
            iris = self.iris.run(frame, points)
        elif observation.iris is not None:
            iris = observation.iris
        else:
            iris = self.missing_items["iris"]
        if mirrored:
            # The frame was flipped for the models; report source-file pixels.
            flip = mirror_matrix(frame.shape[1])
            matrix = compose(matrix, flip)
            points = np.hstack([transform_points(points[:, :2], flip), points[:, 2:3]])
            iris = transform_points(iris, flip)
        self._add(index, True, observation, matrix, laplacian_variance(crop), extent)
        streams = self.building.streams
        streams["landmarks"].append(points[:, :2])
        streams["landmarks_z"].append(points[:, 2])
        streams["crop_landmarks"].append(crop_points)
        streams["iris"].append(iris)
        streams["crop_ends"].append(np.int64(self.building.crops.append(crop)))

    def _add(
        self,
        index: int,
        found: bool,
        observation: Observation,
        matrix: np.ndarray,
        blur: float,
        extent: float,
    ) -> None:
        streams = self.building.streams
        streams["frame_indices"].append(np.int64(index))
        streams["found"].append(np.bool_(found))
        streams["crop_matrices"].append(matrix)
        streams["presence"].append(np.float32(observation.presence))
        streams["detector_score"].append(np.float32(observation.detector_score))
        streams["blur"].append(np.float32(blur))
        streams["faces_detected"].append(np.int32(observation.faces_detected))
        streams["face_extent"].append(np.float32(extent))
