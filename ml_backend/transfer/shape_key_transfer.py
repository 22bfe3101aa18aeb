"""``generate_shape_keys``: the persona's ARKit blendshapes as new shape keys on any head mesh.

The target is aligned to the persona (marked ``fp_`` groups, shared topology or detected
landmarks: :mod:`.alignment`, :mod:`.head_alignment`); every key the mesh does not have yet is
carried over by deformation transfer (:mod:`.deformation`), confined to where the target lies
on the persona's face.  Nothing existing is changed: names the mesh already has are skipped and
listed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .alignment import Alignment
from .closest import TriangleMeshQuery
from .deformation import (
    correspond_triangles,
    deformation_gradients,
    direct_displacements,
    solve_displacements,
    target_gradients,
)
from .sampling import Falloff


@dataclass(frozen=True)
class GeneratedKeys:
    """``names (K,)`` the keys made, ``positions (K, V, 3)`` their vertex positions in the target's
    frame, ``skipped`` names the mesh already had, ``region (V,)`` each vertex's face weight in
    [0, 1], and notes for the report."""

    names: tuple[str, ...]
    positions: np.ndarray
    skipped: tuple[str, ...]
    region: np.ndarray
    notes: list[str] = field(default_factory=list)


def generate_shape_keys(
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    alignment: Alignment,
    source_neutral: np.ndarray,
    source_shapes: np.ndarray,
    source_faces: np.ndarray,
    names: tuple[str, ...],
    existing: tuple[str, ...] = (),
    falloff: Falloff | None = None,
) -> GeneratedKeys:
    """Deformation-transfer the persona's ``source_shapes (K, V_s, 3)`` (absolute, over
    ``names``) from ``source_neutral (V_s, 3)`` onto ``target_vertices (V, 3)`` /
    ``target_faces (F, 3)`` through ``alignment`` (target -> persona); ``existing`` names are
    skipped."""
    target_vertices = np.asarray(target_vertices, np.float64)
    target_faces = np.asarray(target_faces, np.int64)
    if len(source_shapes) != len(names):
        raise InputError(f"{len(source_shapes)} blendshapes but {len(names)} names")
    have = set(existing)
    wanted = [i for i, n in enumerate(names) if n not in have]
    skipped = tuple(n for n in names if n in have)
    made = tuple(names[i] for i in wanted)
    if not wanted:
        region = np.zeros(len(target_vertices))
        return GeneratedKeys((), np.zeros((0, *target_vertices.shape)), skipped, region)
    shapes = np.asarray(source_shapes, np.float64)[wanted]
    persona = TriangleMeshQuery(source_neutral, source_faces)
    correspondence = correspond_triangles(target_vertices, target_faces, alignment, persona, falloff)
    region = np.zeros(len(target_vertices))
    np.maximum.at(region, target_faces.ravel(), np.repeat(correspondence.weight, 3))
    gradients = target_gradients(
        deformation_gradients(source_neutral, shapes, source_faces), correspondence, alignment
    )
    anchor = direct_displacements(
        target_vertices, target_faces, alignment, persona, shapes, wanted=region > 0
    )
    displacement = solve_displacements(
        target_vertices, target_faces, gradients, correspondence.weight, anchor * region[None, :, None]
    )
    notes = []
    if not region.any():
        notes.append("no part of the mesh lies on the persona's face: the keys are the rest shape")
    return GeneratedKeys(made, target_vertices[None] + displacement, skipped, region, notes)
