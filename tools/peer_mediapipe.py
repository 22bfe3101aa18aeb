"""Track the benchmark inputs with MediaPipe's Face Landmarker, the peer an artist would pick instead.

Writes the peer's 52 blendshape scores per frame (``facepersona.peer_weights``,
``ml_backend/formats/peer_weights.py``) for the Cycles expression set (each identity's frame
folder, one image at a time) and for the real clips (each video in tracking mode), so that
``facepersona bench expressions --peer FILE`` and ``facepersona bench real --peer FILE`` score
MediaPipe's own weights beside FacePersona's on the same frames and the same truth.

Runs under a Python that has ``mediapipe`` (0.10.x; e.g. a Python 3.12 virtual environment:
``python3.12 -m venv /tmp/mp && /tmp/mp/bin/pip install mediapipe==0.10.21``); FacePersona
itself never imports mediapipe.  The model is MediaPipe's Face Landmarker task bundle
(``face_landmarker.task``, float16 version 1, Apache-2.0, 3,758,596 bytes); its SHA-256 is
checked so that every figure is made with the same file.

Usage: ``python tools/peer_mediapipe.py --task face_landmarker.task [--set out/expressions]
[--clips out/real_clips] [--out out/peer_mediapipe.npz]``
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from ml_backend.formats.peer_weights import PeerWeights, clip_key, identity_key, save  # noqa: E402

TASK_SHA256 = "64184e229b263107bc2b804c6625db1341ff2bb731874b0bcc2fe6544e0bc9ff"
"""SHA-256 of MediaPipe's ``face_landmarker.task`` (float16, version 1)."""
SOURCE = "MediaPipe Face Landmarker (face_landmarker.task float16 v1), blendshape scores"
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm")
FALLBACK_FPS = 30.0
"""Timestamps for a video whose frame rate OpenCV cannot read."""


def check_task(path: Path) -> None:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != TASK_SHA256:
        raise SystemExit(f"{path}: SHA-256 {digest} is not face_landmarker.task float16 v1 ({TASK_SHA256})")


def landmarker(task: Path, video: bool):
    """A Face Landmarker with blendshapes, in image or video mode."""
    from mediapipe.tasks import python as mp_tasks
    from mediapipe.tasks.python import vision

    mode = vision.RunningMode.VIDEO if video else vision.RunningMode.IMAGE
    options = vision.FaceLandmarkerOptions(
        base_options=mp_tasks.BaseOptions(model_asset_path=str(task)),
        running_mode=mode,
        output_face_blendshapes=True,
        num_faces=1,
    )
    return vision.FaceLandmarker.create_from_options(options)


def scores(result) -> tuple[list[str], list[float]] | None:
    """(names, scores) of the first face, or None when no face was found."""
    if not result.face_blendshapes:
        return None
    categories = result.face_blendshapes[0]
    return [c.category_name for c in categories], [float(c.score) for c in categories]


def frame_rows(frames, detect, names: list[str]) -> list[list[float] | None]:
    """Per RGB frame the scores, or None without a face; ``names`` is filled on the first face."""
    rows: list[list[float] | None] = []
    for index, rgb in enumerate(frames):
        found = scores(detect(index, rgb))
        if found is not None and not names:
            names.extend(found[0])
        rows.append(None if found is None else found[1])
    return rows


def as_table(rows: list[list[float] | None], width: int) -> np.ndarray:
    """``(T, width)`` float32, NaN rows where no face was found."""
    table = np.full((len(rows), width), np.nan, np.float32)
    for i, row in enumerate(rows):
        if row is not None:
            table[i] = row
    return table


def folder_frames(folder: Path):
    import cv2

    for png in sorted(folder.glob("frame_*.png")):
        yield cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2RGB)


def video_frames(path: Path):
    import cv2

    capture = cv2.VideoCapture(str(path))
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    capture.release()


def track_set(task: Path, root: Path, items: dict, names: list[str]) -> None:
    """Each identity folder of the expression set at ``root``, one image at a time."""
    import mediapipe as mp

    seeds = json.loads((root / "expression_set.json").read_text())["seeds"]
    model = landmarker(task, video=False)
    for seed in seeds:
        rows = frame_rows(
            folder_frames(root / str(seed) / "frames"),
            lambda _i, rgb: model.detect(mp.Image(image_format=mp.ImageFormat.SRGB, data=rgb)),
            names,
        )
        items[identity_key(seed)] = rows
        print(f"identity {seed}: {sum(r is not None for r in rows)}/{len(rows)} faces", flush=True)


def timed_detector(model, fps: float, mp):
    """``detect(index, rgb)`` for a video-mode landmarker: frame ``index`` at its timestamp."""

    def detect(index: int, rgb: np.ndarray):
        image = mp.Image(image_format=mp.ImageFormat.SRGB, data=rgb)
        return model.detect_for_video(image, round(index * 1000.0 / fps))

    return detect


def track_clips(task: Path, clips: Path, items: dict, names: list[str]) -> None:
    """Each video in ``clips``, in tracking mode (a fresh landmarker per video)."""
    import cv2
    import mediapipe as mp

    for video in sorted(p for p in clips.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES):
        fps = cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FPS) or FALLBACK_FPS
        model = landmarker(task, video=True)
        rows = frame_rows(video_frames(video), timed_detector(model, fps, mp), names)
        items[clip_key(video.stem)] = rows
        print(f"clip {video.stem}: {sum(r is not None for r in rows)}/{len(rows)} faces", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", type=Path, required=True, help="MediaPipe's face_landmarker.task")
    parser.add_argument("--set", type=Path, default=None, help="the Cycles expression set folder")
    parser.add_argument("--clips", type=Path, default=None, help="folder with the real clips")
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "out" / "peer_mediapipe.npz")
    args = parser.parse_args(argv)
    if args.set is None and args.clips is None:
        parser.error("give --set and/or --clips")
    check_task(args.task)
    items: dict[str, list] = {}
    names: list[str] = []
    if args.set is not None:
        track_set(args.task, args.set, items, names)
    if args.clips is not None:
        track_clips(args.task, args.clips, items, names)
    if not names:
        raise SystemExit("the peer found no face in any frame")
    tables = {key: as_table(rows, len(names)) for key, rows in items.items()}
    print(f"wrote {save(PeerWeights(SOURCE, tuple(names), tables), args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
