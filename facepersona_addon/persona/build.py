# SPDX-License-Identifier: GPL-3.0-or-later
"""Engine face data -> a Blender object with shape keys and a UV map."""

from __future__ import annotations

from collections.abc import Sequence

import bpy
import numpy as np

from ..blender_io import mesh as mesh_io
from ..blender_io import shape_keys


def unique_name(collection: bpy.types.bpy_prop_collection, base: str) -> str:
    """``base``, or ``base.001``... : the first name not used in ``collection``."""
    if collection.get(base) is None:
        return base
    index = 1
    while collection.get(f"{base}.{index:03d}") is not None:
        index += 1
    return f"{base}.{index:03d}"


def build_face_object(
    context: bpy.types.Context,
    name: str,
    neutral: np.ndarray,
    faces: np.ndarray,
    uv: np.ndarray,
    names: Sequence[str],
    blendshapes: np.ndarray,
) -> bpy.types.Object:
    """A new object (never an existing one) linked to the active collection.

    Args:
        neutral: (V, 3) meters. faces: (F, 3). uv: (V, 2).
        names: K shape-key names. blendshapes: (K, V, 3) absolute positions.
    """
    object_name = unique_name(bpy.data.objects, name)
    mesh = mesh_io.create_mesh(unique_name(bpy.data.meshes, name), neutral, faces, uv)
    obj = bpy.data.objects.new(object_name, mesh)
    context.collection.objects.link(obj)
    shape_keys.add_shape_keys(obj, names, blendshapes)
    return obj


PERSONA_PROP = "facepersona_template_id"
"""Custom property on persona objects: the template id their topology comes from."""


def masked_dynamic_maps(persona: object) -> dict[str, np.ndarray]:
    """Shape-key name -> ``A_i * Delta_i`` (Hd, Wd, 3) for every stored (non-pruned) dynamic map."""
    names = persona.blendshape_names
    return {names[i]: masked for i, masked in persona.masked_dynamic().items()}


def build_persona_object(
    context: bpy.types.Context, persona: object, name: str = "Persona"
) -> bpy.types.Object:
    """A new object from an ``ml_backend.formats.persona.Persona``: shape keys, UVs, the eq. 2 material."""
    from ..blender_io import dynamic_albedo

    obj = build_face_object(
        context,
        name,
        persona.neutral,
        persona.faces,
        persona.uv,
        persona.blendshape_names,
        persona.blendshapes,
    )
    material = dynamic_albedo.build_material(
        unique_name(bpy.data.materials, f"{obj.name}_skin"),
        obj.data.shape_keys,
        persona.albedo,
        masked_dynamic_maps(persona),
        mesh_io.UV_LAYER_NAME,
        image_prefix=obj.name,
    )
    obj.data.materials.append(material)
    obj[PERSONA_PROP] = persona.template_id
    return obj
