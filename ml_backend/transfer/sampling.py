"""Transfer the persona's static and dynamic albedo maps into a target mesh's own UV space.

For every texel of the target's UV layout (rasterised at texel centers, docs/architecture.md
convention) the covered surface point is mapped into the persona frame with the fitted
:class:`~ml_backend.transfer.alignment.Similarity`, projected onto the closest point of the
persona surface (:mod:`.closest`), and the persona maps are sampled bilinearly at that point's
UV (the same F as ``ml_backend.model.uvmap``).

Blend falloff: a texel takes the persona's colour with weight ``w = w_distance * w_border``,
where ``w_distance`` falls smoothly from 1 to 0 as the distance to the persona surface grows
from ``inner_m`` to ``outer_m`` (the back of a head, ears, a neck) and ``w_border`` rises
from 0 to 1 over ``border_m`` inward from the persona's outer contour (its face-region border).
Elsewhere the static map keeps the *background* (the target's own base colour, or a neutral
skin tone, the median of the persona's albedo) and the dynamic maps are 0.

Gutters: texels outside every UV triangle but within ``dilation_px`` of one copy the nearest
covered texel, so bilinear filtering at chart borders never reads the background.

Sizes: output maps are ``(size, size, 3)`` float32, rows top-down.  Lengths are meters in the
persona frame.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError
from ..model.uvmap import bilinear_stencil, texel_uv
from ..progress import ProgressCallback, check_cancel, null_progress
from .alignment import PointMap
from .closest import TriangleMeshQuery
from .mesh_checks import check_triangles
from .raster import check_corner_uv, rasterize_uv

DEFAULT_SIZE = 512
DEFAULT_DILATION_PX = 4
MIN_SIZE = 16
MAX_SIZE = 8192
NO_BORDER_M = 1e6
"""Distance to the contour assumed for a persona surface without one."""


@dataclass(frozen=True)
class Falloff:
    """Region blend (meters, persona frame): full weight within ``inner_m`` of the persona surface,
    none beyond ``outer_m``; weight rises over ``border_m`` inward from the persona's outer contour."""

    inner_m: float = 0.004
    outer_m: float = 0.012
    border_m: float = 0.012

    def __post_init__(self) -> None:
        if not (0 <= self.inner_m < self.outer_m) or self.border_m < 0:
            raise InputError(
                f"falloff needs 0 <= inner ({self.inner_m} m) < outer ({self.outer_m} m) and border >= 0 "
                f"({self.border_m} m); e.g. 0.004, 0.012, 0.012."
            )


@dataclass(frozen=True)
class SourceSurface:
    """The persona side.  ``vertices (V, 3)`` meters, ``faces (F, 3)``, ``uv (V, 2)`` Blender convention,
    ``albedo (H, W, 3)`` in [0, 1], ``dynamic``: name -> ``(h, w, 3)`` signed mask-multiplied corrections
    (``A_i * Delta_i``; any size each)."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    albedo: np.ndarray
    dynamic: Mapping[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_persona(cls, persona: object) -> SourceSurface:
        """From an ``ml_backend.formats.persona.Persona``: its neutral, UVs, static albedo and masked dynamic maps."""
        names = persona.blendshape_names
        dynamic = {names[i]: masked for i, masked in persona.masked_dynamic().items()}
        return cls(persona.neutral, persona.faces, persona.uv, persona.albedo, dynamic)


@dataclass(frozen=True)
class TargetSurface:
    """The mesh receiving the maps: ``vertices (V, 3)`` (its own frame), ``triangles (F, 3)`` and the
    UV layer written to, per corner ``corner_uv (F, 3, 2)``."""

    vertices: np.ndarray
    triangles: np.ndarray
    corner_uv: np.ndarray


@dataclass(frozen=True)
class Background:
    """What the target keeps outside the face region: a constant ``color (3,)``, or an ``image (H, W, 3)``
    sampled through its own per-corner UVs ``corner_uv (F, 3, 2)`` (the target's base-colour texture)."""

    color: np.ndarray | None = None
    image: np.ndarray | None = None
    corner_uv: np.ndarray | None = None


@dataclass(frozen=True)
class TransferResult:
    """``albedo (S, S, 3)`` float32 static map; ``dynamic`` name -> ``(S, S, 3)`` float32 (zero outside the
    region); ``weight (S, S)`` float32 region weight; ``covered (S, S)`` bool texels inside the target's UV
    triangles; ``face_weight (F,)`` float32 the largest weight over each triangle's texels and centroid;
    ``median_distance_m`` from covered texels with weight > 0 to the persona surface."""

    albedo: np.ndarray
    dynamic: dict[str, np.ndarray]
    weight: np.ndarray
    covered: np.ndarray
    face_weight: np.ndarray
    median_distance_m: float


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """0 below ``edge0``, 1 above ``edge1``, C1-smooth cubic in between."""
    if edge1 <= edge0:
        return (x >= edge0).astype(np.float64)
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def outer_boundary_vertices(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Vertex indices on the longest boundary contour (the face-region border, not eye or mouth holes)."""
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    boundary = unique[counts == 1]
    if len(boundary) == 0:
        return np.zeros(0, dtype=np.int64)
    n = len(vertices)
    graph = coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    lengths = np.linalg.norm(vertices[boundary[:, 0]] - vertices[boundary[:, 1]], axis=1)
    per_label = np.bincount(label[boundary[:, 0]], weights=lengths, minlength=label.max() + 1)
    longest = int(per_label.argmax())
    return np.unique(boundary[label[boundary[:, 0]] == longest])


def neutral_skin_tone(source: SourceSurface) -> np.ndarray:
    """``(3,)`` median of the static albedo at the persona's vertices: the colour outside the region."""
    index, weight = bilinear_stencil(source.uv, *source.albedo.shape[:2])
    flat = np.asarray(source.albedo, dtype=np.float64).reshape(-1, 3)
    return np.median((flat[index] * weight[..., None]).sum(axis=1), axis=0)


def _sample(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    height, width = image.shape[:2]
    index, weight = bilinear_stencil(uv, height, width)
    flat = image.reshape(height * width, -1)
    return np.einsum("nk,nkc->nc", weight.astype(np.float32), flat[index].astype(np.float32))


def _check_inputs(source: SourceSurface, target: TargetSurface, size: int) -> None:
    if not MIN_SIZE <= size <= MAX_SIZE:
        raise InputError(f"texture size {size} is outside [{MIN_SIZE}, {MAX_SIZE}]; pick e.g. 512 or 1024.")
    target_vertices = np.asarray(target.vertices)
    if target_vertices.ndim != 2 or target_vertices.shape[1] != 3 or not np.isfinite(target_vertices).all():
        raise InputError(f"target vertices must be finite (V, 3), got {target_vertices.shape}.")
    triangles = check_triangles(target.triangles, len(target_vertices))
    corner_uv = check_corner_uv(target.corner_uv)
    if corner_uv.shape[0] != len(triangles):
        raise InputError(
            f"{corner_uv.shape[0]} UV triangles for {len(triangles)} mesh triangles; pass one per triangle."
        )
    check_triangles(source.faces, len(source.vertices))
    albedo = np.asarray(source.albedo)
    if albedo.ndim != 3 or albedo.shape[2] != 3:
        raise InputError(f"persona albedo must be (H, W, 3), got {albedo.shape}.")
    for name, correction in source.dynamic.items():
        if np.asarray(correction).ndim != 3 or np.asarray(correction).shape[2] != 3:
            raise InputError(f"dynamic map {name!r} must be (h, w, 3), got {np.asarray(correction).shape}.")


def transfer_textures(
    source: SourceSurface,
    target: TargetSurface,
    mapping: PointMap,
    size: int = DEFAULT_SIZE,
    background: Background | None = None,
    falloff: Falloff | None = None,
    dilation_px: int = DEFAULT_DILATION_PX,
    progress: ProgressCallback = null_progress,
    cancel: threading.Event | None = None,
    vertex_correspondence: np.ndarray | None = None,
) -> TransferResult:
    """Persona maps -> ``size x size`` maps in the target's UV layout (module doc for the method).

    ``vertex_correspondence (V_target,)``: the persona vertex of each target vertex, for a target
    on the persona's topology (a stylized head, a copy with other UVs).  Then a texel with
    barycentrics b in target triangle (i, j, k) reads the persona at b over persona vertices
    (i', j', k') exactly, with no projection (so big eyes still get the eyelids' colour) and no
    distance falloff; only the border falloff applies.

    ``mapping`` takes target coordinates into the persona frame (``Alignment.to_persona``'s
    mapping, or a plain :class:`~ml_backend.transfer.alignment.Similarity`).  Raises
    :class:`~ml_backend.errors.InputError` for malformed inputs and a layout that covers no
    texel; :class:`~ml_backend.errors.CancelledError` when ``cancel`` is set.
    """
    _check_inputs(source, target, size)
    falloff = falloff or Falloff()
    progress(0.0, "rasterising the target's UV layout")
    triangles = np.asarray(target.triangles, dtype=np.int64)
    raster = rasterize_uv(target.corner_uv, size, size)
    covered = raster.covered
    if not covered.any():
        raise InputError(
            "the target's UV layer covers no texel (all faces collapsed in UV); unwrap the mesh again."
        )
    texels = np.flatnonzero(covered)
    face = raster.face.ravel()[texels]
    bary = raster.bary.reshape(-1, 3)[texels]
    target_vertices = np.asarray(target.vertices, dtype=np.float64)
    points = np.einsum("nk,nkd->nd", bary, target_vertices[triangles[face]])
    check_cancel(cancel)
    progress(0.15, f"projecting {len(texels)} texels onto the persona surface")
    region = _RegionWeight(
        np.asarray(source.vertices, np.float64), np.asarray(source.faces, np.int64), falloff
    )
    corners, weights, distance, centroid_weight = _texel_sources(
        source, target_vertices, triangles, face, points, bary, mapping, region, vertex_correspondence
    )
    weight = region(corners, weights, distance)
    check_cancel(cancel)
    progress(0.5, "blending the face region")
    source_uv = np.einsum("nk,nkd->nd", weights, np.asarray(source.uv, dtype=np.float64)[corners])
    inside = weight > 0
    median_distance = float(np.median(distance[inside])) if inside.any() else float("inf")

    back = _background_values(source, background, face, bary, len(texels))
    pixels = size * size
    fill_from = _gutter_sources(covered, dilation_px)

    def to_map(values: np.ndarray, outside: np.ndarray | float) -> np.ndarray:
        out = np.empty((pixels, 3), dtype=np.float32)
        out[:] = outside
        out[texels] = values
        grown = fill_from >= 0
        out[grown] = out[fill_from[grown]]
        return out.reshape(size, size, 3)

    w = weight[:, None]
    static = w * _sample(source.albedo, source_uv) + (1.0 - w) * back
    outside_color = np.median(back, axis=0) if back.ndim == 2 else back
    albedo = np.clip(to_map(static, outside_color), 0.0, 1.0)
    dynamic: dict[str, np.ndarray] = {}
    for number, (name, correction) in enumerate(source.dynamic.items()):
        check_cancel(cancel)
        progress(0.6 + 0.4 * number / max(len(source.dynamic), 1), f"dynamic map {name}")
        dynamic[name] = to_map(w * _sample(correction, source_uv), 0.0)
    weight_map = np.zeros(pixels, dtype=np.float32)
    weight_map[texels] = weight
    face_weight = centroid_weight.copy()
    np.maximum.at(face_weight, face, weight)
    progress(1.0, f"transferred {1 + len(dynamic)} maps")
    return TransferResult(
        albedo=albedo,
        dynamic=dynamic,
        weight=weight_map.reshape(size, size),
        covered=covered,
        face_weight=face_weight,
        median_distance_m=median_distance,
    )


class _RegionWeight:
    """Region weight ``w_distance * w_border`` (module doc) of closest points on the persona surface."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, falloff: Falloff) -> None:
        self.falloff = falloff
        border = outer_boundary_vertices(vertices, faces)
        no_border = np.full(len(vertices), NO_BORDER_M)  # a closed surface: no border falloff
        self.border_distance = cKDTree(vertices[border]).query(vertices)[0] if len(border) else no_border

    def __call__(self, corners: np.ndarray, bary: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """``(N,)`` float32 weights in [0, 1] of points at barycentrics ``bary (N, 3)`` over persona vertices
        ``corners (N, 3)``, ``distance (N,)`` meters off the persona surface."""
        depth = (bary * self.border_distance[corners]).sum(axis=1)
        w_border = smoothstep(0.0, self.falloff.border_m, depth)
        w_distance = 1.0 - smoothstep(self.falloff.inner_m, self.falloff.outer_m, distance)
        return (w_distance * w_border).astype(np.float32)


def _texel_sources(
    source: SourceSurface,
    target_vertices: np.ndarray,
    triangles: np.ndarray,
    face: np.ndarray,
    points: np.ndarray,
    bary: np.ndarray,
    mapping: PointMap,
    region: _RegionWeight,
    vertex_correspondence: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each texel reads the persona: its persona triangle corners ``(N, 3)``, barycentrics
    ``(N, 3)``, distance ``(N,)``, and each target triangle's centroid weight ``(F,)``."""
    source_vertices = np.asarray(source.vertices, dtype=np.float64)
    source_faces = np.asarray(source.faces, dtype=np.int64)
    if vertex_correspondence is not None:
        persona_of = _check_correspondence(vertex_correspondence, len(target_vertices), len(source_vertices))
        corners, weights, distance = persona_of[triangles[face]], bary, np.zeros(len(face))
        centroid_weight = region(
            persona_of[triangles], np.full((len(triangles), 3), 1 / 3), np.zeros(len(triangles))
        )
    else:
        # Each texel prefers persona triangles facing its own (mapped) triangle's way, so a texel
        # on the lower lip reads the lower lip even where the upper lip lies closer.
        mapped = mapping.apply(target_vertices[triangles].reshape(-1, 3)).reshape(-1, 3, 3)
        normals = np.cross(mapped[:, 1] - mapped[:, 0], mapped[:, 2] - mapped[:, 0])
        query = TriangleMeshQuery(source_vertices, source_faces)
        closest, _ = query.query_facing(mapping.apply(points), normals[face])
        corners, weights, distance = source_faces[closest.face], closest.bary, closest.distance
        # Triangles smaller than a texel still get a weight, from their centroid.
        at_centroids, _ = query.query_facing(mapped.mean(axis=1), normals)
        centroid_weight = region(source_faces[at_centroids.face], at_centroids.bary, at_centroids.distance)
    return corners, weights, distance, centroid_weight


def _background_values(
    source: SourceSurface, background: Background | None, face: np.ndarray, bary: np.ndarray, count: int
) -> np.ndarray:
    """``(N, 3)`` or ``(3,)`` float32 background colour per covered texel."""
    if background is not None and background.image is not None:
        image = np.asarray(background.image, dtype=np.float32)
        corner_uv = check_corner_uv(background.corner_uv)
        if image.ndim != 3 or image.shape[2] < 3 or len(corner_uv) <= int(face.max()):
            raise InputError("the background image must be (H, W, 3) with one UV triangle per mesh triangle.")
        uv = np.einsum("nk,nkd->nd", bary, corner_uv[face])
        return _sample(image[..., :3], np.mod(uv, 1.0))
    if background is not None and background.color is not None:
        color = np.asarray(background.color, dtype=np.float32).reshape(-1)[:3]
        if color.shape != (3,) or not np.isfinite(color).all():
            raise InputError(f"background colour must be 3 finite values, got {background.color!r}.")
        return color
    return neutral_skin_tone(source).astype(np.float32)


def _check_correspondence(correspondence: np.ndarray, num_target: int, num_source: int) -> np.ndarray:
    persona_of = np.asarray(correspondence)
    if persona_of.shape != (num_target,) or persona_of.dtype.kind not in "iu":
        raise InputError(f"vertex correspondence must be ({num_target},) integers, got {persona_of.shape}.")
    if num_target and (persona_of.min() < 0 or persona_of.max() >= num_source):
        raise InputError(f"vertex correspondence indexes outside the persona's {num_source} vertices.")
    return persona_of.astype(np.int64)


def _gutter_sources(covered: np.ndarray, dilation_px: int) -> np.ndarray:
    """Flat index of the nearest covered texel for each uncovered texel within ``dilation_px``, else -1."""
    out = np.full(covered.size, -1, dtype=np.int64)
    if dilation_px <= 0 or covered.all():
        return out
    distance, (rows, cols) = ndimage.distance_transform_edt(~covered, return_indices=True)
    grow = (~covered) & (distance <= dilation_px)
    out[grow.ravel()] = (rows * covered.shape[1] + cols)[grow]
    return out


def texel_centers_uv(size: int) -> np.ndarray:
    """``(size, size, 2)`` UVs of the texel centers (for checks and tests)."""
    return texel_uv(size, size)
