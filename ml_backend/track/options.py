"""What ``track`` can be told (:class:`TrackOptions`) and what it reports (:class:`TrackReport`).

Plain data, built by the CLI or the extension; validated on construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry import fitting
from ..runtime.nets import DEFAULT_THREADS, MODELS_DIR
from . import smoothing

REFINE_MODES = ("auto", "always", "never")
WEIGHT_PRIORS = ("tracknet", "neutral")


@dataclass(frozen=True)
class TrackOptions:
    """Everything ``track`` can be told (plain data, built by the CLI or the extension)."""

    smoothing: smoothing.OneEuroSettings = field(default_factory=smoothing.OneEuroSettings)
    smooth: bool = True
    """Apply the One-Euro filter to weights, head pose and gaze."""
    neutral_frame: int | str | None = None
    """None: no calibration; "auto": the most relaxed frame; an int: that source frame."""
    calibrate_head: bool = False
    """With a neutral frame, also make its head rotation the rest pose."""
    refine: str = "always"
    """"always" (default): the landmark solve reads every frame; "auto": only frames whose
    TrackNet NME exceeds ``refine_nme``; "never": TrackNet alone.  TrackNet's weights read
    nothing on renders by another renderer (r ~ 0, ``bench expressions``), so by default it only
    gives the starting pose and the lighting."""
    refine_nme: float = 0.025
    """NME (per inter-ocular distance) above which TrackNet is not trusted: 2.5 % is about 1.7 px
    on a 224 px crop (inter-ocular ~68 px).  With 4 % the demo kept a briefly fine-tuned
    TrackNet's raw estimate on 40 of 96 sample frames, whose FaceMesh fit is ~2.5 %."""
    refine_iterations: int = fitting.MAX_ITERATIONS
    weight_prior: str = "neutral"
    """What the landmark solve pulls the weights toward: "neutral" (zero, default) or
    "tracknet" (TrackNet's estimate, which carries no expression on other renderers)."""
    prior_strength: float = fitting.WEIGHT_PRIOR
    """lambda of that pull, px^2 per unit weight^2 (:data:`.refine.WEIGHT_PRIOR`)."""
    absorb_neutral: bool = True
    """Take the landmark model's neutral from the video: the mean residual of the most relaxed
    frames (fitted rigidly, weights at zero) is added to the persona's landmark vertices, then
    every frame is solved again, so an identity mismatch or the detector's own offsets are not
    read as expressions (:func:`.refine.neutral_residual`)."""
    gaze: bool = True
    """Estimate eyeLook* channels and eye rotations from the iris."""
    photometric_blink: bool = True
    """Let the eye's image contrast (:func:`.gaze.blink_from_contrast`) finish a blink the
    landmarks began (:func:`.blinks.confirm_blinks`): real blinks the attention mesh reads half
    closed reach closed, open eyes stay open (``bench real``)."""
    response: bool = True
    """Re-read the solved weights through the detector's measured response
    (:mod:`.response`, ``ml_backend/assets/expression_response.npz``)."""
    couple_blinks: bool = True
    """Draw the weaker eye's blink toward the stronger one where both close (:mod:`.blinks`;
    winks and open eyes unchanged)."""
    tracknet: bool = True
    """Start from TrackNet's estimate (False: every frame starts from the neutral frontal face,
    and the landmark solve alone reads the weights)."""
    models_dir: Path = MODELS_DIR
    threads: int = DEFAULT_THREADS

    def __post_init__(self) -> None:
        if self.weight_prior not in WEIGHT_PRIORS:
            raise InputError(f"weight_prior must be one of {WEIGHT_PRIORS}, got {self.weight_prior!r}")
        if not (np.isfinite(self.prior_strength) and self.prior_strength >= 0):
            raise InputError(f"prior_strength must be >= 0, got {self.prior_strength}")
        if self.refine not in REFINE_MODES:
            raise InputError(f"refine must be one of {REFINE_MODES}, got {self.refine!r}")
        if not (np.isfinite(self.refine_nme) and self.refine_nme >= 0):
            raise InputError(f"refine_nme must be >= 0, got {self.refine_nme}")


@dataclass(frozen=True, kw_only=True)
class TrackReport:
    """Diagnostics of one run: per tracked frame ``nme_tracknet``, ``nme_final`` (crop space,
    after refinement), ``nme_source`` (the smoothed motion, before calibration, projected into the source frames),
    ``refined`` flags; ``skipped`` source frames without a face; ``flags`` source frame ->
    reasons its tracking is doubtful (:mod:`.frame_flags`); :attr:`notes` for the user."""

    frames: np.ndarray
    nme_tracknet: np.ndarray
    nme_final: np.ndarray
    nme_source: np.ndarray
    refined: np.ndarray
    skipped: list[int]
    run_notes: list[str] = field(default_factory=list)
    """Notes about the run itself (the frame rate, TrackNet, the solve, the neutral)."""
    flags: dict[int, tuple[str, ...]] = field(default_factory=dict)
    frame_warnings: list[str] = field(default_factory=list)
    """Held and flagged frames, described (what a user should be warned of)."""

    @property
    def notes(self) -> list[str]:
        """Every note for the user: the run's, then the frame warnings."""
        return [*self.run_notes, *self.frame_warnings]
