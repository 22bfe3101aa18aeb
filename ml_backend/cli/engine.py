"""CLI verbs ``personalize``, ``track`` and ``export-motion`` (the engine an artist's request runs through).

``export`` (checkpoint -> ONNX) belongs to the training verbs, so motion / persona export is
``export-motion``.  Heavy modules are imported inside the verbs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from .. import outputs
from ..errors import InputError
from ..progress import JsonLinesProgress, ProgressCallback, TerminalBar

MOTION_NAME = "motion.npz"
"""Default motion file inside a work directory."""


@contextlib.contextmanager
def cancel_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT / SIGTERM while the block runs (previous handlers restored after).

    Jobs check it between steps and raise ``CancelledError``; files are written atomically, so
    the last good result stays in place.
    """
    event = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield event
        return

    def handler(signum: int, frame: object) -> None:
        event.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield event
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def progress_for(args: argparse.Namespace, label: str) -> ProgressCallback:
    """A JSON-lines reporter with ``--progress-json``, else a terminal bar on stderr."""
    return JsonLinesProgress() if getattr(args, "progress_json", False) else TerminalBar(label)


def emit_result(args: argparse.Namespace, payload: dict[str, object], text: str) -> None:
    """Print the final result: one JSON line with ``--progress-json``, else ``text``."""
    if getattr(args, "progress_json", False):
        print(json.dumps({"progress": 1.0, "message": "done", **payload}), flush=True)
    else:
        print(text)


def parse_frames(text: str | None) -> list[int] | None:
    """``"3,10,25"`` -> [3, 10, 25]; None stays None."""
    if text is None:
        return None
    try:
        frames = [int(part) for part in text.replace(" ", "").split(",") if part]
    except ValueError as error:
        raise InputError(
            f"--frames must be comma-separated frame numbers like 3,10,25, got {text!r}"
        ) from error
    if not frames:
        raise InputError("--frames is empty; list frame numbers like 3,10,25 or leave it out")
    return frames


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``personalize``, ``track`` and ``export-motion``."""
    _add_personalize(subparsers)
    _add_track(subparsers)
    _add_export(subparsers)


def _add_personalize(subparsers: argparse._SubParsersAction) -> None:
    from ..runtime.nets import MODELS_DIR
    from ..texture.persona_texture import DEFAULT_TEXTURE_SIZE, TEXTURE_SIZES, TEXTURE_SOURCES

    p = subparsers.add_parser(
        "personalize",
        help="ModelNet over selected frames -> a persona (feed-forward)",
        description="Run ModelNet (onnxruntime) on the analysis's selected frames (or --frames) and write a "
        "persona: personalized neutral, 56 blendshapes, static and dynamic albedo.  The static albedo is "
        "the person's own skin, baked from the same frames (--texture model: the net's albedo).",
    )
    p.add_argument("workdir", type=Path, help="analysis work directory (facepersona analyze)")
    p.add_argument("--frames", help="source frame numbers to use, e.g. 3,10,25 (default: the selection)")
    p.add_argument("--out", type=Path, help="persona file to write (default: WORKDIR/persona.persona)")
    p.add_argument("--models", type=Path, default=MODELS_DIR, help="folder with the ModelNet ONNX files")
    p.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    p.add_argument(
        "--texture",
        choices=TEXTURE_SOURCES,
        default="frames",
        help="static albedo: baked from the frames (default) or the net's own",
    )
    p.add_argument(
        "--texture-size",
        type=int,
        choices=TEXTURE_SIZES,
        default=DEFAULT_TEXTURE_SIZE,
        help="texels (default 512)",
    )
    p.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")
    p.set_defaults(func=run_personalize)


def _add_track(subparsers: argparse._SubParsersAction) -> None:
    from ..runtime.nets import MODELS_DIR
    from ..track import OneEuroSettings, TrackOptions

    t = subparsers.add_parser(
        "track",
        help="the landmark expression solve over a whole video -> a motion",
        description="Track every analyzed frame: TrackNet for the starting pose and light, the landmark expression solve, gaze from "
        "the iris, One-Euro smoothing, optional neutral calibration. Writes a motion (.npz) and optionally "
        "a Live Link Face CSV.",
    )
    t.add_argument("workdir", type=Path, help="analysis work directory")
    t.add_argument(
        "--persona", type=Path, help="persona (default: WORKDIR/persona.persona, else the template)"
    )
    t.add_argument("--out", type=Path, help="motion file (default: WORKDIR/motion.npz)")
    t.add_argument("--csv", type=Path, help="also write a Live Link Face CSV here")
    t.add_argument("--models", type=Path, default=MODELS_DIR, help="folder with tracknet.onnx")
    euro = OneEuroSettings()
    t.add_argument(
        "--min-cutoff",
        type=float,
        default=euro.min_cutoff_hz,
        help=f"One-Euro min cutoff in Hz (default {euro.min_cutoff_hz})",
    )
    t.add_argument(
        "--beta", type=float, default=euro.beta, help=f"One-Euro speed coefficient (default {euro.beta})"
    )
    t.add_argument("--no-smooth", action="store_true", help="no temporal smoothing")
    t.add_argument("--neutral", help="neutral calibration: 'auto' or a source frame number")
    t.add_argument(
        "--calibrate-head", action="store_true", help="also make the neutral frame's head pose the rest"
    )
    t.add_argument(
        "--refine",
        choices=("auto", "always", "never"),
        default=TrackOptions.refine,
        help="landmark solve: every frame (always, default), where TrackNet is unsure (auto), or TrackNet alone",
    )
    t.add_argument(
        "--photometric-blink",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="let the eyes' image contrast finish blinks the landmarks began (default on)",
    )
    t.add_argument("--no-gaze", action="store_true", help="do not estimate eyeLook channels")
    t.add_argument(
        "--no-video-neutral",
        action="store_true",
        help="keep the persona's neutral instead of the clip's most relaxed frames (for a person who "
        "never relaxes the face in the clip, e.g. smiles throughout)",
    )
    t.add_argument(
        "--independent-blinks",
        action="store_true",
        help="do not draw the weaker eye's blink toward the stronger one's",
    )
    t.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    t.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")
    t.set_defaults(func=run_track)


def _add_export(subparsers: argparse._SubParsersAction) -> None:
    e = subparsers.add_parser(
        "export-motion",
        help="motion -> Live Link Face CSV; persona -> OBJ (+ albedo PNG)",
        description="Convert FacePersona files for other tools: a motion to a Live Link Face CSV, a persona "
        "to a neutral OBJ with its albedo as PNG (and optionally one OBJ per blendshape).",
    )
    e.add_argument("--motion", type=Path, help="motion (.npz) to export")
    e.add_argument("--csv", type=Path, help="Live Link Face CSV to write")
    e.add_argument("--start-frame", type=int, default=0, help="timecode of the first frame (frames)")
    e.add_argument("--persona", type=Path, help="persona to export")
    e.add_argument("--obj", type=Path, help="neutral OBJ to write (albedo PNG next to it)")
    e.add_argument(
        "--blendshapes", action="store_true", help="also write one OBJ per blendshape next to --obj"
    )
    e.set_defaults(func=run_export)


def run_personalize(args: argparse.Namespace) -> int:
    from ..formats import persona as persona_format
    from ..formats.persona import PERSONA_NAME
    from ..personalize.feedforward import personalize
    from ..video.cli import analysis_frames

    estimate = outputs.persona_estimate(args.texture_size)
    analyzed = analysis_frames(args.workdir) is not None
    out = outputs.check_workdir_output(args.workdir, args.out, PERSONA_NAME, estimate, analyzed)
    progress = progress_for(args, "personalize")
    result = personalize(
        args.workdir,
        parse_frames(args.frames),
        progress,
        models_dir=args.models,
        threads=args.threads,
        texture=args.texture,
        texture_size=args.texture_size,
    )
    persona_format.save(result, out)
    frames = list(result.metadata["frames_used"])
    emit_result(
        args,
        {
            "persona": str(out),
            "frames_used": frames,
            "model": result.metadata["model"],
            "texture": result.metadata.get("texture", {"source": "model"}),
        },
        f"persona from {len(frames)} frames ({result.metadata['model']}; {texture_summary(result)}) -> {out}",
    )
    return 0


def texture_summary(persona: object) -> str:
    """One line on the persona's static albedo: baked (its size and skin coverage) or the net's."""
    texture = persona.metadata.get("texture")
    if not texture:
        return "albedo from the net"
    left = texture.get("frames_left_out") or []
    note = f", frames {left} left out" if left else ""
    return f"texture {texture['size']}px from {len(texture['frames'])} frames, {texture['skin_coverage']:.0%} of the skin seen{note}"


def parse_neutral(text: str | None) -> int | str | None:
    """``--neutral``: None, 'auto' or a frame number."""
    if text is None or text == "auto":
        return text
    try:
        return int(text)
    except ValueError as error:
        raise InputError(f"--neutral must be 'auto' or a frame number, got {text!r}") from error


def run_track(args: argparse.Namespace) -> int:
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
    from ..video.cli import analysis_frames

    frames = analysis_frames(args.workdir)
    channels = len(persona.blendshape_names) if persona is not None else load_template().num_blendshapes
    estimate = outputs.motion_bytes(frames or 0, channels)
    out = outputs.check_workdir_output(args.workdir, args.out, MOTION_NAME, estimate, frames is not None)
    if args.csv:
        outputs.check_output_file(args.csv, outputs.livelink_csv_bytes(frames or 0))
    return out


def run_export(args: argparse.Namespace) -> int:
    from ..formats.persona import load as load_persona

    if not ((args.motion and args.csv) or (args.persona and args.obj)):
        raise InputError("give --motion with --csv, and/or --persona with --obj")
    if bool(args.motion) != bool(args.csv) or bool(args.persona) != bool(args.obj):
        raise InputError("--motion needs --csv and --persona needs --obj (and the other way round)")
    motion = load_arkit_motion(args.motion) if args.motion else None
    persona = load_persona(args.persona) if args.persona else None
    if motion is not None:
        outputs.check_output_file(args.csv, outputs.livelink_csv_bytes(motion.num_frames))
    if persona is not None:
        check_obj_outputs(persona, args.obj, args.blendshapes)
    lines: list[str] = []
    if motion is not None:
        lines += export_csv(motion, args.csv, args.start_frame)
    if persona is not None:
        lines += export_obj(persona, args.persona.name, args.obj, args.blendshapes)
    print("\n".join(lines))
    return 0


def load_arkit_motion(motion_path: Path) -> object:
    """The motion at ``motion_path``; raises when none of its channels is an ARKit name."""
    from ..formats.motion import load as load_motion
    from ..model.arkit import ARKIT_52

    motion = load_motion(motion_path)
    known = {name.lower() for name in ARKIT_52}
    if not any(name.lower() in known for name in motion.names):
        raise InputError(
            f"{motion_path}: none of its {len(motion.names)} channels ({', '.join(motion.names[:5])}...) is an "
            "ARKit blendshape name, so a Live Link CSV would be empty; retarget or rename the channels first"
        )
    return motion


def export_csv(motion: object, csv_path: Path, start_frame: int = 0) -> list[str]:
    """A loaded motion -> Live Link Face CSV at ``csv_path``; returns the lines to print."""
    from ..formats import livelink

    warnings = livelink.write_csv(motion, csv_path, start_frame=start_frame)
    return [f"wrote {csv_path} ({motion.num_frames} frames)", *(f"  warning: {w}" for w in warnings)]


def blendshape_folder(obj_path: Path) -> Path:
    """Where ``export-motion --blendshapes`` writes one OBJ per blendshape: ``<obj stem>_blendshapes``."""
    folder = obj_path.with_suffix("")
    return folder.parent / f"{folder.name}_blendshapes"


def check_obj_outputs(persona: object, obj_path: Path, blendshapes: bool) -> None:
    """The OBJ, its albedo PNG and (with ``blendshapes``) the blendshape folder checked writable with room."""
    one_obj = outputs.obj_bytes(persona.num_vertices, len(persona.faces))
    shapes = one_obj * persona.num_blendshapes if blendshapes else 0
    size = int(persona.albedo.shape[0])
    outputs.check_output_file(
        obj_path, one_obj + outputs.rgb_image_bytes(size, size) + shapes, create_folder=True
    )
    if blendshapes:
        outputs.check_output_dir(blendshape_folder(obj_path), shapes)


def export_obj(persona: object, source_name: str, obj_path: Path, blendshapes: bool) -> list[str]:
    """A loaded persona -> neutral OBJ + static albedo PNG (+ one OBJ per blendshape)."""
    import cv2
    import numpy as np

    from ..template.obj import write_obj
    from ..video.cache import write_json_atomic

    write_obj(
        obj_path,
        persona.neutral,
        persona.uv,
        persona.faces,
        comment=f"FacePersona neutral of {source_name}",
    )
    png = obj_path.with_suffix(".albedo.png")
    bgr = cv2.cvtColor((np.clip(persona.albedo, 0, 1) * 255 + 0.5).astype(np.uint8), cv2.COLOR_RGB2BGR)
    tmp = png.with_suffix(".tmp.png")
    if not cv2.imwrite(str(tmp), bgr):
        raise InputError(f"cannot write {png}; check the folder is writable")
    tmp.replace(png)
    lines = [f"wrote {obj_path} and {png}"]
    if blendshapes:
        folder = blendshape_folder(obj_path)
        for name, shape in zip(persona.blendshape_names, persona.blendshapes, strict=True):
            write_obj(folder / f"{name}.obj", shape, persona.uv, persona.faces, comment=name)
        write_json_atomic(folder / "names.json", {"blendshapes": list(persona.blendshape_names)})
        lines.append(f"wrote {len(persona.blendshape_names)} blendshape OBJs to {folder}")
    return lines
