# SPDX-License-Identifier: GPL-3.0-or-later
"""Read what a texture transfer needs from the scene as numpy copies, and write its results back.

Nothing here creates a datablock except :func:`write_uv_layer` (a new layer, never an existing
one), called from the operators' ``finish`` after every check passed.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..blender_io import dynamic_albedo, images
from ..blender_io import mesh as mesh_io

SRGB_COLORSPACE = "sRGB"
UV_SEAM_TOLERANCE = 1e-4
"""A persona's per-loop UVs must agree per vertex to this much (persona UVs have no seams)."""


@dataclass(frozen=True)
class MeshData:
    """A mesh as triangles: ``vertices (V, 3)`` float64 (object frame, the basis shape), ``triangles (F, 3)``
    vertex indices, ``loops (F, 3)`` loop indices, ``polygon (F,)`` polygon of each triangle, plus counts
    that tell whether the mesh changed while a job ran."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    loops: np.ndarray
    polygon: np.ndarray
    num_loops: int
    num_polygons: int

    def unchanged(self, mesh: bpy.types.Mesh) -> bool:
        return (
            len(mesh.vertices) == len(self.vertices)
            and len(mesh.loops) == self.num_loops
            and len(mesh.polygons) == self.num_polygons
        )


def read_mesh(obj: bpy.types.Object) -> MeshData:
    """Triangles of ``obj``'s mesh data (modifiers are not applied)."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    count = len(mesh.loop_triangles)
    triangles = np.empty(count * 3, dtype=np.int32)
    loops = np.empty(count * 3, dtype=np.int32)
    polygon = np.empty(count, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    mesh.loop_triangles.foreach_get("loops", loops)
    mesh.loop_triangles.foreach_get("polygon_index", polygon)
    return MeshData(
        name=obj.name,
        vertices=mesh_io.read_vertices(mesh).astype(np.float64),
        triangles=triangles.reshape(-1, 3).astype(np.int64),
        loops=loops.reshape(-1, 3).astype(np.int64),
        polygon=polygon.astype(np.int64),
        num_loops=len(mesh.loops),
        num_polygons=len(mesh.polygons),
    )


def corner_uv(mesh: bpy.types.Mesh, layer_name: str, loops: np.ndarray) -> np.ndarray:
    """``(F, 3, 2)`` float64 UVs of a layer at the triangle corners ``loops (F, 3)``."""
    layer = mesh.uv_layers[layer_name]
    flat = np.empty(len(mesh.loops) * 2, dtype=np.float32)
    layer.data.foreach_get("uv", flat)
    return flat.reshape(-1, 2)[loops].astype(np.float64)


def active_render_uv(mesh: bpy.types.Mesh) -> str | None:
    """Name of the UV layer used for rendering (None when the mesh has no UV layer)."""
    for layer in mesh.uv_layers:
        if layer.active_render:
            return layer.name
    return mesh.uv_layers[0].name if len(mesh.uv_layers) else None


def unique_uv_name(mesh: bpy.types.Mesh, base: str) -> str:
    if mesh.uv_layers.get(base) is None:
        return base
    index = 1
    while mesh.uv_layers.get(f"{base}.{index:03d}") is not None:
        index += 1
    return f"{base}.{index:03d}"


def write_uv_layer(
    mesh: bpy.types.Mesh, base_name: str, loops: np.ndarray, uv: np.ndarray
) -> tuple[str, int]:
    """A new UV layer (named ``base_name`` or ``base_name.001``...) from per-corner ``uv (F, 3, 2)``.

    Returns its name and how many loops got different UVs from two triangles of one polygon
    (an n-gon cut by a chart seam; 0 for triangle meshes).  Existing layers are untouched and the
    active render layer is kept.
    """
    name = unique_uv_name(mesh, base_name)
    per_loop = np.zeros((len(mesh.loops), 2), dtype=np.float32)
    flat_loops = loops.ravel()
    flat_uv = np.asarray(uv, dtype=np.float32).reshape(-1, 2)
    per_loop[flat_loops] = flat_uv
    conflicts = int((np.abs(per_loop[flat_loops] - flat_uv).max(axis=1) > UV_SEAM_TOLERANCE).sum())
    render = active_render_uv(mesh)
    layer = mesh.uv_layers.new(name=name, do_init=False)
    layer.data.foreach_set("uv", per_loop.ravel())
    if render is not None:
        mesh.uv_layers[render].active_render = True
    mesh.update()
    return layer.name, conflicts


def marked_points(obj: bpy.types.Object, prefix: str) -> dict[str, np.ndarray]:
    """``{group name: (3,) weighted centroid}`` (object frame) of the vertex groups named ``prefix*``."""
    groups = {g.index: g.name for g in obj.vertex_groups if g.name.startswith(prefix)}
    if not groups:
        return {}
    vertices = mesh_io.read_vertices(obj.data).astype(np.float64)
    sums = {index: np.zeros(3) for index in groups}
    weights = dict.fromkeys(groups, 0.0)
    for vertex in obj.data.vertices:
        for element in vertex.groups:
            if element.group in groups and element.weight > 0:
                sums[element.group] += element.weight * vertices[vertex.index]
                weights[element.group] += element.weight
    return {groups[i]: sums[i] / weights[i] for i in groups if weights[i] > 0}


def empty_groups(obj: bpy.types.Object, prefix: str, found: dict[str, np.ndarray]) -> list[str]:
    """Names of ``prefix*`` vertex groups that hold no weighted vertex."""
    return sorted(g.name for g in obj.vertex_groups if g.name.startswith(prefix) and g.name not in found)


def shape_key_names(obj: bpy.types.Object) -> list[str]:
    """The object's shape keys except the reference (Basis) key."""
    keys = obj.data.shape_keys
    if keys is None:
        return []
    return [block.name for block in keys.key_blocks if block != keys.reference_key]


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """The sRGB transfer function inverted (IEC 61966-2-1), for byte textures marked sRGB."""
    values = np.clip(values, 0.0, 1.0)
    return np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)


def image_as_linear(image: bpy.types.Image) -> np.ndarray:
    """``(H, W, 3)`` float32 pixels of an image, rows top-down, sRGB-encoded images decoded to linear."""
    pixels = images.read_image(image)[..., :3]
    if image.colorspace_settings.name == SRGB_COLORSPACE and not image.is_float:
        pixels = srgb_to_linear(pixels).astype(np.float32)
    return pixels


@dataclass(frozen=True)
class BaseColor:
    """The target's own base colour: an ``image (H, W, 3)`` read through UV layer ``uv_layer``, or ``color (3,)``."""

    image: np.ndarray | None
    uv_layer: str | None
    color: np.ndarray | None
    source: str


def _principled(material: bpy.types.Material) -> bpy.types.Node | None:
    if material is None or material.node_tree is None:
        return None
    return next((n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"), None)


def main_slot(obj: bpy.types.Object, mesh_data: MeshData) -> int | None:
    """Index of the material slot used by most triangles (the skin); None when the mesh has no slot."""
    materials = obj.data.materials
    if not len(materials):
        return None
    index = np.empty(len(obj.data.polygons), dtype=np.int32)
    obj.data.polygons.foreach_get("material_index", index)
    counts = np.bincount(np.clip(index[mesh_data.polygon], 0, len(materials) - 1), minlength=len(materials))
    return int(counts.argmax())


def main_material(obj: bpy.types.Object, mesh_data: MeshData) -> bpy.types.Material | None:
    """The material used by most triangles (None when the mesh has none)."""
    slot = main_slot(obj, mesh_data)
    return None if slot is None else obj.data.materials[slot]


def base_color(obj: bpy.types.Object, mesh_data: MeshData) -> BaseColor | None:
    """The target's base colour from its main material's Principled BSDF, when readable."""
    material = main_material(obj, mesh_data)
    bsdf = _principled(material)
    if bsdf is None:
        return None
    socket = bsdf.inputs["Base Color"]
    if not socket.is_linked:
        return BaseColor(
            None, None, np.array(socket.default_value[:3], dtype=np.float32), f"{material.name} colour"
        )
    node = socket.links[0].from_node
    if node.bl_idname != "ShaderNodeTexImage" or node.image is None or not node.image.has_data:
        return None
    vector = node.inputs["Vector"]
    layer = active_render_uv(obj.data)
    if vector.is_linked:
        uv_node = vector.links[0].from_node
        if uv_node.bl_idname != "ShaderNodeUVMap":
            return None
        layer = uv_node.uv_map or layer
    if layer is None or obj.data.uv_layers.get(layer) is None:
        return None
    return BaseColor(image_as_linear(node.image), layer, None, f"{material.name} texture {node.image.name!r}")


@dataclass(frozen=True)
class PersonaMaps:
    """A persona read back from a scene object built by ``facepersona.build_persona``."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    albedo: np.ndarray
    dynamic: dict[str, np.ndarray]
    names: tuple[str, ...]


def persona_material(obj: bpy.types.Object) -> bpy.types.Material | None:
    """The object's dynamic-albedo material (the one holding the static-albedo node)."""
    for material in obj.data.materials:
        tree = material.node_tree if material is not None else None
        if tree is not None and tree.nodes.get(dynamic_albedo.STATIC_NODE) is not None:
            return material
    return None


def read_persona_object(obj: bpy.types.Object, material: bpy.types.Material) -> PersonaMaps:
    """Neutral, triangles, per-vertex UVs and the maps of a built persona object (numpy copies)."""
    mesh_data = read_mesh(obj)
    nodes = material.node_tree.nodes
    uv_name = (
        nodes[dynamic_albedo.UV_NODE].uv_map
        if nodes.get(dynamic_albedo.UV_NODE)
        else active_render_uv(obj.data)
    )
    if uv_name is None or obj.data.uv_layers.get(uv_name) is None:
        from ml_backend.errors import InputError

        raise InputError(
            f"persona object {obj.name!r} has lost its UV layer {uv_name!r}; build the persona again."
        )
    corners = corner_uv(obj.data, uv_name, mesh_data.loops)
    uv = np.zeros((len(mesh_data.vertices), 2))
    uv[mesh_data.triangles.ravel()] = corners.reshape(-1, 2)
    if np.abs(uv[mesh_data.triangles] - corners).max() > UV_SEAM_TOLERANCE:
        from ml_backend.errors import InputError

        raise InputError(
            f"persona object {obj.name!r} has UV seams (edited UVs?); transfer from the persona file instead."
        )
    static = nodes[dynamic_albedo.STATIC_NODE].image
    dynamic = {
        node.name[len(dynamic_albedo.TEXTURE_PREFIX) :]: images.read_image(node.image)[..., :3]
        for node in nodes
        if node.name.startswith(dynamic_albedo.TEXTURE_PREFIX) and node.image is not None
    }
    return PersonaMaps(
        vertices=mesh_data.vertices,
        faces=mesh_data.triangles,
        uv=uv,
        albedo=images.read_image(static)[..., :3],
        dynamic=dynamic,
        names=tuple(shape_key_names(obj)),
    )
