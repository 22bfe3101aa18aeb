"""Does eq. 5 at TrackNet's pose teach the shape the pose's error?  (torch, CPU)

For a checkpoint (by default ``make train``'s row-A warm-up, where row D starts) and corpus
identities (seed 4242, N frames each), this compares two poses per frame with the true one
(the rigid pose that puts the true frame mesh on the true landmarks, refitted in the crop's
camera): TrackNet's, and TrackNet's refitted to the landmarks with the predicted shape held
fixed (what ``LossWeights.landmark_refit`` trains the shapes at).  At each pose it evaluates
eq. 5 on the predicted frame shapes and its gradient with respect to a shared identity offset
Delta_0 (V, 3), and prints the cosine between eq. 5's descent direction and the true identity
direction (template -> truth): the larger, the more of eq. 5's push on the identity goes where
the truth is.  The landmark loss at the refitted pose (``landmark_refit``) is the reference.

Usage: ``python bench/probe_parsing_pose.py [CHECKPOINT] [--identities 12] [--frames 4]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PROBE_SEED = 4242
"""Corpus seed (neither the training seed nor Table 1's)."""
TRUTH_REFIT_ITERATIONS = 50
"""Levenberg-Marquardt iterations of the true pose's refit (exact landmarks: it converges)."""
DEFAULT_CHECKPOINT = REPO / "out/train/warm/checkpoint.safetensors"
PITCH, YAW = 0, 2
"""Euler indices (Blender 'XYZ': X pitch, Z yaw)."""
MM_PER_M = 1000.0


def descent_cosine(value, offset, direction) -> float:
    """Cosine between -d value / d offset (V, 3) and ``direction`` (V, 3)."""
    import torch

    grad = torch.autograd.grad(value, offset)[0]
    return float(-(grad * direction).sum() / (grad.norm() * direction.norm()).clamp_min(1e-30))


def main() -> None:
    import torch

    from ml_backend import template as template_io
    from ml_backend.render.pose import pose_to_camera
    from ml_backend.render.projection import project
    from ml_backend.train import losses
    from ml_backend.train.corpus import SyntheticCorpus
    from ml_backend.train.loop import load_joint_model
    from ml_backend.train.pose_refit import refit_pose

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", nargs="?", type=Path, default=DEFAULT_CHECKPOINT)
    parser.add_argument("--identities", type=int, default=12)
    parser.add_argument("--frames", type=int, default=4)
    args = parser.parse_args()

    torch.set_num_threads(1)
    template = template_io.load()
    config, joint = load_joint_model(args.checkpoint, template)
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PROBE_SEED, frames=args.frames)
    renderer = joint.face.renderer
    idx, k, size = renderer.landmarks468_idx, renderer.k, renderer.size_px
    print(
        f"checkpoint {args.checkpoint} (row {config.ablation}), seed {PROBE_SEED}, {args.frames} frames each"
    )
    print(
        "identity | pose error vs truth, TrackNet / refit: pitch deg, yaw deg, shift mm | "
        "eq. 5 at TrackNet / refit | descent cosine with the true identity: eq. 5 at TrackNet, "
        "eq. 5 at refit, L_lm at refit"
    )
    rows = []
    for i in range(args.identities):
        s = corpus[i]
        images = torch.from_numpy(np.ascontiguousarray(s.images)).permute(0, 3, 1, 2)[None].float()
        target_lm = torch.from_numpy(s.landmarks468).float()
        with torch.no_grad():
            rec = joint.reconstruct(images, landmarks468=target_lm[None])
        shapes, track = rec.shapes, rec.track
        poses = {
            "tracknet": (track.euler_rad, track.translation_m),
            "refit": refit_pose(shapes[:, idx], track.euler_rad, track.translation_m, target_lm, k),
        }
        truth = refit_pose(
            torch.from_numpy(s.vertices).float()[:, idx],
            track.euler_rad,
            track.translation_m,
            target_lm,
            k,
            iterations=TRUTH_REFIT_ITERATIONS,
        )
        direction = torch.from_numpy(s.identity.neutral - template.neutral).float()
        target_parsing = torch.from_numpy(s.parsing)
        row = []
        for euler, shift in poses.values():
            error = np.degrees((euler - truth[0]).abs().mean(0).numpy())
            row += [error[PITCH], error[YAW], float((shift - truth[1]).norm(dim=1).mean()) * MM_PER_M]
        cosines, values = [], []
        for euler, shift in poses.values():
            offset = torch.zeros_like(direction, requires_grad=True)
            parsing = renderer.parsing_map(pose_to_camera(shapes + offset, euler, shift))
            value = losses.parsing_loss(parsing, target_parsing)
            values.append(float(value.detach()))
            cosines.append(descent_cosine(value, offset, direction))
        offset = torch.zeros_like(direction, requires_grad=True)
        at_fit = project(pose_to_camera(shapes[:, idx] + offset[idx], *poses["refit"]), k)
        cosines.append(descent_cosine(losses.landmark_l2(at_fit, target_lm, size), offset, direction))
        rows.append(row + values + cosines)
        print(
            f"{i:8d} | {row[0]:5.2f} {row[1]:5.2f} {row[2]:5.1f} / {row[3]:5.2f} {row[4]:5.2f} {row[5]:5.1f} | "
            f"{values[0]:.4f} / {values[1]:.4f} | {cosines[0]:+.3f} {cosines[1]:+.3f} {cosines[2]:+.3f}"
        )
    mean = np.mean(rows, axis=0)
    print(
        f"    mean | {mean[0]:5.2f} {mean[1]:5.2f} {mean[2]:5.1f} / {mean[3]:5.2f} {mean[4]:5.2f} {mean[5]:5.1f} | "
        f"{mean[6]:.4f} / {mean[7]:.4f} | {mean[8]:+.3f} {mean[9]:+.3f} {mean[10]:+.3f}"
    )


if __name__ == "__main__":
    main()
