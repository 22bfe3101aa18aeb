"""One-Euro filter (Casiez, Roussel and Vogel, CHI 2012) over (T, C) channels, vectorized.

Jitter is the first complaint users of every face tracker have.  The One-Euro filter is a
low-pass whose cutoff rises with the signal's speed: still faces get a low cutoff (no jitter),
fast motion a high one (little lag).  ``min_cutoff`` (Hz) sets the smoothing of slow motion,
``beta`` (s) how fast the cutoff rises with speed, ``d_cutoff`` (Hz) the smoothing of the speed
estimate.  Time comes from the frames' timestamps, so dropped frames do not speed it up.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class OneEuroSettings:
    """Filter settings; the defaults suit blendshape weights tracked at 24-60 fps."""

    min_cutoff_hz: float = 2.0
    """Cutoff for a still signal: 2 Hz removes about two thirds of frame-to-frame jitter."""
    beta: float = 5.0
    """Speed coefficient (seconds per unit): cutoff = min_cutoff + beta * |speed|.  A blink
    changes a weight by ~10-20 units/s, which opens the filter: with these settings eyeBlink
    reached 0.7 on 43 % of labelled real blink frames (56 % unsmoothed), with 1.5 Hz and 0.3 on
    12 % (``bench real``)."""
    d_cutoff_hz: float = 1.0
    """Cutoff of the speed estimate (the paper's recommended 1 Hz)."""

    def __post_init__(self) -> None:
        for name in ("min_cutoff_hz", "d_cutoff_hz"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"One-Euro {name} must be > 0 Hz, got {value}")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            raise InputError(f"One-Euro beta must be >= 0, got {self.beta}")


def _alpha(cutoff_hz: np.ndarray | float, dt_s: float) -> np.ndarray:
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff_hz))
    return 1.0 / (1.0 + tau / dt_s)


def one_euro(values: np.ndarray, times_s: np.ndarray, settings: OneEuroSettings) -> np.ndarray:
    """Filter ``values (T, C)`` sampled at ``times_s (T,)`` (strictly increasing) -> (T, C) float64."""
    x = np.asarray(values, dtype=np.float64)
    t = np.asarray(times_s, dtype=np.float64)
    if x.ndim != 2 or t.shape != (x.shape[0],):
        raise InputError(f"one_euro needs values (T, C) and times (T,), got {x.shape} and {t.shape}")
    if x.shape[0] > 1 and np.any(np.diff(t) <= 0):
        raise InputError("one_euro: times must be strictly increasing")
    out = np.empty_like(x)
    if x.shape[0] == 0:
        return out
    out[0] = x[0]
    speed = np.zeros(x.shape[1])
    for i in range(1, x.shape[0]):
        dt = t[i] - t[i - 1]
        raw_speed = (x[i] - out[i - 1]) / dt
        a_d = _alpha(settings.d_cutoff_hz, dt)
        speed = a_d * raw_speed + (1.0 - a_d) * speed
        cutoff = settings.min_cutoff_hz + settings.beta * np.abs(speed)
        a = _alpha(cutoff, dt)
        out[i] = a * x[i] + (1.0 - a) * out[i - 1]
    return out


def jitter(values: np.ndarray) -> float:
    """Mean absolute second difference of ``values (T, C)``: a frame-rate jitter measure."""
    x = np.asarray(values, dtype=np.float64)
    if x.shape[0] < 3:
        return 0.0
    return float(np.abs(np.diff(x, n=2, axis=0)).mean())


FAST_CHANNELS = ("eyeBlinkLeft", "eyeBlinkRight")
FAST_BETA_SCALE = 4.0
"""The lid channels' One-Euro speed coefficient, relative to the others'.  A blink lasts 2-3
frames at 25 fps; with one filter for all channels 43 % of labelled real blink frames reached
0.7 (56 % unsmoothed)."""


def smooth_weights(
    weights: np.ndarray, times: np.ndarray, settings: OneEuroSettings, names: tuple[str, ...]
) -> np.ndarray:
    """One-Euro over the ``(T, K)`` weights; the lid channels (:data:`FAST_CHANNELS`) with
    ``FAST_BETA_SCALE`` times the speed coefficient, so a 2-3 frame blink keeps its height."""
    out = one_euro(weights, times, settings)
    fast = [i for i, name in enumerate(names) if name in FAST_CHANNELS]
    if fast:
        quick = replace(settings, beta=settings.beta * FAST_BETA_SCALE)
        out[:, fast] = one_euro(weights[:, fast], times, quick)
    return out
