"""Where the persona's surface lands in a source frame, and which of it the camera sees (numpy + cv2).

A :class:`View` is one source frame with the persona's pose and expression in it (a Motion
frame: ``ml_backend.track``).  :func:`camera_vertices` poses the persona into the source camera
of ``ml_backend.track.pose`` (OpenCV frame, meters); :func:`triangle_ids` is a painter's
z-buffer (triangles drawn far to near by ``cv2.fillConvexPoly``) giving the visible triangle
per pixel, from which :func:`visible_depth` reads the depth of the nearest surface.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..formats.motion import euler_xyz_to_matrix
from ..model.camera import blender_to_camera
from ..track.pose import source_focal_px

SUBPIXEL_BITS = 4
"""Fixed-point bits of the polygon corners handed to ``cv2.fillConvexPoly``."""
NO_TRIANGLE = -1
REMAP_ROW = 1024
"""Samples per row of the coordinate maps handed to ``cv2.remap`` (it takes under 32767 rows)."""


@dataclass(frozen=True)
class View:
    """One source frame seen through the persona.

    image: ``(H, W, 3)`` float32 RGB in [0, 1] (the frame as decoded).
    weights: ``(K,)`` blendshape weights; rotation ``(3,)`` Blender 'XYZ' rad and translation
    ``(3,)`` m as a Motion stores them.  frame: source frame index; quality: the analysis's
    per-frame quality (detector presence x sharpness) in [0, 1].
    """

    image: np.ndarray
    weights: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    frame: int
    quality: float = 1.0
    landmarks: np.ndarray | None = None
    """``(468, 2)`` the front end's landmarks in source px (their face oval bounds the samples)."""
    mask: np.ndarray | None = None
    """``(H, W)`` float32 in [0, 1]: how surely each pixel shows the person's face (not hair or
    background, :mod:`.skin_mask`); samples are weighted by it.  None: every pixel may."""

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the frame."""
        return int(self.image.shape[1]), int(self.image.shape[0])


def camera_vertices(vertices: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Template-frame ``vertices (V, 3)`` posed by a Motion frame -> source-camera points ``(V, 3)``
    (OpenCV frame, meters), the frame :func:`ml_backend.track.pose.project_source` projects."""
    posed = np.asarray(vertices, np.float64) @ euler_xyz_to_matrix(rotation).T + translation
    return blender_to_camera(posed)


def project(points_cam: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Source-camera points ``(N, 3)`` -> pixels ``(N, 2)`` of a ``size = (width, height)`` frame."""
    width, height = size
    focal = source_focal_px(width)
    return points_cam[:, :2] / points_cam[:, 2:3] * focal + np.array([width / 2.0, height / 2.0])


def triangle_ids(
    pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, size: tuple[int, int]
) -> np.ndarray:
    """The visible triangle per pixel, ``(H, W)`` int32 (:data:`NO_TRIANGLE` on background).

    ``pixels (V, 2)`` projected vertices, ``depth (V,)`` their camera depth, ``faces (F, 3)``.
    Triangles are sorted by mean depth and drawn far to near, so the nearest one covers a pixel
    (exact for a face mesh's small triangles up to a tie between touching neighbours).
    """
    import cv2

    width, height = size
    ids = np.full((height, width), NO_TRIANGLE, np.int32)
    faces = np.asarray(faces, np.int64)
    corners = np.rint((pixels - 0.5) * (1 << SUBPIXEL_BITS)).astype(np.int32)[faces]  # (F, 3, 2)
    lo = corners.min(axis=1) >> SUBPIXEL_BITS
    hi = corners.max(axis=1) >> SUBPIXEL_BITS
    onscreen = (hi[:, 0] >= 0) & (hi[:, 1] >= 0) & (lo[:, 0] < width) & (lo[:, 1] < height)
    in_front = (depth[faces] > 0).all(axis=1)
    order = np.flatnonzero(onscreen & in_front)
    order = order[np.argsort(-depth[faces[order]].mean(axis=1), kind="stable")]
    for f in order.tolist():
        cv2.fillConvexPoly(ids, corners[f], f, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return ids


def pixel_surface(
    pixels: np.ndarray, faces: np.ndarray, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels covered in ``ids (H, W)`` (:func:`triangle_ids` of ``pixels (V, 2)`` / ``faces``): flat indices ``(P,)``, their triangle ``(P,)``, barycentrics ``(P, 3)``
    (affine in the image, clipped to the triangle)."""
    width = ids.shape[1]
    flat = np.flatnonzero(ids.ravel() != NO_TRIANGLE)
    tri = ids.ravel()[flat].astype(np.int64)
    centre = np.stack([flat % width + 0.5, flat // width + 0.5], axis=1)
    a, b, c = (pixels[np.asarray(faces, np.int64)[tri, k]] for k in range(3))
    v0, v1, v2 = b - a, c - a, centre - a
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    w1 = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / det
    w2 = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / det
    bary = np.clip(np.stack([1.0 - w1 - w2, w1, w2], axis=1), 0.0, 1.0)
    return flat, tri, bary / bary.sum(axis=1, keepdims=True)


def visible_depth(ids: np.ndarray, points_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(H, W)`` depth (m) of the visible triangle's plane at each pixel (its mean depth; inf on
    background)."""
    mean_depth = np.asarray(points_cam, np.float64)[np.asarray(faces, np.int64), 2].mean(axis=1)
    out = np.full(ids.shape, np.inf)
    hit = ids != NO_TRIANGLE
    out[hit] = mean_depth[ids[hit]]
    return out


def landmark_mask(
    landmarks: np.ndarray, polygons: Sequence[np.ndarray], shape: tuple[int, int]
) -> np.ndarray:
    """``shape`` bool mask of the pixels inside ``polygons`` (landmark index loops, e.g.
    ``model.parsing_regions.face_oval()``) of the front end's ``landmarks (468, 2)`` source px."""
    import cv2

    mask = np.zeros(shape, np.uint8)
    corners = [np.rint(np.asarray(landmarks)[p] - 0.5).astype(np.int32) for p in polygons]
    cv2.fillPoly(mask, corners, 1)
    return mask.astype(bool)


def sample_image(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear samples ``(N, 3)`` of ``image (H, W, 3)`` at pixel positions ``(N, 2)`` (centers at
    +0.5; outside the image: 0)."""
    import cv2

    count = len(pixels)
    rows = -(-count // REMAP_ROW)
    coords = np.full((rows * REMAP_ROW, 2), -1.0, np.float32)
    coords[:count] = np.asarray(pixels, np.float32) - 0.5
    coords = coords.reshape(rows, REMAP_ROW, 2)
    out = cv2.remap(
        np.ascontiguousarray(image, np.float32),
        coords[..., 0],
        coords[..., 1],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.reshape(-1, 3)[:count]
