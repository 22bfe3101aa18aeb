"""TrackNet (paper section 3.3): per-frame expression weights, head pose and SH lighting.

E^track is a ResNet-18 (He et al. 2016: a 7x7/2 stem, 3x3/2 max-pool, four stages of two
BasicBlocks, global average pooling), written here because torchvision is not a dependency
and no pretrained weights are used.  Fully connected layers regress
``p_n = (w_n, R_n, t_n, gamma_n)``:

* ``weights`` (F, K) in [0, 1] (sigmoid, paper 3.4);
* ``euler_rad`` (F, 3) Blender 'XYZ' Euler angles (``ml_backend.render.pose``);
* ``translation_m`` (F, 3) OpenCV camera frame, meters;
* ``sh`` (F, 27) channel-major SH coefficients (``ml_backend.render.shading``).

The last layer starts at zero weights, so an untrained TrackNet predicts a frontal face at
the crop distance, neutral light and near-zero weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..errors import InputError
from .blocks import BasicBlock
from .config import NetDims
from .modelnet import IMAGE_CENTER

BLOCKS_PER_STAGE = 2
"""ResNet-18: [2, 2, 2, 2] BasicBlocks."""
STEM_KERNEL = 7
STEM_STRIDE = 2
POSE_DOF = 3
"""Euler angles and translation have 3 components each."""
SH_PER_CHANNEL = 9


@dataclass(frozen=True)
class TrackParams:
    """Per-frame tracking parameters (see the module docstring for units)."""

    weights: torch.Tensor
    euler_rad: torch.Tensor
    translation_m: torch.Tensor
    sh: torch.Tensor


class ResNet18(nn.Module):
    """(F, 3, P, P) -> (F, widths[-1]) globally pooled features."""

    def __init__(self, widths: tuple[int, ...]) -> None:
        super().__init__()
        stem = widths[0]
        self.stem = nn.Sequential(
            nn.Conv2d(3, stem, STEM_KERNEL, stride=STEM_STRIDE, padding=STEM_KERNEL // 2, bias=False),
            nn.BatchNorm2d(stem),
            nn.ReLU(),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        layers: list[nn.Module] = []
        in_ch = stem
        for index, width in enumerate(widths):
            for block in range(BLOCKS_PER_STAGE):
                stride = 2 if index > 0 and block == 0 else 1
                layers.append(BasicBlock(in_ch, width, stride))
                in_ch = width
        self.layers = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.flatten(self.pool(self.layers(self.stem(x))), 1)


class TrackNet(nn.Module):
    """ResNet-18 + fully connected layers -> :class:`TrackParams` per frame."""

    def __init__(self, dims: NetDims) -> None:
        super().__init__()
        if dims.sh_coeffs != 3 * SH_PER_CHANNEL:
            raise InputError(f"TrackNet: sh_coeffs must be {3 * SH_PER_CHANNEL} (9 per channel)")
        self.k = dims.num_blendshapes
        self.image_px = dims.image_px
        self.encoder = ResNet18(dims.track_widths)
        n_out = self.k + 2 * POSE_DOF + dims.sh_coeffs
        self.fc = nn.Sequential(
            nn.Linear(dims.track_widths[-1], dims.track_fc_hidden),
            nn.ReLU(),
            nn.Linear(dims.track_fc_hidden, n_out),
        )
        last = self.fc[-1]
        nn.init.zeros_(last.weight)
        with torch.no_grad():
            last.bias.zero_()
            last.bias[: self.k] = dims.weight_logit_init
        self.rotation_scale_rad = dims.rotation_scale_rad
        self.translation_scale_m = dims.translation_scale_m
        self.register_buffer("translation_init", torch.tensor(dims.translation_init_m, dtype=torch.float32))
        sh0 = torch.zeros(3, SH_PER_CHANNEL)
        sh0[:, 0] = dims.ambient_init
        self.register_buffer("sh_init", sh0.reshape(-1))

    def forward(self, images: torch.Tensor) -> TrackParams:
        """images: (F, 3, P, P) in [0, 1] -> :class:`TrackParams` of F frames."""
        if images.ndim != 4 or images.shape[1] != 3 or images.shape[-2:] != (self.image_px, self.image_px):
            raise InputError(
                f"TrackNet: images must be (F, 3, {self.image_px}, {self.image_px}) in [0, 1], got "
                f"{tuple(images.shape)}; resize the crops to the trained input size"
            )
        raw = self.fc(self.encoder(images - IMAGE_CENTER)).float()
        k, d = self.k, POSE_DOF
        return TrackParams(
            weights=torch.sigmoid(raw[:, :k]),
            euler_rad=raw[:, k : k + d] * self.rotation_scale_rad,
            translation_m=self.translation_init + raw[:, k + d : k + 2 * d] * self.translation_scale_m,
            sh=self.sh_init + raw[:, k + 2 * d :],
        )
