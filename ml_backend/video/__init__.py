"""Video front end: decode, detect, landmarks, crops, parsing maps, frame selection, analysis cache.

``analyze(input, workdir, ...)`` runs it; ``load_analysis(workdir)`` reads the cached result.
Both are imported on first use so ``import ml_backend.video.crops`` stays light.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["SAMPLE_VIDEO", "Analysis", "analyze", "load_analysis"]

SAMPLE_VIDEO = Path(__file__).resolve().parents[1] / "assets" / "sample" / "sample_expressions.mp4"
"""The embedded sample: a synthetic person performing scripted expressions (its truth beside it,
``sample_expressions.json``)."""


def __getattr__(name: str) -> Any:
    if name == "analyze":
        from .pipeline import analyze

        return analyze
    if name in ("Analysis", "load_analysis"):
        from . import cache

        return getattr(cache, name)
    raise AttributeError(f"module 'ml_backend.video' has no attribute {name!r}")
