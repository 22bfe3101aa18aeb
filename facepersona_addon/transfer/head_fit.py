# SPDX-License-Identifier: GPL-3.0-or-later
"""How a rig mesh is aligned to the persona, in Blender: marked groups, shared topology, or landmarks.

Order: ``fp_`` vertex groups (the artist's marks) win; then a shared topology; then the
landmark object ``<mesh>_FP_Landmarks`` if the scene has one (468 points the artist may have
moved); else the landmarks are detected on the mesh (``ml_backend.transfer.head_landmarks``)
and written to that object, which is shown in front of the mesh so the fit can be checked
and corrected (move points in Edit Mode, run again; tick Re-detect to start over).  The
artist's mesh itself is never changed here.
"""

from __future__ import annotations

from typing import Any

import bpy
import numpy as np

from . import scene_io

LANDMARKS_SUFFIX = "_FP_Landmarks"
LANDMARK_COUNT = 468
UNSEEN_ATTRIBUTE = "fp_unseen_at"
"""Point attribute of the landmark object: where a landmark no render saw was parked (NaN for
the seen ones), so reading it back leaves it unseen unless the artist moved it."""
MOVED_TOLERANCE = 1e-6
"""How far (object units) a parked landmark must be moved to count as placed by the artist."""


def landmarks_name(target: bpy.types.Object) -> str:
    return f"{target.name}{LANDMARKS_SUFFIX}"


def _to_local(target: bpy.types.Object, world: np.ndarray) -> np.ndarray:
    matrix = np.asarray(target.matrix_world, np.float64)
    inverse = np.linalg.inv(matrix)
    return world @ inverse[:3, :3].T + inverse[:3, 3]


def _to_world(target: bpy.types.Object, local: np.ndarray) -> np.ndarray:
    matrix = np.asarray(target.matrix_world, np.float64)
    return local @ matrix[:3, :3].T + matrix[:3, 3]


def read_landmark_object(target: bpy.types.Object) -> Any | None:
    """The :class:`HeadLandmarks` held by ``<mesh>_FP_Landmarks`` (target's frame), or None."""
    from ml_backend.errors import InputError
    from ml_backend.transfer.head_landmarks import HeadLandmarks

    obj = bpy.data.objects.get(landmarks_name(target))
    if obj is None:
        return None
    if obj.type != "MESH" or len(obj.data.vertices) != LANDMARK_COUNT:
        raise InputError(
            f"{obj.name!r} is not a FacePersona landmark object ({LANDMARK_COUNT} points); rename or delete "
            "it, or tick Re-detect"
        )
    local = np.empty(LANDMARK_COUNT * 3, np.float32)
    obj.data.vertices.foreach_get("co", local)
    local = local.reshape(-1, 3)
    notes = [f"landmarks read from {obj.name!r}"]
    parked = obj.data.attributes.get(UNSEEN_ATTRIBUTE)
    unseen = np.zeros(LANDMARK_COUNT, bool)
    if parked is not None and parked.domain == "POINT" and parked.data_type == "FLOAT_VECTOR":
        at = np.empty(LANDMARK_COUNT * 3, np.float32)
        parked.data.foreach_get("vector", at)
        at = at.reshape(-1, 3)
        unseen = np.isfinite(at).all(axis=1) & (np.abs(local - at).max(axis=1) <= MOVED_TOLERANCE)
        if unseen.any():
            notes.append(
                f"{int(unseen.sum())} landmarks unseen on the surface (move them onto it to use them)"
            )
    world = _to_world(obj, local.astype(np.float64))
    points = np.where(unseen[:, None], np.nan, _to_local(target, world))
    return HeadLandmarks(points, np.where(unseen, 0.0, 1.0), 0.0, (), notes)


def write_landmark_object(context: bpy.types.Context, target: bpy.types.Object, landmarks: Any) -> str:
    """Create or update ``<mesh>_FP_Landmarks`` with the landmarks; unseen ones are parked at the
    mesh's bounding-box center and marked (:data:`UNSEEN_ATTRIBUTE`), so they are read back as
    unseen until the artist moves them.  Returns its name."""
    name = landmarks_name(target)
    seen = np.isfinite(landmarks.points).all(axis=1)
    center = np.asarray(target.bound_box, np.float64).mean(axis=0)
    points = np.where(seen[:, None], landmarks.points, center)
    world = _to_world(target, points).astype(np.float32)
    obj = bpy.data.objects.get(name)
    if obj is None:
        mesh = bpy.data.meshes.new(name)
        mesh.vertices.add(LANDMARK_COUNT)
        obj = bpy.data.objects.new(name, mesh)
        collection = target.users_collection[0] if target.users_collection else context.scene.collection
        collection.objects.link(obj)
    obj.matrix_world = ((1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
    obj.data.vertices.foreach_set("co", world.ravel())
    parked = obj.data.attributes.get(UNSEEN_ATTRIBUTE) or obj.data.attributes.new(
        UNSEEN_ATTRIBUTE, "FLOAT_VECTOR", "POINT"
    )
    parked.data.foreach_set("vector", np.where(seen[:, None], np.nan, world).astype(np.float32).ravel())
    obj.data.update()
    obj.show_in_front = True
    obj["facepersona_landmarks_of"] = target.name
    return obj.name


def detect(target: bpy.types.Object, mesh_data: scene_io.MeshData) -> Any:
    """Landmarks found on ``target`` (rendered in the world frame: Z up, the face toward -Y),
    in the target's object frame."""
    from dataclasses import replace

    from ml_backend.transfer.head_landmarks import find_head_landmarks

    world = _to_world(target, mesh_data.vertices)
    found = find_head_landmarks(world, mesh_data.triangles, name=target.name)
    points = np.where(np.isfinite(found.points), _to_local(target, np.nan_to_num(found.points)), np.nan)
    return replace(found, points=points)


def fit_alignment(
    target: bpy.types.Object,
    mesh_data: scene_io.MeshData,
    persona_vertices: np.ndarray,
    persona_faces: np.ndarray,
    redetect: bool = False,
) -> tuple[Any, list[str], Any | None]:
    """The target -> persona :class:`~ml_backend.transfer.Alignment` (module docstring), notes
    for the report, and the landmarks just detected (to show with :func:`write_landmark_object`
    once the job succeeds; None when none were detected).  Creates nothing in the scene."""
    from ml_backend import template
    from ml_backend.transfer import align
    from ml_backend.transfer.alignment import LANDMARK_PREFIX, align_by_topology
    from ml_backend.transfer.head_alignment import align_detected

    landmarks468 = template.load().landmarks468
    notes: list[str] = []
    marked = scene_io.marked_points(target, LANDMARK_PREFIX)
    empty = scene_io.empty_groups(target, LANDMARK_PREFIX, marked)
    if empty:
        notes.append(f"landmark group(s) without vertices ignored: {', '.join(empty)}")
    if marked:
        return align(mesh_data.vertices, persona_vertices, landmarks468, marked), notes, None
    shared = align_by_topology(mesh_data.vertices, persona_vertices, landmarks468)
    if shared is not None:
        return shared, notes, None
    landmarks = None if redetect else read_landmark_object(target)
    detected = None
    if landmarks is None:
        landmarks = detected = detect(target, mesh_data)
        notes.append(
            f"landmarks detected on {target.name!r} and shown as {landmarks_name(target)!r} "
            "(move any that are wrong, run again)"
        )
    alignment = align_detected(
        landmarks, mesh_data.vertices, mesh_data.triangles, persona_vertices, persona_faces, landmarks468
    )
    return alignment, notes, detected
