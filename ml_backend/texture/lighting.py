"""Normals and SH Lambertian shading in numpy (paper section 3.3), for baking and measuring texture.

The same model as :mod:`ml_backend.render.shading` (torch, for training), on the constants and
basis of :mod:`ml_backend.model.sh`: 9 real SH coefficients per colour channel,
``color = albedo * (H(n) @ gamma_c)``, normals in the OpenCV camera frame.

Albedo and light are only known up to a common factor (a dark face in bright light looks like a
pale one in dim light).  Baking fixes the factor with :data:`REFERENCE_IRRADIANCE`: the mean
shading over the visible face is taken as 1, so two people filmed alike keep their difference
in skin tone, and the texture is as bright as the face looks in the frames.
"""

from __future__ import annotations

import numpy as np

from ..model.sh import A_0, C_0, SH_PER_CHANNEL, basis_terms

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


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """The 9 Lambertian-convolved SH basis values ``H(n) (..., 9)`` of unit normals ``(..., 3)``."""
    return np.stack(basis_terms(*np.moveaxis(np.asarray(normals, np.float64), -1, 0)), axis=-1)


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
