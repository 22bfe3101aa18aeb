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

from ..errors import CancelledError, FacePersonaError, FormatError, InputError, NoFaceError
from ..outputs import check_output_dir
from ..progress import ProgressCallback, check_cancel, null_progress
from ..runtime.face_detector import FaceDetector
from ..runtime.face_iris import IrisModel
from ..runtime.face_mesh import DEFAULT_MESH_MODEL, MESH_MODELS, FaceMesh
from ..runtime.face_models import DEFAULT_THREADS, models_fingerprint
from . import cache
from .background import BackgroundConsumer
from .building import ROWS, Building, Counters, remove_unreferenced
from .collector import Collector
from .crop_store import CROPS_NAME
from .crops import face_frame
from .frames import FrameSpec, frame_ranges, parse_frame_spec
from .head_pose import coverage, coverage_warning, view_angles
from .quality import TINY_FACE_PX, quality_score
from .selection import DEFAULT_SELECT, select_frames
from .sources import FrameSource, open_source, prefetch
from .tracking import FaceTracker, Observation
from .workdir_lock import workdir_lock

log = logging.getLogger(__name__)

PROGRESS_EVERY = 8
"""Report progress every this many frames."""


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
        positions = select_frames(
            crop_landmarks, arrays["quality"], found, int(select), arrays["view_angles"]
        )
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
    with workdir_lock(workdir, "analyze"):
        previous = cache.read_manifest(workdir)
        reusable = previous is not None and previous.get("key") == key and not previous.get("crops_removed")
        if not force and reusable:
            try:
                analysis = cache.load_analysis(workdir)
            except FormatError as error:
                log.warning("cached analysis unusable (%s); analyzing again", error)
            else:
                progress(1.0, "reused cached analysis")
                return analysis
        remove_unreferenced(workdir)
        check_output_dir(workdir, estimate_bytes(len(spec.indices(source.frame_count))))
        building = Building.open(workdir, key)
        try:
            collector = Collector(building, IrisModel(threads) if iris else None)
            result = _analyze_into(
                collector, source, spec, select, mirrored, progress, cancel, threads, mesh_model
            )
        except FacePersonaError as error:
            if isinstance(error, CancelledError):
                building.close_files()
            else:
                building.discard()
            raise
        except BaseException:
            building.close_files()  # an interrupt or a crash: resumable from the last checkpoint
            raise
        arrays, warnings, notes, stats = result
        manifest = _manifest(key, source, input_path, arrays, warnings, stats)
        building.commit(arrays, manifest)
    for message in notes:
        log.warning("%s", message)
    progress(1.0, f"{manifest['frames']['with_face']}/{manifest['frames']['analyzed']} frames with a face")
    return cache.load_analysis(workdir)


def estimate_bytes(frames: int) -> int:
    """Disk an analysis of ``frames`` frames needs while it is built (streams, crops, arrays)."""
    streamed = sum(
        int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        for shape, dtype in cache.STREAMED.values()
    )
    rows = sum(
        int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize for shape, dtype in ROWS.values()
    )
    return frames * (streamed + 2 * rows + cache.CROP_BYTES_PER_FRAME)


def _analyze_into(
    collector: Collector,
    source: FrameSource,
    spec: FrameSpec,
    select: int | Sequence[int],
    mirrored: bool,
    progress: ProgressCallback,
    cancel: threading.Event | None,
    threads: int,
    mesh_model: str,
) -> tuple[dict[str, np.ndarray], list[str], list[str], dict[str, object]]:
    """Run the frame loop into ``collector`` and choose frames: (arrays, warnings, notes, stats)."""
    building = collector.building
    if building.resumed_frames:
        progress(0.0, f"resuming after frame {building.last_frame()} ({building.resumed_frames} frames kept)")
    else:
        progress(0.0, "loading face models")
    tracker = FaceTracker(FaceDetector(threads), FaceMesh(threads, mesh_model))
    _run(source, spec, tracker, collector, mirrored, progress, cancel)
    rows = building.rows()
    stats, warnings = _frame_report(rows, building.counters, source.path, spec)
    arrays = {name: rows[name] for name in cache.ARRAY_SHAPES if name in rows}
    arrays["quality"] = quality_score(arrays["presence"], arrays["blur"]).astype(np.float32)
    crop_landmarks = building.crop_landmarks()
    arrays["view_angles"] = view_angles(crop_landmarks, arrays["found"])
    stats["view_coverage_deg"] = coverage(arrays["view_angles"])
    narrow = coverage_warning(stats["view_coverage_deg"])
    warnings += [f"{source.path}: {narrow}"] if narrow else []
    arrays["selected"], notes = _choose(arrays, crop_landmarks, select, source.path)
    return arrays, _unique(building.counters.source_warnings + warnings + notes), notes, stats


def _unique(messages: list[str]) -> list[str]:
    return list(dict.fromkeys(messages))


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
        "files": [cache.ARRAYS_NAME, CROPS_NAME, *(f"{name}.npy" for name in cache.STREAMED)],
    }


def _run(
    source: FrameSource,
    spec: FrameSpec,
    tracker: FaceTracker,
    collector: Collector,
    mirrored: bool,
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> None:
    """The frame loop, from the building's last checkpoint to the end of ``spec``.

    Every ``building.every`` frames the results are synced and checkpointed and the tracker
    re-detects, so an interrupted and resumed run gives the same arrays as an uninterrupted one.
    """
    building = collector.building
    counters = building.counters
    last = building.last_frame()
    frames = source.frames(spec if last is None else spec.starting_at(last + 1))
    expected = max(len(spec.indices(source.frame_count)), 1)
    count = building.count
    base_seconds, base_runs, base_warnings = (
        counters.seconds,
        counters.mesh_runs,
        list(counters.source_warnings),
    )
    start = time.perf_counter()
    finisher = BackgroundConsumer(lambda item: collector.add(*item, mirrored=mirrored), name="crop")
    try:
        for index, frame in prefetch(frames):
            check_cancel(cancel)
            count += 1
            observation, kept, extent = _observe(tracker, frame, mirrored, source.kind)
            counters.detections += observation.detected
            finisher.submit((index, observation, kept, extent))
            if count % building.every == 0:
                finisher.drain()
                counters.seconds = base_seconds + time.perf_counter() - start
                counters.mesh_runs = base_runs + tracker.mesh.runs
                counters.source_warnings = _unique(base_warnings + source.warnings)
                building.checkpoint()
                tracker.reset()
            if count % PROGRESS_EVERY == 0:
                progress(min(count / expected, 0.99), f"frame {index}")
    finally:
        finisher.close()
    counters.seconds = base_seconds + time.perf_counter() - start
    counters.mesh_runs = base_runs + tracker.mesh.runs
    counters.source_warnings = _unique(base_warnings + source.warnings)


def _observe(
    tracker: FaceTracker, frame: np.ndarray | None, mirrored: bool, kind: str
) -> tuple[Observation, np.ndarray | None, float]:
    """Track one frame: (observation, the frame to crop or None when it shows no usable face,
    the face's extent in px or NaN)."""
    if frame is None:
        tracker.reset()
        return Observation(None, 0.0, float("nan"), 0, False), None, float("nan")
    if mirrored:
        frame = cv2.flip(frame, 1)
    if kind != "video":
        tracker.reset()  # images in a folder may be unrelated photos: detect each one
    observation = tracker.observe(frame)
    extent = _face_extent(observation)
    if extent is None:
        tracker.reset()
        return observation, None, float("nan")
    return observation, frame, extent


def _frame_report(
    rows: dict[str, np.ndarray], counters: Counters, where: Path, spec: FrameSpec
) -> tuple[dict[str, object], list[str]]:
    """Run statistics and the per-frame warnings from every analyzed frame's rows."""
    indices = rows["frame_indices"].tolist()
    count = len(indices)
    if count == 0:
        raise InputError(
            f"{where}: no frames to analyze (--frames {spec.text!r} selects none of them); check --frames"
        )
    found = rows["found"]
    missing = [i for i, f in zip(indices, found, strict=True) if not f]
    if len(missing) == count:
        raise NoFaceError(
            f"{where}: no face found in any of the {count} analyzed frames ({frame_ranges(missing)}); "
            "use footage where the face is visible and spans at least ~1/30 of the frame width"
        )
    several = [i for i, n in zip(indices, rows["faces_detected"], strict=True) if n > 1]
    tiny = [i for i, e in zip(indices, rows["face_extent"], strict=True) if e < TINY_FACE_PX]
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
            "landmarks are unreliable there (flagged 'small face' when tracked), move closer or use a "
            "higher resolution"
        )
    for message in warnings:
        log.warning("%s", message)
    seconds = counters.seconds
    stats = {
        "seconds": round(seconds, 3),
        "frames_per_second": round(count / seconds, 2) if seconds > 0 else None,
        "detector_runs": counters.detections,
        "mesh_runs": counters.mesh_runs,
        "small_face_frames": len(tiny),
    }
    return stats, warnings
