"""The ``--frames SPEC`` mini-language: which frames of an input to analyze.

Grammar (whitespace ignored)::

    SPEC  := "all" | ITEM ("," ITEM)*
    ITEM  := INDEX | [START] ":" [STOP] [":" STEP]

Indices are 0-based source frame numbers; ranges are half-open like Python slices
(``0:300:2`` = 0, 2, ..., 298; ``100:`` = 100 to the end; ``:50`` = 0..49).  Items may mix:
``"0:10, 20, 30:100:10"``.  Timeline markers from the extension arrive as an explicit list.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import InputError

ALL = "all"
SPEC_HELP = 'use "all", "START:STOP[:STEP]" (e.g. "0:300:2"), or a list such as "5,10,20"'


@dataclass(frozen=True)
class FrameRange:
    """Frames start, start + step, ... below stop (stop None = to the end)."""

    start: int
    stop: int | None
    step: int

    def __contains__(self, index: int) -> bool:
        if index < self.start or (self.stop is not None and index >= self.stop):
            return False
        return (index - self.start) % self.step == 0


@dataclass(frozen=True)
class FrameSpec:
    """A parsed frame selection: a union of ranges, in ascending frame order."""

    ranges: tuple[FrameRange, ...]
    text: str

    def __contains__(self, index: int) -> bool:
        return any(index in r for r in self.ranges)

    @property
    def last(self) -> int | None:
        """The largest selected index, or None when a range runs to the end."""
        if any(r.stop is None for r in self.ranges):
            return None
        ends = [r.start + (r.stop - r.start - 1) // r.step * r.step for r in self.ranges if r.stop > r.start]
        return max(ends) if ends else -1

    def starting_at(self, first: int) -> FrameSpec:
        """The same selection without the frames before ``first`` (a resumed analysis's rest)."""
        ranges = []
        for r in self.ranges:
            start = r.start if first <= r.start else r.start + -(-(first - r.start) // r.step) * r.step
            if r.stop is None or start < r.stop:
                ranges.append(FrameRange(start, r.stop, r.step))
        return FrameSpec(tuple(ranges), f"{self.text} from {first}")

    def indices(self, count: int) -> list[int]:
        """Selected indices below ``count``, ascending, without repeats."""
        chosen: set[int] = set()
        for r in self.ranges:
            stop = count if r.stop is None else min(r.stop, count)
            chosen.update(range(r.start, stop, r.step))
        return sorted(chosen)


def _int(text: str, spec: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"--frames {spec!r}: {text!r} is not a frame number; {SPEC_HELP}") from None
    if value < 0:
        raise InputError(f"--frames {spec!r}: negative frame {value}; frames count from 0")
    return value


def parse_frame_spec(spec: str | Iterable[int] | None) -> FrameSpec:
    """Parse ``spec`` (a SPEC string, an iterable of frame numbers, or None = all)."""
    if spec is None:
        return FrameSpec((FrameRange(0, None, 1),), ALL)
    if not isinstance(spec, str):
        frames = sorted({int(f) for f in spec})
        if not frames:
            raise InputError("the explicit frame list is empty; pass at least one frame number")
        return parse_frame_spec(",".join(map(str, frames)))
    text = "".join(spec.split())
    if text.lower() == ALL:
        return FrameSpec((FrameRange(0, None, 1),), ALL)
    if not text:
        raise InputError(f"--frames is empty; {SPEC_HELP}")
    ranges: list[FrameRange] = []
    for item in text.split(","):
        parts = item.split(":")
        if len(parts) == 1:
            index = _int(parts[0], spec)
            ranges.append(FrameRange(index, index + 1, 1))
            continue
        if len(parts) > 3:
            raise InputError(f"--frames {spec!r}: {item!r} has too many ':'; {SPEC_HELP}")
        start = _int(parts[0], spec) if parts[0] else 0
        stop = _int(parts[1], spec) if parts[1] else None
        step = _int(parts[2], spec) if len(parts) == 3 and parts[2] else 1
        if step == 0:
            raise InputError(f"--frames {spec!r}: step 0 in {item!r}; use a step of 1 or more")
        if stop is not None and stop <= start:
            raise InputError(f"--frames {spec!r}: {item!r} selects nothing (stop <= start)")
        ranges.append(FrameRange(start, stop, step))
    return FrameSpec(tuple(ranges), text)


def marker_frames_to_indices(
    marker_frames: Iterable[int], clip_start_frame: int, scene_fps: float, video_fps: float
) -> list[int]:
    """Blender timeline-marker frames -> 0-based video frame indices (for ``frames=``).

    ``clip_start_frame`` is the scene frame where the clip's first video frame shows (a movie
    strip's ``frame_start``); scene and video frame rates may differ (the nearest video frame is
    taken).  Markers before the clip are dropped; the result is ascending without repeats.
    """
    if scene_fps <= 0 or video_fps <= 0:
        raise InputError(
            f"frame rates must be positive (scene {scene_fps}, video {video_fps}); check the clip"
        )
    ratio = video_fps / scene_fps
    indices = {round((int(f) - clip_start_frame) * ratio) for f in marker_frames}
    return sorted(i for i in indices if i >= 0)


MAX_LISTED_RANGES = 5
"""Frame ranges spelled out in a message before the rest are summarized."""


def frame_ranges(frames: Sequence[int]) -> str:
    """'3-7, 12, 20-21 (+2 more)' for sorted frame numbers."""
    runs: list[list[int]] = []
    for f in frames:
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    text = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:MAX_LISTED_RANGES])
    more = len(runs) - MAX_LISTED_RANGES
    return text + (f" (+{more} more ranges)" if more > 0 else "")
