"""CLI verbs that need Blender (``blend``, ``retarget``, ``generate-keys``: ``verbs.BLENDER_VERBS``), run in a child process.

The engine never imports bpy: these verbs start ``python -m
facepersona_addon.batch <verb> ...`` in the same interpreter (which must have the
``bpy`` module, as the project's .venv does), so ``facepersona blend ...`` and
``blender -b -c facepersona blend ...`` run the very same code.  The ``--out`` file is checked
writable, with room for an estimate, before the child starts (the batch verb checks it again).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from ..errors import FacePersonaError, MissingDependencyError
from ..outputs import blend_bytes, check_output_file, file_bytes

ADDON_PACKAGE = "facepersona_addon"
HELP_OPTIONS = ("-h", "--help")
LIVE_LINK_SUFFIX = ".csv"


def addon_root() -> Path:
    """The folder that holds ``facepersona_addon`` next to this engine (a source checkout)."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ADDON_PACKAGE / "batch.py").is_file():
        raise MissingDependencyError(
            f"{ADDON_PACKAGE} is not next to the engine at {root}; inside Blender run "
            "`blender -b -c facepersona <verb> ...` with the extension installed instead"
        )
    return root


def option_value(arguments: list[str], name: str) -> str | None:
    """The value given to option ``name`` (``--out X`` or ``--out=X``) in ``arguments``, else None."""
    for position, argument in enumerate(arguments):
        if argument == name and position + 1 < len(arguments):
            return arguments[position + 1]
        if argument.startswith(f"{name}="):
            return argument[len(name) + 1 :]
    return None


def motion_keyframes(path: str | None) -> int:
    """Keys of the action a motion file becomes (frames x channels); 0 without a readable motion
    (the batch verb reports an unreadable one)."""
    from ..formats import livelink, motion

    if path is None:
        return 0
    try:
        take = livelink.read_csv(path) if Path(path).suffix.lower() == LIVE_LINK_SUFFIX else motion.load(path)
    except (FacePersonaError, OSError):
        return 0
    return take.num_frames * len(take.names)


def check_blender_output(arguments: list[str]) -> None:
    """A Blender verb's ``--out`` checked writable with room for the ``.blend`` (estimated from
    its ``--persona``, ``--rig`` and ``--motion``), before Blender starts; raises InputError."""
    out = option_value(arguments, "--out")
    if out is None or any(argument in HELP_OPTIONS for argument in arguments):
        return
    base = file_bytes(option_value(arguments, "--persona"), option_value(arguments, "--rig"))
    estimate = blend_bytes(base, motion_keyframes(option_value(arguments, "--motion")))
    check_output_file(out, estimate, create_folder=True)


def run_in_blender(verb: str, arguments: list[str]) -> int:
    """Run ``facepersona_addon.batch`` with ``verb`` in a child Python that has bpy; returns its exit code.

    The ``--out`` is checked first (:func:`check_blender_output`); raises InputError when it
    cannot be written.
    """
    check_blender_output(arguments)
    if importlib.util.find_spec("bpy") is None:
        raise MissingDependencyError(
            f"`facepersona {verb}` needs the bpy module (Blender 5.2 as a Python module), which this Python "
            "lacks; run `make setup` and use .venv/bin/facepersona, or `blender -b -c facepersona ...`"
        )
    root = addon_root()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH", "")) if p)
    command = [sys.executable, "-m", f"{ADDON_PACKAGE}.batch", verb, *arguments]
    return subprocess.run(command, env=env, check=False).returncode


def configure(parser: argparse.ArgumentParser) -> None:
    """A Blender verb's arguments: everything after the verb, passed on to the batch verb."""
    parser.add_argument("arguments", nargs=argparse.REMAINDER, help="see `facepersona %(prog)s --help`")


def command(args: argparse.Namespace) -> int:
    return run_in_blender(args.verb, args.arguments)
