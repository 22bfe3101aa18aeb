"""Probe: does test-time augmentation of FaceMesh (mirror, ROI jitter) bring its landmarks
closer to the true vertices?

Why: on renders FaceMesh misses the true vertices by ~5 % of the eye distance, and that error,
not the nets, bounds the identity the landmark lift can recover (docs/training.md, session 11).
Averaging FaceMesh over a mirrored crop and jittered ROIs cancels the part of its error that
depends on the crop; what is left is the part a calibration must remove or nothing can.

Reads a held-out pair written by ``tools/make_heldout_set.py`` (the FaceMesh set's crops and the
truth set's landmarks; both hold the same crops) and prints, per variant, the landmark error in
percent of the true eye distance: raw, after removing the per-landmark error shared by every
identity (leave-one-identity-out, the part a calibration removes), and the part of that which is
constant per identity (what the lift would read as shape).

Usage: ``python bench/probe_facemesh_tta.py [--facemesh out/heldout/cycles_facemesh.npz]
[--truth out/heldout/cycles_truth.npz]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ml_backend.runtime.face_mesh import ROI_EYE_LANDMARKS, FaceMesh, Roi, roi_from_landmarks
from ml_backend.template import load

SHIFT_FRACTION = 0.03
"""ROI jitter: shift as a fraction of the ROI side."""
SCALE_STEP = 0.05
"""ROI jitter: relative change of the ROI side."""


def landmark_mirror(template) -> np.ndarray:
    """(468,) index of each FaceMesh landmark's mirror image (the template's vertex mirror)."""
    vertex_to_landmark = {int(v): i for i, v in enumerate(template.landmarks468)}
    return np.array([vertex_to_landmark[int(template.mirror[v])] for v in template.landmarks468])


def run_mirrored(mesh: FaceMesh, image: np.ndarray, roi: Roi, mirror: np.ndarray) -> np.ndarray:
    """(468, 2) landmarks of ``image`` read from its left-right mirror image."""
    width = image.shape[1]
    flipped = np.ascontiguousarray(image[:, ::-1])
    center = np.array([width - 1.0 - roi.center[0], roi.center[1]])
    direction = np.array([roi.direction[0], -roi.direction[1]])
    points = mesh.run(flipped, Roi(center, roi.size, direction)).landmarks[:, :2]
    points = points[mirror].copy()
    points[:, 0] = width - 1.0 - points[:, 0]
    return points


def variants(mesh: FaceMesh, image: np.ndarray, roi: Roi, mirror: np.ndarray) -> dict[str, np.ndarray]:
    base = mesh.run(image, roi).landmarks[:, :2]
    flip = run_mirrored(mesh, image, roi, mirror)
    jitter = []
    side = roi.size * SHIFT_FRACTION
    for dx, dy, scale in (
        (side, 0, 1),
        (-side, 0, 1),
        (0, side, 1),
        (0, -side, 1),
        (0, 0, 1 - SCALE_STEP),
        (0, 0, 1 + SCALE_STEP),
    ):
        moved = Roi(roi.center + np.array([dx, dy]), roi.size * scale, roi.direction)
        jitter.append(mesh.run(image, moved).landmarks[:, :2])
    jittered = np.mean([base, *jitter], axis=0)
    return {
        "single ROI": base,
        "mirror average": 0.5 * (base + flip),
        "ROI jitter average (7)": jittered,
        "mirror + jitter": 0.5 * (jittered + flip),
    }


def summarize(errors: np.ndarray, eye: np.ndarray) -> tuple[float, float, float]:
    """errors (I, F, 468, 2) px, eye (I, F) px -> (raw, de-biased, per-identity) % of eye distance."""
    norm = errors / eye[..., None, None]
    raw = np.linalg.norm(norm, axis=-1).mean()
    count = len(norm)
    total = norm.sum(axis=(0, 1))
    others = [(total - norm[i].sum(axis=0)) / ((count - 1) * norm.shape[1]) for i in range(count)]
    debiased = norm - np.stack(others)[:, None]
    per_identity = debiased.mean(axis=1)
    return (
        100 * raw,
        100 * np.linalg.norm(debiased, axis=-1).mean(),
        100 * np.linalg.norm(per_identity, axis=-1).mean(),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--facemesh", type=Path, default=Path("out/heldout/cycles_facemesh.npz"))
    parser.add_argument("--truth", type=Path, default=Path("out/heldout/cycles_truth.npz"))
    args = parser.parse_args(argv)
    with np.load(args.facemesh, allow_pickle=False) as fm, np.load(args.truth, allow_pickle=False) as tr:
        crops, start, truth = (
            fm["crops"],
            fm["landmarks468"].astype(np.float64),
            tr["landmarks468"].astype(np.float64),
        )
    mirror = landmark_mirror(load())
    mesh = FaceMesh(threads=1)
    results: dict[str, np.ndarray] = {}
    for i in range(crops.shape[0]):
        for f in range(crops.shape[1]):
            found = variants(mesh, crops[i, f], roi_from_landmarks(start[i, f]), mirror)
            for name, points in found.items():
                results.setdefault(name, np.zeros(truth.shape))[i, f] = points
    eye = np.linalg.norm(truth[:, :, ROI_EYE_LANDMARKS[0]] - truth[:, :, ROI_EYE_LANDMARKS[1]], axis=-1)
    print(
        f"{args.facemesh}: {crops.shape[0]} identities x {crops.shape[1]} frames, {crops.shape[2]} px crops"
    )
    print("landmark error, % of the true eye distance (mean over landmarks and frames)")
    print(f"{'variant':<26}{'raw':>8}{'de-biased':>11}{'per identity':>14}")
    for name, points in {"set (front end)": start, **results}.items():
        raw, debiased, per_identity = summarize(points - truth, eye)
        print(f"{name:<26}{raw:>8.2f}{debiased:>11.2f}{per_identity:>14.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
