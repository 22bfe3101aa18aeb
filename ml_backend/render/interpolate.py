"""Differentiable pixel attributes from fixed triangle ids (torch).

The z-buffer (``raster``) only decides *which* triangle a pixel sees.  Everything here is
recomputed in torch from those ids and the (differentiable) projected vertices:
screen-space barycentrics at the pixel center, perspective-correct barycentrics, attribute
interpolation, bilinear UV texture lookup and scattering back into images.  Pixels are
handled "packed": only the N covered pixels of the whole batch, in row-major batch order.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as nnf

from ..errors import InputError

AREA_EPS_PX2 = 1e-12
"""Doubled screen areas smaller than this are clamped (sign kept) before dividing."""


class Fragments(NamedTuple):
    """The N covered pixels of a (B, H, W) id image.

    pixel: (N,) int64 flat index into B*H*W; batch: (N,) batch item; face: (N,) triangle id;
    col, row: (N,) pixel column and row (integers).
    """

    pixel: torch.Tensor
    batch: torch.Tensor
    face: torch.Tensor
    col: torch.Tensor
    row: torch.Tensor


def fragments_from_ids(tri_ids: torch.Tensor) -> Fragments:
    """Pack the covered pixels of ``tri_ids`` (B, H, W) int (-1 = background)."""
    if tri_ids.ndim != 3:
        raise InputError(f"triangle ids must be (B, H, W), got {tuple(tri_ids.shape)}")
    _, height, width = tri_ids.shape
    flat = tri_ids.reshape(-1)
    pixel = torch.nonzero(flat >= 0).squeeze(1)
    hw = height * width
    return Fragments(pixel, pixel // hw, flat[pixel].long(), pixel % width, (pixel // width) % height)


def perspective_barycentrics(
    screen_xy: torch.Tensor, depth: torch.Tensor, faces: torch.Tensor, frags: Fragments
) -> tuple[torch.Tensor, torch.Tensor]:
    """Perspective-correct barycentrics and depth at the pixel centers of ``frags``.

    Screen-space barycentrics ``l_i`` come from the edge functions at the pixel center
    ``(col + 0.5, row + 0.5)``; the perspective-correct ones are
    ``b_i = (l_i / z_i) / sum_j (l_j / z_j)`` and the depth ``1 / sum_j (l_j / z_j)``.

    Args:
        screen_xy: (B, V, 2) projected vertices in pixels.
        depth: (B, V) camera-frame depth in meters.
        faces: (F, 3) int64.
        frags: the covered pixels.

    Returns:
        bary: (N, 3) perspective-correct barycentrics (sum to 1); depth_m: (N,) meters.
    """
    n_vertices = screen_xy.shape[1]
    corner = frags.batch.unsqueeze(1) * n_vertices + faces[frags.face]  # (N, 3) rows of (B*V)
    xyz = torch.cat([screen_xy, depth.unsqueeze(-1)], dim=-1).reshape(-1, 3)[corner]  # (N, 3 corners, 3)
    px = frags.col.to(xyz.dtype) + 0.5
    py = frags.row.to(xyz.dtype) + 0.5
    x0, x1, x2 = xyz[:, 0, 0], xyz[:, 1, 0], xyz[:, 2, 0]
    y0, y1, y2 = xyz[:, 0, 1], xyz[:, 1, 1], xyz[:, 2, 1]
    e0 = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)
    e1 = (x0 - x2) * (py - y2) - (y0 - y2) * (px - x2)
    e2 = (x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)
    area = e0 + e1 + e2
    area = torch.where(area.abs() < AREA_EPS_PX2, torch.full_like(area, AREA_EPS_PX2), area)
    q = torch.stack([e0, e1, e2], dim=1) / (area.unsqueeze(1) * xyz[:, :, 2])
    inv_depth = q.sum(1)
    return q / inv_depth.unsqueeze(1), 1.0 / inv_depth


def interpolate(
    attributes: torch.Tensor, faces: torch.Tensor, frags: Fragments, bary: torch.Tensor
) -> torch.Tensor:
    """Barycentric interpolation of per-vertex attributes at the covered pixels.

    Args:
        attributes: (B, V, C) per batch item or (V, C) shared by the batch.
        faces: (F, 3) int64.
        frags: the N covered pixels.
        bary: (N, 3) barycentrics.

    Returns:
        (N, C) interpolated attributes.
    """
    if attributes.ndim == 2:
        corners = attributes[faces[frags.face]]  # (N, 3, C)
    elif attributes.ndim == 3:
        rows = frags.batch.unsqueeze(1) * attributes.shape[1] + faces[frags.face]
        corners = attributes.reshape(-1, attributes.shape[-1])[rows]
    else:
        raise InputError(f"attributes must be (B, V, C) or (V, C), got {tuple(attributes.shape)}")
    return (corners * bary.unsqueeze(-1)).sum(1)


def uv_to_grid(uv: torch.Tensor) -> torch.Tensor:
    """Blender UV (origin bottom-left, v up) -> ``grid_sample`` coordinates (align_corners=False).

    Texel (row r, col c) of an H x W map sits at uv = ((c + 0.5) / W, 1 - (r + 0.5) / H)
    (docs/architecture.md), which is grid x = 2u - 1, y = 1 - 2v.
    """
    u, v = uv.unbind(-1)
    return torch.stack([2.0 * u - 1.0, 1.0 - 2.0 * v], dim=-1)


def sample_texture(texture: torch.Tensor, uv: torch.Tensor, frags: Fragments) -> torch.Tensor:
    """Bilinear lookup of a UV texture at the covered pixels (``grid_sample``, border clamp).

    Args:
        texture: (B, C, Ht, Wt) maps (row 0 = top = v near 1).
        uv: (N, 2) Blender UV of each covered pixel.
        frags: the covered pixels (their batch items select the map).

    Returns:
        (N, C) sampled values, differentiable w.r.t. ``texture`` and ``uv``.
    """
    n_batch = texture.shape[0]
    counts = torch.bincount(frags.batch, minlength=n_batch)
    n_max = int(counts.max()) if counts.numel() else 0
    if n_max == 0:
        return texture.new_zeros(0, texture.shape[1])
    slot = (
        torch.arange(frags.batch.shape[0], device=uv.device) - (torch.cumsum(counts, 0) - counts)[frags.batch]
    )
    grid = uv.new_zeros(n_batch, n_max, 2).index_put((frags.batch, slot), uv_to_grid(uv))
    sampled = nnf.grid_sample(
        texture, grid.unsqueeze(1), mode="bilinear", padding_mode="border", align_corners=False
    )  # (B, C, 1, n_max)
    return sampled[:, :, 0].transpose(1, 2)[frags.batch, slot]


def scatter_image(
    values: torch.Tensor,
    frags: Fragments,
    shape: tuple[int, int, int],
    background: float | torch.Tensor = 0.0,
) -> torch.Tensor:
    """Place packed values (N, C) into a (B, C, H, W) image, ``background`` elsewhere."""
    n_batch, height, width = shape
    channels = values.shape[1]
    if isinstance(background, torch.Tensor):
        flat = background.expand(n_batch, channels, height, width).permute(0, 2, 3, 1).reshape(-1, channels)
    else:
        flat = values.new_full((n_batch * height * width, channels), background)
    flat = flat.index_put((frags.pixel,), values)
    return flat.view(n_batch, height, width, channels).permute(0, 3, 1, 2)
