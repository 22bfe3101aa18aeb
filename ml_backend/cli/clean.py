"""``facepersona clean WORKDIR [--crops]``: what a work folder holds, and what a finished take can lose."""

from __future__ import annotations

import argparse
from pathlib import Path

DESCRIPTION = (
    "Remove an interrupted analysis, superseded analyses and temporary files from WORKDIR "
    "(with --crops also the face crops, the largest part; personalize and track then need the "
    "analysis again).  --dry-run only prints the sizes."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The ``clean`` verb's options."""
    parser.add_argument("workdir", type=Path, help="work folder (facepersona analyze --out)")
    parser.add_argument("--crops", action="store_true", help="also remove the analysis's face crops")
    parser.add_argument(
        "--dry-run", action="store_true", help="print the folder's size by part, remove nothing"
    )


def command(args: argparse.Namespace) -> int:
    """Run ``clean``; prints the sizes before and after."""
    from ..errors import InputError
    from ..video.clean import clean_workdir, folder_usage

    if args.dry_run:
        if not args.workdir.is_dir():
            raise InputError(f"{args.workdir}: no such work folder")
        print(f"{args.workdir}: {folder_usage(args.workdir).describe()}")
        return 0
    report = clean_workdir(args.workdir, crops=args.crops)
    for path in report.removed:
        print(f"removed {path}")
    print(f"{args.workdir}: {report.before.describe()} -> {report.after.describe()}")
    return 0
