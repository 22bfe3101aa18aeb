"""FaceMesh-style tracking: crop each frame from the previous landmarks, re-detect when lost.

Per frame: if a face was tracked, run the mesh on the ROI from the previous landmarks; when its
face-presence score stays above ``MIN_PRESENCE`` the face is tracked.  Otherwise (first frame,
or the face was lost) run the detector (short range, then full range for small faces), take
the largest face and run the mesh on its ROI: MediaPipe's own rules, so a detected frame's
landmarks match MediaPipe's FaceMesh on the same image (``tests/test_front_end_parity.py``;
a second pass on the landmarks' own ROI moved them 1.2 % of the eye distance away from
MediaPipe's output and no closer to the truth).  When a tracked face moved fast (the landmarks' own ROI differs from the one used by more than the SETTLE_*
tolerances), the mesh runs again on the new ROI, at most MAX_SETTLE_RUNS times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runtime.face_detector import FaceDetector
from ..runtime.face_mesh import FaceMesh, MeshResult, Roi, roi_from_detection, roi_from_landmarks

MIN_PRESENCE = 0.5
"""FaceMesh face-presence score below which the face counts as lost (MediaPipe's default)."""
SETTLE_SHIFT = 0.08
"""Re-run the mesh when the new ROI's center moved more than this fraction of the ROI side..."""
SETTLE_SCALE = 0.12
"""...or its side changed by more than this fraction..."""
SETTLE_ANGLE_RAD = 0.15
"""...or it turned by more than this (about 8.6 degrees): the face moved fast."""
MAX_SETTLE_RUNS = 2
"""At most this many extra mesh runs per frame."""


@dataclass(frozen=True)
class Observation:
    """One frame's result: landmarks (468, 3) px or None, presence, detector score, faces seen,
    and the mesh's irises (2, 5, 2) px when its model gives them."""

    landmarks: np.ndarray | None
    presence: float
    detector_score: float
    faces_detected: int
    detected: bool
    iris: np.ndarray | None = None

    @property
    def found(self) -> bool:
        return self.landmarks is not None


NOT_FOUND = Observation(None, 0.0, float("nan"), 0, True)


class FaceTracker:
    """Stateful tracker over consecutive frames of one input (RGB uint8 frames)."""

    def __init__(self, detector: FaceDetector, mesh: FaceMesh, min_presence: float = MIN_PRESENCE) -> None:
        self.detector = detector
        self.mesh = mesh
        self.min_presence = min_presence
        self.previous: MeshResult | None = None

    def reset(self) -> None:
        """Forget the tracked face (the next frame runs the detector)."""
        self.previous = None

    def observe(self, frame_u8: np.ndarray) -> Observation:
        """Track or detect the face in one frame."""
        if self.previous is not None:
            result = self._settle(frame_u8, roi_from_landmarks(self.previous.landmarks))
            if result.presence >= self.min_presence:
                self.previous = result
                return Observation(result.landmarks, result.presence, float("nan"), 1, False, result.iris)
        return self._detect(frame_u8)

    def _detect(self, frame_u8: np.ndarray) -> Observation:
        self.previous = None
        detections = self.detector.detect(frame_u8)
        if not detections:
            return NOT_FOUND
        largest = max(detections, key=lambda d: d.area)
        result = self.mesh.run(frame_u8, roi_from_detection(largest))
        if result.presence < self.min_presence:
            return Observation(None, result.presence, largest.score, len(detections), True)
        self.previous = result
        return Observation(
            result.landmarks, result.presence, largest.score, len(detections), True, result.iris
        )

    def _settle(self, frame_u8: np.ndarray, roi: Roi) -> MeshResult:
        """Run the mesh on ``roi``; re-run on the landmarks' own ROI while that moved a lot."""
        result = self.mesh.run(frame_u8, roi)
        for _ in range(MAX_SETTLE_RUNS):
            if result.presence < self.min_presence:
                break
            new = roi_from_landmarks(result.landmarks)
            if not roi_moved(roi, new):
                break
            again = self.mesh.run(frame_u8, new)
            if again.presence < self.min_presence:
                break
            roi, result = new, again
        return result


def roi_moved(old: Roi, new: Roi) -> bool:
    """Whether ``new`` differs from ``old`` by more than the SETTLE_* tolerances."""
    shift = float(np.hypot(*(new.center - old.center))) / old.size
    scale = abs(new.size / old.size - 1.0)
    cross = old.direction[0] * new.direction[1] - old.direction[1] * new.direction[0]
    dot = float(np.dot(old.direction, new.direction))
    angle = abs(float(np.arctan2(cross, dot)))
    return shift > SETTLE_SHIFT or scale > SETTLE_SCALE or angle > SETTLE_ANGLE_RAD
