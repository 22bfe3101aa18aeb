"""Live Link Face timecodes (``HH:MM:SS:FF[.fff]``): parsing, the capture rate, frame numbers.

``FF`` counts frames within the second at the timecode rate; ``.fff`` is the sub-frame
fraction.  Used by :mod:`.livelink`, which reads and writes the takes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

from ..errors import FormatError, InputError

DEFAULT_FPS = 60.0
"""Live Link Face's default capture rate, assumed when a take is too short to infer it."""

STANDARD_RATES = (24, 25, 30, 48, 50, 60, 72, 90, 100, 120)
"""Timecode rates considered when inferring the fps of a take."""

_TIMECODE = re.compile(r"^\s*(\d{1,3}):(\d{1,2}):(\d{1,2})[:;](\d{1,3})(?:\.(\d+))?\s*$")
_FRAME_NUMBER = re.compile(r"^\s*\d+\s*$")


def format_timecode(frame: int, rate: int) -> str:
    """``frame`` (count since 00:00:00:00) at an integer timecode ``rate`` -> ``HH:MM:SS:FF.000``."""
    seconds, ff = divmod(int(frame), rate)
    minutes, ss = divmod(seconds, 60)
    hh, mm = divmod(minutes, 60)
    return f"{hh:02d}:{mm:02d}:{ss:02d}:{ff:02d}.000"


def _parse_timecodes(cells: Sequence[str], label: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """-> (whole seconds (T,), frames-in-second + sub-frame (T,), is_plain_frame_number)."""
    if all(_FRAME_NUMBER.match(c) for c in cells):
        return np.zeros(len(cells)), np.array([float(c) for c in cells]), True
    seconds = np.empty(len(cells))
    frames = np.empty(len(cells))
    for row, cell in enumerate(cells):
        match = _TIMECODE.match(cell)
        if not match:
            raise FormatError(
                f"{label}: row {row + 2}: timecode {cell!r} is not HH:MM:SS:FF[.fff]; fix the Timecode column"
            )
        hh, mm, ss, ff, frac = match.groups()
        if int(mm) > 59 or int(ss) > 59:
            raise FormatError(f"{label}: row {row + 2}: timecode {cell!r} has minutes/seconds above 59")
        seconds[row] = (int(hh) * 60 + int(mm)) * 60 + int(ss)
        frames[row] = int(ff) + (float("0." + frac) if frac else 0.0)
    return seconds, frames, False


def _infer_rate(seconds: np.ndarray, frames: np.ndarray, warnings: list[str]) -> float:
    """The smallest standard rate above the largest frame number seen (60 for a take under a second)."""
    top = int(np.floor(frames.max())) if frames.size else 0
    if len(np.unique(seconds)) < 2:
        rate = (
            DEFAULT_FPS if top < DEFAULT_FPS else float(next((r for r in STANDARD_RATES if r > top), top + 1))
        )
        warnings.append(
            f"take spans less than one timecode second; assuming {rate:g} fps (pass fps= to override)"
        )
        return rate
    candidates = [r for r in STANDARD_RATES if r > top]
    return float(candidates[0]) if candidates else float(top + 1)


def _strictly_increasing(values: np.ndarray) -> bool:
    """Whether each value is larger than the one before."""
    return bool(np.all(np.diff(values) > 0))


def _frames_from_timecode(
    seconds: np.ndarray, in_second: np.ndarray, rate: float, infer: bool, warnings: list[str]
) -> tuple[np.ndarray, float]:
    """Frame indices relative to the first row, and the capture rate.

    Whole timecode frames are used first (sub-frames ignored, so writers that put other
    things after the dot cannot shift frames).  When whole frames repeat, the timecode runs
    slower than the capture and the sub-frames tell the rows apart: the capture rate is then
    ``rate * m`` with ``m = round(1 / sub-frame step)`` (when inferring the rate).
    """
    timecode_rate = round(rate)
    whole = seconds * timecode_rate + np.floor(in_second)
    if _strictly_increasing(whole):
        return (whole - whole[0]).astype(np.int64), rate
    exact = seconds * timecode_rate + in_second
    steps = np.diff(exact)
    positive = steps[steps > 1e-6]
    if infer and positive.size and np.any(in_second % 1.0 > 0):
        multiplier = round(1.0 / float(np.median(positive)))
        scaled = np.round((exact - exact[0]) * multiplier)
        if multiplier >= 2 and _strictly_increasing(scaled):
            warnings.append(
                f"timecode runs at {timecode_rate} fps with sub-frames; reading the take as "
                f"{timecode_rate * multiplier} fps (pass fps= to override)"
            )
            return scaled.astype(np.int64), float(timecode_rate * multiplier)
    warnings.append("timecodes are not strictly increasing at this rate; frames numbered by row instead")
    return np.arange(len(seconds), dtype=np.int64), rate


def frames_and_rate(
    cells: Sequence[str], label: str, fps: float | None, warnings: list[str]
) -> tuple[np.ndarray, float]:
    """Frame numbers ``(T,)`` from a take's Timecode ``cells`` and the capture rate (given or inferred)."""
    seconds, in_second, plain = _parse_timecodes(cells, label)
    if fps is not None:
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not (math.isfinite(fps) and fps > 0):
            raise InputError(f"fps must be a finite number > 0, got {fps!r}")
        rate = float(fps)
    elif plain:
        rate = DEFAULT_FPS
        warnings.append(f"Timecode holds plain frame numbers; assuming {rate:g} fps (pass fps= to override)")
    else:
        rate = _infer_rate(seconds, in_second, warnings)
    if not plain and in_second.size and in_second.max() >= round(rate):
        raise FormatError(
            f"{label}: timecode frame {int(in_second.max())} does not exist at {rate:g} fps; "
            "pass the take's real capture rate as fps"
        )
    return _frames_from_timecode(seconds, in_second, rate, fps is None, warnings)
