"""Mesh operators the losses need (numpy; index arrays torch code can use directly).

* :func:`vertex_normals`: area-weighted unit vertex normals (the rig, the texture bake).
* :func:`vertex_adjacency` / :func:`laplacian_coo`: the neighbour pairs of eq. 6 (shape
  deformation smoothness, sum over v and u in N(v) of ||D(v) - D(u)||^2).
* :func:`deformation_gradients`: per-triangle deformation gradients G_{a->b} of eq. 7 in the
  construction of Sumner & Popovic 2004 / Li et al. 2010: each triangle gets a fourth vertex
  along its normal, scaled by 1/sqrt(|normal|) so the frame scales like the triangle, and
  G = V_b V_a^-1 with V = [v2 - v1, v3 - v1, v4 - v1].  :func:`deformation_gradients_torch`
  is the differentiable version (torch imported inside it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .topology import unique_edges

if TYPE_CHECKING:
    import torch

NORMAL_EPSILON = 1e-20


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)`` (outward for counter-clockwise faces)."""
    p = positions
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    out = np.zeros_like(p)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)


def vertex_adjacency(faces: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Directed neighbour pairs of eq. 6: ``(src (2E,), dst (2E,))`` int64, each edge both ways."""
    edges = unique_edges(np.asarray(faces))
    if edges.size and edges.max() >= num_vertices:
        raise InputError(
            f"faces index vertex {edges.max()} but the mesh has {num_vertices}; pass matching arrays."
        )
    return np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])


def laplacian_coo(faces: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Graph Laplacian L = D - A as COO ``(rows, cols, values)``; ``x^T L x`` = sum over edges of (x_u - x_v)^2.

    The eq. 6 loss of a displacement field D (V, 3) is ``2 * trace(D^T L D)`` (each edge counted
    from both ends).  Build a sparse tensor with ``torch.sparse_coo_tensor(stack([rows, cols]), values)``.
    """
    src, dst = vertex_adjacency(faces, num_vertices)
    degree = np.bincount(src, minlength=num_vertices).astype(np.float64)
    rows = np.concatenate([np.arange(num_vertices), src])
    cols = np.concatenate([np.arange(num_vertices), dst])
    values = np.concatenate([degree, -np.ones(len(src))])
    return rows, cols, values


def smoothness_loss(displacement: np.ndarray, faces: np.ndarray) -> float:
    """Eq. 6: sum over vertices v and neighbours u of ``||D(v) - D(u)||^2``; ``displacement (V, 3)`` meters."""
    src, dst = vertex_adjacency(faces, len(displacement))
    diff = displacement[src] - displacement[dst]
    return float((diff * diff).sum())


def triangle_frames(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Frames ``(..., F, 3, 3)`` whose columns are v2 - v1, v3 - v1, v4 - v1 (Sumner-Popovic).

    ``positions (..., V, 3)``; the fourth vertex is v1 + n / sqrt(|n|), n = (v2 - v1) x (v3 - v1).
    """
    p = np.asarray(positions, dtype=np.float64)
    v1, v2, v3 = p[..., faces[:, 0], :], p[..., faces[:, 1], :], p[..., faces[:, 2], :]
    e1, e2 = v2 - v1, v3 - v1
    n = np.cross(e1, e2)
    length = np.sqrt(np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), NORMAL_EPSILON))
    e3 = n / length
    return np.stack([e1, e2, e3], axis=-1)


def deformation_gradients(rest: np.ndarray, deformed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """G_{rest->deformed} of eq. 7: ``(..., F, 3, 3)``, one 3x3 matrix per triangle.

    ``rest (V, 3)``, ``deformed (..., V, 3)`` meters.  G maps each rest-triangle frame onto the
    deformed one, G = V_deformed V_rest^-1 (identity where nothing moves).
    """
    faces = np.asarray(faces, dtype=np.int64)
    rest_inverse = np.linalg.inv(triangle_frames(rest, faces))
    return triangle_frames(deformed, faces) @ rest_inverse


def rest_frame_inverses(rest: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``V_rest^-1 (F, 3, 3)``: precompute once, then G = frames(deformed) @ this (works in torch too)."""
    return np.linalg.inv(triangle_frames(rest, np.asarray(faces, dtype=np.int64)))


def blendshape_gradient_loss(
    rest: np.ndarray, corrected: np.ndarray, template_shapes: np.ndarray, faces: np.ndarray
) -> float:
    """Eq. 7: sum over shapes i of ||G_{S0->(S_i + D_i)} - G_{S0->S_i}||^2.

    ``rest (V, 3)`` = S_0; ``corrected (K, V, 3)`` = S_i + D_i; ``template_shapes (K, V, 3)`` = S_i.
    """
    diff = deformation_gradients(rest, corrected, faces) - deformation_gradients(rest, template_shapes, faces)
    return float((diff * diff).sum())


def deformation_gradients_torch(
    deformed: torch.Tensor, faces: np.ndarray, rest_inverse: np.ndarray
) -> torch.Tensor:
    """G of eq. 7 in torch (differentiable): ``deformed (..., V, 3)`` -> ``(..., F, 3, 3)``.

    ``rest_inverse (F, 3, 3)`` from :func:`rest_frame_inverses`; torch is imported here only.
    """
    import torch

    index = torch.as_tensor(np.asarray(faces, dtype=np.int64), device=deformed.device)
    v1, v2, v3 = deformed[..., index[:, 0], :], deformed[..., index[:, 1], :], deformed[..., index[:, 2], :]
    e1, e2 = v2 - v1, v3 - v1
    n = torch.cross(e1, e2, dim=-1)
    length = torch.sqrt(torch.clamp(torch.linalg.norm(n, dim=-1, keepdim=True), min=NORMAL_EPSILON))
    frames = torch.stack([e1, e2, n / length], dim=-1)
    return frames @ torch.as_tensor(rest_inverse, dtype=deformed.dtype, device=deformed.device)
