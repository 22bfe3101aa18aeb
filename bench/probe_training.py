"""What a training checkpoint has learned, on held-out synthetic identities (torch, CPU).

Prints, for each checkpoint given:

* TrackNet's head pose against the true pose in the crop camera, per parameter (SD of truth
  and prediction, correlation, RMSE, bias).  The true crop-camera pose is the rigid refit of the
  ground-truth shape onto the ground-truth landmarks (``ml_backend.train.pose_refit``), which
  reprojects them to ~0.07 px.
* Landmark RMS (px at the net's input size) at TrackNet's pose and after refitting the pose to
  the landmarks with the predicted shape: how much of the error is pose.
* Table 1's 3D frame error with TrackNet's expression weights and with the true ones (what
  part of the error is tracking, what part the personalized model).
* The mean offset of the predicted frame shapes from the true ones on the skin, before any
  alignment (template frame): a rigid drift of the shapes that Table 1's aligned errors hide
  and TrackNet's pose has to make up for.
* ModelNet's identity correction Delta_0^S on the skin against the truth, split into its
  identity-independent part (the mean over identities: a bias the template does not have) and
  its per-identity part (what personalization is for): RMS, correlation, least-squares gain.

Usage: ``python bench/probe_training.py CHECKPOINT [CHECKPOINT ...] [--identities 16]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PROBE_SEED = 4242
"""Held-out corpus seed of the probe (neither the training seed nor Table 1's)."""
FRAMES = 4
TRUE_POSE_ITERATIONS = 30
MM_PER_M = 1000.0
POSE_NAMES = ("pitch rx", "roll ry", "yaw rz", "tx", "ty", "tz")


def probe(checkpoint: Path, identities: int) -> str:
    """The tables for one checkpoint, as text."""
    import torch

    from ml_backend.geometry.alignment import aligned_error_mm
    from ml_backend.nets.config import ABLATION_ROWS
    from ml_backend.render.pose import pose_to_camera
    from ml_backend.render.projection import project
    from ml_backend.template import SKIN, load
    from ml_backend.train.checkpoint import read_metadata
    from ml_backend.train.compose import frame_shapes
    from ml_backend.train.corpus import SyntheticCorpus
    from ml_backend.train.loop import load_joint_model
    from ml_backend.train.pose_refit import refit_pose

    _, state = read_metadata(checkpoint)
    template = load()
    config, joint = load_joint_model(checkpoint, template)
    face = joint.face
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PROBE_SEED, frames=FRAMES)
    skin = template.vertex_part == SKIN
    idx, k = face.renderer.landmarks468_idx, face.renderer.k
    predicted_pose, true_pose, at_track, at_refit, delta_pred, delta_true = [], [], [], [], [], []
    frame_mm, frame_mm_true_weights, drift = [], [], []
    for index in range(identities):
        sample = corpus[index]
        images = torch.from_numpy(sample.images).permute(0, 3, 1, 2).unsqueeze(0).contiguous()
        target = torch.from_numpy(sample.landmarks468)
        with torch.no_grad():
            rec = joint.reconstruct(images, landmarks468=target[None])
        euler, shift = rec.track.euler_rad, rec.track.translation_m
        true_e, true_t = refit_pose(
            torch.from_numpy(sample.vertices)[:, idx], euler, shift, target, k, TRUE_POSE_ITERATIONS
        )
        predicted_pose.append(torch.cat([euler, shift], 1).numpy())
        true_pose.append(torch.cat([true_e, true_t], 1).numpy())
        points = rec.shapes[:, idx]
        fit_e, fit_t = refit_pose(points, euler, shift, target, k)
        refit_px = project(pose_to_camera(points, fit_e, fit_t), k).numpy()
        at_track.append(_rms(rec.render.landmarks468.numpy(), sample.landmarks468))
        at_refit.append(_rms(refit_px, sample.landmarks468))
        pred = rec.model.delta0[0].numpy()[skin]
        truth = (sample.identity.neutral - template.neutral)[skin]
        delta_pred.append(pred - pred.mean(0))
        delta_true.append(truth - truth.mean(0))
        with torch.no_grad():
            true_weights = torch.from_numpy(sample.weights)[None].float()
            with_truth = frame_shapes(rec.model, face, true_weights).numpy()
        shapes = rec.shapes.numpy()
        drift.append((shapes[:, skin] - sample.vertices[:, skin]).mean(axis=(0, 1)))
        frame_mm.append(
            np.mean([aligned_error_mm(shapes[f], sample.vertices[f], skin) for f in range(FRAMES)])
        )
        frame_mm_true_weights.append(
            np.mean([aligned_error_mm(with_truth[f], sample.vertices[f], skin) for f in range(FRAMES)])
        )
    row = next((name for name, a in ABLATION_ROWS.items() if a == config.ablation), str(config.ablation))
    lines = [f"{checkpoint}: step {state['step']}, row {row}, {identities} identities x {FRAMES}"]
    lines += _pose_table(np.concatenate(predicted_pose), np.concatenate(true_pose))
    lines.append(
        f"landmark RMS px: at TrackNet's pose {np.mean(at_track):.2f}, after the pose refit {np.mean(at_refit):.2f}"
    )
    lines.append(
        f"3D frame error mm: with TrackNet's weights {np.mean(frame_mm):.3f}, with the true weights "
        f"{np.mean(frame_mm_true_weights):.3f} (the rest is the personalized model)"
    )
    drift_mm = np.stack(drift) * MM_PER_M
    lines.append(
        "frame shapes' mean offset from the truth on the skin, unaligned, mm (x, y, z; mean +- SD over "
        "identities): "
        + ", ".join(f"{m:+.2f} +- {d:.2f}" for m, d in zip(drift_mm.mean(0), drift_mm.std(0), strict=True))
    )
    lines += _identity_table(np.stack(delta_pred), np.stack(delta_true))
    return "\n".join(lines)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))


def _pose_table(pred: np.ndarray, truth: np.ndarray) -> list[str]:
    lines = [f"{'pose':<9} {'truth SD':>9} {'pred SD':>8} {'corr':>6} {'RMSE':>7} {'bias':>8}"]
    for j, name in enumerate(POSE_NAMES):
        p, t = pred[:, j], truth[:, j]
        corr = float(np.corrcoef(p, t)[0, 1]) if p.std() > 0 else float("nan")
        lines.append(
            f"{name:<9} {t.std():9.4f} {p.std():8.4f} {corr:+6.3f} {np.sqrt(((p - t) ** 2).mean()):7.4f} "
            f"{(p - t).mean():+8.4f}"
        )
    lines.append("(rad for rotations, m for translations)")
    return lines


def _identity_table(pred: np.ndarray, truth: np.ndarray) -> list[str]:
    """pred, truth: (identities, skin vertices, 3) m, each centered per identity."""
    shared = pred.mean(0)
    own, own_true = (pred - shared).ravel(), (truth - truth.mean(0)).ravel()
    power = float(np.dot(own, own))
    corr = float(np.corrcoef(own, own_true)[0, 1]) if power > 0 else float("nan")
    gain = float(np.dot(own, own_true) / power) if power > 0 else float("nan")
    rms = lambda x: float(np.sqrt((x**2).mean()) * MM_PER_M)  # noqa: E731
    return [
        f"Delta_0^S on the skin: truth RMS {rms(truth):.3f} mm (per identity {rms(own_true.reshape(truth.shape)):.3f})",
        f"  predicted identity-independent part RMS {rms(shared):.3f} mm (a bias: the truth's mean is 0)",
        f"  predicted per-identity part RMS {rms(own):.3f} mm, correlation with the truth {corr:+.3f}, "
        f"least-squares gain {gain:+.2f}",
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--identities", type=int, default=16)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    for path in args.checkpoints:
        print(probe(path, args.identities))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
