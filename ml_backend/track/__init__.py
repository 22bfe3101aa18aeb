"""Tracking: TrackNet + landmark refinement + gaze + smoothing + calibration -> Motion.

``track(workdir, persona=None, options=TrackOptions(), progress=None, cancel=None) -> Motion``.
"""

from __future__ import annotations

from .pipeline import TrackOptions, TrackReport, track, track_with_report
from .smoothing import OneEuroSettings

__all__ = ["OneEuroSettings", "TrackOptions", "TrackReport", "track", "track_with_report"]
