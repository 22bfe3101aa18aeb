"""MediaPipe's 468 face landmarks found on any head mesh: render it, detect, cast back onto it.

:func:`find_head_landmarks` renders the mesh (:mod:`.head_views`) from the front, runs the
video front end's detector and landmark mesh on the render (the same models ``analyze`` uses),
frames the found face closer, renders it again from the front and from :data:`SIDE_YAWS_DEG`,
and carries each view's landmarks back onto the surface through the visible triangle under the
pixel.  Per landmark the views are combined by a weighted median (weight: how squarely the
surface faces that view's camera), so points on the cheeks come from the side that sees them.
The mesh is tried turned by each of :data:`TURNS_DEG` (a head facing +Y or sideways); the turn
whose render shows the face best is used and the report says so when it is not 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, NoFaceError
from . import head_views

SIDE_YAWS_DEG = (-30.0, 30.0)
"""Extra views around the front, degrees of yaw (the detector's mesh holds to about 45)."""
TURNS_DEG = (0.0, 180.0, 90.0, -90.0)
"""Turns about the vertical axis tried, in order, until a face is found."""
MAX_VERTICES = 1_000_000
"""Meshes above this are refused before rendering (decimate a copy first)."""
MIN_FACING = 0.2
"""A view's landmark counts only where the surface faces its camera at least this much (cos)."""
FACE_FILL = 0.55
"""Share of the close view's side that the first view's face covers (the mesh's own crop size)."""
EYE_CORNERS = (33, 263)
"""FaceMesh's outer eye corners (the eye distance used in reports)."""


@dataclass(frozen=True)
class HeadLandmarks:
    """``points (468, 3)`` on the mesh (its frame; NaN where no view saw the landmark),
    ``confidence (468,)`` in [0, 1] (the best view's facing), the ``turn_deg`` the mesh was
    rendered at, the views used, and notes for the report."""

    points: np.ndarray
    confidence: np.ndarray
    turn_deg: float
    views: tuple[float, ...]
    notes: list[str] = field(default_factory=list)

    @property
    def found(self) -> np.ndarray:
        """``(468,)`` bool: landmarks placed on the surface."""
        return np.all(np.isfinite(self.points), axis=1)

    @property
    def eye_distance(self) -> float:
        """Distance between the outer eye corners, in mesh units (NaN when one is unseen)."""
        return float(np.linalg.norm(self.points[EYE_CORNERS[0]] - self.points[EYE_CORNERS[1]]))


class _Detector:
    """The front end's face detector + landmark mesh on still images (one face per image)."""

    def __init__(self, threads: int) -> None:
        from ..runtime.face_detector import FaceDetector
        from ..runtime.face_mesh import FaceMesh
        from ..video.tracking import FaceTracker

        self.tracker = FaceTracker(FaceDetector(threads), FaceMesh(threads))

    def landmarks(self, image_u8: np.ndarray) -> tuple[np.ndarray | None, int, float]:
        """``(468, 2)`` px or None, how many faces the detector saw, and the mesh's presence
        score.  The mesh runs twice: on the detector's box, then on its own landmarks' crop (as
        in video)."""
        self.tracker.reset()
        first = self.tracker.observe(image_u8)
        if first.landmarks is None:
            return None, first.faces_detected, 0.0
        again = self.tracker.observe(image_u8)
        best = again if again.landmarks is not None else first
        return np.asarray(best.landmarks[:, :2], np.float64), first.faces_detected, float(best.presence)


def turned(points: np.ndarray, turn_deg: float, center: np.ndarray) -> np.ndarray:
    """``points (N, 3)`` turned by ``turn_deg`` about the Z axis through ``center (3,)``."""
    a = np.radians(turn_deg)
    rotation = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return (np.asarray(points, np.float64) - center) @ rotation.T + center


def _check_mesh(vertices: np.ndarray, faces: np.ndarray, name: str) -> None:
    if len(vertices) > MAX_VERTICES:
        raise InputError(
            f"'{name}' has {len(vertices):,} vertices; landmark detection renders meshes up to "
            f"{MAX_VERTICES:,}: detect on a decimated copy and mark its landmarks as fp_ vertex groups"
        )
    if len(faces) == 0 or len(vertices) < 3:
        raise InputError(f"'{name}' has no faces to render; pick the head mesh")
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"'{name}' has vertices at NaN or infinite positions; fix the mesh first")


def _first_face(
    detector: _Detector, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, name: str
) -> tuple[float, np.ndarray, head_views.HeadView]:
    """The turn whose front render shows the face best: the turn, its landmarks, the view.

    Every turn of :data:`TURNS_DEG` is tried; a face counts by the mesh's presence score times
    the share of its landmarks on triangles facing the camera, so the inside of an open face
    shell (a hollow face, seen from behind) loses to its outside."""
    best: tuple[float, float, np.ndarray, head_views.HeadView] | None = None
    faces_seen = 0
    center = _center(vertices)
    for turn in TURNS_DEG:
        moved = turned(vertices, turn, center)
        camera = head_views.frame_camera(moved, head_views.look_from(0.0))
        view = head_views.render_view(moved, faces, camera, 0.0, colors)
        points, count, presence = detector.landmarks(view.image)
        faces_seen = max(faces_seen, count)
        if count > 1:
            raise InputError(
                f"'{name}' shows {count} faces in one render; separate the head you want into its own "
                "object (or mark its landmarks as fp_ vertex groups)"
            )
        if points is None:
            continue
        _, facing = view.surface_points(points)
        score = presence * float(np.mean(facing > 0.0))
        if best is None or score > best[0]:
            best = (score, turn, points, view)
    if best is None or best[0] <= 0.0:
        raise NoFaceError(
            f"no face was found on '{name}' in renders from the front, back and sides (faces detected: "
            f"{faces_seen}); a stylized face without realistic eyes, nose and mouth needs its landmarks "
            "marked by hand as fp_ vertex groups (docs/transfer.md)"
        )
    return best[1], best[2], best[3]


def _center(vertices: np.ndarray) -> np.ndarray:
    return (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0


def _face_region(view: head_views.HeadView, landmarks_px: np.ndarray) -> np.ndarray:
    """Mesh points ``(N, 3)`` under the detected face (for framing the close views)."""
    points, _ = view.surface_points(landmarks_px)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 3:
        raise NoFaceError(
            "the detected face does not lie on the mesh; mark its landmarks as fp_ vertex groups"
        )
    return points


def _combine(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-landmark weighted median over views of ``points (views, 468, 3)`` with ``weights
    (views, 468)`` -> ``(468, 3)`` (NaN where every weight is 0) and the best weight ``(468,)``."""
    out = np.full(points.shape[1:], np.nan)
    usable = weights > 0
    for i in np.flatnonzero(usable.any(axis=0)):
        w = weights[usable[:, i], i]
        for c in range(3):
            values = points[usable[:, i], i, c]
            order = np.argsort(values)
            cumulative = np.cumsum(w[order])
            out[i, c] = values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])]
    return out, weights.max(axis=0)


def find_head_landmarks(
    vertices: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray | None = None,
    name: str = "mesh",
    threads: int = 2,
) -> HeadLandmarks:
    """The 468 landmarks on ``vertices (V, 3)`` / ``faces (F, 3)`` (mesh frame: Z up; the face
    toward -Y, else found by turning).  Raises :class:`InputError` for meshes it cannot render or
    several faces, :class:`NoFaceError` when no render shows a face."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    _check_mesh(vertices, faces, name)
    detector = _Detector(threads)
    turn, first_px, first_view = _first_face(detector, vertices, faces, colors, name)
    center = _center(vertices)
    moved = turned(vertices, turn, center)
    region = _face_region(first_view, first_px)
    gathered, weights, used = [], [], []
    for yaw in (0.0, *SIDE_YAWS_DEG):
        camera = head_views.frame_camera(region, head_views.look_from(yaw), fill=FACE_FILL)
        view = head_views.render_view(moved, faces, camera, yaw, colors)
        found, _, _ = detector.landmarks(view.image)
        if found is None:
            continue
        points, facing = view.surface_points(found)
        gathered.append(turned(np.nan_to_num(points, nan=0.0), -turn, center))
        weights.append(np.where(np.isfinite(points[:, 0]) & (facing >= MIN_FACING), facing**2, 0.0))
        used.append(yaw)
    if not gathered:
        raise NoFaceError(f"the face found on '{name}' was lost in the close renders; mark fp_ vertex groups")
    points, confidence = _combine(np.stack(gathered), np.stack(weights))
    notes = []
    if turn:
        notes.append(f"the face was found with the mesh turned {turn:+.0f} degrees about Z (not facing -Y)")
    missing = int(np.isnan(points[:, 0]).sum())
    if missing:
        notes.append(f"{missing} of 468 landmarks were not seen on the surface")
    return HeadLandmarks(points, np.sqrt(confidence), turn, tuple(used), notes)
