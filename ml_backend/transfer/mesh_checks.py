"""Checks on a target mesh before texture transfer or UV generation (bpy-free).

Inputs are triangles ``(F, 3)`` vertex indices (a Blender mesh's loop triangles); an edge of a
manifold surface borders one (open boundary) or two triangles.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

MIN_TRIANGLES = 1


def check_triangles(triangles: np.ndarray, num_vertices: int) -> np.ndarray:
    """Validate ``triangles (F, 3)`` against ``num_vertices``; returns them as int64."""
    triangles = np.asarray(triangles)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) < MIN_TRIANGLES:
        raise InputError(f"the mesh has no faces (triangles {triangles.shape}); pick a mesh with a surface.")
    triangles = triangles.astype(np.int64)
    if triangles.min() < 0 or triangles.max() >= num_vertices:
        raise InputError(
            f"triangle indices leave [0, {num_vertices}); the mesh data is damaged (Mesh > Clean Up)."
        )
    return triangles


def edge_face_counts(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges ``(E, 2)`` and how many triangles use each ``(E,)``."""
    triangles = np.asarray(triangles, dtype=np.int64)
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    edges = np.sort(edges, axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique, counts


def non_manifold_edge_count(triangles: np.ndarray) -> int:
    """Number of edges shared by more than two triangles."""
    _, counts = edge_face_counts(triangles)
    return int((counts > 2).sum())


def require_manifold(triangles: np.ndarray, mesh_name: str) -> None:
    """Raise :class:`InputError` when an edge joins three or more faces (UV charts cannot be cut there)."""
    bad = non_manifold_edge_count(triangles)
    if bad:
        raise InputError(
            f"mesh {mesh_name!r} is non-manifold: {bad} edge(s) join three or more faces, so it cannot be "
            "unwrapped into charts; in Edit Mode use Select > Select All by Trait > Non Manifold and separate "
            "or dissolve those faces, then run again."
        )


def degenerate_triangle_count(vertices: np.ndarray, triangles: np.ndarray, min_area_m2: float = 1e-14) -> int:
    """Triangles whose 3D area (square meters) is below ``min_area_m2``."""
    v = np.asarray(vertices, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    return int((area < min_area_m2).sum())
