"""Normals and SH Lambertian shading in numpy (paper section 3.3), for baking and measuring texture.

The same model as :mod:`ml_backend.render.shading` (which is torch, for training): 9 real SH
coefficients per colour channel, Lambertian-convolved basis ``H(n)``, ``color = albedo * (H(n) @
gamma_c)``, normals in the OpenCV camera frame.  ``tests/test_texture_bake.py`` checks the
basis against the torch one.

Albedo and light are only known up to a common factor (a dark face in bright light looks like a
pale one in dim light).  Baking fixes the factor with :data:`REFERENCE_IRRADIANCE`: the mean
shading over the visible face is taken as 1, so two people filmed alike keep their difference
in skin tone, and the texture is as bright as the face looks in the frames.
"""

from __future__ import annotations

import math

import numpy as np

SH_PER_CHANNEL = 9
A_0, A_1, A_2 = math.pi, 2.0 * math.pi / math.sqrt(3.0), 2.0 * math.pi / math.sqrt(8.0)
"""Lambertian kernel per band."""
C_0 = 1.0 / math.sqrt(4.0 * math.pi)
C_1 = math.sqrt(3.0) / math.sqrt(4.0 * math.pi)
C_2 = 3.0 * math.sqrt(5.0) / math.sqrt(12.0 * math.pi)
"""SH normalisation per band."""
REFERENCE_IRRADIANCE = 1.0
"""Mean shading over the visible face that the baked light is scaled to: the texture keeps the
brightness the face has in the footage, with only the light's direction divided out.  (Levels
that would keep the skin unclipped: 0.93-1.04 on the Cycles set, 0.72-1.15 on the real clips,
docs/texture.md.)"""
LIGHT_RIDGE = 1e-3
"""Ridge on the band-1/2 coefficients of a light fit (relative to the data term's scale)."""
NORMAL_EPS = 1e-12


def uniform_light() -> np.ndarray:
    """``gamma (27,)``: white light from every direction at :data:`REFERENCE_IRRADIANCE`."""
    gamma = np.zeros((3, SH_PER_CHANNEL))
    gamma[:, 0] = REFERENCE_IRRADIANCE / (A_0 * C_0)
    return gamma.reshape(-1)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals ``(V, 3)`` of ``vertices (V, 3)``, ``faces (F, 3)``."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    summed = np.zeros_like(v)
    for corner in range(3):
        np.add.at(summed, f[:, corner], face_n)
    return summed / np.sqrt((summed * summed).sum(-1, keepdims=True) + NORMAL_EPS)


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """The 9 Lambertian-convolved SH basis values ``H(n) (..., 9)`` of unit normals ``(..., 3)``."""
    nx, ny, nz = np.moveaxis(np.asarray(normals, np.float64), -1, 0)
    band1, band2 = A_1 * C_1, A_2 * C_2
    return np.stack(
        [
            np.full_like(nx, A_0 * C_0),
            -band1 * ny,
            band1 * nz,
            -band1 * nx,
            band2 * nx * ny,
            -band2 * ny * nz,
            band2 * 0.5 / math.sqrt(3.0) * (3.0 * nz * nz - 1.0),
            -band2 * nx * nz,
            band2 * 0.5 * (nx * nx - ny * ny),
        ],
        axis=-1,
    )


def shading(basis: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Per-channel irradiance ``(N, 3)`` of ``basis (N, 9)`` under ``gamma (27,)`` (channel-major)."""
    return basis @ np.asarray(gamma, np.float64).reshape(3, SH_PER_CHANNEL).T


def fit_light(
    colors: np.ndarray, albedo: np.ndarray, basis: np.ndarray, weights: np.ndarray, gray: bool = False
) -> np.ndarray:
    """Least-squares SH light ``gamma (27,)`` explaining ``colors (N, 3) ~ albedo (N, 3) * H gamma``.

    ``weights (N,)`` weight each sample; ``gray``: one light for all channels (white light,
    fitted to the mean over channels), so an image's colour cast stays in the albedo.
    """
    w = np.sqrt(np.maximum(np.asarray(weights, np.float64), 0.0))[:, None]
    ridge = np.full(SH_PER_CHANNEL, LIGHT_RIDGE)
    ridge[0] = 0.0
    channels = (
        [(colors.mean(axis=1), albedo.mean(axis=1))]
        if gray
        else [(colors[:, c], albedo[:, c]) for c in range(3)]
    )
    gammas = []
    for observed, reflectance in channels:
        design = basis * reflectance[:, None] * w
        target = observed * w[:, 0]
        scale = max(float(np.mean(design[:, 0] ** 2)), NORMAL_EPS)
        normal = design.T @ design + np.diag(ridge * scale * len(design))
        gammas.append(np.linalg.solve(normal, design.T @ target))
    gamma = np.stack(gammas * 3 if gray else gammas)
    return gamma.reshape(-1)


def normalize_level(gamma: np.ndarray, basis: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``gamma (27,)`` scaled so the weighted mean shading over ``basis (N, 9)`` (all channels)
    is :data:`REFERENCE_IRRADIANCE` (the albedo/light scale ambiguity, module docstring)."""
    level = np.average(shading(basis, gamma).mean(axis=1), weights=np.maximum(weights, NORMAL_EPS))
    return np.asarray(gamma, np.float64) * (REFERENCE_IRRADIANCE / max(float(level), NORMAL_EPS))
