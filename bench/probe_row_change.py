"""Which held-out identities a Table 1 row helps or hurts, and what they have in common.

For two checkpoints (UPPER, the row above, and LOWER), this evaluates the 3D frame error of each
synthetic held-out identity (``facepersona bench table1``'s set: ``--seed``, ``--identities`` x
``--frames``) and prints the per-identity change LOWER - UPPER: its mean, median, how many
identities got worse, the five worst and best, and its correlation with each identity's
attributes (head yaw and pitch, expression intensity, how far the face is from the template,
UPPER's own error).  A change with no correlation is noise of the kind a larger set averages
out; one that tracks an attribute points at where the row's loss misleads.

Usage: ``python bench/probe_row_change.py UPPER.safetensors LOWER.safetensors [--identities 50]
[--frames 8] [--seed 31337]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

TABLE1_SEED = 31337
"""``facepersona bench table1``'s default held-out seed."""
SHOWN = 5
"""Identities listed at each end."""
MM_PER_M = 1000.0


def identity_attributes(identities: int, frames: int, seed: int) -> dict[str, np.ndarray]:
    """(identities,) arrays of the held-out identities' attributes, by name."""
    from ml_backend.nets.config import TrainingConfig
    from ml_backend.template import load
    from ml_backend.train.corpus import SyntheticCorpus

    template = load()
    config = TrainingConfig()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=seed, frames=frames)
    rows = []
    for index in range(identities):
        s = corpus[index]
        yaw, pitch = np.degrees(np.abs(s.euler_rad[:, 2])), np.degrees(np.abs(s.euler_rad[:, 0]))
        offset_mm = MM_PER_M * np.linalg.norm(s.identity.neutral - template.neutral, axis=1).mean()
        rows.append((yaw.mean(), yaw.max(), pitch.mean(), s.weights.sum(1).mean(), offset_mm))
    names = ("mean |yaw| deg", "max |yaw| deg", "mean |pitch| deg", "weights per frame", "identity mm")
    return dict(zip(names, np.array(rows).T, strict=True))


def main() -> None:
    from ml_backend.bench.table1 import evaluate_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("upper", type=Path, help="checkpoint of the row above")
    parser.add_argument("lower", type=Path, help="checkpoint of the row below")
    parser.add_argument("--identities", type=int, default=50)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--seed", type=int, default=TABLE1_SEED)
    args = parser.parse_args()

    upper, lower = (
        np.array(evaluate_checkpoint(path, args.identities, args.frames, args.seed).frame_mm_per_identity)
        for path in (args.upper, args.lower)
    )
    change = lower - upper
    order = np.argsort(change)
    print(
        f"{args.lower} against {args.upper}: {args.identities} identities x {args.frames} frames, seed {args.seed}"
    )
    print(
        f"3D frame error change: mean {change.mean():+.4f} +- {change.std(ddof=1) / np.sqrt(change.size):.4f} mm, "
        f"median {np.median(change):+.4f}, worse for {(change > 0).sum()} of {change.size}"
    )
    print("worst: " + ", ".join(f"#{i} {change[i]:+.3f}" for i in order[::-1][:SHOWN]))
    print("best:  " + ", ".join(f"#{i} {change[i]:+.3f}" for i in order[:SHOWN]))
    attributes = identity_attributes(args.identities, args.frames, args.seed)
    attributes["upper row's error mm"] = upper
    for name, values in attributes.items():
        print(f"  correlation with {name:22s} {np.corrcoef(change, values)[0, 1]:+.3f}")


if __name__ == "__main__":
    main()
