"""Import and export of Live Link Face CSV takes (Epic's iPhone app) as :class:`~ml_backend.formats.motion.Motion`.

Layout of a take, as written by the app (header row of real captures, reproduced by
several open importers, e.g. the PyLiveLinkFace-based Blender add-ons)::

    Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,HeadRoll,
    LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll
    14:03:52:28.207,61,0.0123,...

* 52 PascalCase ARKit columns in the app's order, which differs from Apple's list
  in two places (``JawRight`` before ``JawLeft``, ``MouthRight`` before
  ``MouthLeft``); then the 9 head/eye channels (61 channels, the count in column 2).
* ``Timecode`` is ``HH:MM:SS:FF.fff``: FF counts frames within the second at the
  timecode rate (the capture rate, 60 by default), ``.fff`` is the sub-frame fraction.
* Head and eye angles are in radians (values seen in captures stay within +-pi/2; the
  open Maya importer keys them as angular curves, whose internal unit is radians).
  Epic documents neither unit nor sign; see :func:`rotation_from_livelink`.

Reading is tolerant: columns in any order and any letter case, the fractional
timecode part optional, unknown columns ignored (reported), missing ARKit columns
reported and left out of the motion, missing head columns read as zero, shape-key
weights outside [0, 1] clamped (reported).  Timecodes: :mod:`.livelink_timecode`.
"""

from __future__ import annotations

import csv
import io
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import FacePersonaError, FormatError, InputError
from ..model.arkit import ARKIT_52, LIVE_LINK_HEAD_EYE_CHANNELS, pascal_case
from .livelink_timecode import DEFAULT_FPS, STANDARD_RATES, format_timecode, frames_and_rate
from .motion import SH_COEFFS, WEIGHT_MAX, WEIGHT_MIN, Motion
from .npzio import atomic_write

logger = logging.getLogger(__name__)

_APP_SWAPS = {
    "jawLeft": "jawRight",
    "jawRight": "jawLeft",
    "mouthLeft": "mouthRight",
    "mouthRight": "mouthLeft",
}
LIVE_LINK_BLENDSHAPES: tuple[str, ...] = tuple(_APP_SWAPS.get(n, n) for n in ARKIT_52)
"""The 52 ARKit names (camelCase) in the column order Live Link Face writes."""

TIMECODE_COLUMN = "Timecode"
COUNT_COLUMN = "BlendShapeCount"
HEADER: tuple[str, ...] = (
    TIMECODE_COLUMN,
    COUNT_COLUMN,
    *(pascal_case(n) for n in LIVE_LINK_BLENDSHAPES),
    *LIVE_LINK_HEAD_EYE_CHANNELS,
)
"""The header :func:`write_csv` writes (63 columns; 61 channels)."""

CHANNEL_COUNT = len(LIVE_LINK_BLENDSHAPES) + len(LIVE_LINK_HEAD_EYE_CHANNELS)

LISTED_NAMES = 10
"""Longest list of column or channel names a warning spells out; more are counted, not listed."""

WEIGHT_LOW = 0.0
WEIGHT_HIGH = 1.0
"""Shape-key weights are clamped to [WEIGHT_LOW, WEIGHT_HIGH] on import (with a warning); values
beyond Motion's [WEIGHT_MIN, WEIGHT_MAX] are refused as corrupt data."""

__all__ = [
    "CHANNEL_COUNT",
    "DEFAULT_FPS",
    "HEADER",
    "LIVE_LINK_BLENDSHAPES",
    "STANDARD_RATES",
    "format_timecode",
    "livelink_from_rotation",
    "read_csv",
    "rotation_from_livelink",
    "write_csv",
]


def name_list(names: Sequence[str], limit: int = LISTED_NAMES) -> str:
    """``names`` joined by commas, at most ``limit`` of them: ``"A, B, C"`` or ``"A, B, ... (9,937 in all)"``."""
    if len(names) <= limit:
        return ", ".join(names)
    return f"{', '.join(names[:limit])}, ... ({len(names):,} in all)"


def rotation_from_livelink(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Live Link head (or eye) angles -> ``(T, 3)`` Blender 'XYZ' Euler radians (Motion convention).

    ARKit's face frame has +X toward the subject's left, +Y up and +Z out of the face;
    the template/Blender frame has the same X, Z up and the face looking down -Y, so
    ARKit (x, y, z) = Blender (x, -z, y).  With Live Link's pitch about ARKit X, yaw
    about ARKit Y and roll about ARKit Z (right-handed), this gives
    ``rx = pitch``, ``ry = -roll``, ``rz = yaw``.  The map is per component (exact
    for single-axis motion, first-order for combined rotations) and exactly invertible
    by :func:`livelink_from_rotation`.
    """
    return np.stack([np.asarray(pitch), -np.asarray(roll), np.asarray(yaw)], axis=-1).astype(np.float32)


def livelink_from_rotation(rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`rotation_from_livelink`: ``(..., 3)`` -> ``(yaw, pitch, roll)`` radians."""
    r = np.asarray(rotation, dtype=np.float32)
    return r[..., 2], r[..., 0], -r[..., 1]


def _format_value(value: float) -> str:
    """Shortest decimal that reads back to the same float32 (no exponent)."""
    text = np.format_float_positional(np.float32(value), unique=True, trim="-")
    return "0" if text == "-0" else text


def _read_rows(path: Path, warnings: list[str]) -> list[list[str]]:
    """The CSV's non-blank rows; warns when the last row has no line end (the file may be cut short)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise FormatError(f"{path}: not a UTF-8 text CSV ({error}); export the take again") from None
    except OSError as error:
        raise InputError(f"cannot read {path}: {error}") from None
    try:
        rows = [row for row in csv.reader(io.StringIO(text)) if any(cell.strip() for cell in row)]
    except csv.Error as error:
        raise FormatError(f"{path}: malformed CSV ({error})") from None
    if not rows:
        raise FormatError(f"{path}: the file is empty; expected a Live Link Face CSV with a header row")
    if len(rows) > 1 and not text.endswith(("\n", "\r")):
        warnings.append(
            f"the last row (row {len(rows)}) has no line end, so the file may be cut short; check its "
            "values or export the take again"
        )
    return rows


class _Table:
    """A Live Link CSV's cells: ``header``, ``body`` rows, lower-cased column index, checked shape."""

    def __init__(self, target: Path, warnings: list[str]) -> None:
        self.label = str(target)
        rows = _read_rows(target, warnings)
        self.header = [cell.strip() for cell in rows[0]]
        self.body = rows[1:]
        if not self.body:
            raise FormatError(f"{self.label}: header only, no frames; record a take with at least one frame")
        self.columns: dict[str, int] = {}
        for index, name in enumerate(self.header):
            if name.lower() in self.columns:
                raise FormatError(f"{self.label}: column {name!r} appears twice; remove the duplicate")
            self.columns[name.lower()] = index
        if TIMECODE_COLUMN.lower() not in self.columns:
            raise FormatError(f"{self.label}: no 'Timecode' column; this is not a Live Link Face CSV")
        for row_number, row in enumerate(self.body, start=2):
            if len(row) != len(self.header):
                raise FormatError(
                    f"{self.label}: row {row_number} has {len(row)} cells, the header has {len(self.header)}; "
                    "the file is truncated or damaged"
                )

    def column(self, name: str) -> np.ndarray | None:
        """The named column as finite floats ``(T,)``, or None when the take lacks it."""
        index = self.columns.get(name.lower())
        if index is None:
            return None
        values = np.empty(len(self.body))
        for row_number, row in enumerate(self.body, start=2):
            try:
                values[row_number - 2] = float(row[index])
            except ValueError:
                raise FormatError(
                    f"{self.label}: row {row_number}, column {self.header[index]!r}: {row[index]!r} is not a number"
                ) from None
        if not np.all(np.isfinite(values)):
            raise FormatError(f"{self.label}: column {self.header[index]!r} holds NaN or infinite values")
        return values


def _blendshapes(table: _Table, warnings: list[str]) -> tuple[list[str], np.ndarray]:
    """The ARKit channels present (ARKit order) and their weights ``(T, K)``."""
    names = [n for n in ARKIT_52 if n.lower() in table.columns]
    missing = [pascal_case(n) for n in ARKIT_52 if n.lower() not in table.columns]
    if missing:
        warnings.append(
            f"{len(missing)} ARKit column(s) missing, left out of the motion: {', '.join(missing)}"
        )
    known = {n.lower() for n in ARKIT_52} | {n.lower() for n in LIVE_LINK_HEAD_EYE_CHANNELS}
    known |= {TIMECODE_COLUMN.lower(), COUNT_COLUMN.lower()}
    extra = [h for h in table.header if h.lower() not in known]
    if extra:
        warnings.append(f"ignored {len(extra):,} unknown column(s), e.g. {name_list(extra)}")
    weights = np.stack([table.column(n) for n in names], axis=1) if names else np.zeros((len(table.body), 0))
    return names, _clamped(weights, table.label, warnings)


def _clamped(weights: np.ndarray, label: str, warnings: list[str]) -> np.ndarray:
    """``weights`` clamped to [WEIGHT_LOW, WEIGHT_HIGH], with a warning that counts the values moved.

    Values beyond Motion's [WEIGHT_MIN, WEIGHT_MAX] are left for Motion to refuse as corrupt.
    """
    sane = (weights >= WEIGHT_MIN) & (weights <= WEIGHT_MAX)
    outside = sane & ((weights < WEIGHT_LOW) | (weights > WEIGHT_HIGH))
    count = int(outside.sum())
    if not count:
        return weights
    low, high = float(weights[outside].min()), float(weights[outside].max())
    warnings.append(
        f"{count:,} value(s) outside {WEIGHT_LOW:g}..{WEIGHT_HIGH:g} in {Path(label).name} were clamped "
        f"(they ranged over {low:.3g}..{high:.3g})"
    )
    return np.where(sane, np.clip(weights, WEIGHT_LOW, WEIGHT_HIGH), weights)


def _head_and_eyes(table: _Table, warnings: list[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """Head rotation ``(T, 3)`` and, when any eye column is there, eye rotations ``(T, 2, 3)``."""
    pose: dict[str, np.ndarray] = {}
    absent = []
    for name in LIVE_LINK_HEAD_EYE_CHANNELS:
        values = table.column(name)
        if values is None:
            absent.append(name)
            values = np.zeros(len(table.body))
        pose[name] = values
    if absent:
        warnings.append(f"head/eye column(s) missing, read as 0: {', '.join(absent)}")
    rotation = rotation_from_livelink(pose["HeadYaw"], pose["HeadPitch"], pose["HeadRoll"])
    if all(n in absent for n in LIVE_LINK_HEAD_EYE_CHANNELS[3:]):
        return rotation, None
    eyes = [
        rotation_from_livelink(pose[f"{side}EyeYaw"], pose[f"{side}EyePitch"], pose[f"{side}EyeRoll"])
        for side in ("Left", "Right")
    ]
    return rotation, np.stack(eyes, axis=1)


def read_csv(
    path: str | os.PathLike[str], fps: float | None = None, warnings_out: list[str] | None = None
) -> Motion:
    """Read a Live Link Face CSV take as a Motion (radians, Motion's Euler convention).

    ``fps``: capture rate; when None it is inferred from the timecodes (the smallest
    standard rate above the largest FF seen; 60 for takes under a second).  Warnings
    (ignored/missing columns, clamped weights, assumptions) are appended to ``warnings_out``
    when it is given (the caller shows them), and logged otherwise, so each is shown once.
    Shape-key weights are clamped to [0, 1].  The motion holds only the ARKit channels
    present, in ARKit order; ``frames`` count from the first row's timecode; translation
    and SH are zero; ``eye_rotation`` is filled when any eye column is present.
    """
    target = Path(path)
    if not target.is_file():
        raise InputError(f"Live Link CSV {target} does not exist; check the path")
    warnings: list[str] = []
    table = _Table(target, warnings)
    names, weights = _blendshapes(table, warnings)
    rotation, eye_rotation = _head_and_eyes(table, warnings)
    cells = [row[table.columns[TIMECODE_COLUMN.lower()]] for row in table.body]
    frames, rate = frames_and_rate(cells, table.label, fps, warnings)
    frame_count = len(table.body)
    try:
        motion = Motion(
            names=tuple(names),
            weights=weights,
            rotation=rotation,
            translation=np.zeros((frame_count, 3), np.float32),
            sh=np.zeros((frame_count, SH_COEFFS), np.float32),
            fps=rate,
            frames=frames,
            eye_rotation=eye_rotation,
        )
    except FacePersonaError as error:
        raise FormatError(f"{table.label}: invalid take: {error}") from None
    if warnings_out is not None:
        warnings_out.extend(warnings)
    else:
        for message in warnings:
            logger.warning("%s: %s", table.label, message)
    return motion


def write_csv(motion: Motion, path: str | os.PathLike[str], start_frame: int = 0) -> list[str]:
    """Write ``motion`` as a Live Link Face CSV (atomically); returns the warnings (the caller
    shows them; they are not logged here, so each is printed once).

    Channels are matched to ARKit names ignoring case (``EyeBlinkLeft`` = ``eyeBlinkLeft``);
    others are dropped (listed in the warnings), absent ARKit channels are written as 0.
    Timecodes are ``start_frame + motion.frames`` at the integer rate ``round(fps)``
    (non-drop-frame, sub-frame 0).  Translation and SH have no column and are dropped.
    """
    if not isinstance(motion, Motion):
        raise InputError(f"write_csv() takes a Motion, got {type(motion).__name__}")
    if isinstance(start_frame, bool) or not isinstance(start_frame, int) or start_frame < 0:
        raise InputError(f"start_frame must be an integer >= 0, got {start_frame!r}")
    if motion.frames[0] + start_frame < 0:
        raise InputError("frames + start_frame must be >= 0 to form a timecode; raise start_frame")
    warnings: list[str] = []
    lookup = {n.lower(): n for n in ARKIT_52}
    source: dict[str, int] = {}
    dropped = []
    for index, name in enumerate(motion.names):
        arkit = lookup.get(name.lower())
        if arkit is None or arkit in source:
            dropped.append(name)
        else:
            source[arkit] = index
    if dropped:
        warnings.append(
            f"dropped {len(dropped):,} channel(s) that are not ARKit blendshapes: {name_list(dropped)}"
        )
    absent = [n for n in ARKIT_52 if n not in source]
    if absent:
        warnings.append(
            f"{len(absent)} ARKit channel(s) not in the motion, written as 0: {', '.join(absent)}"
        )
    if np.any(motion.translation != 0):
        warnings.append("head translation has no Live Link column and was dropped")
    if np.any(motion.sh != 0):
        warnings.append("SH lighting has no Live Link column and was dropped")
    timecode_rate = max(1, round(motion.fps))
    if abs(timecode_rate - motion.fps) > 1e-6:
        warnings.append(
            f"fps {motion.fps:g} written as {timecode_rate} fps non-drop timecode; read back with fps={motion.fps:g}"
        )

    frame_count = motion.num_frames
    zeros = np.zeros(frame_count, np.float32)
    head_yaw, head_pitch, head_roll = livelink_from_rotation(motion.rotation)
    pose_columns = [head_yaw, head_pitch, head_roll]
    if motion.eye_rotation is not None:
        for side in range(2):
            pose_columns.extend(livelink_from_rotation(motion.eye_rotation[:, side]))
    else:
        pose_columns.extend([zeros] * 6)
    blend_columns = [motion.weights[:, source[n]] if n in source else zeros for n in LIVE_LINK_BLENDSHAPES]
    table = np.stack(blend_columns + pose_columns, axis=1)

    lines = [",".join(HEADER)]
    for t in range(frame_count):
        cells = [format_timecode(int(motion.frames[t]) + start_frame, timecode_rate), str(CHANNEL_COUNT)]
        cells.extend(_format_value(v) for v in table[t])
        lines.append(",".join(cells))
    payload = ("\n".join(lines) + "\n").encode("utf-8")

    def write(handle: BinaryIO) -> None:
        handle.write(payload)

    atomic_write(path, write)
    return warnings
