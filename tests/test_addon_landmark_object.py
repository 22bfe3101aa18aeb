"""The landmark object `<mesh>_FP_Landmarks`: landmarks no render saw stay unseen when read back."""

from __future__ import annotations

import bpy
import numpy as np

from facepersona_addon.transfer import head_fit
from ml_backend.transfer.head_landmarks import HeadLandmarks

UNSEEN = (13, 14, 157, 158, 159, 312, 317, 385, 386)
"""Inner lips and upper lids: what a closed-mouth, closed-eye head hides from the renders."""


def _target() -> bpy.types.Object:
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.3, 0.0, 1.5))
    target = bpy.context.object
    target.name = "Head"
    return target


def _landmarks() -> HeadLandmarks:
    points = np.random.default_rng(0).uniform(-0.08, 0.08, (468, 3))
    points[list(UNSEEN)] = np.nan
    confidence = np.where(np.isfinite(points[:, 0]), 0.9, 0.0)
    return HeadLandmarks(points, confidence, 0.0, (0.0,), [])


def test_unseen_landmarks_are_read_back_unseen_until_moved(empty_scene) -> None:
    target = _target()
    written = _landmarks()
    name = head_fit.write_landmark_object(bpy.context, target, written)
    read = head_fit.read_landmark_object(target)
    assert np.flatnonzero(~read.found).tolist() == sorted(UNSEEN)
    assert int(read.found.sum()) == 468 - len(UNSEEN)
    seen = np.isfinite(written.points[:, 0])
    np.testing.assert_allclose(read.points[seen], written.points[seen], atol=1e-5)
    assert any("9 landmarks unseen" in note for note in read.notes)
    # The artist drags one hidden lid point onto the surface: it counts from then on.
    obj = bpy.data.objects[name]
    obj.data.vertices[158].co.z += 0.01
    again = head_fit.read_landmark_object(target)
    assert again.found[158] and int(again.found.sum()) == 468 - len(UNSEEN) + 1
    # Parked points sit at the mesh's center, not at its origin.
    parked = np.array(obj.data.vertices[13].co)
    np.testing.assert_allclose(parked, [0.3, 0.0, 1.5], atol=1e-5)
