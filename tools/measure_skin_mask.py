"""Does the face segmentation keep hair out of the persona's skin?  Region by region, on real clips.

For each analyzed work folder the persona (ModelNet, net albedo) is textured twice from the
analysis's selected frames: with every pixel allowed (``segment=False``) and with hair and
background excluded by the face segmentation (``segment=True``, the default of
``personalize``).  Both are rendered at :data:`HELD` frames the texture was not made from, at
the tracked pose and expression under the frame's best light, and the photometric error (mean
RGB L2, [0, 1]) is reported per face region, over the pixels the held-out frame's own
segmentation calls the person's face, under the light fitted to those pixels (a persona should
not be scored for painting the hair that covers the forehead in that frame).  Regions are drawn from the front end's landmarks:

* ``forehead``: face pixels above the brows (where fringes and hairlines fall);
* ``brows``, ``eyes`` (the eye openings grown by :data:`EYE_RING_FRACTION` of the eye distance, the
  lids and lashes around them), ``mouth`` (the lips), ``cheeks`` (the rest of the face between
  the eyes and the mouth corners' height), ``all``.

Also the baked albedo's upper face: the share of its face-skin texels above the brows whose
colour is more than :data:`OFF_SKIN_RGB` from the cheeks' median colour (hair, lashes or a
shadow band baked in).

    .venv/bin/python tools/measure_skin_mask.py WORKDIR [WORKDIR ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

import cv2
import numpy as np

from ml_backend.model.parsing_regions import face_oval, region_polygons
from ml_backend.model.regions import Region
from ml_backend.personalize.feedforward import personalize
from ml_backend.texture.persona_texture import TextureSource, bake_views, views_for
from ml_backend.texture.photometric import render_view
from ml_backend.texture.projection import landmark_mask
from ml_backend.video import load_analysis

HELD = 12
"""Held-out frames per clip, spread over it."""
EYE_RING_FRACTION = 0.25
"""The eye region: the eye openings grown by this fraction of the eye distance."""
PERSON_THRESHOLD = 0.9
"""Held-out pixels whose person probability is below this are not scored (hair that covers the
face in a held-out frame would reward a texture that carries the same hair)."""
OFF_SKIN_RGB = 0.15
"""RGB distance from the cheeks' median colour above which an upper-face texel is off-skin."""
BROW_TOP = (70, 63, 105, 66, 107, 336, 296, 334, 293, 300)
"""MediaPipe landmarks along the top of both brows."""
MOUTH_CORNERS = (61, 291)
EYES = ((33, 133), (362, 263))
REGIONS = ("forehead", "brows", "eyes", "mouth", "cheeks", "all")


def region_masks(landmarks: np.ndarray, shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """``shape`` bool masks of the regions (module docstring) from ``landmarks (468, 2)`` px."""
    polygons = region_polygons()
    face = landmark_mask(landmarks, [face_oval()], shape)
    rows = np.arange(shape[0])[:, None] * np.ones((1, shape[1]))
    brow_y = float(np.min(landmarks[list(BROW_TOP), 1]))
    eye_distance = float(np.linalg.norm(landmarks[EYES[0][0]] - landmarks[EYES[1][1]]))
    ring = max(int(EYE_RING_FRACTION * eye_distance), 1)
    eye_open = landmark_mask(landmarks, polygons[Region.EYES], shape).astype(np.uint8)
    eyes = cv2.dilate(eye_open, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring + 1,) * 2)) > 0
    brows = landmark_mask(landmarks, polygons[Region.BROWS], shape)
    lips = landmark_mask(landmarks, polygons[Region.UPPER_LIP] + polygons[Region.LOWER_LIP], shape)
    mouth_y = float(np.max(landmarks[list(MOUTH_CORNERS), 1]))
    eye_y = float(np.max(landmarks[[p for pair in EYES for p in pair], 1]))
    cheeks = face & ~eyes & ~lips & ~brows & (rows > eye_y) & (rows < mouth_y)
    return {
        "forehead": face & (rows < brow_y) & ~brows,
        "brows": brows,
        "eyes": eyes & face,
        "mouth": lips,
        "cheeks": cheeks,
        "all": face,
    }


def region_errors(persona: object, view: object, albedo: np.ndarray) -> dict[str, float]:
    """Mean RGB L2 of the persona with ``albedo`` in ``view`` per region, on the view's person pixels."""
    rendered = render_view(persona, view, albedo, fit_mask=view.mask >= PERSON_THRESHOLD)
    error = np.linalg.norm(rendered.image - view.image, axis=2)
    scored = rendered.skin & (view.mask >= PERSON_THRESHOLD)
    out = {}
    for name, mask in region_masks(view.landmarks, error.shape).items():
        use = scored & mask
        out[name] = float(error[use].mean()) if use.sum() > 20 else float("nan")
    return out


def off_skin_share(persona: object, albedo: np.ndarray) -> float:
    """Share of the albedo's face-skin texels above the brows whose colour is more than
    OFF_SKIN_RGB from the cheeks' median colour."""
    from ml_backend.model.uvmap import sample_uv_map
    from ml_backend.template.labels import SKIN

    neutral = np.asarray(persona.neutral)
    part = persona.vertex_part
    skin = np.asarray(part) == SKIN if part is not None else np.ones(len(neutral), bool)
    colour = sample_uv_map(np.asarray(albedo), np.asarray(persona.uv))
    height, side = neutral[:, 2], np.abs(neutral[:, 0])
    brow = float(np.max(neutral[[105, 334], 2]))
    nose = float(neutral[1, 2])
    upper = skin & (height > brow)
    cheeks = skin & (np.abs(height - nose) < 0.02) & (side > 0.03) & (side < 0.06)
    reference = np.median(colour[cheeks], axis=0)
    return float((np.linalg.norm(colour[upper] - reference, axis=1) > OFF_SKIN_RGB).mean())


def measure(workdir: Path) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Per albedo ("all pixels", "segmented"): (region -> median error, forehead/cheek ratio)."""
    analysis = load_analysis(workdir)
    made_from = [int(f) for f in analysis.selected]
    others = [int(f) for f in analysis.frame_indices[analysis.found] if int(f) not in made_from]
    held = others[:: max(1, len(others) // HELD)][:HELD]
    persona = personalize(workdir, frames=made_from, texture=TextureSource.MODEL)
    albedos = {
        "all pixels": bake_views(persona, views_for(workdir, persona, made_from, segment=False)).albedo,
        "segmented": bake_views(persona, views_for(workdir, persona, made_from, segment=True)).albedo,
    }
    held_views = views_for(workdir, persona, held, segment=True)
    errors, ratios = {}, {}
    for label, albedo in albedos.items():
        textured = dataclasses.replace(persona, albedo=albedo)
        rows = [region_errors(textured, view, albedo) for view in held_views]
        errors[label] = np.array([[r[name] for name in REGIONS] for r in rows])
        ratios[label] = off_skin_share(persona, albedo)
    return errors, ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("workdirs", nargs="+", type=Path, help="analyzed work folders of real clips")
    args = parser.parse_args()
    logging.disable(logging.WARNING)
    print("| clip | albedo | " + " | ".join(REGIONS) + " | upper face off-skin |")
    print("|---|---|" + "---|" * (len(REGIONS) + 1))
    ratios_all = []
    for workdir in args.workdirs:
        errors, ratios = measure(workdir)
        medians = {label: np.nanmedian(values, axis=0) for label, values in errors.items()}
        for label, values in medians.items():
            cells = " | ".join(f"{v:.4f}" for v in values)
            print(f"| {workdir.name} | {label} | {cells} | {ratios[label]:.1%} |")
        ratio = medians["segmented"] / medians["all pixels"]
        ratios_all.append(ratio)
        print(f"| {workdir.name} | ratio | " + " | ".join(f"{v:.2f}x" for v in ratio) + " | |")
    overall = np.nanmedian(np.stack(ratios_all), axis=0)
    print(f"| median of {len(ratios_all)} | ratio | " + " | ".join(f"{v:.2f}x" for v in overall) + " | |")


if __name__ == "__main__":
    main()
