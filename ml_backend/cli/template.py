"""``facepersona template``: inspect the template face and export its shapes as OBJ."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.regions import Region
from ..template.labels import PART_NAMES

MM_PER_M = 1000.0


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``template`` verb's options and its ``info`` and ``export-obj`` sub-commands."""
    parser.add_argument("--asset", type=Path, default=None, help="another template .npz (default: shipped)")
    sub = parser.add_subparsers(dest="template_command", metavar="COMMAND", required=True)
    info = sub.add_parser("info", help="counts, blendshape names and sizes")
    info.set_defaults(func=run_info)
    export = sub.add_parser("export-obj", help="write the neutral or one blendshape as OBJ with UVs")
    export.add_argument("path", type=Path)
    export.add_argument("--shape", default="neutral", help="blendshape name (default: neutral)")
    export.add_argument("--weight", type=float, default=1.0, help="blendshape weight (default 1)")
    export.set_defaults(func=run_export)


def _load(args: argparse.Namespace):
    from ..template import load

    return load(args.asset)


def run_info(args: argparse.Namespace) -> int:
    """Print counts, sizes, parts and every blendshape with its largest displacement."""
    tpl = _load(args)
    extent = tpl.neutral.max(axis=0) - tpl.neutral.min(axis=0)
    print(f"template {tpl.template_id} (format version {tpl.version})")
    print(f"vertices {tpl.num_vertices}, faces {len(tpl.faces)}, blendshapes {tpl.num_blendshapes}")
    for label, name in enumerate(PART_NAMES):
        print(
            f"  {name}: {int((tpl.vertex_part == label).sum())} vertices, "
            f"{int((tpl.face_part == label).sum())} faces"
        )
    print(f"size (m) X {extent[0]:.3f}  Y {extent[1]:.3f}  Z {extent[2]:.3f}")
    print(f"UV maps {tpl.masks.shape[1]}x{tpl.masks.shape[2]}, display albedo {tpl.albedo_hires.shape[0]}")
    counts = np.bincount(tpl.parsing_uv.ravel(), minlength=len(Region))
    print("parsing T texels: " + ", ".join(f"{r.name.lower()} {counts[r]}" for r in Region))
    print("blendshapes (max displacement mm):")
    peak = np.linalg.norm(tpl.deltas, axis=2).max(axis=1) * MM_PER_M
    for name, mm in zip(tpl.names, peak, strict=True):
        print(f"  {name:22s} {mm:6.1f}")
    return 0


def run_export(args: argparse.Namespace) -> int:
    """Write ``args.path`` as OBJ."""
    from ..template.obj import write_obj

    tpl = _load(args)
    if args.shape == "neutral":
        positions = tpl.neutral
    elif args.shape in tpl.names:
        positions = tpl.neutral + args.weight * tpl.deltas[tpl.index(args.shape)]
    else:
        raise InputError(f"unknown shape '{args.shape}'; use 'neutral' or one of: {', '.join(tpl.names)}")
    write_obj(
        args.path, positions, tpl.uv, tpl.faces, comment=f"{tpl.template_id} {args.shape} w={args.weight}"
    )
    print(f"{args.path}: {args.shape} ({tpl.num_vertices} vertices)")
    return 0
