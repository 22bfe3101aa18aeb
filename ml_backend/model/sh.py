"""Second-order spherical harmonics for Lambertian shading (paper section 3.3), array-agnostic.

One home for the lighting model's constants and basis, shared by the training renderer
(``ml_backend.render.shading``, torch) and the texture bake (``ml_backend.texture.lighting``,
numpy): 9 real SH coefficients per colour channel, the basis pre-multiplied by the Lambertian
kernel (``A_*``) and the SH normalisation (``C_*``), as in Tewari et al. (MoFA) and
Deep3DFaceRecon.  :func:`basis_terms` uses arithmetic only, so it serves numpy arrays and torch
tensors (and their gradients) alike.
"""

from __future__ import annotations

import math
from typing import Any

SH_PER_CHANNEL = 9
"""Second-order real SH: bands 0, 1, 2."""

SH_COEFFS = 3 * SH_PER_CHANNEL
"""27 illumination coefficients (paper section 3.3)."""

A_0 = math.pi
"""Lambertian kernel, band 0."""
A_1 = 2.0 * math.pi / math.sqrt(3.0)
"""Lambertian kernel, band 1."""
A_2 = 2.0 * math.pi / math.sqrt(8.0)
"""Lambertian kernel, band 2."""
C_0 = 1.0 / math.sqrt(4.0 * math.pi)
"""SH normalisation, band 0."""
C_1 = math.sqrt(3.0) / math.sqrt(4.0 * math.pi)
"""SH normalisation, band 1."""
C_2 = 3.0 * math.sqrt(5.0) / math.sqrt(12.0 * math.pi)
"""SH normalisation, band 2."""


def basis_terms(nx: Any, ny: Any, nz: Any) -> list[Any]:
    """The 9 Lambertian-convolved SH basis values H(n) of unit normals given by their components
    (same-shaped numpy arrays or torch tensors), in coefficient order; stack them on the last axis."""
    band1 = A_1 * C_1
    band2 = A_2 * C_2
    return [
        nx * 0.0 + A_0 * C_0,
        -band1 * ny,
        band1 * nz,
        -band1 * nx,
        band2 * nx * ny,
        -band2 * ny * nz,
        band2 * 0.5 / math.sqrt(3.0) * (3.0 * nz * nz - 1.0),
        -band2 * nx * nz,
        band2 * 0.5 * (nx * nx - ny * ny),
    ]
