"""The ``facepersona`` command line: one verb per arrow of the data flow.

``verbs.VERBS`` is the one table of verbs: each verb's name, its module (``configure(parser)``
adds its options, ``command(args) -> int`` runs it) and its help; ``bench`` is a verb group
whose sub-verbs (``verbs.BENCHES``) are registered the same way.  Verb modules are imported
only to build the parser; heavy libraries (onnxruntime, torch, bpy) are imported inside the
verbs themselves, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import CancelledError, FacePersonaError
from ..outputs import describe_os_error
from .verbs import BLENDER_VERBS, VERBS, add_verbs

EXIT_OK = 0
EXIT_USER_ERROR = 2
EXIT_CANCELLED = 130


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available verb."""
    parser = argparse.ArgumentParser(
        prog="facepersona",
        description="Personalized face rigs from video (Chaudhuri et al., ECCV 2020).",
    )
    parser.add_argument("--version", action="version", version=f"facepersona {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    subparsers = parser.add_subparsers(dest="verb", metavar="VERB")
    add_verbs(subparsers, VERBS)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facepersona`` console script; returns the exit code."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    verb_at = next((i for i, a in enumerate(argv) if not a.startswith("-")), None)
    if verb_at is not None and argv[verb_at] in BLENDER_VERBS:
        # Everything after a Blender verb is that verb's, options first included (argparse's
        # REMAINDER would refuse an option right after the verb, `--help` too).
        args = parser.parse_args(argv[: verb_at + 1])
        args.arguments = argv[verb_at + 1 :]
    else:
        args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USER_ERROR
    try:
        return int(args.func(args) or EXIT_OK)
    except (KeyboardInterrupt, CancelledError):
        print(f"facepersona {args.verb}: cancelled; the last good result was kept", file=sys.stderr)
        return EXIT_CANCELLED
    except FacePersonaError as error:
        print(f"facepersona {args.verb}: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as error:
        # Any I/O failure a check before the work could not foresee (a disk filling up, a
        # folder removed mid-run): one line naming the path and the fix, never a traceback.
        print(f"facepersona {args.verb}: error: {describe_os_error(error)}", file=sys.stderr)
        return EXIT_USER_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
