"""How small a face the front end can read: landmark error against the face's size in pixels.

For each input (videos or images of real people) a spread of frames is analyzed at full
resolution (the reference), then shrunk so the face extent (``crops.face_frame``) is each of
:data:`EXTENTS` px and detected afresh.  The landmark error is the mean distance to the
reference landmarks over the reference eye distance (NME).  The table prints the median NME per
extent, and the extent under which it is at least twice the error at :data:`BASELINE_PX`
(where the mesh model's 192 px input is about filled); that extent is
``ml_backend.video.pipeline.TINY_FACE_PX``.

    .venv/bin/python tools/measure_small_faces.py out/real_clips/*.mp4 --frames 12
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from ml_backend.runtime.face_detector import FaceDetector
from ml_backend.runtime.face_mesh import FaceMesh
from ml_backend.video.crops import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, face_frame
from ml_backend.video.frames import parse_frame_spec
from ml_backend.video.sources import open_source
from ml_backend.video.tracking import FaceTracker

EXTENTS = (192, 160, 128, 96, 80, 64, 56, 48, 40, 32, 24, 20, 16)
"""Face extents (px) the frames are shrunk to."""
BASELINE_PX = 128
"""The extent whose error is the baseline (about the mesh model's input size)."""
DOUBLING = 2.0


def _frames(path: Path, count: int) -> list[np.ndarray]:
    source = open_source(path)
    total = max(source.frame_count, 1)
    wanted = sorted({int(i) for i in np.linspace(0, total - 1, count)})
    return [rgb for _, rgb in source.frames(parse_frame_spec(wanted)) if rgb is not None]


def _landmarks(tracker: FaceTracker, rgb: np.ndarray) -> np.ndarray | None:
    tracker.reset()
    observation = tracker.observe(rgb)
    if not observation.found:
        return None
    return observation.landmarks[:, :2].astype(np.float64)


def _errors(tracker: FaceTracker, rgb: np.ndarray) -> dict[int, float]:
    """Extent -> NME of the shrunk frame's landmarks (NaN where no face was found)."""
    reference = _landmarks(tracker, rgb)
    if reference is None:
        return {}
    extent = face_frame(reference)[2]
    eyes = np.linalg.norm(
        reference[list(RIGHT_EYE_CORNERS)].mean(0) - reference[list(LEFT_EYE_CORNERS)].mean(0)
    )
    out = {}
    for target in EXTENTS:
        scale = target / extent
        if scale > 1.0:
            continue
        size = (max(round(rgb.shape[1] * scale), 1), max(round(rgb.shape[0] * scale), 1))
        small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        found = _landmarks(tracker, small)
        if found is None:
            out[target] = float("nan")
            continue
        back = found / np.array([size[0] / rgb.shape[1], size[1] / rgb.shape[0]])
        out[target] = float(np.linalg.norm(back - reference, axis=1).mean() / eyes)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("inputs", nargs="+", type=Path, help="videos or images of real faces")
    parser.add_argument("--frames", type=int, default=12, help="frames per video (default 12)")
    args = parser.parse_args()
    tracker = FaceTracker(FaceDetector(1), FaceMesh(1))
    rows: dict[int, list[float]] = {e: [] for e in EXTENTS}
    for path in args.inputs:
        for rgb in _frames(path, args.frames):
            for extent, error in _errors(tracker, rgb).items():
                rows[extent].append(error)
    baseline = float(np.nanmedian(rows[BASELINE_PX]))
    print(f"| face extent px | frames | found | median NME | x the {BASELINE_PX} px error |")
    print("|---|---|---|---|---|")
    doubled = None
    for extent in EXTENTS:
        values = np.array(rows[extent])
        if not len(values):
            continue
        found = np.isfinite(values)
        median = float(np.median(np.where(found, values, np.inf))) if found.any() else float("nan")
        ratio = median / baseline
        if doubled is None and ratio >= DOUBLING:
            doubled = extent
        print(f"| {extent} | {len(values)} | {found.mean():.0%} | {median:.4f} | {ratio:.2f} |")
    print(f"\nerror doubles at a face extent of {doubled} px and below (baseline NME {baseline:.4f})")


if __name__ == "__main__":
    main()
