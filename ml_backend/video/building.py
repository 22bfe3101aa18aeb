"""An analysis under construction: streamed beside the current one, checkpointed, swapped in whole.

``WORKDIR/.analysis-building/`` holds every per-frame array as a ``.partial`` stream plus the
JPEG crops.  Every :data:`CHECKPOINT_FRAMES` frames the streams are synced and
``checkpoint.json`` records the cache key and how many frames are complete, so an analysis
interrupted by Ctrl-C, a crash or ``kill -9`` resumes there (:meth:`Building.open` truncates
each stream back to that count).  :meth:`Building.commit` turns the folder into a new
``analysis-<id>/`` generation, points the manifest at it (atomic rename) and only then removes
the previous generation, so the previous analysis stays usable until the new one is complete.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from . import cache
from .crop_store import CROPS_NAME, JpegCropWriter

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "checkpoint.json"
CHECKPOINT_FORMAT = "facepersona.analysis_checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_FRAMES = 256
"""Frames between checkpoints; the face tracker also re-detects here, so a resumed analysis
sees exactly what an uninterrupted one sees."""
ROWS: dict[str, tuple[tuple[int, ...], type]] = {
    "frame_indices": ((), np.int64),
    "found": ((), np.bool_),
    "crop_matrices": ((2, 3), np.float64),
    "presence": ((), np.float32),
    "detector_score": ((), np.float32),
    "blur": ((), np.float32),
    "faces_detected": ((), np.int32),
    "face_extent": ((), np.float32),
}
"""Per-frame scalars streamed while analyzing; the first six become analysis.npz."""


@dataclass
class Counters:
    """Run statistics carried across a resume."""

    detections: int = 0
    mesh_runs: int = 0
    seconds: float = 0.0
    source_warnings: list[str] = field(default_factory=list)


def _read_checkpoint(folder: Path, key: dict[str, Any], every: int) -> tuple[int, Counters] | None:
    """(frames complete, counters) of a checkpoint for ``key`` taken every ``every`` frames in
    ``folder``, else None."""
    try:
        data = json.loads((folder / CHECKPOINT_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        return None
    if data.get("version") != CHECKPOINT_VERSION or data.get("key") != key or data.get("every") != every:
        return None
    try:
        count = int(data["frames"])
        counters = Counters(**data["counters"])
    except (KeyError, TypeError, ValueError):
        return None
    return (count, counters) if count > 0 else None


class Building:
    """The streams of an analysis in progress in ``WORKDIR/.analysis-building``."""

    def __init__(
        self, workdir: Path, key: dict[str, Any], every: int, count: int, counters: Counters
    ) -> None:
        self.workdir = workdir
        self.every = every
        self.folder = workdir / cache.BUILDING_NAME
        self.key = key
        self.resumed_frames = count
        self.counters = counters
        specs = {**cache.STREAMED, **ROWS}
        self.streams = {
            name: cache.NpyAppender(self.folder / f"{name}.npy", shape, dtype, resume_count=count)
            for name, (shape, dtype) in specs.items()
        }
        crops_end = int(self._last_row("crop_ends", count))
        self.crops = JpegCropWriter(self.folder / CROPS_NAME, resume_at=crops_end)

    @classmethod
    def open(cls, workdir: Path, key: dict[str, Any], every: int | None = None) -> Building:
        """Resume the building folder when its checkpoint has ``key``, else start it afresh.

        ``every``: frames between checkpoints (default CHECKPOINT_FRAMES)."""
        every = every or CHECKPOINT_FRAMES
        folder = workdir / cache.BUILDING_NAME
        found = _read_checkpoint(folder, key, every)
        if found is not None:
            try:
                return cls(workdir, key, every, *found)
            except (OSError, FormatError, ValueError) as error:
                log.warning(
                    "the interrupted analysis in %s cannot be resumed (%s); starting over", folder, error
                )
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        return cls(workdir, key, every, 0, Counters())

    def _last_row(self, name: str, count: int) -> int:
        """The value of stream ``name`` at item ``count - 1`` (0 when nothing is written)."""
        if count == 0:
            return 0
        stream = self.streams[name]
        stream.file.flush()
        with open(stream.partial, "rb") as handle:
            handle.seek(cache.NPY_HEADER_BYTES + (count - 1) * stream.item_bytes)
            raw = handle.read(stream.item_bytes)
        if len(raw) != stream.item_bytes:
            raise FormatError(f"{stream.partial}: shorter than its checkpoint")
        return int(np.frombuffer(raw, stream.dtype)[0])

    @property
    def count(self) -> int:
        return self.streams["frame_indices"].count

    def last_frame(self) -> int | None:
        """The source frame number of the last complete frame, or None."""
        return self._last_row("frame_indices", self.count) if self.count else None

    def checkpoint(self) -> None:
        """Sync every stream and record the complete frame count (and the counters)."""
        for stream in self.streams.values():
            stream.flush()
        self.crops.flush()
        payload = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "key": self.key,
            "frames": self.count,
            "every": self.every,
            "counters": self.counters.__dict__,
        }
        cache.write_json_atomic(self.folder / CHECKPOINT_NAME, payload)

    def crop_landmarks(self) -> np.ndarray:
        """The crop landmarks so far, memory-mapped (T, 468, 2) (flushes the stream)."""
        return self.memmap("crop_landmarks")

    def memmap(self, name: str) -> np.ndarray:
        """Stream ``name`` so far, memory-mapped read-only (flushes it)."""
        stream = self.streams[name]
        stream.file.flush()
        shape = (stream.count, *stream.item_shape)
        if stream.count == 0:
            return np.zeros(shape, stream.dtype)
        return np.memmap(
            stream.partial, dtype=stream.dtype, mode="r", offset=cache.NPY_HEADER_BYTES, shape=shape
        )

    def rows(self) -> dict[str, np.ndarray]:
        """Every per-frame row so far as an in-memory array (T, ...)."""
        return {name: np.array(self.memmap(name)) for name in ROWS}

    def close_files(self) -> None:
        """Close the streams and keep everything for a resume (after an interrupt or a crash)."""
        for stream in self.streams.values():
            if not stream.file.closed:
                stream.file.close()
        self.crops.close()

    def discard(self) -> None:
        """Close and remove the building folder (the analysis failed for good)."""
        self.close_files()
        shutil.rmtree(self.folder, ignore_errors=True)

    def commit(self, arrays: dict[str, np.ndarray], manifest: dict[str, Any]) -> Path:
        """Finish the streams, swap the new generation in, remove the old; returns its folder."""
        for name in ROWS:
            self.streams.pop(name).abort()
        for stream in self.streams.values():
            stream.close()
        self.crops.close()
        cache.write_arrays(self.folder, arrays)
        (self.folder / CHECKPOINT_NAME).unlink(missing_ok=True)
        name = f"{cache.DATA_PREFIX}{uuid.uuid4().hex[:12]}"
        os.replace(self.folder, self.workdir / name)
        cache.write_json_atomic(self.workdir / cache.MANIFEST_NAME, {**manifest, "data": name})
        remove_unreferenced(self.workdir)
        return self.workdir / name


def remove_unreferenced(workdir: Path) -> list[Path]:
    """Delete ``analysis-*`` folders the manifest does not name (left by an interrupted swap),
    and the loose files of the version-2 layout; returns what was removed."""
    manifest = cache.read_manifest(workdir)
    keep = manifest.get("data") if manifest else None
    removed = []
    for path in workdir.glob(f"{cache.DATA_PREFIX}*"):
        if path.is_dir() and path.name != keep:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    for name in LEGACY_FILES:
        for path in workdir.glob(name):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


LEGACY_FILES = (
    "analysis.npz",
    "analysis.npz.partial.npz",
    "landmarks.npy*",
    "landmarks_z.npy*",
    "crop_landmarks.npy*",
    "iris.npy*",
    "crops.npy*",
    "parsing.npy*",
    "analysis.json.partial",
)
"""Files an older (version 2) analysis kept at the top of the work folder."""
