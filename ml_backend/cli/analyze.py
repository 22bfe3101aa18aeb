"""``facepersona analyze INPUT --out WORKDIR``: the video front end on the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..progress import JsonLinesProgress, TerminalBar
from ..runtime.face_models import DEFAULT_MESH_MODEL, MESH_MODELS
from ..video.selection import DEFAULT_SELECT

DESCRIPTION = (
    "Analyze a video (mp4, mov, avi, mkv), a folder of images or one image into WORKDIR "
    "(analysis.json + arrays); a rerun with the same input and options reuses the cache."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``analyze`` verb's options."""
    parser.add_argument("input", help="video file, image folder or image")
    parser.add_argument(
        "--out", required=True, metavar="WORKDIR", help="work directory for the analysis cache"
    )
    parser.add_argument(
        "--frames",
        default="all",
        metavar="SPEC",
        help='frames to analyze: "all", "START:STOP[:STEP]" (e.g. "0:300:2") or a list "5,10,20"',
    )
    parser.add_argument(
        "--mirrored", action="store_true", help="the input is a mirrored (selfie) view; un-mirror it"
    )
    parser.add_argument(
        "--select",
        default=str(DEFAULT_SELECT),
        metavar="N|LIST",
        help=f"frames to choose for personalization: a count (default {DEFAULT_SELECT}) or a list '3,40,97'",
    )
    parser.add_argument(
        "--iris",
        action="store_true",
        help="also run MediaPipe's iris model (the default mesh finds irises itself)",
    )
    parser.add_argument(
        "--mesh-model",
        choices=sorted(MESH_MODELS),
        default=DEFAULT_MESH_MODEL,
        help="landmark model: MediaPipe's attention mesh (refined lips, lids, irises; default) or the base mesh",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads per model (default 1)")
    parser.add_argument("--force", action="store_true", help="analyze again even if the cache matches")
    parser.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")


def _parse_select(text: str) -> int | list[int]:
    from ..errors import InputError

    try:
        if "," in text:
            return [int(t) for t in text.split(",") if t.strip()]
        return int(text)
    except ValueError:
        raise InputError(
            f"--select {text!r}: give a count such as 20 or frame numbers such as 3,40,97"
        ) from None


def analysis_frames(workdir: str | Path) -> int | None:
    """Frames analyzed in ``workdir`` (from its manifest), or None without a readable analysis."""
    from ..video.cache import read_manifest

    manifest = read_manifest(Path(workdir))
    try:
        return int(manifest["frames"]["analyzed"]) if manifest else None
    except (KeyError, TypeError, ValueError):
        return None


def check_workdir(input_path: str, workdir: str, frames: str, force: bool) -> None:
    """``workdir`` checked writable, with room for an analysis of the frames ``frames`` selects.

    A work folder that already holds an analysis is only checked writable unless ``force``: a
    rerun with the same input reuses it, and ``analyze`` checks the room itself when it must
    analyze again.  An input that cannot be opened is left for ``analyze`` to report.
    """
    from ..errors import InputError
    from ..outputs import check_output_dir
    from ..video.frames import parse_frame_spec
    from ..video.pipeline import estimate_bytes
    from ..video.sources import open_source

    estimate = 0
    if force or analysis_frames(workdir) is None:
        try:
            count = len(parse_frame_spec(frames).indices(open_source(input_path).frame_count))
        except InputError:
            count = 0
        estimate = estimate_bytes(count)
    check_output_dir(workdir, estimate)


def command(args: argparse.Namespace) -> int:
    """Run ``analyze``; prints a summary and the warnings; returns the exit code."""
    from ..video.clean import folder_usage
    from ..video.pipeline import analyze

    check_workdir(args.input, args.out, args.frames, args.force)
    progress = JsonLinesProgress() if args.progress_json else TerminalBar("analyze")
    analysis = analyze(
        args.input,
        args.out,
        frames=args.frames,
        mirrored=args.mirrored,
        select=_parse_select(args.select),
        progress=progress,
        threads=args.threads,
        force=args.force,
        iris=args.iris,
        mesh_model=args.mesh_model,
    )
    stream = sys.stderr if args.progress_json else sys.stdout
    for message in analysis.warnings:
        print(f"warning: {message}", file=stream)
    frames = analysis.manifest["frames"]
    print(
        f"analyzed {frames['analyzed']} frames ({frames['with_face']} with a face) -> {args.out}; "
        f"selected {len(analysis.selected)} frames: {analysis.selected.tolist()}",
        file=stream,
    )
    views = analysis.manifest.get("stats", {}).get("view_coverage_deg", {})
    if len(views.get("yaw", [])) == 2 and len(views.get("pitch", [])) == 2:
        (yaw_low, yaw_high), (pitch_low, pitch_high) = views["yaw"], views["pitch"]
        print(
            f"views: yaw {yaw_low:+.0f} to {yaw_high:+.0f}, pitch {pitch_low:+.0f} to {pitch_high:+.0f} degrees",
            file=stream,
        )
    print(
        f"work folder: {folder_usage(args.out).describe()} (facepersona clean shows and trims it)",
        file=stream,
    )
    return 0
