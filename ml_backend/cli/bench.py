"""``facepersona bench``: the benchmarks, a verb group (``ml_backend.cli.verbs.BENCHES``) over
``ml_backend/bench/``; ``bench`` alone prints the engine table (``bench engine``)."""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    """The engine table's options, then one sub-verb per benchmark."""
    from ..bench import engine
    from .verbs import BENCHES, add_verbs

    engine.configure(parser)
    add_verbs(parser.add_subparsers(dest="bench", metavar="BENCH"), BENCHES)


def command(args: argparse.Namespace) -> int:
    from ..bench import engine

    return engine.command(args)
