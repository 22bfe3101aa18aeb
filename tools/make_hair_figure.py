"""docs/persona_hair.png: a persona's neutral face textured with every pixel, and with the face
segmentation keeping hair and background out of the skin (``texture.skin_mask``).

Usage: ``python tools/make_hair_figure.py OUT.png WORKDIR [WORKDIR ...]`` (analyzed work folders;
the committed figure uses the demo's public-domain astronaut photo, ``out/demo/astronaut_work``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import cv2
import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO_ROOT), str(REPO_ROOT / "tools")]

from make_persona_figure import neutral_panel  # noqa: E402

from ml_backend.personalize.feedforward import personalize  # noqa: E402
from ml_backend.texture.persona_texture import with_texture_from_frames  # noqa: E402

LABELS = ("every pixel", "hair and background excluded")
LABEL_PX = 24


def panels(workdir: Path) -> list[np.ndarray]:
    """The persona of ``workdir`` at neutral, textured without and with the segmentation."""
    base = personalize(workdir, texture="model")
    return [neutral_panel(with_texture_from_frames(workdir, base, segment=s)) for s in (False, True)]


def labelled(panel: np.ndarray, text: str) -> np.ndarray:
    band = np.full((LABEL_PX, panel.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, panel])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("workdirs", nargs="+", type=Path)
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    rows = [
        np.hstack([labelled(p, t) for p, t in zip(panels(w), LABELS, strict=True)]) for w in args.workdirs
    ]
    cv2.imwrite(str(args.out), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out}: {len(rows)} rows")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
