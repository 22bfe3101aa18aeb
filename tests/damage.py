"""Damaged copies of a good file, and the check that a loader refuses each one cleanly.

A loader passes on a damaged copy when it raises a one-line
:class:`~ml_backend.errors.FacePersonaError` that names the file, or (where the damage may leave
a valid file: a flipped byte, a cut that only drops trailing whitespace) when it loads.  Anything
else (another exception, a cut file that loads) is a problem, collected as text so one test
reports every failing case at once.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ml_backend.errors import FacePersonaError

EVERY_CUT_UP_TO = 64
"""Every truncation offset from 0 to this one is tried (headers and magic numbers live there)."""
EVERY_CUT_FROM_END = 32
"""Every truncation within this many bytes of the end is tried (a zip's directory, a text's last value)."""
SPREAD_CUTS = 40
"""Further truncation offsets, evenly spaced over the whole file."""
FLIPS = 8
"""Single-bit flips per file: the first sets the top bit of the middle byte (not UTF-8 in a text
file), the others are random."""


@dataclass(frozen=True)
class Damage:
    """One damaged copy: ``kind`` "cut" (the first ``offset`` bytes kept) or "flip" (a bit of byte ``offset``)."""

    kind: str
    offset: int
    data: bytes

    def __str__(self) -> str:
        return f"{self.kind} at byte {self.offset}"


def cut_offsets(size: int) -> list[int]:
    """Truncation offsets below ``size``: every one up to EVERY_CUT_UP_TO and within
    EVERY_CUT_FROM_END of the end, and SPREAD_CUTS evenly spaced ones."""
    spread = np.linspace(0, size - 1, SPREAD_CUTS).astype(int) if size else []
    start, end = range(min(size, EVERY_CUT_UP_TO + 1)), range(max(0, size - EVERY_CUT_FROM_END), size)
    return sorted({*start, *end, *(int(i) for i in spread)})


def damaged_copies(good: bytes, flips: int = FLIPS, seed: int = 0) -> Iterator[Damage]:
    """Truncations of ``good`` at :func:`cut_offsets`, then ``flips`` single-bit flips (see FLIPS)."""
    for offset in cut_offsets(len(good)):
        yield Damage("cut", offset, good[:offset])
    rng = np.random.default_rng(seed)
    for flip in range(flips if good else 0):
        data = bytearray(good)
        offset, bit = (
            (len(data) // 2, 7) if flip == 0 else (int(rng.integers(len(data))), int(rng.integers(8)))
        )
        data[offset] ^= 1 << bit
        yield Damage("flip", offset, bytes(data))


def whole_file_left(good: bytes, damage: Damage) -> bool:
    """Whether ``damage`` may leave a valid file: a flip, or a cut of trailing whitespace only."""
    return damage.kind == "flip" or not good[damage.offset :].strip()


def problem_with(
    load: Callable[[], object],
    damage: Damage,
    name: str,
    may_load: Callable[[Damage, object], bool],
) -> str | None:
    """None when ``load()`` behaves on ``damage`` (see the module docstring), else what went wrong."""
    try:
        result = load()
    except FacePersonaError as error:
        message = str(error)
        if name not in message:
            return f"{damage}: the message does not name {name}: {message}"
        if "\n" in message:
            return f"{damage}: the message spans several lines: {message!r}"
        return None
    except Exception as error:  # any other exception is the failure being looked for
        where = traceback.extract_tb(error.__traceback__)[-1]
        return f"{damage}: {type(error).__name__}: {error} (at {where.filename}:{where.lineno})"
    if not may_load(damage, result):
        return f"{damage}: loaded without an error"
    return None


def check_damaged(
    path: Path,
    load: Callable[[], object],
    *,
    name: str | None = None,
    flips: int = FLIPS,
    may_load: Callable[[Damage, object], bool] | None = None,
) -> list[str]:
    """Write each damaged copy of ``path`` over it, call ``load()``, and restore the good bytes.

    ``name`` is what the error must mention (default: the file's name); ``may_load(damage,
    result)`` says when loading is fine (default: :func:`whole_file_left`).  Returns the problems.
    """
    good = path.read_bytes()
    allowed = may_load or (lambda damage, _result: whole_file_left(good, damage))
    problems = []
    try:
        for damage in damaged_copies(good, flips):
            path.write_bytes(damage.data)
            problem = problem_with(load, damage, name or path.name, allowed)
            if problem:
                problems.append(f"{path.name} {problem}")
    finally:
        path.write_bytes(good)
    return problems
