"""``facepersona export-motion``: a motion -> Live Link Face CSV; a persona -> OBJ (+ albedo PNG).

``export`` (checkpoint -> ONNX) is the training's verb, hence ``export-motion``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import outputs
from ..errors import InputError

DESCRIPTION = (
    "Convert FacePersona files for other tools: a motion to a Live Link Face CSV, a persona "
    "to a neutral OBJ with its albedo as PNG (and optionally one OBJ per blendshape)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``export-motion`` verb's options."""
    parser.add_argument("--motion", type=Path, help="motion (.npz) to export")
    parser.add_argument("--csv", type=Path, help="Live Link Face CSV to write")
    parser.add_argument("--start-frame", type=int, default=0, help="timecode of the first frame (frames)")
    parser.add_argument("--persona", type=Path, help="persona to export")
    parser.add_argument("--obj", type=Path, help="neutral OBJ to write (albedo PNG next to it)")
    parser.add_argument(
        "--blendshapes", action="store_true", help="also write one OBJ per blendshape next to --obj"
    )


def command(args: argparse.Namespace) -> int:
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
