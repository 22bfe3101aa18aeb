"""The personalized face model, eq. 1 (shape) and eq. 2 (albedo), in numpy (no torch, no bpy).

Inference twin of :mod:`ml_backend.model.facemodel`; same equations, channel-last arrays as
everywhere in the engine (UV maps ``(H, W, C)``, docs/architecture.md).

Shapes: V vertices, K blendshapes (56 in the paper), UV maps H x W.
Units: positions and shape corrections in meters (Blender / template frame); albedo in
[0, 1] linear-ish RGB; masks in [0, 1]; weights unitless.

Eq. 1 is evaluated as ``S = S_0 + F(D_0) + sum_i w_i [(S_i - S_0) + F(A_i D_i)]``, which equals
``w_0 S_0 + F(D_0) + sum_i w_i [S_i + F(A_i D_i)]`` with ``w_0 = 1 - sum_i w_i``.  F is linear,
so the K masked corrections are sampled once per identity, not once per frame.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .uvmap import sample_uv_map


def _check_maps(name: str, maps: np.ndarray, count: int | None, channels: int | None) -> None:
    expected_ndim = (2 if channels is None else 3) + (0 if count is None else 1)
    shape_ok = maps.ndim == expected_ndim and (count is None or maps.shape[0] == count)
    if not shape_ok or (channels is not None and maps.shape[-1] != channels):
        want = ("K, " if count is not None else "") + "H, W" + (f", {channels}" if channels else "")
        raise InputError(f"{name} must be ({want}) with K = {count}, got {maps.shape}")


def sample_shape_corrections(
    identity_correction_uv: np.ndarray,
    blendshape_corrections_uv: np.ndarray,
    masks_uv: np.ndarray,
    uv: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """F(D_0^S) and F(A_i D_i^S) of eq. 1, sampled once per identity.

    Args:
        identity_correction_uv: D_0^S (H, W, 3) meters.
        blendshape_corrections_uv: D_i^S (K, H, W, 3) meters.
        masks_uv: A_i (K, H, W) attention masks in [0, 1].
        uv: (V, 2) per-vertex UV (Blender convention).

    Returns:
        identity (V, 3) and blendshape corrections (K, V, 3) in meters, vertex space.
    """
    n_shapes = masks_uv.shape[0]
    _check_maps("identity shape correction", identity_correction_uv, None, 3)
    _check_maps("blendshape corrections", blendshape_corrections_uv, n_shapes, 3)
    if blendshape_corrections_uv.shape[1:3] != masks_uv.shape[1:]:
        raise InputError(
            f"blendshape corrections {blendshape_corrections_uv.shape} and masks {masks_uv.shape} must share H x W"
        )
    masked = blendshape_corrections_uv * masks_uv[..., None]  # (K, H, W, 3)
    height, width = masks_uv.shape[1:]
    stacked = masked.transpose(1, 2, 0, 3).reshape(height, width, n_shapes * 3)  # one F call for all K
    corrections = sample_uv_map(stacked, uv).reshape(-1, n_shapes, 3).transpose(1, 0, 2)
    return sample_uv_map(identity_correction_uv, uv), corrections


def face_shape(
    neutral: np.ndarray,
    blendshapes: np.ndarray,
    weights: np.ndarray,
    identity_correction: np.ndarray,
    blendshape_corrections: np.ndarray,
) -> np.ndarray:
    """Eq. 1: S = w_0 S_0 + F(D_0^S) + sum_i w_i [S_i + F(A_i D_i^S)], w_0 = 1 - sum_i w_i.

    Args:
        neutral: S_0 (V, 3) meters.
        blendshapes: S_i (K, V, 3) meters, absolute positions (not deltas).
        weights: w_i (K,) or (B, K).
        identity_correction: F(D_0^S) (V, 3) meters (:func:`sample_shape_corrections`).
        blendshape_corrections: F(A_i D_i^S) (K, V, 3) meters.

    Returns:
        (V, 3) or (B, V, 3) vertex positions in meters.
    """
    n_shapes = blendshapes.shape[0]
    if neutral.ndim != 2 or blendshapes.shape[1:] != neutral.shape:
        raise InputError(
            f"blendshapes must be (K, V, 3) like neutral {neutral.shape}, got {blendshapes.shape}"
        )
    if weights.shape[-1] != n_shapes or weights.ndim not in (1, 2):
        raise InputError(f"weights must be (K,) or (B, K) with K = {n_shapes}, got {weights.shape}")
    if identity_correction.shape != neutral.shape or blendshape_corrections.shape != blendshapes.shape:
        raise InputError(
            "shape corrections must be (V, 3) and (K, V, 3); sample them with sample_shape_corrections"
        )
    per_shape = blendshapes - neutral + blendshape_corrections  # (K, V, 3)
    return neutral + identity_correction + np.einsum("...k,kvc->...vc", weights, per_shape)


def face_albedo(
    mean_albedo: np.ndarray,
    identity_albedo_correction: np.ndarray,
    dynamic_corrections: np.ndarray,
    masks_uv: np.ndarray,
    weights: np.ndarray,
) -> np.ndarray:
    """Eq. 2: R = R_0^t + D_0^R + sum_i w_i [A_i D_i^R] (static plus masked dynamic albedo).

    Args:
        mean_albedo: R_0^t (H, W, 3) in [0, 1].
        identity_albedo_correction: D_0^R (H, W, 3).
        dynamic_corrections: D_i^R (K, H, W, 3).
        masks_uv: A_i (K, H, W).
        weights: w_i (K,) or (B, K).

    Returns:
        (H, W, 3) or (B, H, W, 3) albedo maps (not clipped).
    """
    n_shapes = masks_uv.shape[0]
    _check_maps("mean albedo", mean_albedo, None, 3)
    if identity_albedo_correction.shape != mean_albedo.shape:
        raise InputError(
            f"albedo correction must be {mean_albedo.shape}, got {identity_albedo_correction.shape}"
        )
    _check_maps("dynamic albedo corrections", dynamic_corrections, n_shapes, 3)
    if dynamic_corrections.shape[1:] != mean_albedo.shape or masks_uv.shape[1:] != mean_albedo.shape[:2]:
        raise InputError("dynamic corrections (K, H, W, 3) and masks (K, H, W) must match the albedo's H x W")
    if weights.shape[-1] != n_shapes or weights.ndim not in (1, 2):
        raise InputError(f"weights must be (K,) or (B, K) with K = {n_shapes}, got {weights.shape}")
    return (
        mean_albedo
        + identity_albedo_correction
        + np.einsum("...k,khw,khwc->...hwc", weights, masks_uv, dynamic_corrections)
    )


def personalized_blendshapes(
    neutral: np.ndarray,
    blendshapes: np.ndarray,
    identity_correction: np.ndarray,
    blendshape_corrections: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 1 baked into a neutral and K absolute shape keys for a linear rig (e.g. Blender).

    Returns ``(S_0 + F(D_0), S_i + F(A_i D_i) + F(D_0))``, (V, 3) and (K, V, 3) meters, so
    that ``neutral' + sum_i w_i (key_i' - neutral')`` equals :func:`face_shape` for any w.
    """
    personal_neutral = neutral + identity_correction
    return personal_neutral, blendshapes + blendshape_corrections + identity_correction
