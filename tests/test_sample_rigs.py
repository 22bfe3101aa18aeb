"""Retarget onto every sample rig through the installed extension: the expected keys move, nothing else."""

from __future__ import annotations

import json

import bpy
import numpy as np
import pytest

from facepersona_addon.animation.motion_io import shape_key_names
from facepersona_addon.blender_io import actions, drivers
from ml_backend.formats import motion as motion_format
from ml_backend.model.arkit import ARKIT_52

from conftest import REPO

pytestmark = pytest.mark.blender

RIGS = json.loads((REPO / "sample_rigs" / "sample_rigs.json").read_text())
FPS = 24.0


def take(frames: int = 10) -> motion_format.Motion:
    rng = np.random.default_rng(7)
    zeros = np.zeros((frames, 3), np.float32)
    weights = rng.random((frames, len(ARKIT_52))).astype(np.float32)
    return motion_format.Motion(ARKIT_52, weights, zeros, zeros, np.zeros((frames, 27), np.float32), FPS)


@pytest.mark.parametrize("rig_name", sorted(RIGS))
def test_retarget_matches_every_arkit_key_of_the_rig(
    rig_name: str, installed_extension: str, tmp_path
) -> None:
    spec = RIGS[rig_name]
    bpy.ops.wm.open_mainfile(filepath=str(REPO / "sample_rigs" / f"{rig_name}.blend"))
    obj = bpy.data.objects[spec["object"]]
    names_before = shape_key_names(obj)
    assert set(names_before) == set(spec["keys"])
    motion = take()
    path = tmp_path / "take.npz"
    motion_format.save(motion, path)
    result = bpy.ops.facepersona.apply_motion(
        filepath=str(path), target_name=obj.name, head_bone=spec["head_bone"] or ""
    )
    assert result == {"FINISHED"}
    anim = obj.data.shape_keys.animation_data
    channelbag = anim.action.layers[0].strips[0].channelbag(anim.action_slot)
    keyed = {f.data_path for f in channelbag.fcurves}
    expected = {drivers.shape_key_path(k) for k, sources in spec["keys"].items() if sources}
    assert keyed == expected
    frames = np.arange(1, 11, dtype=np.float32)
    column = {n: i for i, n in enumerate(ARKIT_52)}
    for key, sources in spec["keys"].items():
        if not sources:
            continue
        got = actions.sample_fcurves(anim.action, anim.action_slot, [drivers.shape_key_path(key)], frames)[
            :, 0
        ]
        np.testing.assert_allclose(got, motion.weights[:, column[sources[0]]], atol=1e-5, err_msg=key)
    assert shape_key_names(obj) == names_before
