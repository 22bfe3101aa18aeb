"""Synthetic test footage: scikit-image's astronaut photo (public domain), jittered per frame.

Each frame is the photo warped by a known similarity (rotation, scale, shift) into a
640 x 480 canvas, some frames blurred; the known transforms let tests check that landmarks
follow the face.  Nothing here is stored in the repository; tests write the video to tmp.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import skimage.data

WIDTH, HEIGHT = 640, 480
FACE_CENTER = (225.0, 135.0)
"""Approximate face center in the astronaut photo (px)."""


def astronaut_rgb() -> np.ndarray:
    """The 512 x 512 RGB uint8 astronaut photo."""
    return skimage.data.astronaut()


def jitter_matrix(rng: np.random.Generator, max_angle_deg: float = 15.0) -> np.ndarray:
    """A random similarity (2, 3): photo px -> canvas px, face kept inside the canvas."""
    angle = np.radians(rng.uniform(-max_angle_deg, max_angle_deg))
    scale = rng.uniform(0.85, 1.25)
    shift = rng.uniform([-50.0, -40.0], [50.0, 40.0])
    cos, sin = scale * np.cos(angle), scale * np.sin(angle)
    linear = np.array([[cos, -sin], [sin, cos]])
    target = np.array([WIDTH / 2.0, HEIGHT / 2.0]) + shift
    return np.hstack([linear, (target - linear @ np.array(FACE_CENTER))[:, None]])


def render_frame(
    photo: np.ndarray, matrix: np.ndarray, blur_sigma: float = 0.0, size: tuple[int, int] = (WIDTH, HEIGHT)
) -> np.ndarray:
    """The photo warped into a canvas of ``size`` (width, height), RGB uint8, optionally blurred."""
    shift_in = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]])
    shift_out = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5], [0.0, 0.0, 1.0]])
    full = shift_out @ np.vstack([matrix, [0.0, 0.0, 1.0]]) @ shift_in
    frame = cv2.warpAffine(photo, full[:2], size, flags=cv2.INTER_LINEAR, borderValue=(90, 90, 90))
    if blur_sigma > 0:
        frame = cv2.GaussianBlur(frame, (0, 0), blur_sigma)
    return frame


def write_video(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> Path:
    """RGB frames -> an mp4 (MPEG-4 part 2) at ``path``."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    assert writer.isOpened(), "OpenCV cannot write mp4v here"
    for frame in frames:
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def jittered_video(path: Path, count: int, seed: int = 0, blur_every: int = 5) -> tuple[Path, np.ndarray]:
    """Write ``count`` jittered frames (every ``blur_every``-th blurred); returns (path, matrices (count, 2, 3))."""
    rng = np.random.default_rng(seed)
    photo = astronaut_rgb()
    matrices = np.stack([jitter_matrix(rng) for _ in range(count)])
    frames = [
        render_frame(photo, m, blur_sigma=3.0 if blur_every and i % blur_every == blur_every - 1 else 0.0)
        for i, m in enumerate(matrices)
    ]
    return write_video(path, frames), matrices


def smooth_matrix(t: int, size: tuple[int, int] = (WIDTH, HEIGHT)) -> np.ndarray:
    """Frame ``t`` of a slow, continuous head motion (like real footage): photo px -> canvas px."""
    scale_to_canvas = size[1] / HEIGHT
    angle = np.radians(10.0) * np.sin(2 * np.pi * t / 90.0)
    scale = scale_to_canvas * (1.0 + 0.12 * np.sin(2 * np.pi * t / 130.0))
    shift = scale_to_canvas * np.array(
        [60.0 * np.sin(2 * np.pi * t / 110.0), 25.0 * np.sin(2 * np.pi * t / 70.0)]
    )
    cos, sin = scale * np.cos(angle), scale * np.sin(angle)
    linear = np.array([[cos, -sin], [sin, cos]])
    target = np.array([size[0] / 2.0, size[1] / 2.0]) + shift
    return np.hstack([linear, (target - linear @ np.array(FACE_CENTER))[:, None]])


def smooth_video(path: Path, count: int, size: tuple[int, int] = (WIDTH, HEIGHT), fps: float = 30.0) -> Path:
    """Write ``count`` frames of :func:`smooth_matrix` motion, streamed (never all in memory)."""
    photo = astronaut_rgb()
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert writer.isOpened(), "OpenCV cannot write mp4v here"
    for t in range(count):
        writer.write(cv2.cvtColor(render_frame(photo, smooth_matrix(t, size), size=size), cv2.COLOR_RGB2BGR))
    writer.release()
    return path
