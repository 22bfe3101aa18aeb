"""``facepersona track WORKDIR``: the landmark expression solve over a whole video -> a motion."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import outputs
from ..errors import InputError
from .common import cancel_on_signals, emit_result, progress_for

MOTION_NAME = "motion.npz"
"""Default motion file inside a work directory."""
DESCRIPTION = (
    "Track every analyzed frame: TrackNet for the starting pose and light, the landmark expression solve, gaze from "
    "the iris, One-Euro smoothing, optional neutral calibration. Writes a motion (.npz) and optionally "
    "a Live Link Face CSV."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``track`` verb's options."""
    from ..runtime.nets import MODELS_DIR
    from ..track import OneEuroSettings, TrackOptions

    parser.add_argument("workdir", type=Path, help="analysis work directory")
    parser.add_argument(
        "--persona", type=Path, help="persona (default: WORKDIR/persona.persona, else the template)"
    )
    parser.add_argument("--out", type=Path, help="motion file (default: WORKDIR/motion.npz)")
    parser.add_argument("--csv", type=Path, help="also write a Live Link Face CSV here")
    parser.add_argument("--models", type=Path, default=MODELS_DIR, help="folder with tracknet.onnx")
    euro = OneEuroSettings()
    parser.add_argument(
        "--min-cutoff",
        type=float,
        default=euro.min_cutoff_hz,
        help=f"One-Euro min cutoff in Hz (default {euro.min_cutoff_hz})",
    )
    parser.add_argument(
        "--beta", type=float, default=euro.beta, help=f"One-Euro speed coefficient (default {euro.beta})"
    )
    parser.add_argument("--no-smooth", action="store_true", help="no temporal smoothing")
    parser.add_argument("--neutral", help="neutral calibration: 'auto' or a source frame number")
    parser.add_argument(
        "--calibrate-head", action="store_true", help="also make the neutral frame's head pose the rest"
    )
    parser.add_argument(
        "--refine",
        choices=("auto", "always", "never"),
        default=TrackOptions.refine,
        help="landmark solve: every frame (always, default), where TrackNet is unsure (auto), or TrackNet alone",
    )
    parser.add_argument(
        "--photometric-blink",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="let the eyes' image contrast finish blinks the landmarks began (default on)",
    )
    parser.add_argument("--no-gaze", action="store_true", help="do not estimate eyeLook channels")
    parser.add_argument(
        "--no-video-neutral",
        action="store_true",
        help="keep the persona's neutral instead of the clip's most relaxed frames (for a person who "
        "never relaxes the face in the clip, e.g. smiles throughout)",
    )
    parser.add_argument(
        "--independent-blinks",
        action="store_true",
        help="do not draw the weaker eye's blink toward the stronger one's",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    parser.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")


def parse_neutral(text: str | None) -> int | str | None:
    """``--neutral``: None, 'auto' or a frame number."""
    if text is None or text == "auto":
        return text
    try:
        return int(text)
    except ValueError as error:
        raise InputError(f"--neutral must be 'auto' or a frame number, got {text!r}") from error


def command(args: argparse.Namespace) -> int:
    from ..formats import livelink
    from ..formats import motion as motion_format
    from ..formats.persona import load as load_persona
    from ..track import OneEuroSettings, TrackOptions, track_with_report

    options = TrackOptions(
        smoothing=OneEuroSettings(min_cutoff_hz=args.min_cutoff, beta=args.beta),
        smooth=not args.no_smooth,
        neutral_frame=parse_neutral(args.neutral),
        calibrate_head=args.calibrate_head,
        refine=args.refine,
        photometric_blink=args.photometric_blink,
        gaze=not args.no_gaze,
        absorb_neutral=not args.no_video_neutral,
        couple_blinks=not args.independent_blinks,
        models_dir=args.models,
        threads=args.threads,
    )
    persona = load_persona(args.persona) if args.persona else None
    out = check_track_outputs(args, persona)
    with cancel_on_signals() as cancel:
        motion, report = track_with_report(
            args.workdir, persona, options, progress_for(args, "track"), cancel
        )
    motion_format.save(motion, out)
    payload: dict[str, object] = {
        "motion": str(out),
        "frames": motion.num_frames,
        "nme": round(float(report.nme_source.mean()), 4),
        "refined_frames": int(report.refined.sum()),
        "notes": report.notes,
        "flags": {str(frame): list(reasons) for frame, reasons in report.flags.items()},
    }
    if args.csv:
        payload["warnings"] = livelink.write_csv(motion, args.csv)
        payload["csv"] = str(args.csv)
    text = (
        f"tracked {motion.num_frames} frames at {motion.fps:g} fps, landmark NME {report.nme_source.mean():.4f} "
        f"({int(report.refined.sum())} refined) -> {out}" + (f", {args.csv}" if args.csv else "")
    )
    for note in report.notes:
        text += f"\n  note: {note}"
    for warning in payload.get("warnings", []):
        text += f"\n  warning: {warning}"
    emit_result(args, payload, text)
    return 0


def check_track_outputs(args: argparse.Namespace, persona: object | None) -> Path:
    """The motion path ``track`` writes; it and ``--csv`` checked writable with room first."""
    from ..template import load as load_template
    from .analyze import analysis_frames

    frames = analysis_frames(args.workdir)
    channels = len(persona.blendshape_names) if persona is not None else load_template().num_blendshapes
    estimate = outputs.motion_bytes(frames or 0, channels)
    out = outputs.check_workdir_output(args.workdir, args.out, MOTION_NAME, estimate, frames is not None)
    if args.csv:
        outputs.check_output_file(args.csv, outputs.livelink_csv_bytes(frames or 0))
    return out
