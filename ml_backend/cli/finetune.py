"""CLI verb ``train-personalization`` (torch is imported only when it runs).

The extension runs it as a subprocess of the backend Python with ``--progress-json``: one JSON
object per line (``{"progress": f, "message": m}``), the last one carrying the output paths
and the held-out errors; SIGINT / SIGTERM cancel cleanly (exit 130, earlier results kept).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import cancel_on_signals, parse_frames, progress_for

EXIT_CANCELLED = 130


DESCRIPTION = (
    "Self-supervised fine-tuning of the shipped ModelNet and TrackNet on the selected frames "
    "of an analysis (same losses as training, FaceMesh landmarks and parsing maps as targets). Writes "
    "OUT/persona.persona, OUT/models/ (fine-tuned ONNX, for `track --models`) and "
    "OUT/finetune_report.json with held-out landmark and photometric errors before / after."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``train-personalization`` verb's options."""
    from ..runtime.nets import MODELS_DIR

    parser.add_argument("workdir", type=Path, help="analysis work directory")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--frames", help="source frames to train on, e.g. 3,10,25 (default: the selection)")
    parser.add_argument("--max-seconds", type=float, default=180.0, help="wall-time budget (default 180)")
    parser.add_argument("--max-steps", type=int, default=400, help="step limit (default 400)")
    parser.add_argument("--frames-per-step", type=int, default=2, help="frames rendered per step (default 2)")
    parser.add_argument("--lr", type=float, default=5e-4, help="Adam learning rate (default 5e-4)")
    parser.add_argument(
        "--patience", type=int, default=40, help="early-stopping patience in steps (default 40)"
    )
    parser.add_argument("--models", type=Path, default=MODELS_DIR, help="the shipped ONNX nets to start from")
    parser.add_argument(
        "--checkpoint", type=Path, help="start from a training checkpoint instead of the ONNX"
    )
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")


def command(args: argparse.Namespace) -> int:
    from ..personalize.finetune_output import check_outputs

    check_outputs(args.out, args.models)  # before torch is imported and the nets are built
    from ..errors import CancelledError
    from ..personalize.finetune import FinetuneOptions, finetune

    options = FinetuneOptions(
        max_seconds=args.max_seconds,
        max_steps=args.max_steps,
        frames_per_step=args.frames_per_step,
        learning_rate=args.lr,
        patience=args.patience,
        threads=args.threads,
        models_dir=args.models,
        checkpoint=args.checkpoint,
    )
    with cancel_on_signals() as cancel:
        try:
            result = finetune(
                args.workdir,
                args.out,
                parse_frames(args.frames),
                options,
                progress_for(args, "fine-tune"),
                cancel,
            )
        except CancelledError as error:
            if args.progress_json:
                print(json.dumps({"progress": 1.0, "message": str(error), "cancelled": True}), flush=True)
            else:
                print(f"facepersona train-personalization: {error}")
            return EXIT_CANCELLED
    payload = {"progress": 1.0, "message": "done", **result.to_json()}
    if args.progress_json:
        print(json.dumps(payload), flush=True)
    else:
        b, a = result.before, result.after
        print(
            f"fine-tuned {result.steps} steps in {result.seconds:.0f} s ({result.stopped}) from {result.start}\n"
            f"  held-out landmark NME {b['landmark_nme']:.4f} -> {a['landmark_nme']:.4f}, "
            f"photometric {b['photometric_l21']:.4f} -> {a['photometric_l21']:.4f}\n"
            f"  persona: {result.persona_path}\n  models: {result.models_dir}\n  report: {result.report_path}"
        )
        for note in result.notes:
            print(f"  note: {note}")
    return 0
