"""Small procedural triangle meshes (numpy) for tests, benchmarks and examples.

Vertices are in meters in the Blender / template frame (X left of the subject, -Y toward
the camera, Z up); faces wind counter-clockwise seen from outside (outward normals);
per-vertex UVs follow Blender's convention (origin bottom-left, v up).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import InputError


class Mesh(NamedTuple):
    """A triangle mesh: vertices (V, 3) m, faces (F, 3) int64, uv (V, 2) in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray


def uv_sphere(n_rings: int = 16, n_segments: int = 32, radius_m: float = 0.1) -> Mesh:
    """Latitude-longitude sphere with a UV seam at the back (-Y faces the camera).

    ``u`` runs around the Z axis (u = 0.5 at the front, -Y), ``v`` from the bottom pole (0)
    to the top pole (1).  Vertices: (n_rings + 1) * (n_segments + 1), seam and poles
    duplicated so every vertex has one UV.
    """
    if n_rings < 2 or n_segments < 3 or radius_m <= 0:
        raise InputError(
            f"uv_sphere: need n_rings >= 2, n_segments >= 3, radius > 0; got {n_rings}, {n_segments}, {radius_m}"
        )
    v = np.linspace(0.0, 1.0, n_rings + 1)
    u = np.linspace(0.0, 1.0, n_segments + 1)
    uu, vv = np.meshgrid(u, v)  # (rings+1, segments+1)
    polar = np.pi * (1.0 - vv)  # 0 at top pole
    azimuth = 2.0 * np.pi * uu  # u = 0.5 -> azimuth pi -> -Y
    x = -np.sin(polar) * np.sin(azimuth)
    y = np.sin(polar) * np.cos(azimuth)
    z = np.cos(polar)
    vertices = radius_m * np.stack([x, y, z], axis=-1).reshape(-1, 3)
    uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    cols = n_segments + 1
    faces = []
    for r in range(n_rings):
        for s in range(n_segments):
            a, b = r * cols + s, r * cols + s + 1
            c, d = (r + 1) * cols + s, (r + 1) * cols + s + 1
            if r != 0:
                faces.append((a, b, d))
            if r != n_rings - 1:
                faces.append((a, d, c))
    mesh = Mesh(vertices, np.asarray(faces, dtype=np.int64), uv)
    return _outward(mesh)


def _outward(mesh: Mesh) -> Mesh:
    """Flip all faces if their normals point toward the centroid on average."""
    tri = mesh.vertices[mesh.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = tri.mean(axis=1) - mesh.vertices.mean(axis=0)
    if (normal * outward).sum() < 0:
        return Mesh(mesh.vertices, mesh.faces[:, ::-1].copy(), mesh.uv)
    return mesh


def grid(n: int = 8, size_m: float = 0.2) -> Mesh:
    """A flat square in the XZ plane facing -Y (toward the default camera), n x n quads."""
    if n < 1 or size_m <= 0:
        raise InputError(f"grid: need n >= 1 and size > 0, got {n}, {size_m}")
    t = np.linspace(0.0, 1.0, n + 1)
    uu, vv = np.meshgrid(t, t)
    vertices = np.stack([(uu - 0.5) * size_m, np.zeros_like(uu), (vv - 0.5) * size_m], axis=-1).reshape(-1, 3)
    cols = n + 1
    faces = []
    for r in range(n):
        for c in range(n):
            a, b, d, e = r * cols + c, r * cols + c + 1, (r + 1) * cols + c + 1, (r + 1) * cols + c
            faces += [(a, b, d), (a, d, e)]
    # (a, b, d): +X then +Z -> normal X x Z = -Y, toward the camera.
    return Mesh(vertices, np.asarray(faces, dtype=np.int64), np.stack([uu, vv], -1).reshape(-1, 2))
