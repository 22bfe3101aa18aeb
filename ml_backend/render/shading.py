"""Per-vertex normals and spherical-harmonics Lambertian shading (paper section 3.3), in torch.

The SH constants and basis live in :mod:`ml_backend.model.sh` (shared with the numpy texture
bake); this module is their differentiable use.

Illumination gamma in R^27 follows Tewari et al. (MoFA) / Deep3DFaceRecon: 9 real SH
coefficients per color channel, laid out channel-major ``gamma.view(B, 3, 9)`` (R's 9, then
G's, then B's), band-limited Lambertian reflectance: ``color = albedo * (H(n) @ gamma_c)``
with ``H(n)`` the 9 SH basis functions pre-multiplied by the Lambertian kernel constants
(``A_*``) and SH normalisation (``C_*``).  Normals ``n`` are unit vectors in the OpenCV
camera frame, so the lighting is camera-relative.  ``gamma = 0`` except
``AMBIENT_INIT`` on each channel's first coefficient is a neutral, uniform light.
"""

from __future__ import annotations

import torch

from ..errors import InputError
from ..model.sh import SH_COEFFS, SH_PER_CHANNEL, basis_terms

AMBIENT_INIT = 0.8
"""Deep3DFaceRecon's initial band-0 coefficient: uniform shading ``A_0 C_0 0.8 ~ 0.71``."""

NORMAL_EPS = 1e-12
"""Added under the square root when normalising normals (stable gradients)."""


def vertex_normals(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Unit per-vertex normals, area-weighted mean of the incident face normals.

    Args:
        vertices: (B, V, 3) positions (any frame; normals come out in the same frame).
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.

    Returns:
        (B, V, 3) unit normals.  Differentiable w.r.t. ``vertices``.
    """
    if vertices.ndim != 3 or vertices.shape[-1] != 3:
        raise InputError(f"vertex_normals: vertices must be (B, V, 3), got {tuple(vertices.shape)}")
    v0, v1, v2 = (vertices[:, faces[:, i]] for i in range(3))
    face_n = torch.linalg.cross(v1 - v0, v2 - v0)  # length = 2 x area: area weighting
    summed = torch.zeros_like(vertices)
    for corner in range(3):
        summed = summed.index_add(1, faces[:, corner], face_n)
    return summed / torch.sqrt((summed * summed).sum(-1, keepdim=True) + NORMAL_EPS)


def sh_basis(normals: torch.Tensor) -> torch.Tensor:
    """The 9 Lambertian-convolved SH basis values H(n) (..., 9) of unit normals (..., 3)."""
    return torch.stack(basis_terms(*normals.unbind(-1)), dim=-1)


def sh_irradiance(normals: torch.Tensor, gamma: torch.Tensor) -> torch.Tensor:
    """Shading (RGB irradiance) of unit normals under SH lighting.

    Args:
        normals: (B, N, 3) unit normals, camera frame.
        gamma: (B, 27) coefficients, channel-major (see module docstring).

    Returns:
        (B, N, 3) per-channel shading; multiply by albedo for the color.
    """
    if gamma.ndim != 2 or gamma.shape[1] != SH_COEFFS:
        raise InputError(f"SH coefficients must be (B, {SH_COEFFS}), got {tuple(gamma.shape)}")
    if normals.shape[0] != gamma.shape[0] or normals.shape[-1] != 3:
        raise InputError(
            f"normals (B, N, 3) must match the SH batch {gamma.shape[0]}, got {tuple(normals.shape)}"
        )
    return torch.einsum("bnk,bck->bnc", sh_basis(normals), gamma.view(-1, 3, SH_PER_CHANNEL))


def neutral_sh(batch: int, *, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """(B, 27) uniform white light with band-0 coefficient ``AMBIENT_INIT`` per channel."""
    gamma = torch.zeros(batch, 3, SH_PER_CHANNEL, device=device, dtype=dtype)
    gamma[:, :, 0] = AMBIENT_INIT
    return gamma.view(batch, SH_COEFFS)


def sh_irradiance_packed(normals: torch.Tensor, gamma: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    """:func:`sh_irradiance` for packed pixels: normals (N, 3), gamma (B, 27), batch (N,) -> (N, 3).

    ``batch`` must be sorted (as :func:`~.interpolate.fragments_from_ids` makes it): each batch
    item's pixels are one matrix product with its (9, 3) lighting.
    """
    if gamma.ndim != 2 or gamma.shape[1] != SH_COEFFS:
        raise InputError(f"SH coefficients must be (B, {SH_COEFFS}), got {tuple(gamma.shape)}")
    basis = sh_basis(normals)  # (N, 9)
    counts = torch.bincount(batch, minlength=gamma.shape[0]).tolist()
    if batch.numel() > 1 and not bool((batch[1:] >= batch[:-1]).all()):
        raise InputError(
            "packed pixels must be sorted by batch item (use render.interpolate.fragments_from_ids)"
        )
    lights = gamma.view(-1, 3, SH_PER_CHANNEL).transpose(1, 2)  # (B, 9, 3)
    return torch.cat([part @ lights[b] for b, part in enumerate(basis.split(counts))])
