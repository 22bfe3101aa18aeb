"""Torch versions of F and its inverse (:mod:`ml_backend.model.uvmap`), differentiable.

torch is imported inside each function, so importing this module costs nothing without it.
Both functions take the index arrays that :func:`ml_backend.model.uvmap.bilinear_stencil` and
:func:`ml_backend.model.uvmap.build_uv_operator` precompute once per mesh.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .uvmap import UVOperator, bilinear_stencil

if TYPE_CHECKING:
    import torch


def sample_uv_map_torch(uv_map: torch.Tensor, uv: np.ndarray) -> torch.Tensor:
    """F of paper eq. 1 in torch: ``uv_map (B, H, W, C)`` -> per-vertex ``(B, V, C)``, bilinear."""
    import torch

    batch, height, width, channels = uv_map.shape
    index, weight = bilinear_stencil(uv, height, width)
    flat = uv_map.reshape(batch, height * width, channels)
    idx = torch.as_tensor(index, device=uv_map.device)
    w = torch.as_tensor(weight, dtype=uv_map.dtype, device=uv_map.device)
    return (flat[:, idx] * w[None, :, :, None]).sum(dim=2)


def vertices_to_uv_map_torch(values: torch.Tensor, operator: UVOperator) -> torch.Tensor:
    """Inverse of F in torch: ``values (B, V, C)`` -> ``(B, H, W, C)``; unfilled texels are 0."""
    import torch

    batch, _num_vertices, channels = values.shape
    rows = torch.as_tensor(operator.rows, device=values.device)
    cols = torch.as_tensor(operator.cols, device=values.device)
    weights = torch.as_tensor(operator.weights, dtype=values.dtype, device=values.device)
    contributions = values[:, cols] * weights[None, :, None]
    out = values.new_zeros(batch, operator.height * operator.width, channels)
    out = out.index_add(1, rows, contributions)
    return out.reshape(batch, operator.height, operator.width, channels)
