"""Frame sources: video files (through OpenCV), image folders and single images, streamed.

A source yields ``(frame_index, rgb_u8 (H, W, 3) | None)`` one frame at a time; a long video is
never held whole.  ``None`` marks a frame that could not be decoded (a corrupt image in a
folder); the caller records it as "no face" and warns.  Grayscale, 16-bit and RGBA inputs are
converted to 8-bit RGB.
"""

from __future__ import annotations

import itertools
import logging
import queue
import re
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError
from .frames import FrameSpec

log = logging.getLogger(__name__)

VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
MAX_FRAME_PIXELS = 8192 * 8192
"""Frames larger than this (about 67 megapixels) are refused."""
SEEK_GAP = 120
"""Skip more than this many video frames by seeking instead of grabbing."""
PREFETCH_FRAMES = 4
"""Decoded frames queued ahead of the analysis (bounded, so memory stays flat)."""
REENCODE_HINT = "re-encode it, e.g. `ffmpeg -i INPUT -c:v libx264 -pix_fmt yuv420p out.mp4`"
Frame = tuple[int, np.ndarray | None]


def to_rgb_u8(image: np.ndarray) -> np.ndarray:
    """Any OpenCV-decoded image (gray, BGR, BGRA; 8/16-bit or float) -> RGB uint8 (H, W, 3)."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        image = np.clip(image.astype(np.float64) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if image.ndim == 2 or image.shape[2] == 1:
        return cv2.cvtColor(image.reshape(image.shape[0], image.shape[1]), cv2.COLOR_GRAY2RGB)
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def _natural_key(path: Path) -> list[object]:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _check_not_empty(path: Path) -> None:
    """Raise InputError when ``path`` is a 0-byte file (an interrupted copy or download)."""
    if path.stat().st_size == 0:
        raise InputError(
            f"{path}: the file is empty (0 bytes); copy or export it again (an interrupted copy or "
            "download leaves an empty file)"
        )


def _check_size(width: int, height: int, where: str) -> None:
    if width <= 0 or height <= 0:
        raise InputError(f"{where}: the frame has no pixels ({width} x {height})")
    if width * height > MAX_FRAME_PIXELS:
        raise InputError(
            f"{where}: {width} x {height} is too large to analyze; downscale it, "
            "e.g. `ffmpeg -i INPUT -vf scale=3840:-2 out.mp4`"
        )


@dataclass
class FrameSource:
    """An opened input: kind ('video' | 'images'), frame size, fps and an estimated frame count."""

    path: Path
    kind: str
    width: int
    height: int
    fps: float
    frame_count: int
    files: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def warn(self, message: str) -> None:
        """Log a problem with the input and keep it for the analysis manifest."""
        log.warning("%s", message)
        self.warnings.append(message)

    def frames(self, spec: FrameSpec) -> Iterator[Frame]:
        """Selected frames in ascending order, decoded one at a time."""
        if self.kind == "video":
            yield from self._video_frames(spec)
        else:
            yield from self._image_frames(spec)

    def _image_frames(self, spec: FrameSpec) -> Iterator[Frame]:
        mixed_sizes = False
        for index in spec.indices(len(self.files)):
            path = self.files[index]
            raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if raw is None:
                why = (
                    "the file is empty (0 bytes)" if path.stat().st_size == 0 else "cannot decode this image"
                )
                self.warn(f"{path}: {why} (frame {index}); it is marked as no face")
                yield index, None
                continue
            _check_size(raw.shape[1], raw.shape[0], f"{path} (frame {index})")
            if (raw.shape[1], raw.shape[0]) != (self.width, self.height) and not mixed_sizes:
                mixed_sizes = True
                self.warn(
                    f"{path}: {raw.shape[1]} x {raw.shape[0]} differs from the first image's "
                    f"{self.width} x {self.height}; landmarks are in each image's own pixels"
                )
            yield index, to_rgb_u8(raw)

    def _video_frames(self, spec: FrameSpec) -> Iterator[Frame]:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise InputError(f"{self.path}: OpenCV cannot open this video; {REENCODE_HINT}")
        last = spec.last
        bounded = last is not None
        targets = iter(spec.indices(last + 1)) if bounded else (i for i in itertools.count() if i in spec)
        try:
            position = 0
            for target in targets:
                if target - position > SEEK_GAP:
                    capture.set(cv2.CAP_PROP_POS_FRAMES, target)
                    position = int(capture.get(cv2.CAP_PROP_POS_FRAMES))
                    if position > target:
                        # The seek overshot (some codecs): reopen and grab forward instead.
                        capture.release()
                        capture = cv2.VideoCapture(str(self.path))
                        position = 0
                while position < target and capture.grab():
                    position += 1
                ok, bgr = (False, None) if position < target else capture.read()
                if not ok:
                    if bounded or target < self.frame_count:
                        self._warn_short(position, target)
                    return
                position += 1
                yield target, to_rgb_u8(bgr)
        finally:
            capture.release()

    def _warn_short(self, position: int, target: int) -> None:
        if target >= self.frame_count:
            self.warn(
                f"{self.path}: --frames asks for frame {target} and later, past the video's end "
                f"({self.frame_count} frames); those frames are skipped"
            )
            return
        self.warn(
            f"{self.path}: decoding stopped at frame {position} (wanted frame {target}, the header "
            f"says {self.frame_count} frames); the file may be truncated or corrupt"
        )


def open_source(path: str | Path) -> FrameSource:
    """Open a video file, an image folder or a single image; raises InputError naming the fix."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder; check the path")
    if path.is_dir():
        files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS), key=_natural_key)
        if not files:
            raise InputError(
                f"{path}: the folder holds no images ({', '.join(IMAGE_EXTENSIONS)}); "
                "point at a folder of frames, a video or an image"
            )
        return _image_source(path, files)
    _check_not_empty(path)
    if path.suffix.lower() in IMAGE_EXTENSIONS:
        return _image_source(path, [path])
    return _video_source(path)


def _image_source(path: Path, files: list[Path]) -> FrameSource:
    first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    if first is None and len(files) == 1:
        raise InputError(
            f"{files[0]}: cannot decode this image (corrupt or unsupported); re-save it as PNG or JPEG"
        )
    height, width = first.shape[:2] if first is not None else (0, 0)
    if first is not None:
        _check_size(width, height, str(files[0]))
    return FrameSource(path, "images", width, height, 0.0, len(files), files)


def _video_source(path: Path) -> FrameSource:
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise InputError(f"{path}: OpenCV cannot open this file as a video; {REENCODE_HINT}")
        ok, bgr = capture.read()
        if not ok or bgr is None:
            raise InputError(
                f"{path}: the video has no decodable frames (zero frames or corrupt); {REENCODE_HINT}"
            )
        height, width = bgr.shape[:2]
        _check_size(width, height, f"{path} (frame 0)")
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    finally:
        capture.release()
    return FrameSource(path, "video", width, height, fps if np.isfinite(fps) else 0.0, max(count, 1))


def prefetch(frames: Iterator[Frame], depth: int = PREFETCH_FRAMES) -> Iterator[Frame]:
    """Decode in a background thread, ``depth`` frames ahead; re-raises the decoder's errors."""
    items: queue.Queue[tuple[str, object]] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for item in frames:
                while not stop.is_set():
                    try:
                        items.put(("frame", item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            items.put(("end", None))
        except BaseException as error:  # handed to the consumer thread
            items.put(("error", error))

    thread = threading.Thread(target=work, name="facepersona-decode", daemon=True)
    thread.start()
    try:
        while True:
            kind, payload = items.get()
            if kind == "end":
                return
            if kind == "error":
                raise payload  # type: ignore[misc]
            yield payload  # type: ignore[misc]
    finally:
        stop.set()
        while thread.is_alive():
            try:
                items.get_nowait()
            except queue.Empty:
                thread.join(timeout=0.05)
