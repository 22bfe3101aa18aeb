# SPDX-License-Identifier: GPL-3.0-or-later
"""Create triangle meshes from numpy arrays with foreach_set."""

from __future__ import annotations

import bpy
import numpy as np

UV_LAYER_NAME = "FacePersonaUV"


def create_mesh(
    name: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    uv: np.ndarray | None = None,
    uv_layer_name: str = UV_LAYER_NAME,
) -> bpy.types.Mesh:
    """A new mesh datablock.

    Args:
        vertices: (V, 3) positions in meters, Blender frame.
        faces: (F, 3) vertex indices of triangles.
        uv: optional (V, 2) per-vertex UVs (Blender convention, origin bottom-left).
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float32)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(faces), dtype=bool))
    if uv is not None:
        layer = mesh.uv_layers.new(name=uv_layer_name)
        layer.data.foreach_set("uv", np.asarray(uv, dtype=np.float32)[faces.ravel()].ravel())
    mesh.update(calc_edges=True)
    mesh.validate(clean_customdata=False)
    return mesh


def read_vertices(mesh: bpy.types.Mesh) -> np.ndarray:
    """(V, 3) float32 vertex positions of a mesh."""
    out = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", out)
    return out.reshape(-1, 3)
