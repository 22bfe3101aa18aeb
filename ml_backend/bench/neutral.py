"""``facepersona bench neutral``: the persona's neutral shape against the truth on unseen Cycles faces.

The expression set (``tools/make_expression_set.py``: Cycles renders of identities no net or
calibration saw, 10 frames each in random poses and expressions) goes through the real front
end (``analyze`` of all its frames) and ``personalize``; the persona's neutral is compared with
the identity's true neutral on the skin after rigid alignment (mean mm), beside the template's.
``--gain-factors`` also measures the FaceMesh lift with its calibrated gains scaled (the
shipped calibration already carries its renderer shrink: ``tools/calibrate_facemesh_lift.py``).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import add_set_arguments, machine


def run(
    set_dir: Path, work_dir: Path, factors: tuple[float, ...] = (1.0,), identities: int | None = None
) -> list[dict]:
    """Per identity: its name, the template's and the persona's error (mm) at each gain factor."""
    from ..geometry.alignment import aligned_error_mm
    from ..geometry.lift_calibration import load as load_calibration
    from ..personalize.feedforward import personalize
    from ..template import SKIN
    from ..template import load as load_template
    from ..texture.persona_texture import TextureSource
    from ..video import analyze

    template = load_template()
    skin = np.asarray(template.vertex_part) == SKIN
    calibration = load_calibration()
    folders = sorted(p for p in Path(set_dir).iterdir() if (p / "truth.npz").is_file())[:identities]
    if not folders:
        raise InputError(f"{set_dir}: no expression set (python tools/make_expression_set.py {set_dir})")
    rows = []
    for folder in folders:
        with np.load(folder / "truth.npz", allow_pickle=False) as truth:
            neutral = np.asarray(truth["neutral"], np.float64)
            frames = len(truth["weights"])
        work = Path(work_dir) / folder.name
        analysis = analyze(folder / "frames", work, select=frames)
        if not analysis.found.all():
            continue
        row = {
            "identity": folder.name,
            "template": aligned_error_mm(template.neutral.astype(np.float64), neutral, skin),
        }
        for factor in factors:
            scaled = replace(calibration, gains=calibration.gains * factor)
            persona = personalize(work, texture=TextureSource.MODEL, lift_calibration=scaled)
            row[factor] = aligned_error_mm(np.asarray(persona.neutral, np.float64), neutral, skin)
        rows.append(row)
    return rows


def format_table(rows: list[dict], factors: tuple[float, ...]) -> str:
    """Mean errors over the identities and their ratio to the template's, per gain factor."""
    template = float(np.mean([r["template"] for r in rows]))
    lines = [
        "| persona | neutral error (mm, skin, rigid) | vs the template |",
        "|---|---|---|",
        f"| template prior | {template:.3f} | 1.000x |",
    ]
    for factor in factors:
        mean = float(np.mean([r[factor] for r in rows]))
        better = sum(r[factor] < r["template"] for r in rows)
        label = "personalize" if factor == 1.0 else f"lift gains x {factor:g}"
        lines.append(f"| {label} | {mean:.3f} | {mean / template:.3f}x ({better}/{len(rows)} better) |")
    return "\n".join(lines)


DESCRIPTION = (
    "Analyze and personalize each identity of the set; the neutral's skin error after "
    "rigid alignment beside the template's (ml_backend/bench/neutral.py)."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    add_set_arguments(parser)
    parser.add_argument("--work", type=Path, default=Path("out/neutral_work"), help="analysis cache folder")
    parser.add_argument(
        "--gain-factors",
        type=float,
        nargs="+",
        default=[1.0],
        help="also measure the lift with its gains scaled by these (1: as shipped)",
    )


def command(args: argparse.Namespace) -> int:
    factors = tuple(args.gain_factors)
    rows = run(args.set, args.work, factors, args.identities)
    print(f"{len(rows)} Cycles identities of {args.set}; {machine()}")
    print(format_table(rows, factors))
    return 0
