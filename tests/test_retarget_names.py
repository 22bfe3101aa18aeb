"""Shape-key name matching across rig naming conventions, presets with gains, and ambiguity reports."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from ml_backend.errors import FormatError, InputError
from ml_backend.model.arkit import ARKIT_52, pascal_case
from ml_backend.retarget import (
    Ambiguity,
    Preset,
    common_prefix,
    load_preset,
    match_channels,
    normalize,
    save_preset,
)

SIDED = re.compile(r"^(.*)(Left|Right)$")


def _sided(name: str, fmt: str) -> str:
    """Rename an ARKit name's Left/Right suffix with ``fmt`` ("{base}_{s}" etc., s = L or R)."""
    match = SIDED.match(name)
    if not match:
        return name
    return fmt.format(base=match.group(1), s=match.group(2)[0], side=match.group(2))


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _cc3_arkit(name: str) -> str:
    """CC3+ ARKit-profile spelling: ``A14_Eye_Blink_Left`` (numbered, Title_Snake, sides spelled out)."""
    words = re.sub(r"(?<!^)(?=[A-Z])", " ", name).split()
    return f"A{ARKIT_52.index(name) + 1:02d}_" + "_".join(w.capitalize() for w in words)


def _check(result, expected: dict[str, tuple[str, float, str]], unmatched_sources, unmatched_targets):
    got = {p.target: (p.source, p.gain, p.rule) for p in result.pairs}
    assert got == expected
    assert set(result.unmatched_sources) == set(unmatched_sources)
    assert set(result.unmatched_targets) == set(unmatched_targets)


def test_arkit_camel_exact_with_extra_visemes():
    targets = [*ARKIT_52, "viseme_aa", "viseme_O"]
    result = match_channels(ARKIT_52, targets)
    _check(result, {n: (n, 1.0, "exact") for n in ARKIT_52}, [], ["viseme_aa", "viseme_O"])
    assert result.warnings == ()
    source, target, gain, rule = result.pairs[0]
    assert (source, target, gain, rule) == ("eyeBlinkLeft", "eyeBlinkLeft", 1.0, "exact")
    np.testing.assert_array_equal(result.matrix()[: len(ARKIT_52)], np.eye(len(ARKIT_52)))


def test_pascal_case_live_link_metahuman():
    targets = [pascal_case(n) for n in ARKIT_52]
    result = match_channels(ARKIT_52, targets)
    _check(result, {pascal_case(n): (n, 1.0, "case") for n in ARKIT_52}, [], [])


def _ict_targets() -> list[str]:
    names = [_sided(n, "{base}_{s}") for n in ARKIT_52 if n not in ("browInnerUp", "cheekPuff")]
    return [*names, "browInnerUp_L", "browInnerUp_R", "cheekPuff_L", "cheekPuff_R"]


def test_raw_underscore_sides_with_split_brow_and_cheek():
    result = match_channels(ARKIT_52, _ict_targets())
    expected = {}
    for name in ARKIT_52:
        if name in ("browInnerUp", "cheekPuff"):
            expected[f"{name}_L"] = (name, 1.0, "split")
            expected[f"{name}_R"] = (name, 1.0, "split")
        elif SIDED.match(name):
            expected[_sided(name, "{base}_{s}")] = (name, 1.0, "normalised")
        else:
            expected[name] = (name, 1.0, "exact")
    _check(result, expected, [], [])


def test_merge_of_split_sources_uses_the_mean():
    result = match_channels(_ict_targets(), ARKIT_52)
    merged = {p.source: p for p in result.pairs if p.rule == "merge"}
    assert {(p.source, p.target, p.gain) for p in merged.values()} == {
        ("browInnerUp_L", "browInnerUp", 0.5),
        ("browInnerUp_R", "browInnerUp", 0.5),
        ("cheekPuff_L", "cheekPuff", 0.5),
        ("cheekPuff_R", "cheekPuff", 0.5),
    }
    assert result.unmatched_sources == () and result.unmatched_targets == ()
    weights = np.zeros((1, len(result.source_names)), np.float32)
    weights[0, result.source_names.index("browInnerUp_L")] = 0.2
    weights[0, result.source_names.index("browInnerUp_R")] = 0.6
    np.testing.assert_allclose(result.apply(weights)["browInnerUp"], [0.4])


CC4 = {
    "eyeBlinkLeft": "Eye_Blink_L", "eyeBlinkRight": "Eye_Blink_R",
    "eyeLookDownLeft": "Eye_L_Look_Down", "eyeLookDownRight": "Eye_R_Look_Down",
    "eyeLookInLeft": "Eye_L_Look_R", "eyeLookInRight": "Eye_R_Look_L",
    "eyeLookOutLeft": "Eye_L_Look_L", "eyeLookOutRight": "Eye_R_Look_R",
    "eyeLookUpLeft": "Eye_L_Look_Up", "eyeLookUpRight": "Eye_R_Look_Up",
    "eyeSquintLeft": "Eye_Squint_L", "eyeSquintRight": "Eye_Squint_R",
    "eyeWideLeft": "Eye_Wide_L", "eyeWideRight": "Eye_Wide_R",
    "jawForward": "Jaw_Forward", "jawLeft": "Jaw_L", "jawRight": "Jaw_R", "jawOpen": "Jaw_Open",
    "mouthClose": "Mouth_Close", "mouthFunnel": "Mouth_Funnel", "mouthPucker": "Mouth_Pucker",
    "mouthLeft": "Mouth_L", "mouthRight": "Mouth_R",
    "mouthSmileLeft": "Mouth_Smile_L", "mouthSmileRight": "Mouth_Smile_R",
    "mouthFrownLeft": "Mouth_Frown_L", "mouthFrownRight": "Mouth_Frown_R",
    "mouthDimpleLeft": "Mouth_Dimple_L", "mouthDimpleRight": "Mouth_Dimple_R",
    "mouthStretchLeft": "Mouth_Stretch_L", "mouthStretchRight": "Mouth_Stretch_R",
    "mouthRollLower": "Mouth_Roll_In_Lower", "mouthRollUpper": "Mouth_Roll_In_Upper",
    "mouthShrugLower": "Mouth_Shrug_Lower", "mouthShrugUpper": "Mouth_Shrug_Upper",
    "mouthPressLeft": "Mouth_Press_L", "mouthPressRight": "Mouth_Press_R",
    "mouthLowerDownLeft": "Mouth_Down_Lower_L", "mouthLowerDownRight": "Mouth_Down_Lower_R",
    "mouthUpperUpLeft": "Mouth_Up_Upper_L", "mouthUpperUpRight": "Mouth_Up_Upper_R",
    "browDownLeft": "Brow_Drop_L", "browDownRight": "Brow_Drop_R",
    "browOuterUpLeft": "Brow_Raise_Outer_L", "browOuterUpRight": "Brow_Raise_Outer_R",
    "cheekSquintLeft": "Cheek_Raise_L", "cheekSquintRight": "Cheek_Raise_R",
    "noseSneerLeft": "Nose_Sneer_L", "noseSneerRight": "Nose_Sneer_R",
    "tongueOut": "Tongue_Out",
}  # fmt: skip
CC4_EXTRA = ["Mouth_Smile_Sharp_L", "Mouth_Smile_Sharp_R", "Ear_Up_L", "Nose_Crease_R"]
CC4_ALIASED = {"eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "mouthRollLower",
               "mouthRollUpper", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
               "mouthUpperUpRight", "browDownLeft", "browDownRight", "browOuterUpLeft", "browOuterUpRight",
               "cheekSquintLeft", "cheekSquintRight"}  # fmt: skip


def _cc4_targets() -> list[str]:
    pairs = ["Brow_Raise_Inner_L", "Brow_Raise_Inner_R", "Cheek_Puff_L", "Cheek_Puff_R"]
    return [*CC4.values(), *pairs, *CC4_EXTRA]


def test_character_creator_4():
    result = match_channels(ARKIT_52, _cc4_targets())
    expected = {t: (s, 1.0, "alias" if s in CC4_ALIASED else "normalised") for s, t in CC4.items()}
    for target in ("Brow_Raise_Inner_L", "Brow_Raise_Inner_R"):
        expected[target] = ("browInnerUp", 1.0, "split")
    for target in ("Cheek_Puff_L", "Cheek_Puff_R"):
        expected[target] = ("cheekPuff", 1.0, "split")
    _check(result, expected, [], CC4_EXTRA)


@pytest.mark.parametrize(
    "rename",
    [
        lambda n: f"blendShape1.{n}",  # glTF / Maya blendShape node
        lambda n: f"Face_Blendshape.{n}",
        lambda n: f"BS_{n}",
        lambda n: f"CharacterMesh:Head|{n}",  # namespaces
        lambda n: _sided(n, "{base}.{s}"),  # Blender .L/.R
        lambda n: _sided(n, "{s}_{base}"),  # L_ prefix
        lambda n: _snake(n),  # snake_case words
        lambda n: _snake(n).upper().replace("_", "-"),  # SCREAMING-KEBAB
        lambda n: _sided(pascal_case(n), "{side}_{base}"),  # Left_EyeBlink
        _cc3_arkit,
        lambda n: "facs_bs_" + _sided(pascal_case(n), "{base}_{s}"),  # Daz-style FACS prefix
        lambda n: f"Head_{n}",  # rig-wide prefix word
        lambda n: f"Genesis8Female__{pascal_case(n)}",  # rig-wide multi-word prefix
        lambda n: _sided(n, "{base}_{s}") + "_BS",  # suffix word
    ],
    ids=[
        "glTF",
        "Face_Blendshape",
        "BS_",
        "namespace",
        "dotLR",
        "L_prefix",
        "snake",
        "kebab",
        "side-word-prefix",
        "CC3-ARKit",
        "facs",
        "Head_",
        "Genesis8Female__",
        "_BS",
    ],
)
def test_convention_variants_all_match(rename):
    targets = [rename(n) for n in ARKIT_52] + ["Basis", "teeth_open"]
    assert len(set(targets)) == len(targets)
    result = match_channels(ARKIT_52, targets)
    got = {p.source: p.target for p in result.pairs}
    assert got == {n: rename(n) for n in ARKIT_52}
    assert {p.rule for p in result.pairs} <= {"normalised", "case", "exact"}
    assert set(result.unmatched_targets) == {"Basis", "teeth_open"}
    assert result.unmatched_sources == ()


def test_mixed_case_rig_with_partial_coverage():
    targets = [
        "EyeBlink_L",
        "eyeblink_r",
        "JAWOPEN",
        "mouth-smile-left",
        "Mouth_Smile_R",
        "tongue",
        "cheekPuff",
    ]
    result = match_channels(ARKIT_52, targets)
    _check(
        result,
        {
            "EyeBlink_L": ("eyeBlinkLeft", 1.0, "normalised"),
            "eyeblink_r": ("eyeBlinkRight", 1.0, "normalised"),
            "JAWOPEN": ("jawOpen", 1.0, "case"),
            "mouth-smile-left": ("mouthSmileLeft", 1.0, "normalised"),
            "Mouth_Smile_R": ("mouthSmileRight", 1.0, "normalised"),
            "cheekPuff": ("cheekPuff", 1.0, "exact"),
        },
        [n for n in ARKIT_52 if n not in {"eyeBlinkLeft", "eyeBlinkRight", "jawOpen", "mouthSmileLeft",
                                          "mouthSmileRight", "cheekPuff"}],
        ["tongue"],
    )  # fmt: skip


def test_vrm_presets():
    vrm1 = match_channels(ARKIT_52, ["blink", "blinkLeft", "blinkRight", "lookUp", "aa", "happy"])
    pairs = {(p.source, p.target, p.gain, p.rule) for p in vrm1.pairs}
    assert pairs == {
        ("eyeBlinkLeft", "blinkLeft", 1.0, "alias"),
        ("eyeBlinkRight", "blinkRight", 1.0, "alias"),
        ("eyeLookUpLeft", "lookUp", 0.5, "merge"),
        ("eyeLookUpRight", "lookUp", 0.5, "merge"),
    }
    assert set(vrm1.unmatched_targets) == {"blink", "aa", "happy"}
    vroid = match_channels(ARKIT_52, ["Fcl_EYE_Close", "Fcl_MTH_A"])
    assert {(p.source, p.target, p.gain) for p in vroid.pairs} == {
        ("eyeBlinkLeft", "Fcl_EYE_Close", 0.5),
        ("eyeBlinkRight", "Fcl_EYE_Close", 0.5),
    }


def test_directional_pairs_are_never_merged():
    result = match_channels(["jawLeft", "jawRight", "mouthLeft", "mouthRight"], ["jaw", "mouth"])
    assert result.pairs == ()


def test_two_targets_with_one_key_are_reported_not_driven():
    result = match_channels(ARKIT_52, ["eyeBlink_L", "Eye_Blink_L", "jawOpen"])
    assert (
        Ambiguity("source", "eyeBlinkLeft", ("eyeBlink_L", "Eye_Blink_L"), "normalised") in result.ambiguities
    )
    assert {p.target for p in result.pairs} == {"jawOpen"}
    assert {"eyeBlink_L", "Eye_Blink_L"} <= set(result.unmatched_targets)
    assert any("several targets" in w and "preset" in w for w in result.warnings)
    assert "eyeBlinkLeft" in result.unmatched_sources


def test_two_sources_for_one_target_are_reported_not_driven():
    result = match_channels(["eyeBlinkLeft", "EyeBlink_L"], ["Eye_Blink_L"])
    assert result.pairs == ()
    assert result.ambiguities == (
        Ambiguity("target", "Eye_Blink_L", ("eyeBlinkLeft", "EyeBlink_L"), "normalised"),
    )


def test_later_rule_cannot_steal_a_matched_target():
    result = match_channels(["jawOpen", "JawOpen"], ["jawOpen"])
    assert [(p.source, p.target, p.rule) for p in result.pairs] == [("jawOpen", "jawOpen", "exact")]
    assert result.unmatched_sources == ("JawOpen",)
    assert any("already driven by 'jawOpen'" in w for w in result.warnings)


def test_duplicate_rig_shape_is_reported():
    result = match_channels(["eyeBlinkLeft"], ["eyeBlinkLeft", "EyeBlink_L"])
    assert result.unmatched_targets == ("EyeBlink_L",)
    assert any("normalises like 'eyeBlinkLeft'" in w for w in result.warnings)


def test_preset_with_gains_overrides_automatic(tmp_path: Path):
    preset_file = tmp_path / "cc4.json"
    preset_file.write_text(
        json.dumps(
            {
                "format": "facepersona.retarget_preset",
                "version": 1,
                "channels": {
                    "jawOpen": [{"target": "Jaw_Open", "gain": 1.5}],
                    "browInnerUp": [{"target": "Brow_Raise_Inner_L", "gain": 0.8}],
                    "mouthSmileLeft": [
                        {"target": "Mouth_Smile_L"},
                        {"target": "mouth_smile_sharp_l", "gain": 0.5},
                    ],
                    "tongueOut": [],
                    "notInMotion": [{"target": "Jaw_Open"}],
                    "mouthClose": [{"target": "NoSuchKey"}],
                },
            }
        )
    )
    result = match_channels(ARKIT_52, _cc4_targets(), preset=preset_file)
    by_target = {p.target: p for p in result.pairs}
    assert (by_target["Jaw_Open"].gain, by_target["Jaw_Open"].rule) == (1.5, "preset")
    assert (by_target["Brow_Raise_Inner_L"].source, by_target["Brow_Raise_Inner_L"].gain) == (
        "browInnerUp",
        0.8,
    )
    assert "Brow_Raise_Inner_R" in result.unmatched_targets  # the preset owns browInnerUp
    assert by_target["Mouth_Smile_Sharp_L"].gain == 0.5 and by_target["Mouth_Smile_L"].rule == "preset"
    assert "Tongue_Out" in result.unmatched_targets and "tongueOut" in result.unmatched_sources
    assert "mouthClose" in result.unmatched_sources and "Mouth_Close" in result.unmatched_targets
    text = "\n".join(result.warnings)
    assert "'notInMotion' is not in the motion" in text and "'NoSuchKey'" in text

    weights = np.zeros((2, 52), np.float32)
    weights[:, ARKIT_52.index("jawOpen")] = [0.2, 0.4]
    weights[:, ARKIT_52.index("mouthSmileLeft")] = [1.0, 0.5]
    curves = result.apply(weights)
    np.testing.assert_allclose(curves["Jaw_Open"], [0.3, 0.6])
    np.testing.assert_allclose(curves["Mouth_Smile_Sharp_L"], [0.5, 0.25])
    matrix = result.matrix()
    assert matrix.shape == (len(_cc4_targets()), 52)
    assert matrix[result.target_names.index("Jaw_Open"), ARKIT_52.index("jawOpen")] == 1.5
    np.testing.assert_allclose(matrix @ weights.T, np.stack([curves.get(t, np.zeros(2)) for t in
                                                             result.target_names]))  # fmt: skip
    report = result.report()
    assert "preset (" in report and "Jaw_Open x1.5" in report and "unmatched sources" in report


def test_preset_round_trip_and_validation(tmp_path: Path):
    preset = Preset.from_dict(
        {
            "format": "facepersona.retarget_preset",
            "version": 1,
            "channels": {"jawOpen": [{"target": "J", "gain": 2}]},
        }
    )
    loaded = load_preset(save_preset(preset, tmp_path / "p.json"))
    assert loaded.channels["jawOpen"][0].target == "J" and loaded.channels["jawOpen"][0].gain == 2.0
    bad = [
        {"format": "other", "version": 1, "channels": {}},
        {"format": "facepersona.retarget_preset", "version": 2, "channels": {}},
        {"format": "facepersona.retarget_preset", "version": 1, "channels": {"a": [{"gain": 1}]}},
        {
            "format": "facepersona.retarget_preset",
            "version": 1,
            "channels": {"a": [{"target": "b", "gain": "x"}]},
        },
        {
            "format": "facepersona.retarget_preset",
            "version": 1,
            "channels": {"a": [{"target": "b", "gian": 1}]},
        },
        {"format": "facepersona.retarget_preset", "version": 1, "channels": {"a": {"target": "b"}}},
    ]
    for data in bad:
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(data))
        with pytest.raises(FormatError):
            load_preset(path)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(FormatError, match="JSON"):
        load_preset(tmp_path / "broken.json")


def test_bad_arguments():
    with pytest.raises(InputError, match="duplicates"):
        match_channels(["a", "a"], ["b"])
    with pytest.raises(InputError):
        match_channels("abc", ["b"])
    result = match_channels(["a"], ["a"])
    with pytest.raises(InputError, match="expected"):
        result.apply(np.zeros((3, 2)))


def test_normalize_keys():
    same = ["eyeBlinkLeft", "eyeBlink_L", "EyeBlinkLeft", "Eye_Blink_L", "eye-blink.L", "blendShape1.eyeBlinkLeft",
            "L_eyeBlink", "left_eye_blink", "eyeBlinkL", "eyeblinkleft", "ns:eyeBlink_L", "EYE_BLINK_LEFT"]  # fmt: skip
    assert {normalize(n).key for n in same} == {"eyeblink|L"}
    assert normalize("jawOpen.001").key != normalize("jawOpen").key
    assert normalize("Mouth_Smile_Sharp_L").key != normalize("mouthSmileLeft").key
    assert normalize("L").key == ""


def test_common_prefix_only_for_non_face_words():
    assert common_prefix(ARKIT_52) == ()
    assert common_prefix(["mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthClose"]) == ()
    assert common_prefix([f"GEO_face_{n}" for n in ARKIT_52] + ["Basis"]) == ("geo", "face")
    assert common_prefix(["Head_jawOpen", "Head_mouthClose"]) == ()  # too few names to tell


def test_vroid_face_clips():
    targets = [
        "Fcl_ALL_Neutral",
        "Fcl_ALL_Joy",
        "Fcl_EYE_Close",
        "Fcl_EYE_Close_L",
        "Fcl_EYE_Close_R",
        "Fcl_MTH_A",
    ]
    result = match_channels(ARKIT_52, targets)
    assert {(p.source, p.target, p.rule) for p in result.pairs} == {
        ("eyeBlinkLeft", "Fcl_EYE_Close_L", "alias"),
        ("eyeBlinkRight", "Fcl_EYE_Close_R", "alias"),
    }
    assert "Fcl_EYE_Close" in result.unmatched_targets


def test_merge_needs_both_free_halves():
    result = match_channels(["cheekPuff_L", "jawOpen"], ["cheekPuff", "jawOpen"])
    assert [(p.source, p.target) for p in result.pairs] == [("jawOpen", "jawOpen")]
    assert any("Left/Right source pair" in w for w in result.warnings)
