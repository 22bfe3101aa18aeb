"""``facepersona bench blender``: the Blender side's speed: build a persona object, key a
10-minute motion, retarget it (targets 2 s each); prints a table of medians over a few repeats.

The engine never imports bpy, so the timed code is ``facepersona_addon/bench_blender.py``, run
here in a child of this Python (which must have the bpy module, as the project's .venv does), as
the Blender verbs run ``facepersona_addon.batch`` (``ml_backend/cli/blender_bridge.py``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys

from ..cli.blender_bridge import ADDON_PACKAGE, addon_root
from ..errors import MissingDependencyError

DESCRIPTION = "The Blender side: build a persona object, key a 10-minute motion, retarget it (targets 2 s each); medians over a few repeats."
BLENDER_SIDE = f"{ADDON_PACKAGE}.bench_blender"


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    parser.add_argument("--repeats", type=int, default=3, help="repeats per step (default 3)")


def command(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("bpy") is None:
        raise MissingDependencyError(
            "`facepersona bench blender` needs the bpy module (Blender as a Python module), which this "
            "Python lacks; run `make setup` and use .venv/bin/facepersona"
        )
    root = addon_root()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH", "")) if p)
    child = [sys.executable, "-m", BLENDER_SIDE, "--repeats", str(args.repeats)]
    return subprocess.run(child, env=env, check=False).returncode
