"""``facepersona personalize WORKDIR``: ModelNet over the chosen frames -> a persona (feed-forward)."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import outputs
from .common import emit_result, parse_frames, progress_for

DESCRIPTION = (
    "Run ModelNet (onnxruntime) on the analysis's selected frames (or --frames) and write a "
    "persona: personalized neutral, 56 blendshapes, static and dynamic albedo.  The static albedo is "
    "the person's own skin, baked from the same frames (--texture model: the net's albedo)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``personalize`` verb's options."""
    from ..runtime.nets import MODELS_DIR
    from ..texture.persona_texture import DEFAULT_TEXTURE_SIZE, TEXTURE_SIZES, TEXTURE_SOURCES, TextureSource

    parser.add_argument("workdir", type=Path, help="analysis work directory (facepersona analyze)")
    parser.add_argument("--frames", help="source frame numbers to use, e.g. 3,10,25 (default: the selection)")
    parser.add_argument("--out", type=Path, help="persona file to write (default: WORKDIR/persona.persona)")
    parser.add_argument("--models", type=Path, default=MODELS_DIR, help="folder with the ModelNet ONNX files")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (default 1)")
    parser.add_argument(
        "--texture",
        choices=TEXTURE_SOURCES,
        default=TextureSource.FRAMES.value,
        help="static albedo: baked from the frames (default) or the net's own",
    )
    parser.add_argument(
        "--texture-size",
        type=int,
        choices=TEXTURE_SIZES,
        default=DEFAULT_TEXTURE_SIZE,
        help="texels (default 512)",
    )
    parser.add_argument("--progress-json", action="store_true", help="progress as JSON lines on stdout")


def command(args: argparse.Namespace) -> int:
    from ..formats import persona as persona_format
    from ..formats.persona import PERSONA_NAME
    from ..personalize.feedforward import personalize
    from ..texture.persona_texture import TextureSource
    from .analyze import analysis_frames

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
        texture=TextureSource(args.texture),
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
