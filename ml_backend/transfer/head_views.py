"""Clay renders of any head mesh from chosen directions, with the surface point behind every pixel.

The front end's detector and landmark mesh need an image of a face; an artist's head mesh has
only geometry (and perhaps a base colour).  :func:`render_view` draws the mesh with a pinhole
camera that looks at it from a yaw angle about the vertical axis (the mesh frame is Blender's:
Z up, the face toward -Y), smooth-shaded under a soft key light, through the painter's z-buffer
of :mod:`ml_backend.texture.projection`.  A :class:`HeadView` keeps the visible triangle per
pixel, so :meth:`HeadView.surface_points` carries any pixel (a detected landmark) back onto the
mesh exactly: the camera ray through the pixel meets the visible triangle's plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..template.mesh_ops import vertex_normals
from ..texture.projection import NO_TRIANGLE, pixel_surface, triangle_ids

VIEW_PX = 512
"""Side of a rendered view in pixels."""
FIELD_OF_VIEW_DEG = 30.0
"""Horizontal field of view of the view camera (a portrait lens)."""
FILL = 0.8
"""Share of the image side the framed region's larger extent covers."""
CLAY = (0.80, 0.62, 0.52)
"""Linear RGB reflectance of the clay (a mid skin tone) where the mesh has no colour."""
AMBIENT = 0.35
"""Light reaching every point, in units of the key light."""
KEY_LIGHT = (-0.35, -1.0, 0.45)
"""Direction toward the key light in the camera's view frame (x right, y into the scene, z up):
back toward the camera, a little left and above, so the nose and brows shade softly."""
BACKGROUND = 0.08
"""Grey level of pixels where no surface is seen."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking along its view frame's +y.

    ``rotation (3, 3)`` maps mesh-frame directions into the view frame (x right, y forward, z up);
    ``position (3,)`` the camera center in the mesh frame; ``focal_px``; ``size`` (width, height).
    """

    rotation: np.ndarray
    position: np.ndarray
    focal_px: float
    size: tuple[int, int]

    def to_view(self, points: np.ndarray) -> np.ndarray:
        """Mesh-frame ``points (N, 3)`` -> view-frame ``(N, 3)`` (y is the depth)."""
        return (np.asarray(points, np.float64) - self.position) @ self.rotation.T

    def project(self, view_points: np.ndarray) -> np.ndarray:
        """View-frame points ``(N, 3)`` -> pixels ``(N, 2)`` (x right, y down)."""
        depth = np.maximum(view_points[:, 1:2], 1e-12)
        center = np.array([self.size[0] / 2.0, self.size[1] / 2.0])
        return np.stack([view_points[:, 0], -view_points[:, 2]], axis=1) / depth * self.focal_px + center

    def rays(self, pixels: np.ndarray) -> np.ndarray:
        """Unit mesh-frame directions ``(N, 2) px -> (N, 3)`` of the rays through ``pixels``."""
        center = np.array([self.size[0] / 2.0, self.size[1] / 2.0])
        xz = (np.asarray(pixels, np.float64) - center) / self.focal_px
        view = np.stack([xz[:, 0], np.ones(len(xz)), -xz[:, 1]], axis=1)
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        return view @ self.rotation


@dataclass(frozen=True)
class HeadView:
    """One render: ``image (H, W, 3)`` uint8 RGB, ``triangles (H, W)`` the visible triangle per
    pixel (:data:`~ml_backend.texture.projection.NO_TRIANGLE` on background), the camera, the
    yaw in degrees it looked from, and the mesh it drew (``vertices (V, 3)``, ``faces (F, 3)``)."""

    image: np.ndarray
    triangles: np.ndarray
    camera: Camera
    yaw_deg: float
    vertices: np.ndarray
    faces: np.ndarray

    def surface_points(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mesh points seen at ``pixels (N, 2)``: ``points (N, 3)`` mesh frame (NaN where the
        pixel shows background or lies outside the image) and ``facing (N,)``, the cosine between
        the triangle's winding normal and the direction toward the camera (negative where the
        camera sees the triangle's back, 0 where nothing is seen)."""
        pixels = np.asarray(pixels, np.float64)
        width, height = self.camera.size
        col = np.clip(np.floor(pixels[:, 0]).astype(np.int64), 0, width - 1)
        row = np.clip(np.floor(pixels[:, 1]).astype(np.int64), 0, height - 1)
        inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < width) & (pixels[:, 1] >= 0) & (pixels[:, 1] < height)
        ids = np.where(inside, self.triangles[row, col], NO_TRIANGLE)
        points = np.full((len(pixels), 3), np.nan)
        facing = np.zeros(len(pixels))
        hit = ids != NO_TRIANGLE
        if not hit.any():
            return points, facing
        corners = self.vertices[self.faces[ids[hit]]]  # (H, 3, 3)
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        direction = self.camera.rays(pixels[hit])
        along = np.einsum("nc,nc->n", normal, direction)
        safe = np.where(np.abs(along) < 1e-12, 1e-12, along)
        distance = np.einsum("nc,nc->n", normal, corners[:, 0] - self.camera.position) / safe
        points[hit] = self.camera.position + distance[:, None] * direction
        facing[hit] = -along
        return points, facing


def look_from(yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """``(3, 3)`` mesh -> view rotation of a camera in front of the face (at -Y) turned by
    ``yaw_deg`` about Z (positive: from the subject's left) and ``pitch_deg`` (positive: from above)."""
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    turn = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    tilt = np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(pitch), np.sin(pitch)], [0.0, -np.sin(pitch), np.cos(pitch)]]
    )
    # The camera sits at -Y of the turned head, looking toward +Y: its view frame is the turned frame.
    return tilt @ turn.T


def frame_camera(
    region: np.ndarray, rotation: np.ndarray, size_px: int = VIEW_PX, fill: float = FILL
) -> Camera:
    """A :class:`Camera` with ``rotation`` whose image the points ``region (N, 3)`` fill to ``fill``."""
    focal = size_px / 2.0 / np.tan(np.radians(FIELD_OF_VIEW_DEG) / 2.0)
    view = np.asarray(region, np.float64) @ rotation.T
    lo, hi = view.min(axis=0), view.max(axis=0)
    center = (lo + hi) / 2.0
    extent = max(hi[0] - lo[0], hi[2] - lo[2], 1e-9)
    distance = max(focal * extent / (fill * size_px), hi[1] - lo[1])
    position_view = np.array([center[0], center[1] - distance, center[2]])
    return Camera(rotation, position_view @ rotation, float(focal), (size_px, size_px))


def render_view(
    vertices: np.ndarray,
    faces: np.ndarray,
    camera: Camera,
    yaw_deg: float = 0.0,
    colors: np.ndarray | None = None,
) -> HeadView:
    """Smooth-shaded clay render of ``vertices (V, 3)`` / ``faces (F, 3)`` through ``camera``;
    ``colors (V, 3)`` linear RGB in [0, 1] replace the clay where given."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    view = camera.to_view(vertices)
    pixels = camera.project(view)
    ids = triangle_ids(pixels, view[:, 1], faces, camera.size)
    width, height = camera.size
    image = np.full((height * width, 3), BACKGROUND)
    flat, tri, weights = pixel_surface(pixels, faces, ids)
    if len(flat):
        corners = faces[tri]
        normals = vertex_normals(vertices, faces) @ camera.rotation.T
        normal = np.einsum("nk,nkc->nc", weights, normals[corners])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        # Two-sided: a normal pointing away from the camera (+y) is flipped, so meshes with
        # inconsistent windings still shade as seen.
        normal *= np.where(normal[:, 1:2] > 0.0, -1.0, 1.0)
        light = np.asarray(KEY_LIGHT) / np.linalg.norm(KEY_LIGHT)
        shade = AMBIENT + np.clip(normal @ light, 0.0, None)
        albedo = np.asarray(CLAY) if colors is None else np.einsum("nk,nkc->nc", weights, colors[corners])
        image[flat] = np.clip(albedo * shade[:, None] / (1.0 + AMBIENT), 0.0, 1.0)
    image = image.reshape(height, width, 3)
    srgb = np.where(image <= 0.0031308, 12.92 * image, 1.055 * np.power(image, 1 / 2.4) - 0.055)
    return HeadView(np.rint(srgb * 255).astype(np.uint8), ids, camera, float(yaw_deg), vertices, faces)
