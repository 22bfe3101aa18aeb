"""How much identity the landmark lift recovers, on held-out synthetic identities (torch, CPU).

For each identity, the personalized neutral is the template plus the lift
(``ml_backend.geometry.landmark_lift``) of its first N frames, computed as training computes it
(``ml_backend.train.lift``): TrackNet's expression weights and pose from CHECKPOINT, a rigid
refit, two lift rounds.  Printed: the neutral's error against the true neutral (skin vertices,
after a rigid alignment, mean mm) for several N, next to the template's and an oracle lift
that knows the true expression weights and pose.  No ModelNet: this measures the lift alone.

Usage: ``python bench/probe_lift.py CHECKPOINT [--identities 12] [--frames 1 2 4 8]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PROBE_SEED = 4242
"""Held-out corpus seed (neither the training seed nor Table 1's)."""
TRUE_POSE_ITERATIONS = 30
MM_PER_M = 1000.0


def probe(checkpoint: Path, identities: int, frame_counts: list[int]) -> str:
    import torch

    from ml_backend.geometry.alignment import aligned_error_mm
    from ml_backend.geometry.landmark_lift import lift_identity
    from ml_backend.model.uvmap import sample_uv_map
    from ml_backend.render.projection import intrinsics_tensor
    from ml_backend.template import SKIN, load
    from ml_backend.train.checkpoint import load_checkpoint, read_metadata
    from ml_backend.train.corpus import SyntheticCorpus
    from ml_backend.train.lift import LandmarkLift
    from ml_backend.train.loop import build_nets
    from ml_backend.train.pose_refit import refit_pose

    config, state = read_metadata(checkpoint)
    template = load()
    modelnet, tracknet = build_nets(config, template)
    load_checkpoint(checkpoint, config, modelnet, tracknet, None)
    tracknet.eval()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PROBE_SEED, frames=max(frame_counts))
    skin = template.vertex_part == SKIN
    idx = template.landmarks468
    k = intrinsics_tensor(config.dims.image_px, device=torch.device("cpu"), dtype=torch.float64)
    lift = LandmarkLift(template, torch.as_tensor(np.array(idx)), k, config.dims.uv_size)

    def neutral_error(offsets: np.ndarray, truth: np.ndarray) -> float:
        uv_map = (lift.spread @ torch.from_numpy(offsets).float()).T.reshape(3, lift.uv_size, lift.uv_size)
        dense = sample_uv_map(uv_map.numpy().transpose(1, 2, 0), template.uv)
        return aligned_error_mm(template.neutral + dense, truth, skin)

    def exact_pose(
        points: np.ndarray, euler: np.ndarray, shift: np.ndarray, target: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return euler, shift  # the oracle keeps the true pose

    rows: dict[str, list[float]] = {"template": []}
    for index in range(identities):
        sample = corpus[index]
        truth = sample.identity.neutral
        rows["template"].append(aligned_error_mm(template.neutral, truth, skin))
        images = torch.from_numpy(sample.images).permute(0, 3, 1, 2).contiguous()
        with torch.no_grad():
            track = tracknet(images)
        target = sample.landmarks468.astype(np.float64)
        for n in frame_counts:
            points = template.neutral[idx][None] + np.einsum(
                "fk,kvc->fvc", track.weights[:n].double().numpy(), template.deltas[:, idx]
            )
            offsets = lift_identity(
                points,
                track.euler_rad[:n].double().numpy(),
                track.translation_m[:n].double().numpy(),
                target[:n],
                k.numpy(),
                lift.refit,
            )
            rows.setdefault(f"lift, TrackNet weights, N={n}", []).append(neutral_error(offsets, truth))
        n = max(frame_counts)
        true_points = template.neutral[idx][None] + np.einsum(
            "fk,kvc->fvc", sample.weights, template.deltas[:, idx]
        )
        true_e, true_t = refit_pose(
            torch.from_numpy(sample.vertices[:, idx]),
            track.euler_rad.double(),
            track.translation_m.double(),
            torch.from_numpy(target),
            k,
            TRUE_POSE_ITERATIONS,
        )
        offsets = lift_identity(true_points, true_e.numpy(), true_t.numpy(), target, k.numpy(), exact_pose)
        rows.setdefault(f"oracle lift (true weights, pose), N={n}", []).append(neutral_error(offsets, truth))
    lines = [
        f"{checkpoint}: step {state['step']}, {identities} held-out identities (seed {PROBE_SEED})",
        f"{'neutral':<42} {'error mm':>9} {'SD':>6}",
    ]
    for name, values in rows.items():
        lines.append(f"{name:<42} {np.mean(values):9.3f} {np.std(values):6.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--identities", type=int, default=12)
    parser.add_argument("--frames", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    print(probe(args.checkpoint, args.identities, sorted(set(args.frames))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
