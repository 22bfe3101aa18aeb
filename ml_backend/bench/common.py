"""What the benchmarks share: the machine they ran on (as data in their tables), the Cycles
expression set's options and the peer-weights option."""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo, else platform)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    """One line: nproc, CPU model, load average."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{os.cpu_count()} CPUs ({len(os.sched_getaffinity(0))} usable), {cpu_model()}, load {load:.1f}"


def add_set_arguments(parser: argparse.ArgumentParser) -> None:
    """``--set`` (the Cycles expression set, ``tools/make_expression_set.py``) and ``--identities``."""
    parser.add_argument(
        "--set",
        type=Path,
        default=Path("out/expressions"),
        help="the expression set folder (default out/expressions)",
    )
    parser.add_argument("--identities", type=int, default=None, help="only the first N identities")


def add_peer_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--peer",
        type=Path,
        default=None,
        help="peer weights of the same frames (tools/peer_mediapipe.py): scored beside FacePersona's",
    )


def load_peer(args: argparse.Namespace):
    """The ``--peer`` file, loaded and validated, or None."""
    from ..formats import peer_weights

    return peer_weights.load(args.peer) if args.peer else None
