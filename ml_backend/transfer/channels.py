"""Which dynamic albedo map goes on which of a rig's shape keys (bpy-free).

The rig's keys are matched to the persona's blendshape names with
:func:`ml_backend.retarget.match_channels` (the same rules and preset as motion retargeting),
giving ``target = M @ source`` for the weights (``M``: ``K_target x K_source``, gains,
split and merged channels).  The albedo of eq. 2 is ``sum_s w_s D_s``; with the source
weights recovered as ``w = pinv(M) @ target`` it becomes ``sum_t t_t D'_t`` with one map per
rig key, ``D'_t = sum_s pinv(M)[s, t] D_s``.  So a key split into ``_L``/``_R`` halves
carries half the map each, two merged sides add up on one key, and a gain g divides by g:
at the rig weights retargeting produces, the rig's albedo equals the persona's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from ..retarget import MatchResult, match_channels

ZERO_TOLERANCE = 1e-6
"""A combined map whose largest |value| is at most this is left out (no key drives nothing)."""


def maps_for_rig(
    maps: Mapping[str, np.ndarray],
    source_names: Sequence[str],
    target_names: Sequence[str],
    preset: Any = None,
) -> tuple[dict[str, np.ndarray], MatchResult]:
    """Persona maps ``{source name: (H, W, 3)}`` -> ``{rig key: (H, W, 3)}`` and the match used.

    ``source_names``: every persona blendshape name (maps for some of them); ``target_names``:
    the rig's shape keys; ``preset``: as for ``match_channels``.
    """
    unknown = sorted(set(maps) - set(source_names))
    if unknown:
        raise InputError(f"dynamic maps for unknown blendshapes {', '.join(unknown)}; rebuild the persona.")
    match = match_channels(list(source_names), list(target_names), preset)
    if not maps or not match.pairs:
        return {}, match
    shapes = {np.asarray(m).shape for m in maps.values()}
    if len(shapes) != 1:
        raise InputError(
            f"the persona's dynamic maps differ in size ({sorted(shapes)}); rebuild the persona."
        )
    inverse = np.linalg.pinv(match.matrix().astype(np.float64))  # (K_source, K_target)
    column = {name: i for i, name in enumerate(match.source_names)}
    out: dict[str, np.ndarray] = {}
    for t, target in enumerate(match.target_names):
        if target not in match.matched_targets:
            continue
        combined = None
        for source, correction in maps.items():
            coefficient = inverse[column[source], t]
            if abs(coefficient) > ZERO_TOLERANCE:
                term = coefficient * np.asarray(correction, dtype=np.float32)
                combined = term if combined is None else combined + term
        if combined is not None and np.abs(combined).max() > ZERO_TOLERANCE:
            out[target] = combined.astype(np.float32)
    return out, match
