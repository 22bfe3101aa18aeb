"""Versions of the training config: what each changed, and reading older ones.

Plain Python (no torch).  :func:`upgrade_config` turns a config dict written at an older
version into the current one; :func:`build_dataclass` builds the frozen dataclass tree from a
plain dict, rejecting unknown or missing keys.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..errors import FormatError

CONFIG_VERSION = 13
"""Bumped whenever a field changes meaning; stored in checkpoints and model JSON.
2: L_lm compares the 468 dense MediaPipe landmarks (was the 68 iBUG points).
3: ``LossWeights.landmark_refit`` and ``pose_refit`` (a version-2 config reads as both 0,
which trains exactly as version 2 did; see :func:`upgrade_config`).
4: ``NetDims.landmark_lift`` (older configs read it as False: ModelNet's Delta_0^S is its
decoder output alone, as before).
5: ``LossWeights.dynamic_albedo_to_weights`` (older configs read it as 1.0, the full gradient
they trained with).
6: ``LossWeights.parsing_to_weights``, ``albedo_to_encoder`` and
``albedo_correction_to_geometry`` (older configs read them as 1.0, the full gradients they
trained with).
7: ``LossWeights.smoothness_includes_lift`` (older configs read it as True, the default: eq. 6
measures the landmark lift along with ModelNet's prediction, as they trained).
8: ``LossWeights.parsing_to_identity`` (older configs read it as 1.0, the default: eq. 5's full
gradient into the identity correction).
9: ``LossWeights.parsing_to_blendshapes`` (older configs read it as 1.0, the default: eq. 5's
full gradient into the blendshape corrections).
10: ``CorpusConfig.parsing_target`` (older configs read it as "warped", the targets they trained
with).
11: ``LossWeights.parsing_min_facing`` (older configs read it as 0: eq. 5 on every pixel).
12: ``LossWeights.parsing_at_refit_pose`` (older configs read it as False: eq. 5 at TrackNet's
pose).
13: ``LossWeights.parsing_refit_follows_shape`` (older configs read it as False: eq. 5's refitted
pose held fixed)."""


OLDEST_READABLE_CONFIG = 2
"""Configs from this version on can be upgraded (older ones predate the 468-point L_lm)."""


def upgrade_config(data: dict[str, Any], version: int) -> dict[str, Any]:
    """A config dict written at ``version`` as a :data:`CONFIG_VERSION` dict (a new dict).

    Version 2 had no landmark refit: its two weights read as 0, which trains as version 2 did.
    Versions 2-3 had no landmark lift: ``dims.landmark_lift`` reads as False.
    Versions 2-4 trained eq. 2's full gradient into the weights: ``loss.dynamic_albedo_to_weights``
    reads as 1.0.
    Versions 2-5 trained eq. 5's full gradient into the weights, D_R's into the encoder and
    the albedo corrections' into the geometry: ``loss.parsing_to_weights``,
    ``loss.albedo_to_encoder`` and ``loss.albedo_correction_to_geometry`` read as 1.0.
    Versions 4-6 applied eq. 6 to the lift as well: ``loss.smoothness_includes_lift`` reads as True.
    Versions 2-7 trained eq. 5's full gradient into the identity: ``loss.parsing_to_identity`` reads as 1.0.
    Versions 2-8 trained it into the blendshape corrections: ``loss.parsing_to_blendshapes`` reads as 1.0.
    Versions 2-9 drew eq. 5's targets from the source frame: ``corpus.parsing_target`` reads as "warped".
    Versions 2-10 applied eq. 5 to every pixel: ``loss.parsing_min_facing`` reads as 0.
    Versions 2-11 rendered eq. 5 at TrackNet's pose: ``loss.parsing_at_refit_pose`` reads as False.
    Versions 2-12 held eq. 5's refitted pose fixed: ``loss.parsing_refit_follows_shape`` reads as False.
    Raises :class:`FormatError` for versions that cannot be upgraded.
    """
    if not OLDEST_READABLE_CONFIG <= version <= CONFIG_VERSION:
        raise FormatError(
            f"config version {version} cannot be read (this FacePersona reads {OLDEST_READABLE_CONFIG} to "
            f"{CONFIG_VERSION}); retrain the model"
        )
    out = {**data}
    if version < 3 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "landmark_refit": 0.0, "pose_refit": 0.0}
    if version < 4 and isinstance(out.get("dims"), dict):
        out["dims"] = {**out["dims"], "landmark_lift": False}
    if version < 5 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "dynamic_albedo_to_weights": 1.0}
    if version < 6 and isinstance(out.get("loss"), dict):
        routed = ("parsing_to_weights", "albedo_to_encoder", "albedo_correction_to_geometry")
        out["loss"] = {**out["loss"], **dict.fromkeys(routed, 1.0)}
    if version < 7 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "smoothness_includes_lift": True}
    if version < 8 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_to_identity": 1.0}
    if version < 9 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_to_blendshapes": 1.0}
    if version < 10 and isinstance(out.get("corpus"), dict):
        out["corpus"] = {**out["corpus"], "parsing_target": "warped"}
    if version < 11 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_min_facing": 0.0}
    if version < 12 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_at_refit_pose": False}
    if version < 13 and isinstance(out.get("loss"), dict):
        out["loss"] = {**out["loss"], "parsing_refit_follows_shape": False}
    return out


def plain(value: Any) -> Any:
    """``value`` with tuples as lists, recursively (for JSON)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def build_dataclass(kind: type, data: Any, where: str, nested: dict[str, type]) -> Any:
    """``kind(**data)`` with the fields named in ``nested`` built recursively and lists made tuples."""
    if not isinstance(data, dict):
        raise FormatError(f"{where}: expected an object, got {type(data).__name__}; re-export the model")
    fields = {f.name: f for f in dataclasses.fields(kind)}
    unknown = set(data) - set(fields)
    missing = set(fields) - set(data)
    if unknown or missing:
        raise FormatError(
            f"{where}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}; the file was "
            "written by another version of FacePersona: retrain or re-export it"
        )
    values: dict[str, Any] = {}
    for name in fields:
        raw = data[name]
        sub = nested.get(name)
        if sub is not None:
            values[name] = build_dataclass(sub, raw, f"{where}.{name}", nested)
        elif isinstance(raw, list):
            values[name] = tuple(raw)
        else:
            values[name] = raw
    return kind(**values)
