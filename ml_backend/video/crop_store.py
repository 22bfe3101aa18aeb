"""Aligned face crops stored as JPEG frames, read back through an array-like view.

A raw ``(T, 224, 224, 3)`` uint8 array costs 150 KB a frame: 2.7 GB for a 10-minute take.  The
analysis stores each crop as a JPEG (full-resolution chroma, quality :data:`JPEG_QUALITY`,
about 20-30 KB) appended to ``crops.jpgs``; ``crop_ends.npy`` (streamed like the other per-frame
arrays) holds each frame's end offset in it.  :class:`JpegCrops` decodes frames on access and
answers ``shape``, ``len``, integer, slice and index-array indexing like the array it replaces.

:class:`ParsingMaps` does the same for the parsing maps, which are a pure function of the crop
landmarks (:func:`ml_backend.video.parsing.parsing_map`) and so are drawn on access instead of
being stored.
"""

from __future__ import annotations

import abc
import os
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np

from ..errors import FormatError, InputError
from ..model.camera import CROP_SIZE
from .parsing import parsing_map

JPEG_QUALITY = 95
"""cv2 JPEG quality of the stored crops (mean absolute error about 1 grey level of 255)."""
CROPS_NAME = "crops.jpgs"
"""Concatenated JPEG crops inside an analysis data folder."""
CROP_SHAPE = (CROP_SIZE, CROP_SIZE, 3)
_ENCODE_PARAMS = [
    cv2.IMWRITE_JPEG_QUALITY,
    JPEG_QUALITY,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
]


def encode_crop(crop: np.ndarray) -> bytes:
    """One RGB crop ``(224, 224, 3)`` uint8 -> JPEG bytes."""
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(crop[..., ::-1]), _ENCODE_PARAMS)
    if not ok:
        raise FormatError("OpenCV could not JPEG-encode a face crop")
    return data.tobytes()


class JpegCropWriter:
    """Append JPEG crops to ``path``; :meth:`append` returns the file's new end offset."""

    def __init__(self, path: Path, resume_at: int = 0) -> None:
        self.path = path
        mode = "r+b" if resume_at and path.exists() else "wb"
        self.file: BinaryIO = open(path, mode)  # noqa: SIM115 (closed in close)
        self.file.truncate(resume_at)
        self.file.seek(resume_at)
        self.end = resume_at

    def append(self, crop: np.ndarray) -> int:
        data = encode_crop(crop)
        self.file.write(data)
        self.end += len(data)
        return self.end

    def flush(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def _positions(key: object, count: int) -> tuple[np.ndarray, bool]:
    """Indices a ``key`` selects from ``count`` frames, and whether it was a single integer."""
    if isinstance(key, int | np.integer):
        index = int(key)
        if not -count <= index < count:
            raise IndexError(f"frame {index} out of range for {count} frames")
        return np.array([index % count]), True
    if isinstance(key, slice):
        return np.arange(count)[key], False
    array = np.asarray(key)
    if array.dtype == bool:
        return np.flatnonzero(array), False
    return np.arange(count)[array.astype(np.int64)], False


class FrameView(abc.ABC):
    """A read-only uint8 array of ``shape`` (T, ...) whose frames are made on access by
    :meth:`_frame`: ``len``, integer, slice, boolean and index-array indexing, ``np.asarray``
    and ``astype`` answer as the stored array would."""

    dtype = np.dtype(np.uint8)
    shape: tuple[int, ...]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    @abc.abstractmethod
    def _frame(self, position: int) -> np.ndarray:
        """Frame ``position`` as a ``shape[1:]`` uint8 array."""

    def __getitem__(self, key: object) -> np.ndarray:
        positions, single = _positions(key, len(self))
        out = np.empty((len(positions), *self.shape[1:]), self.dtype)
        for row, position in enumerate(positions):
            out[row] = self._frame(int(position))
        return out[0] if single else out

    def __array__(self, dtype: np.dtype | None = None, copy: bool | None = None) -> np.ndarray:
        array = self[:]
        return array if dtype is None else array.astype(dtype)

    def astype(self, dtype: np.dtype | type) -> np.ndarray:
        """Every frame as an array of ``dtype``."""
        return self[:].astype(dtype)


class JpegCrops(FrameView):
    """Read-only ``(T, 224, 224, 3)`` uint8 view of ``crops.jpgs`` (frames decoded on access)."""

    def __init__(self, path: Path, ends: np.ndarray) -> None:
        self.path = path
        self.ends = np.asarray(ends, dtype=np.int64)
        self.starts = np.concatenate([[0], self.ends[:-1]]).astype(np.int64)
        try:
            # Held open, so a newer analysis swapped into the work folder cannot pull the file
            # away from a job still reading this one.
            self._fd = os.open(path, os.O_RDONLY)
        except OSError as error:
            raise FormatError(f"{path}: cannot read ({error.strerror})") from None
        size = os.fstat(self._fd).st_size
        if len(self.ends) and (size < self.ends[-1] or np.any(np.diff(self.ends) < 0) or self.ends[0] < 0):
            os.close(self._fd)
            self._fd = None
            raise FormatError(
                f"{path}: {size} bytes, shorter than crop_ends.npy beside it says ({int(self.ends[-1])}) "
                "or that index is damaged"
            )
        self.shape = (len(self.ends), *CROP_SHAPE)

    def __del__(self) -> None:
        fd = getattr(self, "_fd", None)
        if fd is not None:
            os.close(fd)

    def _frame(self, position: int) -> np.ndarray:
        start, end = int(self.starts[position]), int(self.ends[position])
        if end == start:
            return np.zeros(CROP_SHAPE, np.uint8)  # a frame without a face
        data = np.frombuffer(os.pread(self._fd, end - start, start), np.uint8)
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape != CROP_SHAPE:
            raise FormatError(f"{self.path}: frame {position} cannot be decoded; the analysis is damaged")
        return bgr[..., ::-1]


class RemovedCrops(FrameView):
    """The crops of an analysis whose crops ``facepersona clean --crops`` removed: the shape is
    known, reading any frame raises InputError with the fix."""

    def __init__(self, workdir: Path, count: int) -> None:
        self.workdir = workdir
        self.shape = (count, *CROP_SHAPE)

    def _frame(self, position: int) -> np.ndarray:
        raise InputError(
            f"{self.workdir}: its face crops were removed by `facepersona clean --crops`; run "
            "`facepersona analyze` on the same input into this folder again to personalize or track"
        )

    def __getitem__(self, key: object) -> np.ndarray:
        return self._frame(0)  # refuses even a selection of no frames


class ParsingMaps(FrameView):
    """Read-only ``(T, 224, 224)`` uint8 parsing maps drawn on access from crop landmarks (T, 468, 2)."""

    def __init__(self, crop_landmarks: np.ndarray) -> None:
        self.crop_landmarks = crop_landmarks
        self.shape = (len(crop_landmarks), CROP_SIZE, CROP_SIZE)

    def _frame(self, position: int) -> np.ndarray:
        return parsing_map(self.crop_landmarks[position])
