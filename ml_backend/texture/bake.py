"""The person's own skin: source frames projected into UV through the fitted persona (numpy + cv2).

For every texel of a ``size x size`` albedo map the persona's surface point is known (the UV
triangle and barycentrics, :func:`texel_surface`).  In each :class:`~.projection.View` that
point is posed, projected into the frame and kept when the camera sees it (in the frame, not
behind nearer surface, facing the camera, away from the silhouette).  Its colour divided by the
frame's fitted white SH light (:mod:`.lighting`) is one albedo sample, weighted by foreshortening
(:data:`FACING_POWER`), silhouette distance, the frame's quality and how surely the pixel is
the person's face rather than hair or background (the view's segmentation mask, :mod:`.skin_mask`).  The samples of all views
are blended by a weighted median per channel, so a frame with a blink, a hand or a reflection
that the others do not share is voted out.  Texels no view sees keep the template's albedo,
tinted to the person's measured skin tone, with a feathered seam (:data:`FEATHER_FRACTION`).
The light is fitted twice: first against the template's albedo, then against the first bake.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..model.parsing_regions import face_oval, region_polygons
from ..model.regions import Region
from ..model.uvmap import rasterize_barycentric
from ..template.labels import EYEBALL, MOUTH_INTERIOR, SKIN
from ..template.mesh_ops import vertex_normals
from . import lighting
from .projection import (
    View,
    camera_vertices,
    landmark_mask,
    project,
    sample_image,
    triangle_ids,
    visible_depth,
)

MIN_FACING = 0.25
"""Cosine between normal and view ray below which a texel is too oblique to sample (~75 deg)."""
FACING_POWER = 2.0
"""Sample weight ``facing ** FACING_POWER``: texels seen head-on count most."""
DEPTH_TOLERANCE_M = 0.003
"""A texel is occluded when the visible surface at its pixel is nearer by more than this."""
EDGE_FRACTION = 0.03
"""Samples within this fraction of the face's pixel width from the silhouette or the frame edge
ramp to zero weight (they mix in background); the front end's face oval counts as silhouette too."""
MIN_SHADING = 0.05
"""Shading floor when dividing out the light (deep shadow carries no albedo)."""
FULL_WEIGHT = 0.25
"""Summed sample weight at which a texel is fully the person's (below it, blended to the fill):
about one frame seeing it at 60 degrees, or half a frontal view, so a single photo is baked."""
FEATHER_FRACTION = 1.0 / 64.0
"""Sigma of the seam feather between baked and filled texels, as a fraction of the map size."""
GUTTER_PX = 8
"""Texels outside every UV triangle filled from their neighbours, so bilinear lookups at chart
borders see no black."""
TONE_SPREAD_FRACTION = 1.0 / 24.0
"""Reach of the seen skin's local tone into unseen skin (Gaussian sigma, fraction of the map)."""
TONE_SUPPORT = 0.25
"""Spread support (share of seen texels under the Gaussian) at which the carried tone is full."""
LIGHT_PASSES = 2
"""Light fits: against the template's albedo, then against the first bake."""
ALBEDO_CEILING = 0.98
"""Where the reference light level (:data:`.lighting.REFERENCE_IRRADIANCE`) would push the
well-seen skin's brightest channel past this (99th percentile; a brightly lit or exposed clip),
the level is raised until it does not, so the texture keeps its detail instead of clipping."""
CEILING_PERCENTILE = 99.0


@dataclass(frozen=True)
class TexelSurface:
    """Texels of a ``size x size`` map that lie on the mesh: flat ``texel (N,)`` indices, their
    ``face (N,)`` and ``bary (N, 3)``, their ``part (N,)`` (``template.labels``: skin, eyeball,
    mouth interior) and ``skin (N,)`` (the part is face skin)."""

    size: int
    texel: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    part: np.ndarray
    skin: np.ndarray


@dataclass
class BakeResult:
    """The baked ``albedo (size, size, 3)`` float32 in [0, 1], per-texel ``confidence (size,
    size)`` (summed sample weight), a JSON-able ``report``, and per view the albedo ``residual
    (F, N, 3)`` of its samples against the blend and their ``weights (F, N)`` at the surface's
    texels (what eq. 2's dynamic maps are fitted to, :mod:`.dynamic`)."""

    albedo: np.ndarray
    confidence: np.ndarray
    report: dict = field(default_factory=dict)
    residual: np.ndarray | None = None
    weights: np.ndarray | None = None
    surface: TexelSurface | None = None
    """The texels ``residual`` and ``weights`` are given at."""


def texel_surface(uv: np.ndarray, faces: np.ndarray, face_part: np.ndarray | None, size: int) -> TexelSurface:
    """:class:`TexelSurface` of a mesh (``uv (V, 2)`` Blender convention, ``faces (F, 3)``)."""
    face_of, bary, _ = rasterize_barycentric(uv, faces, size, size)
    texel = np.flatnonzero(face_of >= 0)
    face = face_of[texel]
    part = np.full(len(texel), SKIN, np.uint8) if face_part is None else np.asarray(face_part, np.uint8)[face]
    return TexelSurface(size, texel, face, bary[texel], part, part == SKIN)


def openings_agree(
    landmarks: np.ndarray, size: tuple[int, int], part: np.ndarray, pixel: tuple
) -> np.ndarray:
    """``(N,)`` whether each texel's pixel lies where the front end says its part may show: skin
    outside the eye and inner-mouth openings (``landmarks (468, 2)`` px), the mouth interior
    inside the inner lips, eyeballs anywhere (where the persona's eye opening is wider than the
    person's, the eyeball takes the lid's colour rather than showing a white the person lacks).
    So neither an iris nor a dark mouth is baked onto skin when the fit is a little off."""
    width, height = size
    masks = {
        region: landmark_mask(landmarks, region_polygons()[region], (height, width))[pixel]
        for region in (Region.EYES, Region.MOUTH_INTERIOR)
    }
    opening = masks[Region.EYES] | masks[Region.MOUTH_INTERIOR]
    return np.where(
        part == EYEBALL, True, np.where(part == MOUTH_INTERIOR, masks[Region.MOUTH_INTERIOR], ~opening)
    )


@dataclass(frozen=True)
class ViewSamples:
    """One view's texel samples: ``color (N, 3)``, ``basis (N, 9)`` SH basis of the texel normal,
    ``weight (N,)`` (0 where unseen)."""

    color: np.ndarray
    basis: np.ndarray
    weight: np.ndarray


def view_samples(vertices: np.ndarray, faces: np.ndarray, view: View, surface: TexelSurface) -> ViewSamples:
    """Project ``surface`` posed as ``vertices (V, 3)`` (the persona at the view's weights) into
    ``view``: colours, normals and weights (module docstring)."""
    import cv2

    cam = camera_vertices(vertices, view.rotation, view.translation)
    pixels = project(cam, view.size)
    ids = triangle_ids(pixels, cam[:, 2], faces, view.size)
    corner = np.asarray(faces, np.int64)[surface.face]  # (N, 3)
    point = np.einsum("nk,nkc->nc", surface.bary, cam[corner])
    normal = np.einsum("nk,nkc->nc", surface.bary, vertex_normals(cam, faces)[corner])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + lighting.NORMAL_EPS
    facing = -np.einsum("nc,nc->n", normal, point / np.linalg.norm(point, axis=1, keepdims=True))
    texel_px = project(point, view.size)
    width, height = view.size
    col = np.clip(np.floor(texel_px[:, 0]).astype(np.int64), 0, width - 1)
    row = np.clip(np.floor(texel_px[:, 1]).astype(np.int64), 0, height - 1)
    inside = (texel_px >= 0).all(axis=1) & (texel_px[:, 0] < width) & (texel_px[:, 1] < height)
    unoccluded = point[:, 2] <= visible_depth(ids, cam, faces)[row, col] + DEPTH_TOLERANCE_M
    covered = ids != -1
    if view.landmarks is not None:  # the face oval the front end sees counts as silhouette too
        covered &= landmark_mask(view.landmarks, [face_oval()], covered.shape)
    covered = np.pad(covered, 1).astype(np.uint8)  # and so does the frame's border
    edge = cv2.distanceTransform(covered, cv2.DIST_L2, 3)[1:-1, 1:-1]
    face_px = max(float(np.ptp(pixels[:, 0])), 1.0)
    ramp = np.clip(edge[row, col] / (EDGE_FRACTION * face_px), 0.0, 1.0)
    seen = inside & unoccluded & (facing > MIN_FACING)
    if view.landmarks is not None:
        seen &= openings_agree(view.landmarks, view.size, surface.part, (row, col))
    weight = np.where(seen, np.clip(facing, 0, 1) ** FACING_POWER * ramp * view.quality, 0.0)
    if view.mask is not None:  # hair and background never colour the persona
        weight = weight * view.mask[row, col]
    return ViewSamples(sample_image(view.image, texel_px), lighting.sh_basis(normal), weight)


def weighted_median(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Per-sample, per-channel weighted median over views: ``values (F, N, C)``, ``weights (F, N)``
    -> ``(N, C)`` (0 where every weight is 0)."""
    order = np.argsort(values, axis=0)
    sorted_values = np.take_along_axis(values, order, axis=0)
    sorted_weights = np.take_along_axis(np.broadcast_to(weights[..., None], values.shape), order, axis=0)
    cumulative = np.cumsum(sorted_weights, axis=0)
    half = 0.5 * cumulative[-1]
    index = np.clip((cumulative < half[None]).sum(axis=0), 0, len(values) - 1)
    out = np.take_along_axis(sorted_values, index[None], axis=0)[0]
    return np.where(cumulative[-1] > 0, out, 0.0)


def _light(samples: ViewSamples, albedo: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """The view's white light ``(27,)`` against ``albedo (N, 3)``, scaled to the reference level."""
    use = skin & (samples.weight > 0)
    if use.sum() < lighting.SH_PER_CHANNEL * 4:
        return lighting.uniform_light()
    gamma = lighting.fit_light(
        samples.color[use], albedo[use], samples.basis[use], samples.weight[use], gray=True
    )
    return lighting.normalize_level(gamma, samples.basis[use], samples.weight[use])


def _albedo_samples(
    samples: list[ViewSamples], reference: np.ndarray, skin: np.ndarray
) -> tuple[np.ndarray, list]:
    """Albedo samples ``(F, N, 3)`` of each view under its light fitted against ``reference``."""
    out, lights = [], []
    for s in samples:
        gamma = _light(s, reference, skin)
        shade = np.maximum(lighting.shading(s.basis, gamma), MIN_SHADING)
        out.append(s.color / shade)
        lights.append(gamma)
    return np.stack(out), lights


def exposure_factor(baked: np.ndarray, weight: np.ndarray, skin: np.ndarray) -> float:
    """How much brighter than the reference level the light must be so the well-seen skin stays
    under :data:`ALBEDO_CEILING` (1.0 when it already does)."""
    good = skin & (weight >= FULL_WEIGHT)
    if good.sum() == 0:
        return 1.0
    peak = float(np.percentile(baked[good].max(axis=1), CEILING_PERCENTILE))
    return max(1.0, peak / ALBEDO_CEILING)


def tinted_fill(template: np.ndarray, baked: np.ndarray, weight: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """``template (N, 3)`` albedo scaled per channel to the person's skin tone (the median ratio
    of ``baked`` to ``template`` over well-seen skin texels)."""
    good = skin & (weight >= FULL_WEIGHT)
    if good.sum() == 0:
        return template
    ratio = np.median(baked[good] / np.maximum(template[good], MIN_SHADING), axis=0)
    return np.clip(template * ratio, 0.0, 1.0)


def carried_tone(
    fill: np.ndarray, baked: np.ndarray, weight: np.ndarray, surface: TexelSurface
) -> np.ndarray:
    """``fill (N, 3)`` with the seen skin's local tone carried into the unseen texels: the
    residual ``baked - fill`` of the well-seen skin, spread by a normalized Gaussian
    (:data:`TONE_SPREAD_FRACTION` of the map) and faded out over the same distance, so a
    forehead under hair or a cheek in the person's own shade does not meet a flat template."""
    import cv2

    size = surface.size
    good = surface.skin & (weight >= FULL_WEIGHT)
    residual = np.zeros((size * size, 3), np.float32)
    known = np.zeros(size * size, np.float32)
    residual[surface.texel[good]] = (baked[good] - fill[good]).astype(np.float32)
    known[surface.texel[good]] = 1.0
    sigma = TONE_SPREAD_FRACTION * size
    spread = cv2.GaussianBlur(residual.reshape(size, size, 3), (0, 0), sigma)
    support = cv2.GaussianBlur(known.reshape(size, size), (0, 0), sigma)
    tone = spread / np.maximum(support, 1e-6)[..., None] * np.clip(support / TONE_SUPPORT, 0, 1)[..., None]
    return np.clip(fill + tone.reshape(-1, 3)[surface.texel] * surface.skin[:, None], 0.0, 1.0)


def _feathered(values: np.ndarray, fill: np.ndarray, weight: np.ndarray, surface: TexelSurface) -> np.ndarray:
    """The ``(size, size, 3)`` map: ``values`` where well seen, ``fill`` elsewhere, feathered,
    with filled gutters."""
    import cv2

    size = surface.size
    alpha = np.zeros(size * size, np.float32)
    alpha[surface.texel] = np.clip(weight / FULL_WEIGHT, 0.0, 1.0)
    sigma = FEATHER_FRACTION * size
    alpha = np.minimum(alpha, cv2.GaussianBlur(alpha.reshape(size, size), (0, 0), sigma).ravel())
    a = alpha[surface.texel][:, None]
    texels = np.zeros((size * size, 3), np.float32)
    texels[surface.texel] = a * values + (1.0 - a) * fill
    image = texels.reshape(size, size, 3)
    known = np.zeros(size * size, np.float32)
    known[surface.texel] = 1.0
    known = known.reshape(size, size)
    for _ in range(GUTTER_PX):
        grown = cv2.blur(known, (3, 3))
        spread = cv2.blur(image * known[..., None], (3, 3)) / np.maximum(grown, 1e-6)[..., None]
        new = (known == 0) & (grown > 0)
        image[new] = spread[new]
        known = np.where(new, 1.0, known)
    return np.clip(image, 0.0, 1.0)


def bake_albedo(
    vertices: list[np.ndarray],
    faces: np.ndarray,
    views: list[View],
    surface: TexelSurface,
    template_albedo: np.ndarray,
) -> BakeResult:
    """Bake the static albedo from ``views`` (``vertices[i] (V, 3)``: the persona at view i's
    weights) over ``surface``, filled from ``template_albedo (size, size, 3)`` (module docstring)."""
    if not views:
        raise InputError("no frames to bake a texture from; select frames where the face is visible")
    if template_albedo.shape[:2] != (surface.size, surface.size):
        raise InputError(f"the fill albedo is {template_albedo.shape[:2]}, the bake is {surface.size}^2")
    template = template_albedo.reshape(-1, 3)[surface.texel].astype(np.float64)
    samples = [view_samples(v, faces, view, surface) for v, view in zip(vertices, views, strict=True)]
    weights = np.stack([s.weight for s in samples])
    reference = template
    total = weights.sum(axis=0)
    for _ in range(LIGHT_PASSES):
        albedo_samples, lights = _albedo_samples(samples, reference, surface.skin)
        baked = weighted_median(albedo_samples, weights)
        exposure = exposure_factor(baked, total, surface.skin)
        baked, lights = baked / exposure, [g * exposure for g in lights]
        reference = np.where((total > 0)[:, None], baked, template)
    fill = carried_tone(tinted_fill(template, baked, total, surface.skin), baked, total, surface)
    albedo = _feathered(np.clip(baked, 0.0, 1.0), fill, total, surface)
    confidence = np.zeros(surface.size**2, np.float32)
    confidence[surface.texel] = total
    seen = [float((s.weight > 0)[surface.skin].mean()) for s in samples]
    report = {
        "size": surface.size,
        "frames": [int(v.frame) for v in views],
        "skin_seen_per_frame": [round(x, 3) for x in seen],
        "skin_coverage": round(float((total >= FULL_WEIGHT)[surface.skin].mean()), 3),
        "frames_left_out": [int(v.frame) for v, x in zip(views, seen, strict=True) if x == 0.0],
        "light_level": round(lighting.REFERENCE_IRRADIANCE * exposure, 3),
        "lights": [np.round(g[:9], 4).tolist() for g in lights],
    }
    residual = np.where(weights[..., None] > 0, albedo_samples - baked[None], 0.0).astype(np.float32)
    return BakeResult(
        albedo.astype(np.float32),
        confidence.reshape(surface.size, surface.size),
        report,
        residual,
        weights.astype(np.float32),
        surface,
    )
