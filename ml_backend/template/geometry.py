"""Assemble the template's neutral geometry: skin, two eyeballs, mouth cavity and tongue.

Vertex and face ranges follow :data:`PART_ORDER`; ``vertex_part (V,)`` / ``face_part (F,)``
label them with :data:`SKIN`, :data:`EYEBALL`, :data:`MOUTH_INTERIOR`.  The mirror map covers
every vertex (the left eyeball mirrors onto the right one).  Build time only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .labels import EYEBALL, MOUTH_INTERIOR, SKIN
from .mediapipe_geometry import CanonicalMesh
from .parts import (
    EYE_UV_CENTER_LEFT,
    EYE_UV_CENTER_RIGHT,
    Cavity,
    Part,
    eye_center,
    eyeball,
    mouth_cavity,
    tongue,
)
from .skin import Skin, build_skin, symmetrize

EYE_SIDES = ("L", "R")
"""Eye order everywhere: the subject's left eye first."""


@dataclass(frozen=True)
class TemplateGeometry:
    """Neutral geometry and the bookkeeping the rig needs.

    ``positions (V, 3)`` meters; ``uv (V, 2)``; ``faces (F, 3)``; ``mirror (V,)``;
    ``vertex_part (V,)`` / ``face_part (F,)`` uint8; ``eye_centers (2, 3)`` meters (L, R);
    ``eye_vertices[side]`` / ``tongue_vertices`` / ``cavity_vertices`` global index ranges;
    ``cavity`` the cavity's source/depth/lower tables (local to ``cavity_vertices``).
    """

    skin: Skin
    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    mirror: np.ndarray
    vertex_part: np.ndarray
    face_part: np.ndarray
    eye_centers: np.ndarray
    eye_vertices: dict[str, np.ndarray]
    cavity_vertices: np.ndarray
    tongue_vertices: np.ndarray
    cavity: Cavity


def build_geometry(canonical: CanonicalMesh, connections: dict[str, list[list[int]]]) -> TemplateGeometry:
    """Skin (see :mod:`.skin`) plus parts (see :mod:`.parts`), exactly mirror-symmetric."""
    skin = build_skin(canonical, connections)
    centers = {}
    for side in EYE_SIDES:
        loop = np.concatenate([skin.lids[(side, "upper")], skin.lids[(side, "lower")][1:-1]])
        centers[side] = eye_center(skin.positions[loop])
    flip = np.array([-1.0, 1.0, 1.0])
    centers["L"] = 0.5 * (centers["L"] + centers["R"] * flip)
    centers["R"] = centers["L"] * flip
    eyes = {"L": eyeball(centers["L"], EYE_UV_CENTER_LEFT), "R": eyeball(centers["R"], EYE_UV_CENTER_RIGHT)}
    cavity = mouth_cavity(skin.positions, skin.inner_lip_upper, skin.inner_lip_lower, skin.mirror)
    tongue_part = tongue(skin.inner_lip_upper, skin.inner_lip_lower, skin.positions)

    positions = [skin.positions]
    uv = [skin.uv]
    faces = [skin.faces]
    vertex_part = [np.full(len(skin.positions), SKIN)]
    face_part = [np.full(len(skin.faces), SKIN)]
    offset = len(skin.positions)
    ranges: dict[str, np.ndarray] = {}

    def append(name: str, part: Part, label: int) -> None:
        nonlocal offset
        positions.append(part.positions)
        uv.append(part.uv)
        faces.append(part.faces + offset)
        vertex_part.append(np.full(len(part.positions), label))
        face_part.append(np.full(len(part.faces), label))
        ranges[name] = np.arange(offset, offset + len(part.positions))
        offset += len(part.positions)

    append("eye_L", eyes["L"], EYEBALL)
    append("eye_R", eyes["R"], EYEBALL)
    append("cavity", cavity.part, MOUTH_INTERIOR)
    append("tongue", tongue_part, MOUTH_INTERIOR)
    mirror = np.concatenate(
        [
            skin.mirror,
            ranges["eye_R"][eyes["L"].mirror_local],
            ranges["eye_L"][eyes["R"].mirror_local],
            ranges["cavity"][cavity.part.mirror_local],
            ranges["tongue"][tongue_part.mirror_local],
        ]
    )
    all_positions = symmetrize(np.concatenate(positions), mirror)
    return TemplateGeometry(
        skin=skin,
        positions=all_positions,
        uv=np.concatenate(uv),
        faces=np.concatenate(faces),
        mirror=mirror,
        vertex_part=np.concatenate(vertex_part).astype(np.uint8),
        face_part=np.concatenate(face_part).astype(np.uint8),
        eye_centers=np.stack([centers["L"], centers["R"]]),
        eye_vertices={"L": ranges["eye_L"], "R": ranges["eye_R"]},
        cavity_vertices=ranges["cavity"],
        tongue_vertices=ranges["tongue"],
        cavity=cavity,
    )
