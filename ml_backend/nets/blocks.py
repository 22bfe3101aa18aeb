"""Small convolutional building blocks shared by ModelNet and TrackNet (torch)."""

from __future__ import annotations

import torch
from torch import nn

GROUPS_PER_NORM = 4
"""GroupNorm groups in ModelNet: batch-size independent (ModelNet sees 1-2 identities per step,
too few for BatchNorm statistics)."""

LEAKY_SLOPE = 0.2
"""Negative slope of ModelNet's LeakyReLU (keeps gradients alive on a small net)."""


def conv_norm_act(in_ch: int, out_ch: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv + GroupNorm + LeakyReLU: (B, in_ch, H, W) -> (B, out_ch, H / stride, W / stride)."""
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False),
        nn.GroupNorm(min(GROUPS_PER_NORM, out_ch), out_ch),
        nn.LeakyReLU(LEAKY_SLOPE),
    )


class BasicBlock(nn.Module):
    """ResNet BasicBlock (He et al. 2016): two 3x3 convs with BatchNorm and a residual.

    (B, in_ch, H, W) -> (B, out_ch, H / stride, W / stride); a 1x1 strided projection on the
    shortcut when the shape changes.
    """

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU()
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )
        nn.init.zeros_(self.bn2.weight)  # each residual starts as identity (Goyal et al. 2017)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.shortcut(x))
