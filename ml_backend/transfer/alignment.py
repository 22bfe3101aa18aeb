"""Align a target mesh's face to the persona surface with a similarity transform (Umeyama).

``persona ≈ scale * rotation @ target + translation``, fitted by least squares to at least
:data:`MIN_POINTS` corresponding points.  Points come from, in order of preference:

1. **Marked points**: vertex groups on the target named after landmarks
   (:data:`LANDMARK_NAMES`, e.g. ``fp_nose_tip``); each group's weighted centroid corresponds
   to the named template vertex.  Names are documented in ``docs/transfer.md``.
2. **Shared topology**: a target with the persona's vertex count uses every vertex; a target
   whose first 468 vertices are MediaPipe's landmarks (as the template's are) uses those.
   Either guess is accepted only when the fit leaves a small residual
   (:data:`AUTO_RESIDUAL_FRACTION` of the face's size), so an unrelated mesh with a
   coincidental vertex count is not silently mis-aligned.

Degenerate point sets (collinear, coincident) and near-zero or absurd scales are rejected
with :class:`~ml_backend.errors.InputError` naming the fix.  Units: meters in each mesh's own
(object) frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.spatial.distance import cdist

from ..errors import InputError

MIN_POINTS = 5
LANDMARK_PREFIX = "fp_"
LANDMARK_NAMES: dict[str, int] = {
    "fp_eye_outer_L": 263,
    "fp_eye_inner_L": 362,
    "fp_eye_outer_R": 33,
    "fp_eye_inner_R": 133,
    "fp_nose_bridge": 168,
    "fp_nose_tip": 1,
    "fp_mouth_corner_L": 291,
    "fp_mouth_corner_R": 61,
    "fp_upper_lip": 0,
    "fp_lower_lip": 17,
    "fp_chin": 152,
    "fp_forehead": 10,
    "fp_cheek_L": 454,
    "fp_cheek_R": 234,
}
"""Marker vertex-group name -> MediaPipe landmark index (the template's vertex via
``Template.landmarks468``).  ``_L`` is the subject's left (+X in the template frame)."""
FLATNESS_TOLERANCE = 1e-3
"""Points whose second principal extent is below this fraction of the first are collinear."""
MIN_EXTENT_M = 1e-5
"""Point sets spanning less than this (meters) are coincident."""
SCALE_RANGE = (1e-3, 1e3)
"""A fitted scale outside this range means the points do not correspond (or units are off by 1000+)."""
AUTO_RESIDUAL_FRACTION = 0.08
"""An automatic (topology) guess is accepted when its RMS residual is below this fraction of
the persona points' RMS radius (8 %: a stylized face on the template topology passes, an
unrelated mesh does not)."""
MEDIAPIPE_LANDMARKS = 468
WARP_CHUNK = 1 << 15
"""Points evaluated per warp call (bounds memory: chunk x centers kernel values)."""
SAME_TOPOLOGY = "same topology"


@dataclass(frozen=True)
class Similarity:
    """``y = scale * rotation @ x + translation``; rotation (3, 3) proper (det +1), translation (3,) meters."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform ``points (N, 3)``; returns float64 ``(N, 3)``."""
        return self.scale * np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation


class PointMap(Protocol):
    """Anything that maps ``(N, 3)`` target points into the persona frame."""

    def apply(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class WarpedSimilarity:
    """The similarity followed by a smooth residual warp that carries each corresponding point exactly
    onto its persona point: different proportions (big eyes, a long chin) then land on the persona's
    features instead of next to them.

    The warp is the 3-D biharmonic spline ``f(x) = sum_j w_j |x - c_j| + A [1, x]`` (kernel ``r``,
    affine part ``A``), interpolating ``offsets`` at ``centers``.  ``centers (N, 3)``: the
    similarity-mapped target points (persona meters); ``weights (N, 3)``, ``affine (4, 3)``.
    """

    similarity: Similarity
    centers: np.ndarray
    weights: np.ndarray
    affine: np.ndarray

    def offset(self, points: np.ndarray) -> np.ndarray:
        """Warp offsets ``(N, 3)`` at persona-frame ``points (N, 3)``."""
        out = np.empty_like(points)
        for start in range(0, len(points), WARP_CHUNK):
            chunk = points[start : start + WARP_CHUNK]
            kernel = cdist(chunk, self.centers)
            out[start : start + WARP_CHUNK] = kernel @ self.weights + self.affine[0] + chunk @ self.affine[1:]
        return out

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform target ``points (N, 3)`` into the persona frame; returns float64 ``(N, 3)``."""
        moved = self.similarity.apply(points)
        return moved + self.offset(moved)


def residual_warp(
    similarity: Similarity, source: np.ndarray, target: np.ndarray, smoothing: float = 0.0
) -> WarpedSimilarity:
    """The :class:`WarpedSimilarity` that maps ``source (N, 3)`` target points onto ``target (N, 3)``:
    exactly with ``smoothing`` 0, else the smoothing spline (``smoothing`` in persona meters on
    the diagonal of the kernel ``-r``, the conditionally positive definite sign), which lets noisy
    points (detected landmarks) miss by a little instead of bending the warp through them.

    Points closer than :data:`MIN_EXTENT_M` to an earlier one are merged (a singular system otherwise).
    """
    centers = similarity.apply(source)
    offsets = np.asarray(target, dtype=np.float64) - centers
    _, keep = np.unique(np.round(centers / MIN_EXTENT_M), axis=0, return_index=True)
    keep = np.sort(keep)
    centers, offsets = centers[keep], offsets[keep]
    count = len(centers)
    system = np.zeros((count + 4, count + 4))
    system[:count, :count] = cdist(centers, centers) - smoothing * np.eye(count)
    system[:count, count] = system[count, :count] = 1.0
    system[:count, count + 1 :] = centers
    system[count + 1 :, :count] = centers.T
    rhs = np.zeros((count + 4, 3))
    rhs[:count] = offsets
    solution = np.linalg.lstsq(system, rhs, rcond=None)[0]
    return WarpedSimilarity(similarity, centers, solution[:count], solution[count:])


@dataclass(frozen=True)
class Alignment:
    """A fitted target -> persona similarity with how it was found.

    ``method``: "marked", "same topology" or "MediaPipe landmarks"; ``num_points``; ``rms_m``
    residual in persona meters; ``warnings`` for the user; ``correspondence (V_target,)`` the
    persona vertex of each target vertex when the topology is shared (else None), for
    :func:`~ml_backend.transfer.sampling.transfer_textures`; ``mapping`` target -> persona points
    (the similarity, plus the residual warp through the corresponding points when those are
    marked landmarks or the MediaPipe prefix).
    """

    similarity: Similarity
    method: str
    num_points: int
    rms_m: float
    warnings: tuple[str, ...] = field(default_factory=tuple)
    correspondence: np.ndarray | None = None
    mapping: PointMap | None = None

    @property
    def point_map(self) -> PointMap:
        """What carries target points into the persona frame: the warp when there is one, else the similarity."""
        return self.mapping if self.mapping is not None else self.similarity


def _check_points(points: np.ndarray, what: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
        raise InputError(f"{what} must be a finite (N, 3) array, got shape {points.shape}.")
    if len(points) < MIN_POINTS:
        raise InputError(
            f"only {len(points)} corresponding point(s) for {what}; a similarity alignment needs at least "
            f"{MIN_POINTS}: mark more landmarks as vertex groups ({', '.join(LANDMARK_NAMES)})."
        )
    centered = points - points.mean(axis=0)
    singular = np.linalg.svd(centered, compute_uv=False)
    extent = singular[0] / np.sqrt(len(points))
    if extent < MIN_EXTENT_M:
        raise InputError(
            f"the {what} all sit at one spot (spread {extent:.2g} m); mark landmarks on distinct vertices."
        )
    if singular[1] < FLATNESS_TOLERANCE * singular[0]:
        raise InputError(
            f"the {what} are collinear, so the rotation about their line is undetermined; mark landmarks "
            "off that line too (e.g. fp_eye_outer_L / _R and fp_chin, not only the midline)."
        )
    return points


def fit_similarity(source: np.ndarray, target: np.ndarray) -> tuple[Similarity, float]:
    """Least-squares ``target ≈ s R source + t`` (Umeyama 1991) from ``(N, 3)`` pairs, N >= 5.

    Returns the similarity and the RMS residual (target units).  Raises :class:`InputError`
    for too few, collinear or coincident points and for a scale outside :data:`SCALE_RANGE`.
    """
    src = _check_points(source, "target mesh points")
    dst = _check_points(target, "persona points")
    if len(src) != len(dst):
        raise InputError(f"{len(src)} target points but {len(dst)} persona points; pair them one to one.")
    src_mean, dst_mean = src.mean(axis=0), dst.mean(axis=0)
    src_c, dst_c = src - src_mean, dst - dst_mean
    covariance = dst_c.T @ src_c / len(src)
    u, sigma, vt = np.linalg.svd(covariance)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rotation = u @ sign @ vt
    variance = (src_c**2).sum() / len(src)
    scale = float(np.trace(np.diag(sigma) @ sign) / variance)
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        raise InputError(
            f"the alignment scale is {scale:.3g} (target -> persona), so the marked points do not describe the "
            "same face (or the mesh is scaled by 1000x); check the landmark vertex groups and apply the object scale."
        )
    translation = dst_mean - scale * rotation @ src_mean
    similarity = Similarity(scale=scale, rotation=rotation, translation=translation)
    rms = float(np.sqrt(((similarity.apply(src) - dst) ** 2).sum(axis=1).mean()))
    return similarity, rms


def landmark_vertices(landmarks468: np.ndarray) -> dict[str, int]:
    """Marker name -> persona vertex index, from the template's ``landmarks468 (468,)``."""
    landmarks468 = np.asarray(landmarks468)
    return {name: int(landmarks468[index]) for name, index in LANDMARK_NAMES.items()}


def _relative_rms(rms: float, persona_points: np.ndarray) -> float:
    radius = float(np.sqrt(((persona_points - persona_points.mean(axis=0)) ** 2).sum(axis=1).mean()))
    return rms / max(radius, MIN_EXTENT_M)


def align_marked(
    marked: Mapping[str, np.ndarray], persona_vertices: np.ndarray, landmarks468: np.ndarray
) -> Alignment:
    """Fit from marker positions ``{name: (3,) target point}`` (names from :data:`LANDMARK_NAMES`)."""
    unknown = sorted(set(marked) - set(LANDMARK_NAMES))
    if unknown:
        raise InputError(
            f"unknown landmark group(s) {', '.join(unknown)}; use these names: {', '.join(LANDMARK_NAMES)}."
        )
    names = [n for n in LANDMARK_NAMES if n in marked]
    if len(names) < MIN_POINTS:
        missing = [n for n in LANDMARK_NAMES if n not in marked]
        raise InputError(
            f"only {len(names)} landmark group(s) marked ({', '.join(names) or 'none'}); mark at least {MIN_POINTS}, "
            f"e.g. {', '.join(missing[: MIN_POINTS - len(names)])}, as vertex groups on the target."
        )
    vertex_of = landmark_vertices(landmarks468)
    source = np.stack([np.asarray(marked[n], dtype=np.float64) for n in names])
    target = np.asarray(persona_vertices, dtype=np.float64)[[vertex_of[n] for n in names]]
    similarity, rms = fit_similarity(source, target)
    warnings = ()
    if _relative_rms(rms, target) > AUTO_RESIDUAL_FRACTION:
        warnings = (
            f"the marked landmarks fit the persona only loosely (RMS {rms * 1000:.1f} mm); check that each "
            "fp_ group sits on the named feature (_L = the character's own left).",
        )
    warp = residual_warp(similarity, source, target)
    return Alignment(similarity, "marked", len(names), rms, warnings, mapping=warp)


def align_by_topology(
    target_vertices: np.ndarray, persona_vertices: np.ndarray, landmarks468: np.ndarray
) -> Alignment | None:
    """Guess correspondences from shared topology; None when neither guess fits (see module doc)."""
    target_vertices = np.asarray(target_vertices, dtype=np.float64)
    persona_vertices = np.asarray(persona_vertices, dtype=np.float64)
    guesses = []
    if len(target_vertices) == len(persona_vertices):
        guesses.append((SAME_TOPOLOGY, np.arange(len(target_vertices)), np.arange(len(persona_vertices))))
    if len(target_vertices) >= MEDIAPIPE_LANDMARKS:
        guesses.append(("MediaPipe landmarks", np.arange(MEDIAPIPE_LANDMARKS), np.asarray(landmarks468)))
    for method, target_index, persona_index in guesses:
        try:
            similarity, rms = fit_similarity(target_vertices[target_index], persona_vertices[persona_index])
        except InputError:
            continue
        if _relative_rms(rms, persona_vertices[persona_index]) <= AUTO_RESIDUAL_FRACTION:
            if method == SAME_TOPOLOGY:
                return Alignment(similarity, method, len(target_index), rms, correspondence=persona_index)
            warp = residual_warp(similarity, target_vertices[target_index], persona_vertices[persona_index])
            return Alignment(similarity, method, len(target_index), rms, mapping=warp)
    return None


def align(
    target_vertices: np.ndarray,
    persona_vertices: np.ndarray,
    landmarks468: np.ndarray,
    marked: Mapping[str, np.ndarray] | None = None,
) -> Alignment:
    """The target -> persona alignment: marked points when any are given, else shared topology.

    Raises :class:`InputError` naming the vertex groups to mark when neither works.
    """
    if marked:
        return align_marked(marked, persona_vertices, landmarks468)
    found = align_by_topology(target_vertices, persona_vertices, landmarks468)
    if found is None:
        raise InputError(
            "the target does not share the persona's topology, so its face cannot be aligned automatically; "
            f"add at least {MIN_POINTS} vertex groups named after landmarks ({', '.join(LANDMARK_NAMES)}), "
            "each holding the vertex (or a few) at that feature, and run again (docs/transfer.md)."
        )
    return found
