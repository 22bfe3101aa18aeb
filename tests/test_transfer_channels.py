"""Dynamic albedo maps per rig shape key: the rig's albedo equals the persona's at retargeted weights
(split, merged (VRM blink), aliased (CC4) and gained channels)."""

from __future__ import annotations

import numpy as np
import pytest

from ml_backend.errors import InputError
from ml_backend.retarget import match_channels
from ml_backend.transfer.channels import maps_for_rig

SOURCES = (
    "browInnerUp",
    "mouthSmileLeft",
    "mouthSmileRight",
    "eyeBlinkLeft",
    "jawOpen",
    "tongueOut",
    "eyeBlinkRight",
)
RIG = ("browInnerUp_L", "browInnerUp_R", "Mouth_Smile_L", "Mouth_Smile_R", "Eye_Blink_L", "Jaw_Open", "Extra")


def maps(names: tuple[str, ...], seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: rng.normal(0, 0.1, (4, 4, 3)).astype(np.float32) for name in names}


def albedo(weights: dict[str, float], per_name: dict[str, np.ndarray]) -> np.ndarray:
    return sum(weights.get(n, 0.0) * m for n, m in per_name.items())


def test_split_alias_and_cc4_names_reproduce_the_persona_albedo() -> None:
    source_maps = maps(SOURCES[:5])
    rig_maps, match = maps_for_rig(source_maps, SOURCES, RIG)
    assert set(rig_maps) == set(RIG) - {"Extra"}
    np.testing.assert_allclose(rig_maps["browInnerUp_L"], 0.5 * source_maps["browInnerUp"], atol=1e-6)
    np.testing.assert_allclose(rig_maps["Mouth_Smile_L"], source_maps["mouthSmileLeft"], atol=1e-6)
    weights = np.random.default_rng(1).random(len(SOURCES)).astype(np.float32)
    rig_weights = {k: float(v[0]) for k, v in match.apply(weights[None]).items()}
    persona = albedo(dict(zip(SOURCES, weights.tolist(), strict=True)), source_maps)
    np.testing.assert_allclose(albedo(rig_weights, rig_maps), persona, atol=1e-5)


def test_merged_sides_add_up_and_gains_divide() -> None:
    source_maps = maps(("eyeBlinkLeft", "eyeBlinkRight", "jawOpen"), seed=2)
    preset = {
        "format": "facepersona.retarget_preset",
        "version": 1,
        "channels": {"jawOpen": [{"target": "Jaw", "gain": 2.0}]},
    }
    rig_maps, match = maps_for_rig(source_maps, SOURCES, ("blink", "Jaw"), preset)
    np.testing.assert_allclose(
        rig_maps["blink"], source_maps["eyeBlinkLeft"] + source_maps["eyeBlinkRight"], atol=1e-6
    )
    np.testing.assert_allclose(rig_maps["Jaw"], source_maps["jawOpen"] / 2.0, atol=1e-6)
    w = {"eyeBlinkLeft": 0.7, "eyeBlinkRight": 0.7, "jawOpen": 0.4}  # merge is exact for equal sides
    rig_weights = {
        k: float(v[0]) for k, v in match.apply(np.array([[w.get(n, 0.0) for n in SOURCES]])).items()
    }
    np.testing.assert_allclose(albedo(rig_weights, rig_maps), albedo(w, source_maps), atol=1e-5)


def test_unmatched_rig_gets_no_maps_and_unknown_maps_are_rejected() -> None:
    rig_maps, match = maps_for_rig(maps(("jawOpen",)), SOURCES, ("Wink", "Smirk"))
    assert rig_maps == {} and not match.pairs
    with pytest.raises(InputError, match="unknown blendshapes"):
        maps_for_rig(maps(("notAShape",)), SOURCES, RIG)


def test_matching_is_the_retarget_matching() -> None:
    _, match = maps_for_rig(maps(("jawOpen",)), SOURCES, RIG)
    assert match == match_channels(SOURCES, RIG)
