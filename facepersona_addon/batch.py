# SPDX-License-Identifier: GPL-3.0-or-later
"""Batch verbs: ``blender -b -c facepersona <verb> ...`` and ``python -m facepersona_addon.batch <verb> ...``.

* ``blend``: persona (+ optional motion / Live Link take) -> a .blend with the persona
  object, its shape keys, the dynamic-albedo material and the animation.
* ``retarget``: motion + a rig .blend -> a copy of the rig .blend with a new action
  on the rig's shape keys (the input file is never overwritten).

The engine's ``facepersona blend`` / ``facepersona retarget`` run this module in a
Python that has bpy.  Each verb checks its ``--out`` can be written, with room for an estimate
of the ``.blend``, before it builds anything; a problem is one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import bpy

EXIT_OK = 0
EXIT_ERROR = 2
"""Exit status of a problem the user can fix (as the engine's command line)."""
EXIT_CANCELLED = 130


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="facepersona", description="FacePersona batch jobs inside Blender")
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    blend = verbs.add_parser("blend", help="write a .blend with a persona object, its material and animation")
    blend.add_argument("--persona", required=True, type=Path, help="persona file (.persona)")
    blend.add_argument(
        "--motion", type=Path, help="motion (.npz) or Live Link Face take (.csv) to animate it with"
    )
    blend.add_argument("--out", required=True, type=Path, help="the .blend to write")
    blend.add_argument("--name", default="Persona", help="object name (default: Persona)")
    blend.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    _add_timeline_argument(blend)

    retarget = verbs.add_parser("retarget", help="retarget a motion onto a rig's shape keys, as a new action")
    retarget.add_argument(
        "--motion", required=True, type=Path, help="motion (.npz) or Live Link Face take (.csv)"
    )
    retarget.add_argument("--rig", required=True, type=Path, help="the .blend holding the rig")
    retarget.add_argument("--object", help="the mesh with shape keys (default: the one with most shape keys)")
    retarget.add_argument("--preset", type=Path, help="name-mapping preset (JSON) with per-channel gains")
    retarget.add_argument("--head-bone", help="key head rotation on this bone of the rig's armature")
    retarget.add_argument("--no-head", action="store_true", help="do not key head rotation")
    retarget.add_argument("--action", default="FacePersonaRetarget", help="name of the new action")
    retarget.add_argument("--out", required=True, type=Path, help="the .blend to write (never the rig file)")
    retarget.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    _add_timeline_argument(retarget)
    keys = verbs.add_parser(
        "generate-keys", help="give a head mesh the persona's ARKit shape keys (deformation transfer)"
    )
    keys.add_argument("--rig", required=True, type=Path, help="the .blend holding the head mesh")
    keys.add_argument("--object", help="the head mesh (default: the mesh with the most vertices)")
    keys.add_argument("--persona", type=Path, help="persona file (.persona; default: the template's shapes)")
    keys.add_argument("--redetect", action="store_true", help="detect the landmarks again")
    keys.add_argument("--out", required=True, type=Path, help="the .blend to write (never the rig file)")
    keys.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    return parser


def _check_out(out: Path, overwrite: bool, estimate_bytes: int, protected: Path | None = None) -> None:
    """Refuse to write over the rig or (without ``overwrite``) an existing file, and make sure
    ``out`` can be written with room for ``estimate_bytes``; its folder is made when saving."""
    from ml_backend.errors import InputError
    from ml_backend.outputs import check_output_file

    if protected is not None and out.resolve() == protected.resolve():
        raise InputError(f"--out {out} is the input rig file; write the result to another file")
    if out.exists() and not overwrite:
        raise InputError(f"{out} exists; pass --overwrite to replace it or pick another --out")
    check_output_file(out, estimate_bytes, create_folder=True)


def _save(out: Path) -> None:
    """Save the open file as ``out`` (compressed); raises InputError naming ``out`` if Blender cannot."""
    from ml_backend.errors import InputError

    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(out.resolve()), check_existing=False, compress=True)
    except RuntimeError as error:
        reason = " ".join(str(error).split())
        raise InputError(
            f"cannot write {out}: {reason}; check the folder is writable and has free space"
        ) from None


def _open_rig(path: Path) -> None:
    """Open the rig file ``path``; raises InputError naming it if Blender cannot read it."""
    from ml_backend.errors import InputError

    if not path.is_file():
        raise InputError(f"rig file {path} does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path.resolve()))
    except RuntimeError as error:
        reason = " ".join(str(error).split()).removeprefix("Error: ")
        raise InputError(
            f"{path}: Blender cannot open it ({reason}); give a .blend file saved by Blender"
        ) from None


def _file_size(path: Path | None) -> int:
    return path.stat().st_size if path is not None and path.is_file() else 0


def _keyframes(motion: object | None) -> int:
    return motion.num_frames * len(motion.names) if motion is not None else 0


def _add_timeline_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timeline",
        choices=("MATCH_SCENE", "RESAMPLE"),
        help="fit the take to the timeline: set the scene to the clip's rate and length (MATCH_SCENE), "
        "or resample the take to the scene's rate (RESAMPLE); default: the file's own setting "
        "(MATCH_SCENE in a new scene)",
    )


def run_blend(args: argparse.Namespace) -> list[str]:
    from ml_backend.formats import persona as persona_format
    from ml_backend.outputs import blend_bytes

    from .animation import motion_io
    from .persona import build

    motion, warnings = motion_io.load_motion(str(args.motion)) if args.motion is not None else (None, [])
    _check_out(args.out, args.overwrite, blend_bytes(_file_size(args.persona), _keyframes(motion)))
    bpy.ops.wm.read_homefile(use_empty=True)
    persona = persona_format.load(args.persona)
    obj = build.build_persona_object(bpy.context, persona, args.name)
    lines = [f"persona {obj.name}: {persona.num_vertices} vertices, {persona.num_blendshapes} shape keys"]
    if motion is not None:
        lines += warnings
        bpy.context.scene.frame_start = 1
        applied = motion_io.apply_motion(
            bpy.context, obj, motion, f"{obj.name}Motion", timeline_fit=args.timeline
        )
        lines += [f"action {applied.shape_action}: {motion.num_frames} frames", applied.report]
        lines += [applied.timeline] if applied.timeline else []
    _save(args.out)
    lines.append(f"wrote {args.out}")
    return lines


def _pick_rig(name: str | None) -> bpy.types.Object:
    from ml_backend.errors import InputError

    from .animation.motion_io import shape_key_names

    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise InputError(
                f"no object {name!r} in the rig file; objects: {sorted(bpy.data.objects.keys())}"
            )
        return obj
    meshes = [o for o in bpy.data.objects if shape_key_names(o)]
    if not meshes:
        raise InputError("the rig file has no mesh with shape keys; retargeting drives shape keys by name")
    return max(meshes, key=lambda o: len(shape_key_names(o)))


def run_retarget(args: argparse.Namespace) -> list[str]:
    from ml_backend.errors import InputError
    from ml_backend.outputs import blend_bytes

    from .animation import motion_io

    if not args.rig.is_file():
        raise InputError(f"rig file {args.rig} does not exist")
    motion, warnings = motion_io.load_motion(str(args.motion))
    estimate = blend_bytes(_file_size(args.rig), _keyframes(motion))
    _check_out(args.out, args.overwrite, estimate, protected=args.rig)
    _open_rig(args.rig)
    rig = _pick_rig(args.object)
    applied = motion_io.apply_motion(
        bpy.context,
        rig,
        motion,
        args.action,
        preset=str(args.preset) if args.preset else None,
        head_bone=args.head_bone,
        head=not args.no_head,
        timeline_fit=args.timeline,
    )
    _save(args.out)
    timeline = [applied.timeline] if applied.timeline else []
    return [
        *warnings,
        applied.report,
        *timeline,
        f"action {applied.shape_action} on {rig.name}",
        f"wrote {args.out}",
    ]


def _pick_mesh(name: str | None) -> bpy.types.Object:
    from ml_backend.errors import InputError

    if name:
        return _pick_rig(name)
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    if not meshes:
        raise InputError("the file has no mesh; pass the .blend holding the head mesh")
    return max(meshes, key=lambda o: len(o.data.vertices))


def run_generate_keys(args: argparse.Namespace) -> list[str]:
    from ml_backend.errors import InputError
    from ml_backend.outputs import blend_bytes, check_output_file

    from .transfer import shape_keys_ops

    if not args.rig.is_file():
        raise InputError(f"rig file {args.rig} does not exist")
    _check_out(args.out, args.overwrite, blend_bytes(_file_size(args.rig)), protected=args.rig)
    shapes = shape_keys_ops.read_shapes(str(args.persona) if args.persona else "", "")
    _open_rig(args.rig)
    target = _pick_mesh(args.object)
    if target.type != "MESH":
        raise InputError(
            f"{target.name!r} is a {target.type.lower()}, not a mesh; pass --object with the head mesh"
        )
    new_positions = len(shapes.names) * len(target.data.vertices)
    estimate = blend_bytes(_file_size(args.rig), shape_key_vertices=new_positions)
    check_output_file(args.out, estimate, create_folder=True)
    plan = shape_keys_ops.plan_keys(target, shapes, args.redetect)
    line, warnings = shape_keys_ops.write_keys(bpy.context, target, plan, plan.compute())
    _save(args.out)
    return [*warnings, line, f"wrote {args.out}"]


VERBS = {"blend": run_blend, "retarget": run_retarget, "generate-keys": run_generate_keys}


def main(argv: Sequence[str]) -> int:
    """Run one batch verb; returns the process exit code: 0, 2 for a problem the user can fix
    (one line on stderr: the message, or the path and the fix of an ``OSError``), 130 when
    interrupted."""
    from ml_backend.errors import CancelledError, FacePersonaError
    from ml_backend.outputs import describe_os_error

    args = build_parser().parse_args(list(argv))
    try:
        for line in VERBS[args.verb](args):
            print(line)
    except (KeyboardInterrupt, CancelledError):
        print(f"facepersona {args.verb}: cancelled; nothing was written", file=sys.stderr)
        return EXIT_CANCELLED
    except FacePersonaError as error:
        print(f"facepersona {args.verb}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as error:
        print(f"facepersona {args.verb}: error: {describe_os_error(error)}", file=sys.stderr)
        return EXIT_ERROR
    return EXIT_OK


def cli_command(argv: list[str]) -> int:
    """The ``blender -c facepersona`` entry point (registered by the add-on)."""
    try:
        return main(argv)
    except SystemExit as done:  # argparse --help / usage errors
        return int(done.code or 0)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
