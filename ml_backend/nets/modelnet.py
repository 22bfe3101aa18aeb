"""ModelNet (paper section 3.2): personalized shape and albedo corrections in UV space.

A shared encoder E^model maps each of the N frames of one person to multi-scale features;
their mean over the frames is the person's feature F^model (so N may vary at test time);
two U-Net-like decoders D_S and D_R turn it into 128 x 128 UV maps:

* D_S: Delta_0^S (identity shape correction) and Delta_i^S, i = 1..K (per blendshape), meters;
* D_R: Delta_0^R (static albedo correction) and Delta_i^R (dynamic albedo), albedo units.

The U-Net skips are the frame-averaged encoder features at the decoder's resolutions.  The
trainable mean albedo R_0^t (eq. 2) lives here too, initialised from the template's R_0.
The last layers start at zero, so an untrained ModelNet returns the template prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import nn

from ..errors import InputError
from ..model.gradient_routing import scale_gradient
from .blocks import conv_norm_act
from .config import NetDims

IMAGE_CENTER = 0.5
"""Input images in [0, 1] are centered by subtracting this inside the nets."""


@dataclass(frozen=True)
class Corrections:
    """ModelNet's raw outputs for B identities (physical units, before attention masks).

    shape0: (B, 3, U, U) meters, Delta_0^S (Blender frame).
    shape: (B, K, 3, U, U) meters, Delta_i^S.
    albedo0: (B, 3, U, U) albedo units, Delta_0^R.
    albedo: (B, K, 3, U, U) albedo units, Delta_i^R.
    """

    shape0: torch.Tensor
    shape: torch.Tensor
    albedo0: torch.Tensor
    albedo: torch.Tensor


class ModelNetEncoder(nn.Module):
    """E^model: (F, 3, P, P) images in [0, 1] -> per-level features, level l of shape
    (F, model_channels[l], P / 2^(l+1), P / 2^(l+1))."""

    def __init__(self, dims: NetDims) -> None:
        super().__init__()
        stages = []
        in_ch = 3
        for out_ch in dims.model_channels:
            stages.append(
                nn.Sequential(conv_norm_act(in_ch, out_ch, stride=2), conv_norm_act(out_ch, out_ch))
            )
            in_ch = out_ch
        self.stages = nn.ModuleList(stages)
        self.image_px = dims.image_px

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        if images.ndim != 4 or images.shape[1] != 3 or images.shape[-2:] != (self.image_px, self.image_px):
            raise InputError(
                f"ModelNet encoder: images must be (F, 3, {self.image_px}, {self.image_px}) in [0, 1], got "
                f"{tuple(images.shape)}; resize the crops to the trained input size"
            )
        x = images - IMAGE_CENTER
        features = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return tuple(features)


class _UVDecoder(nn.Module):
    """One U-Net-like decoder: averaged features -> (B, out_ch, U, U)."""

    def __init__(self, dims: NetDims, out_ch: int) -> None:
        super().__init__()
        enc = list(dims.model_channels)
        dec = list(dims.decoder_channels)
        if len(dec) != len(enc):
            raise InputError(
                f"NetDims: decoder_channels {dec} must have one entry per encoder level {enc} (x2 each)"
            )
        blocks = []
        in_ch = enc[-1]
        skips = [*enc[-2::-1], 0]  # skip widths at 8, 16, ... px; none at the full UV size
        for out, skip in zip(dec, skips, strict=True):
            blocks.append(nn.Sequential(conv_norm_act(in_ch + skip, out), conv_norm_act(out, out)))
            in_ch = out
        self.blocks = nn.ModuleList(blocks)
        self.head = nn.Conv2d(in_ch, out_ch, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self.uv_size = dims.uv_size

    def forward(self, features: tuple[torch.Tensor, ...]) -> torch.Tensor:
        x = features[-1]
        skips = [*features[-2::-1], None]
        for block, skip in zip(self.blocks, skips, strict=True):
            x = nnf.interpolate(x, scale_factor=2.0, mode="nearest")
            if skip is not None:
                x = torch.cat([x, skip], dim=1)
            x = block(x)
        if x.shape[-1] != self.uv_size:
            x = nnf.interpolate(x, size=(self.uv_size, self.uv_size), mode="bilinear", align_corners=False)
        return self.head(x)


class ModelNetDecoder(nn.Module):
    """D_S and D_R: frame-averaged features (B, ...) -> :class:`Corrections` of B identities."""

    def __init__(self, dims: NetDims) -> None:
        super().__init__()
        self.k = dims.num_blendshapes
        channels = 3 * (1 + self.k)
        self.shape_decoder = _UVDecoder(dims, channels)
        self.albedo_decoder = _UVDecoder(dims, channels)
        self.shape_scale_m = dims.shape_scale_m
        self.albedo_scale = dims.albedo_scale

    def forward(
        self, features: tuple[torch.Tensor, ...], albedo_feature_gradient: float = 1.0
    ) -> Corrections:
        """``albedo_feature_gradient`` scales the gradient D_R sends into the features (training
        only, ``LossWeights.albedo_to_encoder``); the outputs do not depend on it."""
        shape = self.shape_decoder(features) * self.shape_scale_m
        albedo_features = tuple(scale_gradient(f, albedo_feature_gradient) for f in features)
        albedo = self.albedo_decoder(albedo_features) * self.albedo_scale
        b, _, u, v = shape.shape
        return Corrections(
            shape0=shape[:, :3],
            shape=shape[:, 3:].reshape(b, self.k, 3, u, v),
            albedo0=albedo[:, :3],
            albedo=albedo[:, 3:].reshape(b, self.k, 3, u, v),
        )


def average_over_frames(features: tuple[torch.Tensor, ...], frames: int) -> tuple[torch.Tensor, ...]:
    """F^model: mean over the N frames of each identity.

    Args:
        features: per level (B * N, C, h, w), identity-major (frames of identity 0 first).
        frames: N.

    Returns:
        per level (B, C, h, w).
    """
    out = []
    for level in features:
        if level.shape[0] % frames:
            raise InputError(
                f"{level.shape[0]} feature rows are not a whole number of {frames}-frame identities"
            )
        out.append(level.reshape(level.shape[0] // frames, frames, *level.shape[1:]).mean(dim=1))
    return tuple(out)


class ModelNet(nn.Module):
    """Encoder + frame averaging + decoders + trainable mean albedo R_0^t.

    Args:
        dims: network sizes.
        mean_albedo: (U, U, 3) template albedo R_0 in [0, 1] (row 0 = top of the UV map).
    """

    def __init__(self, dims: NetDims, mean_albedo: torch.Tensor) -> None:
        super().__init__()
        if mean_albedo.shape != (dims.uv_size, dims.uv_size, 3):
            raise InputError(
                f"ModelNet: the template albedo must be ({dims.uv_size}, {dims.uv_size}, 3), got "
                f"{tuple(mean_albedo.shape)}; rebuild the template or set NetDims.uv_size"
            )
        self.encoder = ModelNetEncoder(dims)
        self.decoder = ModelNetDecoder(dims)
        self.mean_albedo = nn.Parameter(mean_albedo.permute(2, 0, 1).clone().float())
        """R_0^t (3, U, U)."""

    def forward(self, images: torch.Tensor, albedo_feature_gradient: float = 1.0) -> Corrections:
        """images: (B, N, 3, P, P) in [0, 1], N frames per identity -> :class:`Corrections`.

        ``albedo_feature_gradient``: see :meth:`ModelNetDecoder.forward`."""
        if images.ndim != 5:
            raise InputError(f"ModelNet: images must be (B, N, 3, P, P), got {tuple(images.shape)}")
        b, n = images.shape[:2]
        features = self.encoder(images.reshape(b * n, *images.shape[2:]))
        return self.decoder(average_over_frames(features, n), albedo_feature_gradient)
