"""Differentiable per-triangle deformation gradients for eq. 7 (torch twin of ``template.mesh_ops``).

``ml_backend.template.mesh_ops`` computes the same quantities in numpy (not differentiable);
the rest frames' inverses come from there (``rest_frame_inverses``), and a test checks that
both agree.

Following Sumner & Popovic 2004, as used by Li et al. 2010 ("Example-based facial rigging"):
each triangle (v1, v2, v3) gets a fourth point ``v4 = v1 + n / sqrt(|n|)`` with
``n = (v2 - v1) x (v3 - v1)``, so the local frame ``V = [v2 - v1, v3 - v1, v4 - v1]`` also
encodes the direction normal to the triangle with a length scaling like its edges.  The
gradient of the deformation a -> b is ``G = V_b V_a^{-1}`` (3 x 3 per triangle).  The rest
frames' inverses are computed once (the template neutral S_0 never changes).
"""

from __future__ import annotations

import torch

from ..errors import InputError

AREA_EPS = 1e-20
"""Added under the square root of |n| (m^2): degenerate triangles stay finite."""


def corner_frames(corners: torch.Tensor) -> torch.Tensor:
    """Local frames ``[v2 - v1, v3 - v1, v4 - v1]`` (as columns) of triangles given by corners.

    Args:
        corners: (..., T, 3, 3) triangle corners (corner index, then xyz), meters.

    Returns:
        (..., T, 3, 3) frames.
    """
    if corners.shape[-2:] != (3, 3):
        raise InputError(f"triangle corners must be (..., T, 3, 3), got {tuple(corners.shape)}")
    v1 = corners[..., 0, :]
    e1 = corners[..., 1, :] - v1
    e2 = corners[..., 2, :] - v1
    normal = torch.linalg.cross(e1, e2)
    length = torch.sqrt(torch.sqrt((normal * normal).sum(-1, keepdim=True) + AREA_EPS))
    return torch.stack([e1, e2, normal / length], dim=-1)


def triangle_frames(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Local frames (..., F, 3, 3) of the faces (F, 3) of a mesh (..., V, 3) in meters."""
    if vertices.shape[-1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(
            f"deformation gradients need (..., V, 3) vertices and (F, 3) faces, got {tuple(vertices.shape)} "
            f"and {tuple(faces.shape)}"
        )
    return corner_frames(vertices[..., faces, :])


def deformation_gradients(
    deformed: torch.Tensor, faces: torch.Tensor, rest_inverse: torch.Tensor
) -> torch.Tensor:
    """``G_{a -> b} = V_b V_a^{-1}`` per triangle (Li et al. 2010, eq. 7 of the paper).

    Args:
        deformed: (..., V, 3) deformed mesh b, meters.
        faces: (F, 3) int64.
        rest_inverse: (F, 3, 3) ``mesh_ops.rest_frame_inverses`` of the rest mesh a.

    Returns:
        (..., F, 3, 3) dimensionless gradients (identity where b equals a).
    """
    return triangle_frames(deformed, faces) @ rest_inverse
