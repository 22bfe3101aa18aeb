"""The dynamic albedo of eq. 2 from the person's own expression frames.

Eq. 2: ``R = R_static + sum_i w_i A_i Delta_i``.  After the static bake (:mod:`.bake`) every
frame f leaves an albedo residual ``r_f = sample_f - R_static`` at the texels it sees.  With the
frame's tracked weights ``w_f`` that residual is explained per texel by the maps of the channels
the frames exercise, a weighted ridge regression toward the net's maps ``Delta_i^net``
(:func:`dynamic_maps`): where a smile was seen the person's own smile creases win; where it was
not, the net's map stays.  Solved on the maps' own grid (the masks' resolution).
"""

from __future__ import annotations

import numpy as np

MIN_ACTIVATION = 0.5
"""A channel gets a map from the frames when its weights over them sum to at least this."""
RIDGE = 0.25
"""Pull toward the net's map, in units of (summed squared weight x sample weight) per texel."""
MAX_CHANNELS = 16
"""At most this many channels (the most active) are solved from the frames."""


def active_channels(frame_weights: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Indices of the channels exercised enough by the frames (``frame_weights (F, K)``) to solve
    their map, most active first; channels without a mask are never solved."""
    activation = np.asarray(frame_weights).sum(axis=0)
    has_mask = np.asarray(masks).reshape(len(activation), -1).max(axis=1) > 0
    order = [int(k) for k in np.argsort(-activation) if activation[k] >= MIN_ACTIVATION and has_mask[k]]
    return np.asarray(order[:MAX_CHANNELS], np.int64)


def eq2_residual_fit(
    residual: np.ndarray,
    sample_weight: np.ndarray,
    frame_weights: np.ndarray,
    masks: np.ndarray,
    prior: np.ndarray,
) -> np.ndarray:
    """Paper eq. 2 solved for ``Delta``: per texel ``argmin sum_f s_f |r_f - sum_k w_fk A_k Delta_k|^2
    + RIDGE |Delta - prior|^2``.

    Args:
        residual: ``(F, N, 3)`` albedo residuals against the static albedo.
        sample_weight: ``(F, N)`` the samples' weights (0 where unseen).
        frame_weights: ``(F, C)`` the frames' weights of the C solved channels.
        masks: ``(C, N)`` A_k at the texels.
        prior: ``(C, N, 3)`` the net's maps.

    Returns:
        ``(C, N, 3)`` the maps.
    """
    design = frame_weights[:, None, :] * masks.T[None]  # (F, N, C)
    weighted = design * sample_weight[..., None]
    normal = np.einsum("fnk,fnl->nkl", weighted, design)
    count = design.shape[-1]
    normal += RIDGE * np.eye(count)[None]
    rhs = np.einsum("fnk,fnc->nkc", weighted, residual) + RIDGE * prior.transpose(1, 0, 2)
    return np.linalg.solve(normal, rhs).transpose(1, 0, 2)


def dynamic_maps(
    residual_maps: np.ndarray,
    weight_maps: np.ndarray,
    frame_weights: np.ndarray,
    masks: np.ndarray,
    net_maps: np.ndarray,
) -> dict[int, np.ndarray]:
    """Maps ``Delta_k (h, w, 3)`` for the channels the frames exercise (:func:`active_channels`).

    ``residual_maps (F, h, w, 3)`` and ``weight_maps (F, h, w)`` on the maps' grid,
    ``frame_weights (F, K)``, ``masks (K, h, w)``, ``net_maps (K, h, w, 3)`` (the prior).
    """
    channels = active_channels(frame_weights, masks)
    if channels.size == 0:
        return {}
    frames, height, width = weight_maps.shape
    inside = masks[channels].max(axis=0).ravel() > 0
    solved = eq2_residual_fit(
        residual_maps.reshape(frames, -1, 3)[:, inside],
        weight_maps.reshape(frames, -1)[:, inside],
        frame_weights[:, channels],
        masks[channels].reshape(len(channels), -1)[:, inside],
        net_maps[channels].reshape(len(channels), -1, 3)[:, inside],
    )
    out = {}
    for slot, k in enumerate(channels.tolist()):
        full = np.array(net_maps[k], np.float32).reshape(-1, 3)
        full[inside] = solved[slot]
        full[masks[k].ravel() <= 0] = 0.0
        out[k] = np.clip(full.reshape(height, width, 3), -1.0, 1.0)
    return out
