"""Video front end: decode, detect, landmarks, crops, parsing maps, frame selection, analysis cache.

``analyze(input, workdir, ...)`` runs it; ``load_analysis(workdir)`` reads the cached result.
Both are imported on first use so ``import ml_backend.video.crops`` stays light.
"""

from __future__ import annotations

from typing import Any

__all__ = ["Analysis", "analyze", "load_analysis"]


def __getattr__(name: str) -> Any:
    if name == "analyze":
        from .pipeline import analyze

        return analyze
    if name in ("Analysis", "load_analysis"):
        from . import cache

        return getattr(cache, name)
    raise AttributeError(f"module 'ml_backend.video' has no attribute {name!r}")
