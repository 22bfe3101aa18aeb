# SPDX-License-Identifier: GPL-3.0-or-later
"""The paper's eq. 2 inside Blender: static albedo plus shape-key-driven dynamic albedo maps.

    R = R_static + sum_i w_i * (A_i Delta_i^R)

Each stored dynamic map (already multiplied by its attention mask A_i) is an
Image Texture node; a chain of Mix (Add) nodes adds ``w_i * map_i`` where the
Mix factor is driven by shape key ``i``'s value.  The maps hold the persona's own
values, sRGB-encoded reflectance (the frames' and the template's colours), so eq. 2 adds them
as the persona does; a Gamma node (:data:`SRGB_GAMMA`) then decodes the sum to the linear
reflectance the BSDF expects.  Every generated node name starts with :data:`NODE_PREFIX` so the
rig can be found and rebuilt.
"""

from __future__ import annotations

from collections.abc import Sequence

import bpy
import numpy as np

from . import drivers, images

NODE_PREFIX = "fp_"
MIX_PREFIX = NODE_PREFIX + "dyn_mix:"
TEXTURE_PREFIX = NODE_PREFIX + "dyn_tex:"
STATIC_NODE = NODE_PREFIX + "albedo_static"
UV_NODE = NODE_PREFIX + "uv"
DECODE_NODE = NODE_PREFIX + "srgb_to_linear"
SRGB_GAMMA = 2.2
"""The sRGB transfer curve as a power law (within 0.004 of IEC 61966-2-1 above 0.05)."""
COLUMN_SPACING = 220.0
ROW_SPACING = 260.0
SKIN_ROUGHNESS = 0.55


def socket(sockets: bpy.types.bpy_prop_collection, identifier: str) -> bpy.types.NodeSocket:
    """A node socket by its identifier (names repeat across a Mix node's data types)."""
    return next(s for s in sockets if s.identifier == identifier)


def mix_node_name(shape_name: str) -> str:
    return MIX_PREFIX + shape_name


def build_material(
    name: str,
    key: bpy.types.Key,
    albedo: np.ndarray,
    dynamic: dict[str, np.ndarray],
    uv_layer: str,
    image_prefix: str,
) -> bpy.types.Material:
    """A new material with the static albedo and one driven dynamic map per entry of ``dynamic``.

    Args:
        albedo: (H, W, 3) static albedo in [0, 1], rows top-down.
        dynamic: shape-key name -> (h, w, 3) signed, mask-multiplied correction.
        uv_layer: the UV layer the textures are sampled with.
        image_prefix: prefix of the new images' names.
    """
    material = bpy.data.materials.new(name)
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(n for n in nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = SKIN_ROUGHNESS

    uv = nodes.new("ShaderNodeUVMap")
    uv.name = UV_NODE
    uv.uv_map = uv_layer
    uv.location = (-3 * COLUMN_SPACING, 0)

    static = nodes.new("ShaderNodeTexImage")
    static.name = STATIC_NODE
    static.label = "Static albedo"
    static.image = images.create_float_image(f"{image_prefix}_albedo", albedo, images.COLOR_LINEAR)
    static.extension = "EXTEND"
    static.location = (-2 * COLUMN_SPACING, 0)
    links.new(uv.outputs["UV"], static.inputs["Vector"])
    accumulated = static.outputs["Color"]

    for row, (shape_name, correction) in enumerate(dynamic.items(), start=1):
        texture = nodes.new("ShaderNodeTexImage")
        texture.name = TEXTURE_PREFIX + shape_name
        texture.label = f"Δ {shape_name}"
        texture.image = images.create_float_image(
            f"{image_prefix}_dyn_{shape_name}", correction, images.COLOR_DATA
        )
        texture.extension = "EXTEND"
        texture.location = (-2 * COLUMN_SPACING, -row * ROW_SPACING)
        links.new(uv.outputs["UV"], texture.inputs["Vector"])

        mix = nodes.new("ShaderNodeMix")
        mix.name = mix_node_name(shape_name)
        mix.label = shape_name
        mix.data_type = "RGBA"
        mix.blend_type = "ADD"
        mix.clamp_factor = True
        mix.clamp_result = False
        mix.location = (row * COLUMN_SPACING * 0.5 - COLUMN_SPACING, -row * ROW_SPACING * 0.5)
        links.new(accumulated, socket(mix.inputs, "A_Color"))
        links.new(texture.outputs["Color"], socket(mix.inputs, "B_Color"))
        drivers.drive_from_shape_key(socket(mix.inputs, "Factor_Float"), "default_value", key, shape_name)
        accumulated = socket(mix.outputs, "Result_Color")

    decode = nodes.new("ShaderNodeGamma")
    decode.name = DECODE_NODE
    decode.label = "sRGB to linear"
    decode.inputs["Gamma"].default_value = SRGB_GAMMA
    decode.location = ((len(dynamic) + 1) * COLUMN_SPACING * 0.5, -ROW_SPACING)
    links.new(accumulated, decode.inputs["Color"])
    links.new(decode.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.location = ((len(dynamic) + 2) * COLUMN_SPACING * 0.5, 0)
    output = next(n for n in nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    output.location = (bsdf.location.x + 2 * COLUMN_SPACING, 0)
    nodes.active = static  # Workbench's texture colour mode and texture painting show the static albedo
    return material


def dynamic_shape_names(material: bpy.types.Material) -> Sequence[str]:
    """Names of the shape keys that drive dynamic albedo maps in ``material``."""
    return [n.name[len(MIX_PREFIX) :] for n in material.node_tree.nodes if n.name.startswith(MIX_PREFIX)]
