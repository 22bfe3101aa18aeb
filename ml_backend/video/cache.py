"""The analysis cache in a work directory: a versioned JSON manifest plus numpy arrays.

Layout of ``WORKDIR/``::

    analysis.json         manifest: format, version, cache key, source info, warnings, selection,
                          and ``data``: the name of the data folder it describes
    analysis-<id>/        one complete analysis (a "generation"):
        analysis.npz        small per-frame arrays (allow_pickle=False), see ARRAY_SHAPES
        landmarks.npy       (T, 468, 2) float32 source px      \
        landmarks_z.npy     (T, 468) float32                    |  streamed, see STREAMED
        crop_landmarks.npy  (T, 468, 2) float32 crop px         |
        iris.npy            (T, 2, 5, 2) float32 source px      |
        crop_ends.npy       (T,) int64 end offsets in crops.jpgs/
        crops.jpgs          the aligned crops as JPEG frames (crop_store)
    .analysis-building/   an analysis in progress: the same files as ``.partial`` streams, the
                          per-frame rows and ``checkpoint.json`` (see ml_backend.video.resume)

A work folder is a transaction.  An analysis is built in ``.analysis-building/``; when it is
complete the folder is renamed to a fresh ``analysis-<id>/`` and only then does the manifest,
written to a temporary name and renamed, point at it; the previous generation is removed last.
An interrupt at any moment therefore leaves either the previous analysis or the new one, never
a mixture, and ``analyze`` resumes the building folder from its last checkpoint.  Parsing maps
are drawn from the crop landmarks on access (crop_store.ParsingMaps).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..errors import FormatError, InputError
from ..formats.npzio import ZIP_READ_ERRORS
from .crop_store import CROPS_NAME, JpegCrops, ParsingMaps, RemovedCrops

ANALYSIS_FORMAT = "facepersona.analysis"
ANALYSIS_VERSION = 3
MANIFEST_NAME = "analysis.json"
ARRAYS_NAME = "analysis.npz"
DATA_PREFIX = "analysis-"
"""Name prefix of a complete analysis's data folder (a generation)."""
BUILDING_NAME = ".analysis-building"
"""The data folder of an analysis in progress."""
STREAMED: dict[str, tuple[tuple[int, ...], type]] = {
    "landmarks": ((468, 2), np.float32),
    "landmarks_z": ((468,), np.float32),
    "crop_landmarks": ((468, 2), np.float32),
    "iris": ((2, 5, 2), np.float32),
    "crop_ends": ((), np.int64),
}
"""Per-frame arrays streamed to ``<name>.npy``: item shape and dtype."""
CROP_BYTES_PER_FRAME = 32_000
"""Upper estimate of one stored JPEG crop (crop_store), for the free-space check."""
NPY_HEADER_BYTES = 128
"""Fixed .npy header length so the frame count can be rewritten in place."""
FINGERPRINT_CHUNK = 1 << 20
"""Bytes hashed at the start and at the end of an input file for the cache key."""
RERUN_HINT = "delete the work directory (or pass --force) and run `facepersona analyze` again"

ARRAY_SHAPES: dict[str, tuple[str, ...]] = {
    "frame_indices": ("T",),
    "found": ("T",),
    "crop_matrices": ("T", "2", "3"),
    "presence": ("T",),
    "detector_score": ("T",),
    "blur": ("T",),
    "quality": ("T",),
    "face_extent": ("T",),
    "view_angles": ("T", "2"),
    "selected": ("K",),
}
"""Arrays of analysis.npz and their shapes (T frames analyzed, K selected)."""


@dataclass
class Analysis:
    """A loaded analysis.  Pixel arrays are in source-frame pixels unless named ``crop_``.

    * ``frame_indices (T,)`` int64 source frame numbers; ``found (T,)`` bool.
    * ``landmarks (T, 468, 2)`` float32 source px (NaN where no face); ``landmarks_z (T, 468)``.
    * ``crop_matrices (T, 2, 3)`` float64 source px -> crop px (NaN where no face).
    * ``iris (T, 2, 5, 2)`` float32 source px: [subject's right, left eye] x [center, 4 contour
      points]; NaN unless analyzed with ``iris=True``.
    * ``crop_landmarks (T, 468, 2)`` float32 crop px; ``crops (T, 224, 224, 3)`` uint8 and
      ``parsing (T, 224, 224)`` uint8 Region ids (memory-mapped, zeros where no face).
    * ``presence``, ``detector_score`` (NaN on tracked frames), ``blur`` (Laplacian variance),
      ``quality`` in [0, 1], ``face_extent`` px (crops.face_frame; NaN where no face), all (T,).
    * ``view_angles (T, 2)`` float32 [yaw, pitch] degrees of the face in the crop camera
      (head_pose.view_angles; NaN where no face).
    * ``selected (K,)`` source frame numbers chosen for personalization.
    * ``fps`` (0 for image folders), ``source_size`` (width, height), ``mirrored``.
    """

    workdir: Path
    data_dir: Path
    manifest: dict[str, Any]
    frame_indices: np.ndarray
    found: np.ndarray
    landmarks: np.ndarray
    landmarks_z: np.ndarray
    crop_matrices: np.ndarray
    crop_landmarks: np.ndarray
    iris: np.ndarray
    presence: np.ndarray
    detector_score: np.ndarray
    blur: np.ndarray
    quality: np.ndarray
    face_extent: np.ndarray
    view_angles: np.ndarray
    selected: np.ndarray
    crop_ends: np.ndarray
    crops: JpegCrops | RemovedCrops
    parsing: ParsingMaps
    warnings: list[str] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return float(self.manifest["source"]["fps"])

    @property
    def source_size(self) -> tuple[int, int]:
        width, height = self.manifest["source"]["size"]
        return int(width), int(height)

    @property
    def mirrored(self) -> bool:
        return bool(self.manifest["options"]["mirrored"])

    @property
    def selected_positions(self) -> np.ndarray:
        """Positions (K,) of the selected frames in the T analyzed frames."""
        return np.searchsorted(self.frame_indices, self.selected)

    def source_frames(self, frames: Sequence[int]) -> dict[int, np.ndarray]:
        """Source frames ``frames`` of the analyzed input, decoded again: index -> RGB uint8
        ``(H, W, 3)`` (frames the input no longer yields are absent)."""
        from .frames import parse_frame_spec
        from .sources import open_source

        path = Path(self.manifest["key"]["input"]["path"])
        if not path.exists():
            raise InputError(f"{path}: the analyzed input is gone; restore it or analyze the video again")
        wanted = sorted({int(f) for f in frames})
        return {
            index: rgb
            for index, rgb in open_source(path).frames(parse_frame_spec(wanted))
            if rgb is not None and index in wanted
        }


def _npy_header(shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    """A version-1.0 .npy header padded to exactly NPY_HEADER_BYTES."""
    text = repr(
        {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": shape}
    )
    prefix = b"\x93NUMPY\x01\x00"
    body_len = NPY_HEADER_BYTES - len(prefix) - 2
    body = text.encode("latin1").ljust(body_len - 1) + b"\n"
    if len(body) != body_len:
        raise FormatError(f"npy header for shape {shape} does not fit {NPY_HEADER_BYTES} bytes")
    return prefix + body_len.to_bytes(2, "little") + body


class NpyAppender:
    """Stream equally shaped items into ``path`` (.npy) without holding them; atomic on close.

    Items go to ``<path>.partial``; ``resume_count`` reopens an existing partial file and keeps
    its first ``resume_count`` items (an interrupted analysis resumed from a checkpoint).
    """

    def __init__(
        self, path: Path, item_shape: tuple[int, ...], dtype: np.dtype, resume_count: int = 0
    ) -> None:
        self.path = path
        self.partial = path.with_name(path.name + ".partial")
        self.item_shape = item_shape
        self.dtype = np.dtype(dtype)
        self.item_bytes = int(np.prod(item_shape, dtype=np.int64)) * self.dtype.itemsize
        self.count = resume_count
        if resume_count:
            self.file: BinaryIO = open(self.partial, "r+b")  # noqa: SIM115 (closed in close/abort)
            self.file.truncate(NPY_HEADER_BYTES + resume_count * self.item_bytes)
            self.file.seek(0, os.SEEK_END)
        else:
            self.file = open(self.partial, "wb")  # noqa: SIM115 (closed in close/abort)
            self.file.write(_npy_header((0, *item_shape), self.dtype))

    def append(self, item: np.ndarray) -> None:
        item = np.asarray(item)
        if item.shape != self.item_shape:
            raise FormatError(f"{self.path.name}: item shape {item.shape} != {self.item_shape}")
        self.file.write(np.ascontiguousarray(item, dtype=self.dtype).tobytes())
        self.count += 1

    def flush(self) -> None:
        """Push the items so far to disk (a checkpoint may then name their count)."""
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        """Write the final count into the header and rename into place."""
        self.file.seek(0)
        self.file.write(_npy_header((self.count, *self.item_shape), self.dtype))
        self.file.close()
        os.replace(self.partial, self.path)

    def abort(self) -> None:
        self.file.close()
        self.partial.unlink(missing_ok=True)


def input_fingerprint(path: Path) -> dict[str, Any]:
    """Cache-key part for an input: names, sizes and mtimes; for a single file also a hash of its
    first and last MiB (a folder's images are not read, so keying a long image sequence is cheap)."""
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    entries = []
    for file in files:
        stat = file.stat()
        entries.append([file.name, stat.st_size, stat.st_mtime_ns])
    key: dict[str, Any] = {"path": str(path.resolve()), "files": entries}
    if not path.is_dir():
        digest = hashlib.sha256()
        with open(path, "rb") as handle:
            digest.update(handle.read(FINGERPRINT_CHUNK))
            if entries[0][1] > 2 * FINGERPRINT_CHUNK:
                handle.seek(-FINGERPRINT_CHUNK, os.SEEK_END)
                digest.update(handle.read(FINGERPRINT_CHUNK))
        key["sha256_ends"] = digest.hexdigest()
    return key


def write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
    """``payload`` as JSON at ``path``: written to a temporary name, synced, renamed."""
    partial = path.with_name(path.name + ".partial")
    with open(partial, "w") as handle:
        handle.write(json.dumps(payload, indent=2) + "\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(partial, path)


def write_arrays(data_dir: Path, arrays: dict[str, np.ndarray]) -> None:
    """analysis.npz (uncompressed; small per-frame arrays), atomically."""
    missing = set(ARRAY_SHAPES) - set(arrays)
    if missing:
        raise FormatError(f"analysis arrays missing: {sorted(missing)}")
    partial = data_dir / (ARRAYS_NAME + ".partial.npz")
    np.savez(partial, **arrays)
    os.replace(partial, data_dir / ARRAYS_NAME)


def read_manifest(workdir: Path) -> dict[str, Any] | None:
    """The manifest if present and of this format/version, else None (no error)."""
    try:
        data = json.loads((workdir / MANIFEST_NAME).read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict):
        return None
    if data.get("format") != ANALYSIS_FORMAT or data.get("version") != ANALYSIS_VERSION:
        return None
    return data


def data_dir_name(manifest: dict[str, Any], where: Path) -> str:
    """The data folder a manifest names, validated (a plain ``analysis-<id>`` name)."""
    name = manifest.get("data")
    if not isinstance(name, str) or not name.startswith(DATA_PREFIX) or Path(name).name != name:
        raise FormatError(f"{where}: names no valid data folder ({name!r}); {RERUN_HINT}")
    return name


def _check_shape(name: str, array: np.ndarray, sizes: dict[str, int], where: Path) -> None:
    expected = ARRAY_SHAPES[name]
    if array.ndim != len(expected):
        raise FormatError(f"{where}: {name} has {array.ndim} dims, expected {expected}; {RERUN_HINT}")
    for axis, symbol in zip(array.shape, expected, strict=True):
        want = sizes.setdefault(symbol, axis) if not symbol.isdigit() else int(symbol)
        if axis != want:
            raise FormatError(f"{where}: {name} shape {array.shape} != {expected}; {RERUN_HINT}")


def _load_streamed(data_dir: Path, name: str, count: int) -> np.ndarray:
    item_shape, dtype = STREAMED[name]
    path = data_dir / f"{name}.npy"
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except ZIP_READ_ERRORS as error:
        raise FormatError(f"{path}: cannot read ({error}); {RERUN_HINT}") from error
    shape = (count, *item_shape)
    if array.shape != shape or array.dtype != dtype:
        raise FormatError(
            f"{path}: shape {array.shape} {array.dtype}, expected {shape} {np.dtype(dtype)}; {RERUN_HINT}"
        )
    return np.array(array)


def _check_manifest_fields(manifest: dict[str, Any], where: Path) -> None:
    """The manifest fields the Analysis properties read: source fps and size, the mirrored flag."""
    source, options = manifest["source"], manifest["options"]
    size = source.get("size")
    valid = (
        isinstance(source.get("fps"), int | float)
        and isinstance(size, list)
        and len(size) == 2
        and all(isinstance(v, int) and v > 0 for v in size)
        and isinstance(options.get("mirrored"), bool)
        and isinstance(manifest["frames"].get("analyzed"), int)
    )
    if not valid:
        raise FormatError(f"{where}: source fps / size or options are malformed; {RERUN_HINT}")


def _check_found_frames_finite(
    arrays: dict[str, np.ndarray], streamed: dict[str, np.ndarray], where: Path
) -> None:
    """Frames marked as showing a face must have finite landmarks and crop transforms."""
    found = arrays["found"].astype(bool)
    for name, values in (
        ("landmarks", streamed["landmarks"]),
        ("crop_landmarks", streamed["crop_landmarks"]),
        ("crop_matrices", arrays["crop_matrices"]),
    ):
        chosen = values[found]
        bad = ~np.isfinite(chosen.reshape(len(chosen), -1)).all(axis=1) if len(chosen) else np.zeros(0, bool)
        if bad.any():
            frames = arrays["frame_indices"][found][bad]
            raise FormatError(
                f"{where}: {name} are NaN or infinite on {int(bad.sum())} frames with a face "
                f"(first: frame {int(frames[0])}); the analysis is damaged, {RERUN_HINT}"
            )


def load_analysis(workdir: str | Path) -> Analysis:
    """Load and validate ``WORKDIR/analysis.json`` and its arrays (crops/parsing memory-mapped)."""
    workdir = Path(workdir)
    manifest_path = workdir / MANIFEST_NAME
    try:
        manifest = json.loads(manifest_path.read_text())
    except OSError as error:
        raise FormatError(
            f"{manifest_path}: no analysis here ({error}); run `facepersona analyze` first"
        ) from error
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise FormatError(f"{manifest_path}: not valid JSON ({error}); {RERUN_HINT}") from error
    if not isinstance(manifest, dict):
        raise FormatError(f"{manifest_path}: not an analysis manifest; {RERUN_HINT}")
    if manifest.get("format") != ANALYSIS_FORMAT or manifest.get("version") != ANALYSIS_VERSION:
        raise FormatError(
            f"{manifest_path}: format {manifest.get('format')!r} v{manifest.get('version')!r}, "
            f"expected {ANALYSIS_FORMAT} v{ANALYSIS_VERSION}; {RERUN_HINT}"
        )
    for key, kind in (("source", dict), ("options", dict), ("frames", dict), ("warnings", list)):
        if not isinstance(manifest.get(key), kind):
            raise FormatError(f"{manifest_path}: missing or malformed {key!r}; {RERUN_HINT}")
    _check_manifest_fields(manifest, manifest_path)
    data_dir = workdir / data_dir_name(manifest, manifest_path)
    if not data_dir.is_dir():
        raise FormatError(f"{manifest_path}: its data folder {data_dir.name} is missing; {RERUN_HINT}")
    try:
        with np.load(data_dir / ARRAYS_NAME, allow_pickle=False) as data:
            arrays = {name: data[name] for name in ARRAY_SHAPES}
    except ZIP_READ_ERRORS as error:
        raise FormatError(
            f"{data_dir / ARRAYS_NAME}: unreadable or incomplete ({error}); {RERUN_HINT}"
        ) from error
    sizes: dict[str, int] = {}
    for name, array in arrays.items():
        _check_shape(name, array, sizes, data_dir / ARRAYS_NAME)
    count = sizes["T"]
    if count != manifest["frames"].get("analyzed"):
        raise FormatError(f"{manifest_path}: frame count disagrees with {ARRAYS_NAME}; {RERUN_HINT}")
    streamed = {name: _load_streamed(data_dir, name, count) for name in STREAMED}
    _check_found_frames_finite(arrays, streamed, data_dir)
    if manifest.get("crops_removed"):
        crops: JpegCrops | RemovedCrops = RemovedCrops(workdir, count)
    else:
        try:
            crops = JpegCrops(data_dir / CROPS_NAME, streamed["crop_ends"])
        except FormatError as error:
            raise FormatError(f"{error}; {RERUN_HINT}") from None
    return Analysis(
        workdir=workdir,
        data_dir=data_dir,
        manifest=manifest,
        warnings=list(manifest["warnings"]),
        crops=crops,
        parsing=ParsingMaps(streamed["crop_landmarks"]),
        **arrays,
        **streamed,
    )
