"""``facepersona export CHECKPOINT``: a training checkpoint to the ONNX nets, with the parity check."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..formats.nets_info import MODELS_DIR


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``export`` verb's options."""
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--models", type=Path, default=MODELS_DIR)


def command(args: argparse.Namespace) -> int:
    from ..template import load
    from ..train.publish import publish

    diffs = publish(args.checkpoint, load(), args.models)
    print(f"exported to {args.models}; max |onnx - torch| = {max(diffs.values()):.2e}")
    return 0
