"""The landmark expression solve over a video's frames (``track``'s step 2).

``refine_frames`` runs :func:`.refine.fit_frame` on the chosen frames, each started from the
given estimate or the previous frame's fit, pulled toward a prior with per-channel strengths
(:func:`prior_strengths`); ``absorb_neutral`` takes the model's landmark neutral from the
video's most relaxed frames first.  What each choice measures: ``docs/tracking.md``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ..geometry import fitting
from ..progress import ProgressCallback, check_cancel

CHANNEL_PRIOR_SCALE = {
    "eyeBlinkLeft": 0.1,
    "eyeBlinkRight": 0.1,
    "eyeSquintLeft": 10.0,
    "eyeSquintRight": 10.0,
    "eyeWideLeft": 4.0,
    "eyeWideRight": 4.0,
    "jawOpen": 0.5,
    "lipsPart": 4.0,
    "mouthLowerDownLeft": 4.0,
    "mouthLowerDownRight": 4.0,
    "mouthUpperUpLeft": 4.0,
    "mouthUpperUpRight": 4.0,
}
"""Per-channel factors on ``TrackOptions.prior_strength``, for openings the landmarks cannot
attribute.  Blink and squint both close the lids; ARKit reads a closed eye as eyeBlink (one
prior for all: 1 % of labelled real blink frames reached 0.7, with these factors 43-49 %, open
eyes <= 0.2 on every open frame).  The lips part with the jaw, lipsPart, mouthLowerDown and
mouthUpperUp alike; a talking face opens its jaw (jawOpen vs the lip gap on three real speech
clips: r 0.74 / 0.74 / 0.84 with one prior, 0.85 / 0.87 / 0.91 with these; ``bench real``)."""
NEUTRAL_PASS_FRAMES = 64
"""At most this many evenly spread frames are solved to find the relaxed ones."""
RELAXED_SHARE = 0.1
"""Share of the refined frames (the least expressive ones, at least one) whose landmark residual
becomes the neutral offset (``TrackOptions.absorb_neutral``)."""


@dataclass(frozen=True)
class SolveSetup:
    """What every frame's solve shares: the crop landmarks ``targets (T, 468, 2)`` px, the
    prior means ``prior (T, K)``, the per-channel prior ``strength (K,)`` and the iteration cap."""

    targets: np.ndarray
    prior: np.ndarray
    strength: np.ndarray
    iterations: int


def prior_strengths(names: tuple[str, ...], strength: float) -> np.ndarray:
    """``(K,)`` prior strengths: ``strength`` times each channel's :data:`CHANNEL_PRIOR_SCALE`."""
    return strength * np.array([CHANNEL_PRIOR_SCALE.get(n, 1.0) for n in names])


def absorb_neutral(
    model: fitting.FitModel,
    setup: SolveSetup,
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    wanted: np.ndarray,
    names: tuple[str, ...],
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[fitting.FitModel, tuple[np.ndarray, np.ndarray, np.ndarray], str]:
    """The neutral from the video (``TrackOptions.absorb_neutral``): solve at most
    :data:`NEUTRAL_PASS_FRAMES` evenly spread frames, take the relaxed ones' landmark residual
    into the model's neutral; returns the new model, the starting estimate with those frames'
    fits in it, and a note for the report."""
    candidates = np.flatnonzero(wanted)
    sample = candidates[:: max(1, len(candidates) // NEUTRAL_PASS_FRAMES)]
    chosen = np.zeros_like(wanted)
    chosen[sample] = True
    fits = refine_frames(model, setup, start, chosen, progress, cancel)
    relaxed = relaxed_positions(fits[0], chosen, setup.targets)
    offset = fitting.neutral_residual(model, setup.targets[relaxed], fits[1][relaxed], fits[2][relaxed])
    model = fitting.FitModel(model.neutral + offset, model.deltas, model.fitted).with_closed_lids(names)
    note = (
        f"landmark neutral taken from {len(relaxed)} relaxed frames "
        f"(mean offset {1000 * float(np.linalg.norm(offset, axis=1).mean()):.2f} mm)"
    )
    return model, fits[:3], note


def relaxed_positions(weights: np.ndarray, wanted: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Positions of the :data:`RELAXED_SHARE` most relaxed refined frames: the least total
    weight among those whose inner-lip gap in ``targets (T, 468, 2)`` is at most the median (a
    mouth the first pass misread as closed is not taken for the neutral)."""
    upper, lower = fitting.INNER_LIPS
    gap = np.linalg.norm(targets[:, upper] - targets[:, lower], axis=1)
    candidates = np.flatnonzero(wanted & (gap <= np.median(gap[wanted])))
    count = max(1, round(RELAXED_SHARE * len(candidates)))
    order = np.argsort(weights[candidates].sum(axis=1), kind="stable")
    return candidates[order[:count]]


def refine_frames(
    model: fitting.FitModel,
    setup: SolveSetup,
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    wanted: np.ndarray,
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The landmark solve on the ``wanted (T,)`` frames: ``(weights (T, K), euler (T, 3),
    translation (T, 3), nme (T,))``, each frame started from ``start`` or from the previous
    frame's fit where that fits its landmarks better, and pulled toward ``setup.prior``."""
    targets = setup.targets
    weights, euler, translation = (np.array(a, np.float64, copy=True) for a in start)
    nme = np.full(len(targets), np.nan)
    previous: fitting.Fit | None = None
    for i in range(len(targets)):
        if i % 8 == 0:
            check_cancel(cancel)
            progress(i / len(targets), f"refining {i}/{len(targets)}")
        if not wanted[i]:
            previous = None
            continue
        init = (weights[i], euler[i], translation[i])
        if previous is not None:
            mine = fitting.nme(fitting.project_landmarks(model, *init), targets[i])
            theirs = fitting.nme(
                fitting.project_landmarks(model, previous.weights, previous.euler, previous.translation),
                targets[i],
            )
            if theirs < mine:
                init = (previous.weights, previous.euler, previous.translation)
        fit = fitting.fit_frame(
            model,
            targets[i],
            *init,
            weight_prior=setup.prior[i],
            iterations=setup.iterations,
            prior_strength=setup.strength,
        )
        weights[i], euler[i], translation[i], nme[i] = fit.weights, fit.euler, fit.translation, fit.nme
        previous = fit
    return weights, euler, translation, nme
