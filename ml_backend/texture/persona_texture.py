"""A persona's static albedo from the person's own frames: track them, bake them, swap the map.

:func:`views_for` tracks the chosen source frames with the persona (head pose and expression per
frame, ``ml_backend.track``) and decodes them; :func:`with_texture_from_frames` bakes those views
(:mod:`.bake`) into a ``size x size`` static albedo, fits eq. 2's dynamic maps of the channels
the frames exercise to their residuals (:mod:`.dynamic`), and returns the persona carrying both,
with the bake's report in ``metadata["texture"]``.  The dynamic maps keep their own resolution
(``Persona`` allows a finer static map).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..formats.dynamic_albedo import DynamicAlbedo
from ..formats.persona import Persona
from ..progress import ProgressCallback, null_progress
from .bake import BakeResult, TexelSurface, bake_albedo, texel_surface
from .dynamic import dynamic_maps
from .projection import View
from .skin_mask import person_masks

DEFAULT_TEXTURE_SIZE = 512
"""Static albedo side in texels: a 480-720p face spans ~200-400 px, so finer maps add no detail."""
TEXTURE_SIZES = (256, 512, 1024, 2048)


class TextureSource(StrEnum):
    """Where a persona's static albedo comes from (``personalize --texture``)."""

    FRAMES = "frames"
    """Baked from the chosen frames (the default)."""
    MODEL = "model"
    """The net's albedo alone."""


TEXTURE_SOURCES = tuple(source.value for source in TextureSource)
"""``personalize --texture``'s choices, as the user types them."""


def decode_frames(analysis: Any, frames: Sequence[int]) -> dict[int, np.ndarray]:
    """Source frames ``frames`` as RGB float32 ``(H, W, 3)`` in [0, 1] (any input ``analyze`` reads)."""
    return {index: rgb.astype(np.float32) / 255.0 for index, rgb in analysis.source_frames(frames).items()}


def views_for(workdir: Path, persona: Persona, frames: Sequence[int], segment: bool = True) -> list[View]:
    """The persona tracked in source ``frames`` of the analysis at ``workdir``, one :class:`View`
    per frame with a face (unsmoothed: the frames need not be consecutive).  ``segment``: each
    view carries its frame's face segmentation (:mod:`.skin_mask`), so hair and background do
    not colour the skin."""
    from ..track import TrackOptions, track
    from ..video import load_analysis

    analysis = load_analysis(workdir)
    motion = track(workdir, persona, TrackOptions(smooth=False, gaze=False), frames=frames)
    images = decode_frames(analysis, motion.frames)
    position = {int(f): i for i, f in enumerate(analysis.frame_indices.tolist())}
    shown = [int(f) for f in motion.frames if int(f) in images]
    masks = person_masks(analysis, np.array([position[f] for f in shown])) if segment else [None] * len(shown)
    rows = {int(f): i for i, f in enumerate(motion.frames)}
    return [
        View(
            images[f],
            motion.weights[rows[f]],
            motion.rotation[rows[f]],
            motion.translation[rows[f]],
            f,
            float(analysis.quality[position[f]]),
            np.asarray(analysis.landmarks[position[f]], np.float64),
            mask,
        )
        for f, mask in zip(shown, masks, strict=True)
    ]


def fill_albedo(persona: Persona, size: int) -> np.ndarray:
    """The albedo unseen texels start from, at ``size``: the template's high-resolution map when
    the persona is on the shipped template, else the persona's own map, resized."""
    import cv2

    from ..template import load as load_template

    template = load_template()
    hires = getattr(template, "albedo_hires", None)
    source = hires if persona.template_id == template.template_id and hires is not None else persona.albedo
    return cv2.resize(np.asarray(source, np.float32), (size, size), interpolation=cv2.INTER_AREA)


def bake_views(persona: Persona, views: list[View], size: int = DEFAULT_TEXTURE_SIZE) -> BakeResult:
    """:func:`.bake.bake_albedo` of ``views`` on ``persona`` at ``size``."""
    if size not in TEXTURE_SIZES:
        raise InputError(f"texture size must be one of {TEXTURE_SIZES}, got {size}")
    surface = texel_surface(persona.uv, persona.faces, persona.face_part, size)
    vertices = [persona.evaluate(v.weights) for v in views]
    return bake_albedo(vertices, persona.faces, views, surface, fill_albedo(persona, size))


def texel_maps(values: np.ndarray, surface: TexelSurface, size: int) -> np.ndarray:
    """Per-view texel values ``(F, N, C)`` on ``surface`` -> maps ``(F, size, size, C)`` (area
    means; 0 off the surface)."""
    import cv2

    frames, _, channels = values.shape
    full = np.zeros((frames, surface.size * surface.size, channels), np.float32)
    full[:, surface.texel] = values
    full = full.reshape(frames, surface.size, surface.size, channels)
    out = [cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in full]
    return np.stack(out).reshape(frames, size, size, channels)


def bake_dynamic(persona: Persona, views: list[View], bake: BakeResult) -> tuple[DynamicAlbedo, list[str]]:
    """Eq. 2's maps with the channels ``views`` exercise fitted to ``bake``'s residuals
    (:mod:`.dynamic`); the others stay the net's.  Returns the maps and the fitted channel names."""
    size = persona.albedo_dynamic.shape[1]
    surface = bake.surface
    weight = texel_maps(bake.weights[..., None], surface, size)[..., 0]
    residual = texel_maps(bake.residual * bake.weights[..., None], surface, size)
    residual = residual / np.maximum(weight, 1e-6)[..., None]
    frame_weights = np.stack([np.asarray(v.weights, np.float64) for v in views])
    net = np.asarray(persona.albedo_dynamic)
    fitted = dynamic_maps(residual, weight, frame_weights, np.asarray(persona.masks_full), net)
    maps = {i: m for i, m in persona.albedo_dynamic.items()} | fitted
    dynamic = DynamicAlbedo(persona.num_blendshapes, size, persona.albedo_dynamic.shape[2], maps)
    return dynamic, [persona.blendshape_names[k] for k in fitted]


def with_texture_from_frames(
    workdir: str | Path,
    persona: Persona,
    frames: Sequence[int] | None = None,
    size: int = DEFAULT_TEXTURE_SIZE,
    progress: ProgressCallback | None = None,
    segment: bool = True,
) -> Persona:
    """``persona`` with its static albedo baked from source ``frames`` of the analysis at ``workdir``
    (None: the frames it was made from, ``metadata["frames_used"]``); ``segment``: only pixels
    the face segmentation calls the person's own colour it (:mod:`.skin_mask`)."""
    progress = progress or null_progress
    chosen = frames if frames is not None else persona.metadata.get("frames_used")
    if not chosen:
        raise InputError(
            "no frames to bake the texture from; pass the frames the persona should be textured from"
        )
    progress(0.1, f"tracking {len(chosen)} frames for the texture")
    views = views_for(Path(workdir), persona, chosen, segment)
    progress(0.5, f"baking {len(views)} frames into a {size}x{size} texture")
    result = bake_views(persona, views, size)
    progress(0.85, "dynamic albedo from the expression frames")
    dynamic, fitted = bake_dynamic(persona, views, result)
    masks = "hair and background excluded (face segmentation)" if segment else "none"
    texture = {
        "source": TextureSource.FRAMES.value,
        **result.report,
        "dynamic_from_frames": fitted,
        "pixel_mask": masks,
    }
    metadata = {**persona.metadata, "texture": texture}
    progress(1.0, f"texture: {result.report['skin_coverage']:.0%} of the skin seen")
    return dataclasses.replace(persona, albedo=result.albedo, albedo_dynamic=dynamic, metadata=metadata)
