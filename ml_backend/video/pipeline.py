"""``analyze``: input -> per-frame landmarks, aligned crops, parsing maps, quality, chosen frames.

One pass over the selected frames, streamed (decode runs a few frames ahead in a thread);
results go to the analysis cache (:mod:`ml_backend.video.cache`).  A rerun with the same
input (size, mtime, hash of its ends) and options returns the cached analysis.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import FormatError, InputError, NoFaceError
from ..progress import ProgressCallback, check_cancel, null_progress
from ..runtime.face_detector import FaceDetector
from ..runtime.face_iris import IrisModel
from ..runtime.face_mesh import DEFAULT_MESH_MODEL, MESH_MODELS, FaceMesh
from ..runtime.face_models import DEFAULT_THREADS, models_fingerprint
from . import cache
from .background import BackgroundConsumer
from .crops import apply_crop, compose, crop_transform, face_frame, mirror_matrix, transform_points
from .frames import FrameSpec, frame_ranges, parse_frame_spec
from .parsing import parsing_map
from .quality import laplacian_variance, quality_score
from .selection import DEFAULT_SELECT, select_frames
from .sources import FrameSource, open_source, prefetch
from .tracking import FaceTracker, Observation

log = logging.getLogger(__name__)

TINY_FACE_PX = 48.0
"""Face extent (crops.face_frame, px) below which crops are heavily upsampled: warn."""
PROGRESS_EVERY = 8
"""Report progress every this many frames."""


class _Collector:
    """Per-frame results: scalars in lists, landmarks, crops and parsing maps streamed to disk."""

    def __init__(self, workdir: Path, iris: IrisModel | None = None) -> None:
        self.iris = iris
        self.rows: dict[str, list] = {
            name: [] for name in cache.ARRAY_SHAPES if name not in ("selected", "quality")
        }
        self.streams = {
            name: cache.NpyAppender(workdir / f"{name}.npy", shape, dtype)
            for name, (shape, dtype) in cache.STREAMED.items()
        }
        self.missing_items = {name: np.zeros(shape, dtype) for name, (shape, dtype) in cache.STREAMED.items()}
        for name in ("landmarks", "landmarks_z", "crop_landmarks", "iris"):
            self.missing_items[name][:] = np.nan

    def add(self, index: int, observation: Observation, frame: np.ndarray | None, mirrored: bool) -> None:
        """Store one frame: with a face when ``frame`` is given, else marked as missing."""
        if frame is None:
            self.add_missing(index, observation)
        else:
            self.add_found(index, observation, frame, mirrored)

    def add_missing(self, index: int, observation: Observation) -> None:
        self._add(index, False, observation, np.full((2, 3), np.nan), 0.0)
        for name, stream in self.streams.items():
            stream.append(self.missing_items[name])

    def add_found(self, index: int, observation: Observation, frame: np.ndarray, mirrored: bool) -> None:
        """Crop, parse and store one frame with a face."""
        points = observation.landmarks
        matrix = crop_transform(points[:, :2])
        crop = apply_crop(frame, matrix)
        crop_points = transform_points(points[:, :2], matrix)
        if self.iris is not None:
            iris = self.iris.run(frame, points)
        elif observation.iris is not None:
            iris = observation.iris
        else:
            iris = self.missing_items["iris"]
        if mirrored:
            # The frame was flipped for the models; report source-file pixels.
            flip = mirror_matrix(frame.shape[1])
            matrix = compose(matrix, flip)
            points = np.hstack([transform_points(points[:, :2], flip), points[:, 2:3]])
            iris = transform_points(iris, flip)
        self._add(index, True, observation, matrix, laplacian_variance(crop))
        self.streams["landmarks"].append(points[:, :2])
        self.streams["landmarks_z"].append(points[:, 2])
        self.streams["crop_landmarks"].append(crop_points)
        self.streams["iris"].append(iris)
        self.streams["crops"].append(crop)
        self.streams["parsing"].append(parsing_map(crop_points))

    def _add(
        self, index: int, found: bool, observation: Observation, matrix: np.ndarray, blur: float
    ) -> None:
        self.rows["frame_indices"].append(index)
        self.rows["found"].append(found)
        self.rows["crop_matrices"].append(matrix)
        self.rows["presence"].append(observation.presence)
        self.rows["detector_score"].append(observation.detector_score)
        self.rows["blur"].append(blur)

    def arrays(self) -> dict[str, np.ndarray]:
        dtypes = {"frame_indices": np.int64, "found": bool, "crop_matrices": np.float64}
        out = {}
        for name, values in self.rows.items():
            dtype = dtypes.get(name, np.float32)
            shape = tuple(int(s) for s in cache.ARRAY_SHAPES[name][1:])
            out[name] = np.array(values, dtype=dtype).reshape((len(values), *shape))
        return out

    def crop_landmarks(self) -> np.ndarray:
        """The streamed crop landmarks so far, memory-mapped (T, 468, 2) (flushes the stream)."""
        stream = self.streams["crop_landmarks"]
        stream.file.flush()
        shape = (stream.count, *stream.item_shape)
        return np.memmap(
            stream.partial, dtype=stream.dtype, mode="r", offset=cache.NPY_HEADER_BYTES, shape=shape
        )

    def close(self) -> None:
        for stream in self.streams.values():
            stream.close()

    def abort(self) -> None:
        for stream in self.streams.values():
            stream.abort()


def _face_extent(observation: Observation) -> float | None:
    """The face extent in px (crops.face_frame), or None when there is no usable face."""
    if not observation.found or not np.isfinite(observation.landmarks).all():
        return None
    try:
        return face_frame(observation.landmarks[:, :2])[2]
    except InputError:
        return None


def _options_key(
    spec: FrameSpec, mirrored: bool, select: int | Sequence[int], iris: bool, mesh_model: str
) -> dict[str, object]:
    chosen: object = int(select) if isinstance(select, int | np.integer) else sorted(int(f) for f in select)
    return {
        "frames": spec.text,
        "mirrored": bool(mirrored),
        "select": chosen,
        "iris": bool(iris),
        "mesh_model": mesh_model,
    }


def _choose(
    arrays: dict[str, np.ndarray], crop_landmarks: np.ndarray, select: int | Sequence[int], where: Path
) -> tuple[np.ndarray, list[str]]:
    """Selected source frame numbers and any warnings (explicit list or automatic)."""
    indices, found = arrays["frame_indices"], arrays["found"]
    if isinstance(select, int | np.integer):
        positions = select_frames(crop_landmarks, arrays["quality"], found, int(select))
        return indices[positions], []
    wanted = sorted({int(f) for f in select})
    usable = set(indices[found].tolist())
    kept = [f for f in wanted if f in usable]
    dropped = [f for f in wanted if f not in usable]
    notes = []
    if dropped:
        notes.append(
            f"{where}: requested frames {frame_ranges(dropped)} were not analyzed or show no face; skipped"
        )
    if not kept:
        raise InputError(
            f"{where}: none of the requested personalization frames ({frame_ranges(wanted)}) has a face; "
            "pick frames where the face is visible or use automatic selection"
        )
    return np.array(kept, dtype=np.int64), notes


def analyze(
    input_path: str | Path,
    workdir: str | Path,
    frames: str | Iterable[int] | None = "all",
    mirrored: bool = False,
    select: int | Sequence[int] = DEFAULT_SELECT,
    progress: ProgressCallback = null_progress,
    cancel: threading.Event | None = None,
    threads: int = DEFAULT_THREADS,
    force: bool = False,
    iris: bool = False,
    mesh_model: str = DEFAULT_MESH_MODEL,
) -> cache.Analysis:
    """Analyze a video, image folder or image into ``workdir``; returns the loaded analysis.

    ``frames``: a ``--frames`` SPEC string or explicit frame numbers (timeline markers).
    ``mirrored``: the input is a mirrored (selfie) view; frames are flipped before the models
    run, landmarks are reported in the file's pixels, crops are un-mirrored (docs/video.md).
    ``select``: how many frames to choose for personalization, or an explicit list.
    ``iris``: also run MediaPipe's iris model (about two more model runs per frame); the
    default attention mesh gives the irises without it.
    ``mesh_model``: "attention" (MediaPipe's attention mesh: refined lips, lids, irises) or
    "base" (the base FaceMesh, no irises).
    Raises InputError (unreadable input, zero frames) or NoFaceError (no face anywhere).
    """
    if mesh_model not in MESH_MODELS:
        raise InputError(f"mesh_model must be one of {sorted(MESH_MODELS)}, got {mesh_model!r}")
    input_path = Path(input_path)
    workdir = Path(workdir)
    spec = parse_frame_spec(frames)
    source = open_source(input_path)
    key = {
        "input": cache.input_fingerprint(input_path),
        "options": _options_key(spec, mirrored, select, iris, mesh_model),
        "models": models_fingerprint(),
        "version": cache.ANALYSIS_VERSION,
    }
    workdir.mkdir(parents=True, exist_ok=True)
    previous = cache.read_manifest(workdir)
    if not force and previous is not None and previous.get("key") == key:
        try:
            analysis = cache.load_analysis(workdir)
        except FormatError as error:
            log.warning("cached analysis unusable (%s); analyzing again", error)
        else:
            progress(1.0, "reused cached analysis")
            return analysis
    (workdir / cache.MANIFEST_NAME).unlink(missing_ok=True)
    progress(0.0, "loading face models")
    tracker = FaceTracker(FaceDetector(threads), FaceMesh(threads, mesh_model))
    collector = _Collector(workdir, IrisModel(threads) if iris else None)
    try:
        stats = _run(source, spec, tracker, collector, mirrored, progress, cancel)
        arrays = collector.arrays()
        arrays["quality"] = quality_score(arrays["presence"], arrays["blur"]).astype(np.float32)
        selected, notes = _choose(arrays, collector.crop_landmarks(), select, input_path)
    except BaseException:
        collector.abort()
        raise
    arrays["selected"] = selected
    warnings = list(source.warnings) + stats.pop("warnings") + notes
    cache.write_arrays(workdir, arrays)
    collector.close()
    manifest = _manifest(key, source, input_path, arrays, warnings, stats)
    cache.write_json_atomic(workdir / cache.MANIFEST_NAME, manifest)
    for message in notes:
        log.warning("%s", message)
    progress(1.0, f"{manifest['frames']['with_face']}/{manifest['frames']['analyzed']} frames with a face")
    return cache.load_analysis(workdir)


def _manifest(
    key: dict[str, object],
    source: FrameSource,
    input_path: Path,
    arrays: dict[str, np.ndarray],
    warnings: list[str],
    stats: dict[str, object],
) -> dict[str, object]:
    """The analysis.json payload (see docs/video.md)."""
    return {
        "format": cache.ANALYSIS_FORMAT,
        "version": cache.ANALYSIS_VERSION,
        "key": key,
        "source": {
            "path": str(input_path.resolve()),
            "kind": source.kind,
            "fps": source.fps,
            "size": [source.width, source.height],
            "frame_count_header": source.frame_count,
        },
        "options": key["options"],
        "frames": {"analyzed": len(arrays["found"]), "with_face": int(arrays["found"].sum())},
        "selected": arrays["selected"].tolist(),
        "warnings": warnings,
        "stats": stats,
        "files": [cache.ARRAYS_NAME, *(f"{name}.npy" for name in cache.STREAMED)],
    }


def _run(
    source: FrameSource,
    spec: FrameSpec,
    tracker: FaceTracker,
    collector: _Collector,
    mirrored: bool,
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> dict[str, object]:
    """The frame loop; returns stats (and the warnings it raised under 'warnings')."""
    expected = max(len(spec.indices(source.frame_count)), 1)
    missing: list[int] = []
    several: list[int] = []
    tiny: list[int] = []
    detections = 0
    count = 0
    start = time.perf_counter()
    finisher = BackgroundConsumer(lambda item: collector.add(*item, mirrored=mirrored), name="crop")
    try:
        for index, frame in prefetch(source.frames(spec)):
            check_cancel(cancel)
            count += 1
            if frame is None:
                tracker.reset()
                finisher.submit((index, Observation(None, 0.0, float("nan"), 0, False), None))
                missing.append(index)
                continue
            if mirrored:
                frame = cv2.flip(frame, 1)
            if source.kind != "video":
                tracker.reset()  # images in a folder may be unrelated photos: detect each one
            observation = tracker.observe(frame)
            detections += observation.detected
            if observation.faces_detected > 1:
                several.append(index)
            extent = _face_extent(observation)
            if extent is None:
                tracker.reset()
                missing.append(index)
            elif extent < TINY_FACE_PX:
                tiny.append(index)
            finisher.submit((index, observation, frame if extent is not None else None))
            if count % PROGRESS_EVERY == 0:
                progress(min(count / expected, 0.99), f"frame {index}")
    finally:
        finisher.close()
    seconds = time.perf_counter() - start
    where = source.path
    if count == 0:
        raise InputError(
            f"{where}: no frames to analyze (--frames {spec.text!r} selects none of them); check --frames"
        )
    if len(missing) == count:
        raise NoFaceError(
            f"{where}: no face found in any of the {count} analyzed frames ({frame_ranges(missing)}); "
            "use footage where the face is visible and spans at least ~1/30 of the frame width"
        )
    warnings = []
    if missing:
        warnings.append(
            f"{where}: no face in {len(missing)} of {count} frames: {frame_ranges(missing)}; they are marked"
        )
    if several:
        warnings.append(
            f"{where}: several faces in frames {frame_ranges(several)}; the largest face was used"
        )
    if tiny:
        warnings.append(
            f"{where}: the face is smaller than {TINY_FACE_PX:.0f} px in frames {frame_ranges(tiny)}; "
            "crops are upsampled and blurry, move closer or use a higher resolution"
        )
    for message in warnings:
        log.warning("%s", message)
    return {
        "seconds": round(seconds, 3),
        "frames_per_second": round(count / seconds, 2) if seconds > 0 else None,
        "detector_runs": detections,
        "mesh_runs": tracker.mesh.runs,
        "warnings": warnings,
    }
