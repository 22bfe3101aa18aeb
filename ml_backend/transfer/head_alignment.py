"""A head mesh aligned to the persona through landmarks detected on it (:mod:`.head_landmarks`).

Detected landmarks are noisy (a median 3 % of the eye distance on clay renders of the template,
more on the face's outline), so they only start the fit:

1. a similarity fitted to them robustly (points far off the first fit are dropped, then refit);
2. iterated closest points (ICP): the target's vertices near the persona surface are paired with
   their closest persona points of agreeing normal and the similarity refitted, so the surfaces,
   not the landmarks, decide the final pose and scale;
3. only when the landmarks still miss their persona points by more than the detector's noise
   (:data:`STYLIZED_RESIDUAL`: other proportions, big eyes, a long chin) a smoothing spline
   through them warps the target onto the persona's features.
"""

from __future__ import annotations

import numpy as np

from ..errors import NoFaceError
from ..template.mesh_ops import vertex_normals
from .alignment import MIN_POINTS, Alignment, Similarity, fit_similarity, residual_warp
from .closest import TriangleMeshQuery
from .head_landmarks import EYE_CORNERS, HeadLandmarks

DETECTED = "detected landmarks"
OUTLIER_FACTOR = 3.0
"""A landmark is dropped when its first-fit residual exceeds this many times the median."""
ICP_MAX_DISTANCE_M = (0.01, 0.006, 0.004, 0.003, 0.003, 0.003)
"""Per ICP iteration, the farthest (persona meters) a pair may be apart (so the neck, ears and
hair next to the face drop out as the fit tightens)."""
ICP_MAX_POINTS = 40_000
"""ICP pairs at most this many target vertices (evenly strided): a 400K-vertex scan fits as
fast as a 40K one."""
ICP_MIN_COSINE = 0.5
"""Pairs whose normals disagree more than this are not used by ICP."""
STYLIZED_RESIDUAL = 0.06
"""Median landmark residual after ICP, as a share of the eye distance, above which the target's
proportions count as other than the persona's and the landmark warp is added."""
WARP_SMOOTHING_M = 0.02
"""Smoothing of that warp, persona meters on the kernel diagonal.  Detected points miss by a few
mm with a bias of their own: on the template re-topologised, the similarity maps its surface
within 0.38 mm of the truth, the exact warp through the detected points 3.2 mm, this one 2.8 mm;
hence the warp only past :data:`STYLIZED_RESIDUAL`."""
LOOSE_FIT_FRACTION = 0.15
"""Landmark residual above this share of the eye distance is reported as a loose fit."""


def _eye_distance(persona_vertices: np.ndarray, landmarks468: np.ndarray) -> float:
    corners = np.asarray(persona_vertices, np.float64)[np.asarray(landmarks468)[list(EYE_CORNERS)]]
    return float(np.linalg.norm(corners[0] - corners[1]))


def robust_similarity(source: np.ndarray, target: np.ndarray) -> tuple[Similarity, np.ndarray]:
    """Similarity ``target ~ s R source + t`` refitted without the pairs its first fit leaves
    :data:`OUTLIER_FACTOR` x the median residual off; returns it and the kept mask ``(N,)``."""
    similarity, _ = fit_similarity(source, target)
    residual = np.linalg.norm(similarity.apply(source) - target, axis=1)
    keep = residual <= OUTLIER_FACTOR * max(float(np.median(residual)), 1e-9)
    return fit_similarity(source[keep], target[keep])[0], keep


def refine_by_closest_points(
    similarity: Similarity, target_vertices: np.ndarray, target_faces: np.ndarray, persona: TriangleMeshQuery
) -> tuple[Similarity, float, int]:
    """ICP from ``similarity`` against the ``persona`` surface: returns the refined similarity,
    the RMS distance of the last pairs (persona m) and how many target vertices were paired."""
    rms, count = float("nan"), 0
    normals = vertex_normals(np.asarray(target_vertices, np.float64), target_faces)
    stride = max(1, len(target_vertices) // ICP_MAX_POINTS)
    points, normals = np.asarray(target_vertices, np.float64)[::stride], normals[::stride]
    for max_distance in ICP_MAX_DISTANCE_M:
        closest, cosine = persona.query_facing(similarity.apply(points), normals @ similarity.rotation.T)
        pair = (closest.distance < max_distance) & (cosine > ICP_MIN_COSINE)
        if pair.sum() < MIN_POINTS:
            break
        similarity, rms = fit_similarity(points[pair], closest.point[pair])
        count = int(pair.sum())
    return similarity, rms, count


def align_detected(
    landmarks: HeadLandmarks,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    persona_vertices: np.ndarray,
    persona_faces: np.ndarray,
    landmarks468: np.ndarray,
) -> Alignment:
    """Target -> persona alignment of the mesh ``target_vertices (V, 3)`` / ``target_faces``
    from ``landmarks`` found on it (module docstring).  ``landmarks468 (468,)``: the persona
    vertex of each landmark.  ``rms_m``: the ICP pairs' RMS distance (persona m)."""
    found = np.flatnonzero(landmarks.found & (landmarks.confidence > 0))
    if len(found) < MIN_POINTS:
        raise NoFaceError(
            f"only {len(found)} landmarks were placed on the mesh; mark fp_ vertex groups (docs/transfer.md)"
        )
    target_vertices = np.asarray(target_vertices, np.float64)
    source = landmarks.points[found]
    persona_points = np.asarray(persona_vertices, np.float64)[np.asarray(landmarks468)[found]]
    similarity, keep = robust_similarity(source, persona_points)
    similarity, rms, paired = refine_by_closest_points(
        similarity, target_vertices, target_faces, TriangleMeshQuery(persona_vertices, persona_faces)
    )
    eye = _eye_distance(persona_vertices, landmarks468)
    residual = np.linalg.norm(similarity.apply(source[keep]) - persona_points[keep], axis=1)
    miss = float(np.median(residual)) / eye
    warnings = list(landmarks.notes)
    warnings.append(
        f"{len(found)} landmarks found, {int(keep.sum())} kept; surface fit {rms * 1000:.2f} mm RMS over "
        f"{paired} vertices; landmarks miss the persona's by a median {100 * miss:.1f} % of the eye distance"
    )
    if miss > LOOSE_FIT_FRACTION:
        warnings.append(
            "the face is far from human proportions: check the landmarks shown and move any that are wrong"
        )
    mapping = None
    if miss > STYLIZED_RESIDUAL:
        mapping = residual_warp(similarity, source[keep], persona_points[keep], smoothing=WARP_SMOOTHING_M)
        warnings.append("other proportions than the persona's: the face is warped through the landmarks")
    return Alignment(similarity, DETECTED, int(keep.sum()), rms, tuple(warnings), mapping=mapping)
