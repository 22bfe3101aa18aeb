"""Whether training's bf16 autocast runs natively on a device (torch).

bf16 autocast speeds the convolutions up where the hardware computes in bf16 (CPUs with
AVX-512 BF16 or AMX, CUDA GPUs from Ampere on) and slows them down where it must be emulated:
on a 2-core AVX2 CPU a row-A training step takes 2.23 s with it against 0.40 s without
(median of 5; ``facepersona bench train-step``, docs/experiments.md, 2026-12-17).  So
``OptimConfig.bf16_autocast`` is a request that training honours only where it is native.
"""

from __future__ import annotations

import logging

import torch

LOG = logging.getLogger(__name__)


def native_bf16(device: torch.device) -> bool:
    """True when ``device`` computes bf16 natively (oneDNN's bf16 ISA check on a CPU)."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    check = getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", None)
    try:
        return bool(check()) if check is not None else False
    except RuntimeError:
        return False


def training_autocast(requested: bool, device: torch.device) -> bool:
    """Whether a training run autocasts to bf16: when ``requested`` and native on ``device``
    (a warning says when a request is not honoured, and why)."""
    if not requested:
        return False
    if native_bf16(device):
        return True
    LOG.warning(
        "bf16 autocast requested, but this %s has no native bf16 (a CPU needs AVX-512 BF16 or AMX): "
        "training in float32, which is several times faster here (pass --no-bf16 to silence this)",
        device.type,
    )
    return False
