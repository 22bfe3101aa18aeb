"""Gradient routing: values unchanged in the forward pass, gradients scaled in the backward pass (torch).

Training uses it where a term of the paper's loss would otherwise teach a quantity something the
term has no evidence for (see the ``*_to_*`` fields of ``ml_backend.nets.config.LossWeights``).
"""

from __future__ import annotations

import torch


def scale_gradient(x: torch.Tensor, scale: float) -> torch.Tensor:
    """``x`` in the forward pass; its gradient times ``scale`` in the backward pass (0: detached)."""
    if scale == 1.0:
        return x
    frozen = x.detach()
    return frozen if scale == 0.0 else frozen + scale * (x - frozen)
