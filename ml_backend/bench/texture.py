"""``facepersona bench texture``: does the persona look like the person at frames it was not made from?

Two sets, both through the real front end (``analyze``, ``personalize``, the tracker):

* the Cycles expression set (``tools/make_expression_set.py``: identities no net trained on,
  random poses and expressions): per identity the persona is made from frames
  :data:`BAKE_FRAMES` and measured at :data:`HELD_FRAMES`;
* analyzed real clips (``facepersona bench real``'s cache): made from the analysis's selection,
  measured at :data:`REAL_HELD` other frames spread over the clip.

Per persona: the photometric error (:mod:`.photometric`, Table 1's photo error) at the held-out
frames with the net's albedo ("model") and with the albedo baked from the frames ("frames"),
each under its own best-fitting light, at the same tracked pose and expression.  On the Cycles
set also the skin tone: the mean RGB of the static albedo over the face-skin vertices, against
the true albedo's (``truth.npz`` ``albedo``), as the spread across identities (std ratio to the
truth's) and its correlation.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.uvmap import sample_uv_map
from ..template.labels import SKIN
from ..texture.persona_texture import TextureSource, bake_views, views_for
from ..texture.photometric import photometric_error
from .common import add_set_arguments, machine

BAKE_FRAMES = (0, 1, 2, 3, 4, 5)
"""Frames of each Cycles identity the persona is made and textured from (0 is near-frontal)."""
HELD_FRAMES = (6, 7, 8, 9)
"""Frames it is measured at."""
REAL_HELD = 12
"""Held-out frames per real clip."""


@dataclass(frozen=True)
class PersonaScore:
    """One persona: median held-out photo error with the net's and the baked albedo, and the
    skin tones ``(3,)`` of both maps (and the truth's on the Cycles set; NaN elsewhere)."""

    name: str
    error_model: float
    error_frames: float
    tone_model: np.ndarray
    tone_frames: np.ndarray
    tone_truth: np.ndarray
    skin_coverage: float


def skin_tone(persona: object, albedo: np.ndarray) -> np.ndarray:
    """Mean RGB ``(3,)`` of ``albedo`` at the persona's face-skin vertices."""
    part = np.asarray(persona.vertex_part) if persona.vertex_part is not None else None
    uv = np.asarray(persona.uv)[part == SKIN] if part is not None else np.asarray(persona.uv)
    return sample_uv_map(np.asarray(albedo), uv).mean(axis=0)


def score_persona(
    name: str, workdir: Path, made_from: list[int], held: list[int], truth_albedo=None
) -> PersonaScore:
    """Make the persona of ``workdir`` from ``made_from``, bake its texture, measure at ``held``."""
    from ..personalize.feedforward import personalize

    persona = personalize(workdir, frames=made_from, texture=TextureSource.MODEL)
    bake = bake_views(persona, views_for(workdir, persona, made_from))
    baked = dataclasses.replace(persona, albedo=bake.albedo)
    held_views = views_for(workdir, persona, held)
    truth = np.full(3, np.nan) if truth_albedo is None else skin_tone(persona, truth_albedo)
    return PersonaScore(
        name,
        float(np.nanmedian(photometric_error(persona, held_views))),
        float(np.nanmedian(photometric_error(baked, held_views))),
        skin_tone(persona, persona.albedo),
        skin_tone(persona, bake.albedo),
        truth,
        float(bake.report["skin_coverage"]),
    )


def run_set(root: Path, identities: int | None = None) -> list[PersonaScore]:
    """:class:`PersonaScore` per identity of the Cycles set at ``root``."""
    from ..video import analyze
    from .expressions import load_set

    _, folders = load_set(root)
    scores = []
    for folder in folders[:identities] if identities else folders:
        with np.load(folder / "truth.npz", allow_pickle=False) as data:
            truth_albedo = data["albedo"] if "albedo" in data.files else None
        with tempfile.TemporaryDirectory(prefix="facepersona-texture-") as tmp:
            work = Path(tmp) / "work"
            analyze(folder / "frames", work, select=len(BAKE_FRAMES) + len(HELD_FRAMES))
            scores.append(
                score_persona(folder.name, work, list(BAKE_FRAMES), list(HELD_FRAMES), truth_albedo)
            )
    return scores


def run_real(work_root: Path) -> list[PersonaScore]:
    """:class:`PersonaScore` per analyzed clip folder under ``work_root``."""
    from ..video import load_analysis

    scores = []
    for workdir in sorted(p for p in Path(work_root).iterdir() if (p / "analysis.json").exists()):
        analysis = load_analysis(workdir)
        made_from = [int(f) for f in analysis.selected]
        others = [int(f) for f in analysis.frame_indices[analysis.found] if int(f) not in made_from]
        held = others[:: max(1, len(others) // REAL_HELD)][:REAL_HELD]
        scores.append(score_persona(workdir.name, workdir, made_from, held))
    return scores


def _spread(tones: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Std ratio and Pearson r of per-persona luminance against the truth's."""
    lum, true = tones.mean(axis=1), truth.mean(axis=1)
    return float(np.std(lum) / max(np.std(true), 1e-9)), float(np.corrcoef(lum, true)[0, 1])


def format_table(scores: list[PersonaScore], label: str) -> str:
    """Per-persona lines and a summary line (medians over personas)."""
    lines = [
        f"| {label} | photo error, net albedo | photo error, baked | ratio | skin seen |",
        "|---|---|---|---|---|",
    ]
    for s in scores:
        ratio = s.error_frames / max(s.error_model, 1e-9)
        lines.append(
            f"| {s.name} | {s.error_model:.4f} | {s.error_frames:.4f} | {ratio:.2f}x | {s.skin_coverage:.0%} |"
        )
    model = np.array([s.error_model for s in scores])
    frames = np.array([s.error_frames for s in scores])
    lines.append(
        f"| median of {len(scores)} | {np.median(model):.4f} | {np.median(frames):.4f} | "
        f"{np.median(frames / np.maximum(model, 1e-9)):.2f}x | |"
    )
    truth = np.stack([s.tone_truth for s in scores])
    if np.all(np.isfinite(truth)):
        lines += ["", "| skin tone vs truth | spread (std ratio) | r |", "|---|---|---|"]
        for name, tones in (
            ("net albedo", [s.tone_model for s in scores]),
            ("baked", [s.tone_frames for s in scores]),
        ):
            spread, r = _spread(np.stack(tones), truth)
            lines.append(f"| {name} | {spread:.2f}x | {r:.2f} |")
    return "\n".join(lines)


DESCRIPTION = (
    "On the Cycles expression set (made from frames 0-5, measured at 6-9) and on analyzed real "
    "clips (ml_backend/bench/texture.py); also the skin tone against the truth on the set."
)


def configure(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options."""
    add_set_arguments(parser)
    parser.add_argument(
        "--real-work",
        type=Path,
        default=Path("out/real_work"),
        help="analyzed real clips (bench real's cache)",
    )


def command(args: argparse.Namespace) -> int:
    print(f"texture from frames; {machine()}")
    if args.set.exists():
        print(format_table(run_set(args.set, args.identities), "Cycles identity"))
    else:
        print(f"{args.set}: no expression set (python tools/make_expression_set.py {args.set})")
    if args.real_work.exists():
        print()
        print(format_table(run_real(args.real_work), "real clip"))
    return 0
