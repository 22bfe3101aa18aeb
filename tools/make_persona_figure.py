"""docs/persona_real.png: does the persona look like the person?

One row per real clip (an analysis folder, ``facepersona bench real``'s cache, or the demo's
public-domain astronaut photo, ``out/demo/astronaut_work``) and per Cycles identity of the
expression set (``tools/make_expression_set.py``).  The committed figure holds the astronaut and
Cycles rows only: the real clips' footage may not be redistributed (``docs/real_clips.md``), so
their rows are made locally.  Columns: a frame the persona
was not made from; the textured persona at that frame's tracked pose and expression, drawn over
it (its best SH light); a neutral reference (real clips: the most frontal frame it was made
from; Cycles: the identity's rendered neutral frame, the truth); the persona at neutral, frontal,
under a fixed soft light.  Every persona is made by ``personalize`` (texture from frames).

Usage: ``python tools/make_persona_figure.py OUT.png [--real-work out/real_work] [--clips a,b]
[--set out/expressions] [--identities 11000,11005]``
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

PANEL_PX = 200
FACE_MARGIN = 1.5
"""Panels show the face's landmark box grown by this factor."""
NEUTRAL_DISTANCE_M = 0.45
"""Camera distance of the neutral render."""
NEUTRAL_SIZE = (480, 480)
HEADINGS = ("held-out frame", "persona at that frame", "neutral reference", "persona, neutral")


def soft_light() -> np.ndarray:
    """``gamma (27,)``: white, mostly ambient, a little from above the camera."""
    from ml_backend.texture import lighting

    gamma = np.zeros((3, lighting.SH_PER_CHANNEL))
    gamma[:, 0] = 0.85 / (lighting.A_0 * lighting.C_0)
    gamma[:, 1] = 0.12
    gamma[:, 2] = -0.25
    return gamma.reshape(-1)


def face_panel(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A square ``PANEL_PX`` crop of ``image`` around ``points (N, 2)`` px, uint8."""
    import cv2

    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    half = FACE_MARGIN * float((points.max(axis=0) - points.min(axis=0)).max()) / 2
    scale = PANEL_PX / (2 * half)
    matrix = np.array(
        [[scale, 0, PANEL_PX / 2 - scale * centre[0]], [0, scale, PANEL_PX / 2 - scale * centre[1]]]
    )
    crop = cv2.warpAffine(
        np.asarray(image, np.float32), matrix, (PANEL_PX, PANEL_PX), borderValue=(0.2, 0.2, 0.2)
    )
    return (np.clip(crop, 0, 1) * 255 + 0.5).astype(np.uint8)


def neutral_panel(persona) -> np.ndarray:
    """The persona at neutral, frontal, under :func:`soft_light`."""
    from ml_backend.texture.photometric import render_view
    from ml_backend.texture.projection import View, camera_vertices, project

    image = np.full((NEUTRAL_SIZE[1], NEUTRAL_SIZE[0], 3), 0.2, np.float32)
    weights = np.zeros(persona.num_blendshapes, np.float32)
    translation = np.array([0.0, NEUTRAL_DISTANCE_M - 1.2, 0.0])
    view = View(image, weights, np.zeros(3), translation, 0)
    rendered = render_view(persona, view, light=soft_light())
    from ml_backend.template import load as load_template

    points = project(camera_vertices(persona.neutral, np.zeros(3), translation), NEUTRAL_SIZE)
    return face_panel(rendered.image, points[load_template().landmarks468])


def persona_row(
    workdir: Path, made_from: list[int], held: int, reference: np.ndarray | None
) -> list[np.ndarray]:
    """The four panels of one person (``reference``: the neutral panel's image, or None to use the
    most frontal frame it was made from)."""
    from ml_backend.personalize.feedforward import personalize
    from ml_backend.texture.persona_texture import views_for
    from ml_backend.texture.photometric import render_view

    persona = personalize(workdir, frames=made_from)
    view = views_for(workdir, persona, [held])[0]
    at_frame = render_view(persona, view).image
    if reference is None:
        views = views_for(workdir, persona, made_from)
        frontal = min(views, key=lambda v: float(np.abs(v.rotation[:2]).sum() + abs(v.rotation[2])))
        reference_panel = face_panel(frontal.image, frontal.landmarks)
    else:
        reference_panel = reference
    return [
        face_panel(view.image, view.landmarks),
        face_panel(at_frame, view.landmarks),
        reference_panel,
        neutral_panel(persona),
    ]


def real_rows(work_root: Path, clips: list[str]) -> list[tuple[str, list[np.ndarray]]]:
    from ml_backend.video import load_analysis

    rows = []
    for name in clips:
        workdir = work_root / name
        analysis = load_analysis(workdir)
        made_from = [int(f) for f in analysis.selected]
        others = [int(f) for f in analysis.frame_indices[analysis.found] if int(f) not in made_from]
        if others:
            rows.append((name, persona_row(workdir, made_from, others[len(others) // 2], None)))
        else:  # a single photo: the persona is shown at the frame it was made from
            rows.append(
                (f"{name} (made from this photo)", persona_row(workdir, made_from, made_from[0], None))
            )
    return rows


def cycles_rows(root: Path, seeds: list[str]) -> list[tuple[str, list[np.ndarray]]]:
    from ml_backend.video import analyze, load_analysis

    rows = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp) / "work"
            analyze(root / seed / "frames", work, select=10)
            analysis = load_analysis(work)
            neutral = face_panel(np.asarray(_frame(analysis, 0)), analysis.landmarks[0])
            rows.append((f"Cycles {seed}", persona_row(work, [0, 1, 2, 3, 4, 5], 8, neutral)))
    return rows


def _frame(analysis, index: int) -> np.ndarray:
    from ml_backend.texture.persona_texture import decode_frames

    return decode_frames(analysis, [index])[index]


def sheet(rows: list[tuple[str, list[np.ndarray]]]) -> np.ndarray:
    """The labelled grid, RGB uint8."""
    import cv2

    head = np.full((28, PANEL_PX * len(HEADINGS), 3), 255, np.uint8)
    for i, text in enumerate(HEADINGS):
        cv2.putText(
            head, text, (i * PANEL_PX + 6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
        )
    lines = [head]
    for name, panels in rows:
        line = np.concatenate(panels, axis=1)
        cv2.putText(
            line, name, (6, PANEL_PX - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA
        )
        lines.append(line)
    return np.concatenate(lines, axis=0)


def main(argv: list[str] | None = None) -> int:
    import cv2

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--real-work", type=Path, default=REPO_ROOT / "out" / "real_work")
    parser.add_argument(
        "--clips",
        default="lp_d13_selfie_talking,lp_d18_man_expressions,lp_d3_woman_expressions,st_hdtf_aoc_speech,mead_w040_happy_speech",
    )
    parser.add_argument("--set", type=Path, default=REPO_ROOT / "out" / "expressions")
    parser.add_argument("--identities", default="11000,11005,11013")
    args = parser.parse_args(argv)
    rows = real_rows(args.real_work, [c for c in args.clips.split(",") if c])
    rows += cycles_rows(args.set, [s for s in args.identities.split(",") if s])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet(rows)[..., ::-1])
    print(f"wrote {args.out}: {len(rows)} rows")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
