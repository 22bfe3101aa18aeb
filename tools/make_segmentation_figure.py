"""docs/segmentation.png and the figures of docs/segmentation.md: the face segmenter on real crops.

The figure holds crops whose pictures may be committed: the public-domain astronaut photo
(scikit-image), re-framed (rotated and scaled, blurred and darkened, mirrored) as a camera would
see her, and frames of the embedded sample video; each analyzed with ``facepersona analyze``
(the project's own crop), shown beside its class map (background blue, hair red, person green).

``--measure`` also analyzes the given videos (e.g. ``docs/real_clips.md``'s clips; their
footage is not drawn) and prints, per input, over its analyzed frames, with each region placed
from the crop's landmarks:

* ``head top hair``: the share of a patch above the face oval (landmark 10, 15 % of the
  10-152 face height further up) called ``HAIR``;
* ``cheeks person``: the share of patches on both cheeks (landmarks 50, 280) called ``PERSON``;
* ``skin as hair`` / ``skin as bg``: the share of the landmark ``Region.SKIN`` map the
  segmenter calls ``HAIR`` (fringes, strands over the temples) / ``BACKGROUND``;
* ``ms/crop``: the segmenter's time per crop on one thread (median over the input's crops).

Usage: ``python tools/make_segmentation_figure.py [--out docs/segmentation.png] [--measure VIDEO ...]
[--frames 0:200:25]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))
sys.path.insert(0, str(REPO_ROOT / "tests"))

SAMPLE = REPO_ROOT / "ml_backend" / "assets" / "sample" / "sample_expressions.mp4"
SAMPLE_FRAMES = "20,70"
COLORS = np.array([[40, 90, 255], [255, 40, 40], [40, 220, 60]], np.float32)
"""Overlay colour by class id: background, hair, person."""
OVERLAY_ALPHA = 0.5
PATCH_RADIUS = 6


def astronaut_views() -> list[tuple[str, np.ndarray]]:
    """The astronaut photo and three re-framed copies, RGB uint8."""
    import cv2
    from video_synth import astronaut_rgb, render_frame

    photo = astronaut_rgb()

    def similarity(angle_deg: float, scale: float) -> np.ndarray:
        centre = np.array([225.0, 135.0])  # video_synth.FACE_CENTER
        a = np.radians(angle_deg)
        linear = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return np.hstack([linear, (np.array([320.0, 220.0]) - linear @ centre)[:, None]])

    rotated = render_frame(photo, similarity(18.0, 1.1))
    dim = (render_frame(photo, similarity(-10.0, 0.9), blur_sigma=2.0) * 0.55).astype(np.uint8)
    mirrored = np.ascontiguousarray(cv2.flip(render_frame(photo, similarity(6.0, 1.3)), 1))
    return [
        ("astronaut photo", photo),
        ("rotated 18 deg", rotated),
        ("blurred, dark", dim),
        ("mirrored, closer", mirrored),
    ]


def analyze_images(images: list[tuple[str, np.ndarray]], folder: Path):
    """Analyze the images as one image folder; the analysis."""
    import cv2

    from ml_backend.video import analyze, load_analysis

    (folder / "images").mkdir(parents=True)
    for i, (_, image) in enumerate(images):
        cv2.imwrite(str(folder / "images" / f"view{i}.png"), image[:, :, ::-1])
    analyze(folder / "images", folder / "work")
    return load_analysis(folder / "work")


def overlay(crop: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The crop with its class map blended in and the class borders drawn."""
    import cv2

    tinted = (1 - OVERLAY_ALPHA) * crop.astype(np.float32) + OVERLAY_ALPHA * COLORS[labels]
    edges = cv2.morphologyEx(labels, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    tinted[edges] = 255
    return tinted.clip(0, 255).astype(np.uint8)


def figure(panels: list[tuple[str, np.ndarray, np.ndarray]], columns: int = 3) -> np.ndarray:
    """Pairs (crop | class map) in a grid with captions and a legend."""
    import cv2

    size, caption = 224, 26
    tiles = []
    for title, crop, labels in panels:
        tile = np.full((size + caption, 2 * size, 3), 255, np.uint8)
        tile[caption:, :size] = crop
        tile[caption:, size:] = overlay(crop, labels)
        cv2.putText(tile, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    while len(tiles) % columns:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    grid = np.vstack(rows)
    legend = np.full((30, grid.shape[1], 3), 255, np.uint8)
    x = 8
    for name, color in zip(("background", "hair", "person (not hair)"), COLORS, strict=True):
        cv2.rectangle(legend, (x, 8), (x + 16, 24), tuple(int(c) for c in color), -1)
        cv2.putText(legend, name, (x + 22, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        x += 40 + 10 * len(name)
    return np.vstack([grid, legend])


def region_shares(labels: np.ndarray, landmarks: np.ndarray, parsing: np.ndarray) -> dict[str, float]:
    """The landmark-placed checks of the module docstring for one crop."""
    from ml_backend.model.regions import Region
    from ml_backend.runtime.face_segmenter import BACKGROUND, HAIR, PERSON

    def patch(point, cls) -> float:
        x, y = (int(np.rint(v)) for v in point)
        r = PATCH_RADIUS
        window = labels[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
        return float(np.mean(window == cls)) if window.size else float("nan")

    top, chin = landmarks[10], landmarks[152]
    up = (top - chin) / np.linalg.norm(top - chin)
    skin = parsing == Region.SKIN
    return {
        "head top hair": patch(top + 0.15 * np.linalg.norm(top - chin) * up, HAIR),
        "cheeks person": (patch(landmarks[50], PERSON) + patch(landmarks[280], PERSON)) / 2,
        "skin as hair": float(np.mean(labels[skin] == HAIR)),
        "skin as bg": float(np.mean(labels[skin] == BACKGROUND)),
    }


def measure(name: str, analysis, segmenter) -> dict[str, float]:
    """Median region shares and time per crop over the analysis's frames with a face."""
    rows, times = [], []
    for t in np.flatnonzero(analysis.found):
        crop = np.asarray(analysis.crops[int(t)])[None]
        start = time.perf_counter()
        labels = segmenter.segment(crop)[0]
        times.append(time.perf_counter() - start)
        rows.append(
            region_shares(labels, np.asarray(analysis.crop_landmarks[t], np.float64), analysis.parsing[t])
        )
    out = {key: float(np.median([r[key] for r in rows])) for key in rows[0]}
    out["ms/crop"] = 1000.0 * float(np.median(times))
    out["frames"] = len(rows)
    print(f"{name:28s} " + "  ".join(f"{k} {v:.3g}" for k, v in out.items()), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    import cv2

    from ml_backend.runtime.face_segmenter import FaceSegmenter
    from ml_backend.video import analyze, load_analysis

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "docs" / "segmentation.png")
    parser.add_argument("--measure", type=Path, nargs="*", default=[], help="videos to measure (not drawn)")
    parser.add_argument("--frames", default="0:200:25", help="frames of each measured video")
    args = parser.parse_args(argv)
    segmenter = FaceSegmenter(threads=1)
    with tempfile.TemporaryDirectory(prefix="facepersona-segmentation-") as tmp_name:
        tmp = Path(tmp_name)
        views = astronaut_views()
        photos = analyze_images(views, tmp / "astronaut")
        analyze(SAMPLE, tmp / "sample", frames=SAMPLE_FRAMES)
        sample = load_analysis(tmp / "sample")
        panels = []
        for (title, _), crop in zip(views, photos.crops[:], strict=True):
            panels.append((title, crop, segmenter.segment(crop[None])[0]))
        for frame, crop in zip(sample.frame_indices, sample.crops[:], strict=True):
            panels.append((f"sample video, frame {frame}", crop, segmenter.segment(crop[None])[0]))
        args.out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out), figure(panels)[:, :, ::-1])
        print(f"wrote {args.out}")
        measure("astronaut views", photos, segmenter)
        measure("sample video", sample, segmenter)
        for video in args.measure:
            analyze(video, tmp / video.stem, frames=args.frames)
            measure(video.stem, load_analysis(tmp / video.stem), segmenter)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
