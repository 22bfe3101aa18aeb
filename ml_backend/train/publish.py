"""From a training checkpoint to the shipped ONNX files (+ JSON), with an onnxruntime parity check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..errors import FormatError
from ..nets.export import PARITY_ATOL, export_models, parity
from ..template import Template
from .checkpoint import load_checkpoint, read_metadata
from .corpus import SyntheticCorpus
from .loop import RECORD_NAME, build_nets

PARITY_SEED = 424242
"""Corpus seed of the images used for the parity check (never used for training)."""
PARITY_IDENTITIES = 2


def publish(checkpoint: Path, template: Template, models_dir: Path) -> dict[str, float]:
    """Export the nets of ``checkpoint`` into ``models_dir`` and check parity; returns the max diffs.

    Raises :class:`FormatError` when onnxruntime and torch differ by more than ``PARITY_ATOL``.
    """
    config, _ = read_metadata(checkpoint)
    modelnet, tracknet = build_nets(config, template)
    state = load_checkpoint(checkpoint, config, modelnet, tracknet, None)
    record_path = checkpoint.parent / RECORD_NAME
    record = json.loads(record_path.read_text()) if record_path.exists() else {}
    record.setdefault("steps", state.step)
    record.setdefault("duration_s", round(state.elapsed_s, 1))
    record.setdefault("final_losses", state.losses)
    export_models(
        modelnet,
        tracknet,
        template.masks,
        config,
        models_dir,
        template_id=template.template_id,
        blendshape_names=template.names,
        record=record,
    )
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=PARITY_SEED)
    frames = config.corpus.frames_per_identity
    images = np.concatenate([corpus[i].images for i in range(PARITY_IDENTITIES)])
    diffs = parity(
        modelnet,
        tracknet,
        template.masks,
        config,
        models_dir,
        torch.from_numpy(images).permute(0, 3, 1, 2).contiguous(),
        frames,
    )
    worst = max(diffs, key=diffs.get)
    if diffs[worst] > PARITY_ATOL:
        raise FormatError(
            f"ONNX export of {checkpoint} differs from torch by {diffs[worst]:.3g} on {worst} "
            f"(limit {PARITY_ATOL}); report this with the checkpoint"
        )
    return diffs
