"""What ModelNet's D_S adds to the identity, next to the landmark lift (torch, CPU).

Delta_0^S is D_S's output plus the landmark lift (``NetDims.landmark_lift``); the
reconstruction keeps the lift's part (``Personalized.lift``), so the two can be told apart.
For held-out synthetic identities (seed 4242, N frames each) and each CHECKPOINT, printed:

* the 3D frame error (per-frame shapes against the truth, skin, rigid alignment, mm) and the
  neutral's error, with Delta_0^S as trained, with the lift alone (D_S's Delta_0^S dropped),
  and with the template (no identity at all);
* D_S's Delta_0^S split into its mean over the identities (``common``: the same for every
  face; ``shape`` is that mean without its translation) and what is left per identity
  (``per identity``), mean norm over the skin in mm.

A D_S that had learned identity from the images would have a large per-identity part, and
dropping it would make the errors worse.

Usage: ``python bench/probe_identity_path.py CHECKPOINT [CHECKPOINT ...] [--identities 12]``
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

PROBE_SEED = 4242
"""Held-out corpus seed (neither the training seed nor Table 1's)."""
MM_PER_M = 1000.0


def probe(checkpoint: Path, identities: int, frames: int) -> str:
    """The probe's lines for one checkpoint."""
    import torch

    from ml_backend.geometry.alignment import aligned_error_mm
    from ml_backend.template import SKIN, load
    from ml_backend.train.compose import frame_shapes
    from ml_backend.train.corpus import SyntheticCorpus, collate
    from ml_backend.train.loop import load_joint_model

    template = load()
    config, joint = load_joint_model(checkpoint, template)
    face = joint.face
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PROBE_SEED, frames=frames)
    skin = template.vertex_part == SKIN
    errors: dict[str, list[tuple[float, float]]] = {"as trained": [], "lift alone": [], "template": []}
    predicted = []
    for index in range(identities):
        sample = corpus[index]
        batch = collate([sample], torch.device("cpu"))
        with torch.no_grad():
            rec = joint.reconstruct(batch.images, landmarks468=batch.landmarks468)
            if rec.model.lift is None:
                return (
                    f"{checkpoint}: no landmark lift in this row (or no shape corrections); nothing to split"
                )
            weights = rec.track.weights.reshape(1, frames, -1)
            variants = {
                "as trained": rec.model,
                "lift alone": replace(rec.model, delta0=rec.model.lift),
                "template": replace(rec.model, delta0=torch.zeros_like(rec.model.delta0)),
            }
            for name, model in variants.items():
                shapes = frame_shapes(model, face, weights).numpy()
                frame = np.mean(
                    [aligned_error_mm(shapes[f], sample.vertices[f], skin) for f in range(frames)]
                )
                neutral = aligned_error_mm(
                    template.neutral + model.delta0[0].numpy(), sample.identity.neutral, skin
                )
                errors[name].append((float(frame), float(neutral)))
            predicted.append(rec.model.predicted_delta0()[0].numpy()[skin] * MM_PER_M)
    stack = np.stack(predicted)
    common = stack.mean(0)
    shape = common - common.mean(0)
    lines = [f"{checkpoint} ({identities} identities x {frames} frames, seed {PROBE_SEED})"]
    lines.append(f"  {'identity':<12} {'frame mm':>9} {'neutral mm':>11}")
    for name, values in errors.items():
        frame, neutral = np.mean(values, axis=0)
        lines.append(f"  {name:<12} {frame:9.3f} {neutral:11.3f}")
    common_mm = float(np.linalg.norm(common, axis=1).mean())
    shape_mm = float(np.linalg.norm(shape, axis=1).mean())
    own_mm = float(np.linalg.norm(stack - common, axis=2).mean())
    lines.append(
        f"  D_S's Delta_0^S: common {common_mm:.3f} mm (shape {shape_mm:.3f}), per identity {own_mm:.3f} mm"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", type=Path, nargs="+")
    parser.add_argument("--identities", type=int, default=12)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    for checkpoint in args.checkpoints:
        print(probe(checkpoint, args.identities, args.frames), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
