"""The personalized face model, eq. 1 (shape) and eq. 2 (albedo), batched in torch (training).

torch is imported at the top: only training code imports this module (inference uses
:mod:`ml_backend.model.facemodel_np`, which computes the same equations).  UV maps here are
channel-first like network outputs: corrections ``(3, H, W)`` / ``(K, 3, H, W)``, masks
``(K, H, W)``; weights ``(B, K)``.  Units as in :mod:`ml_backend.model.facemodel_np`.

A batch holds frames of one identity (the paper's mini-batch of N images of one person):
identity quantities have no batch dimension and are sampled from UV space by F once, then
combined with all B frames by one einsum, so no (B, K, V, 3) tensor is formed.  Per-frame
identities are accepted too (a leading B on the identity tensors), in which case the caller
already holds them.
"""

from __future__ import annotations

import numpy as np
import torch

from ..errors import InputError
from ..template import Template
from .uvmap_torch import sample_uv_map_torch


def sample_shape_corrections(
    identity_correction_uv: torch.Tensor,
    blendshape_corrections_uv: torch.Tensor,
    masks_uv: torch.Tensor,
    uv: np.ndarray,
) -> tuple[torch.Tensor, torch.Tensor]:
    """F(D_0^S) and F(A_i D_i^S) of eq. 1, one F call for all 1 + K maps.

    Args:
        identity_correction_uv: D_0^S (3, H, W) meters.
        blendshape_corrections_uv: D_i^S (K, 3, H, W) meters.
        masks_uv: A_i (K, H, W) in [0, 1].
        uv: (V, 2) per-vertex UV (numpy; F's stencil is precomputed from it).

    Returns:
        identity (V, 3) and blendshape corrections (K, V, 3), meters, differentiable.
    """
    n_shapes = masks_uv.shape[0]
    if identity_correction_uv.ndim != 3 or identity_correction_uv.shape[0] != 3:
        raise InputError(
            f"identity shape correction must be (3, H, W), got {tuple(identity_correction_uv.shape)}"
        )
    if blendshape_corrections_uv.shape != (n_shapes, 3, *masks_uv.shape[1:]):
        raise InputError(
            f"blendshape corrections must be (K, 3, H, W) = ({n_shapes}, 3, {masks_uv.shape[1]}, "
            f"{masks_uv.shape[2]}) like the masks, got {tuple(blendshape_corrections_uv.shape)}"
        )
    if identity_correction_uv.shape[1:] != masks_uv.shape[1:]:
        raise InputError("identity and blendshape shape corrections must share H x W")
    maps = torch.cat([identity_correction_uv.unsqueeze(0), blendshape_corrections_uv * masks_uv.unsqueeze(1)])
    sampled = sample_uv_map_torch(maps.permute(0, 2, 3, 1), uv)  # (1 + K, V, 3)
    return sampled[0], sampled[1:]


def face_shape(
    neutral: torch.Tensor,
    blendshape_deltas: torch.Tensor,
    weights: torch.Tensor,
    identity_correction: torch.Tensor,
    blendshape_corrections: torch.Tensor,
) -> torch.Tensor:
    """Eq. 1: S = w_0 S_0 + F(D_0^S) + sum_i w_i [S_i + F(A_i D_i^S)], w_0 = 1 - sum_i w_i.

    Evaluated as ``S_0 + F(D_0) + sum_i w_i [(S_i - S_0) + F(A_i D_i)]``.

    Args:
        neutral: S_0 (V, 3) meters.
        blendshape_deltas: S_i - S_0 (K, V, 3) meters (template constant).
        weights: w_i (B, K).
        identity_correction: F(D_0^S) (V, 3) or (B, V, 3) meters.
        blendshape_corrections: F(A_i D_i^S) (K, V, 3) or (B, K, V, 3) meters.

    Returns:
        (B, V, 3) vertex positions, meters, Blender / template frame.
    """
    n_shapes = blendshape_deltas.shape[0]
    if weights.ndim != 2 or weights.shape[1] != n_shapes:
        raise InputError(f"expression weights must be (B, {n_shapes}), got {tuple(weights.shape)}")
    if blendshape_deltas.shape[1:] != neutral.shape or neutral.ndim != 2:
        raise InputError(
            f"blendshape deltas must be (K, V, 3) like the neutral {tuple(neutral.shape)}, "
            f"got {tuple(blendshape_deltas.shape)}"
        )
    if (
        blendshape_corrections.shape[-3:] != blendshape_deltas.shape
        or identity_correction.shape[-2:] != neutral.shape
    ):
        raise InputError(
            "shape corrections must be (V, 3) and (K, V, 3); sample them with sample_shape_corrections"
        )
    expression = torch.einsum("bk,kvc->bvc", weights, blendshape_deltas)
    if blendshape_corrections.ndim == 3:
        expression = expression + torch.einsum("bk,kvc->bvc", weights, blendshape_corrections)
    else:
        expression = expression + torch.einsum("bk,bkvc->bvc", weights, blendshape_corrections)
    return neutral + identity_correction + expression


def face_albedo(
    mean_albedo: torch.Tensor,
    identity_albedo_correction: torch.Tensor,
    dynamic_corrections: torch.Tensor,
    masks_uv: torch.Tensor,
    weights: torch.Tensor,
) -> torch.Tensor:
    """Eq. 2: R = R_0^t + D_0^R + sum_i w_i [A_i D_i^R] (static plus masked dynamic albedo).

    Args:
        mean_albedo: R_0^t (3, H, W), the trainable mean albedo.
        identity_albedo_correction: D_0^R (3, H, W) or (B, 3, H, W).
        dynamic_corrections: D_i^R (K, 3, H, W).
        masks_uv: A_i (K, H, W).
        weights: w_i (B, K).

    Returns:
        (B, 3, H, W) albedo maps, channel-first (ready for :class:`~ml_backend.render.renderer.FaceRenderer`).
    """
    n_shapes = masks_uv.shape[0]
    if mean_albedo.ndim != 3 or mean_albedo.shape[0] != 3:
        raise InputError(f"mean albedo must be (3, H, W), got {tuple(mean_albedo.shape)}")
    if identity_albedo_correction.shape[-3:] != mean_albedo.shape:
        raise InputError(
            f"albedo correction must be {tuple(mean_albedo.shape)}, got {tuple(identity_albedo_correction.shape)}"
        )
    if (
        dynamic_corrections.shape != (n_shapes, *mean_albedo.shape)
        or masks_uv.shape[1:] != mean_albedo.shape[1:]
    ):
        raise InputError(
            f"dynamic corrections must be (K, 3, H, W) and masks (K, H, W) matching the albedo "
            f"{tuple(mean_albedo.shape)}, got {tuple(dynamic_corrections.shape)} and {tuple(masks_uv.shape)}"
        )
    if weights.ndim != 2 or weights.shape[1] != n_shapes:
        raise InputError(f"expression weights must be (B, {n_shapes}), got {tuple(weights.shape)}")
    masked = dynamic_corrections * masks_uv.unsqueeze(1)  # (K, 3, H, W), once per identity
    dynamic = torch.einsum("bk,kchw->bchw", weights, masked)
    return mean_albedo + identity_albedo_correction + dynamic


class FaceModel(torch.nn.Module):
    """The template as buffers plus the trainable mean albedo R_0^t (eq. 1 and eq. 2).

    Args:
        neutral: S_0 (V, 3) meters.  blendshapes: S_i (K, V, 3) meters, absolute.
        masks_uv: A_i (K, H, W).  mean_albedo: R_0 (H, W, 3) channel-last, as the template stores it.
        uv: (V, 2) per-vertex UV.
    """

    def __init__(
        self,
        neutral: np.ndarray,
        blendshapes: np.ndarray,
        masks_uv: np.ndarray,
        mean_albedo: np.ndarray,
        uv: np.ndarray,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        neutral = np.asarray(neutral, dtype=np.float64)
        blendshapes = np.asarray(blendshapes, dtype=np.float64)
        if blendshapes.ndim != 3 or blendshapes.shape[1:] != neutral.shape:
            raise InputError(
                f"blendshapes must be (K, V, 3) like neutral {neutral.shape}, got {blendshapes.shape}"
            )
        self.uv = np.asarray(uv, dtype=np.float64)
        if self.uv.shape != (neutral.shape[0], 2):
            raise InputError(f"uv must be ({neutral.shape[0]}, 2), got {self.uv.shape}")
        self.register_buffer("neutral", torch.as_tensor(neutral, device=device, dtype=dtype))
        self.register_buffer(
            "blendshape_deltas", torch.as_tensor(blendshapes - neutral, device=device, dtype=dtype)
        )
        self.register_buffer("masks_uv", torch.as_tensor(np.array(masks_uv), device=device, dtype=dtype))
        albedo = torch.as_tensor(np.array(mean_albedo), device=device, dtype=dtype).permute(2, 0, 1)
        self.mean_albedo = torch.nn.Parameter(albedo.contiguous())

    @classmethod
    def from_template(
        cls, template: Template, *, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
    ) -> FaceModel:
        """The face model of ``ml_backend.template.load()``."""
        return cls(
            template.neutral,
            template.blendshapes,
            template.masks,
            template.albedo,
            template.uv,
            device=device,
            dtype=dtype,
        )

    @property
    def num_blendshapes(self) -> int:
        """K."""
        return self.blendshape_deltas.shape[0]

    def shape(
        self,
        weights: torch.Tensor,
        identity_correction_uv: torch.Tensor,
        blendshape_corrections_uv: torch.Tensor,
    ) -> torch.Tensor:
        """Eq. 1 for B frames of one identity: UV corrections (3, H, W), (K, 3, H, W) -> (B, V, 3) m."""
        identity, corrections = sample_shape_corrections(
            identity_correction_uv, blendshape_corrections_uv, self.masks_uv, self.uv
        )
        return face_shape(self.neutral, self.blendshape_deltas, weights, identity, corrections)

    def albedo(
        self,
        weights: torch.Tensor,
        identity_albedo_correction: torch.Tensor,
        dynamic_corrections: torch.Tensor,
    ) -> torch.Tensor:
        """Eq. 2 for B frames of one identity -> (B, 3, H, W)."""
        return face_albedo(
            self.mean_albedo, identity_albedo_correction, dynamic_corrections, self.masks_uv, weights
        )
