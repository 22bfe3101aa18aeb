# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: carry a persona's static and dynamic albedo onto any rig; make a UV atlas with xatlas.

Both run their engine work in the background when invoked from the UI (:mod:`.jobs`), and
check every input before the first datablock is created.  Nothing of the artist's is replaced:
UV layers are added, the material goes into a new slot and is assigned to the face's polygons
only when "Replace Material" is ticked (or the mesh had no material at all).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import bpy
import numpy as np

from ..blender_io import dynamic_albedo
from ..jobs import BackgroundJobOperator, Job, ThreadJob
from ..persona.build import unique_name
from ..reporting import lookup
from . import head_fit, scene_io

ATLAS_LAYER_NAME = "FacePersonaAtlas"
UV_MODES = (
    ("AUTO", "Automatic", "The active render UV layer; a new xatlas atlas when the mesh has none"),
    ("ACTIVE", "Active Render Layer", "The UV layer marked for rendering (it must not overlap)"),
    (
        "NEW_ATLAS",
        "New UV Atlas",
        "A new non-overlapping UV layer made with xatlas (existing layers are kept)",
    ),
)
DEFAULT_TEXTURE_SIZE = 512
ATLAS_DEFAULT_SIZE = 1024


def _mesh_object(context: bpy.types.Context, name: str, role: str) -> bpy.types.Object:
    from ml_backend.errors import InputError

    obj = lookup(bpy.data.objects, name, f"{role} object") if name else context.active_object
    if obj is None:
        raise InputError(f"no {role.lower()}: select a mesh object or pick it in the Retarget panel")
    if obj.type != "MESH":
        raise InputError(f"{role} {obj.name!r} is a {obj.type.lower()}, not a mesh; pick the face mesh")
    return obj


@dataclass(frozen=True)
class _Source:
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    albedo: np.ndarray
    dynamic: dict[str, np.ndarray]
    names: tuple[str, ...]
    label: str


def _read_source(
    context: bpy.types.Context, persona_path: str, source_name: str, target: bpy.types.Object
) -> _Source:
    from ml_backend.errors import InputError

    if persona_path:
        from ml_backend.formats import persona as persona_format
        from ml_backend.transfer import SourceSurface

        persona = persona_format.load(bpy.path.abspath(persona_path))
        surface = SourceSurface.from_persona(persona)
        return _Source(
            np.asarray(surface.vertices, np.float64),
            np.asarray(surface.faces, np.int64),
            np.asarray(surface.uv, np.float64),
            np.asarray(surface.albedo, np.float32),
            dict(surface.dynamic),
            persona.blendshape_names,
            f"persona file {bpy.path.basename(persona_path)!r}",
        )
    if not source_name:
        raise InputError("no persona: pick the persona object as Source, or a persona file")
    source = _mesh_object(context, source_name, "Source")
    if source == target:
        raise InputError("source and target are the same object; pick the rig to carry the albedo onto")
    material = scene_io.persona_material(source)
    if material is None:
        raise InputError(
            f"{source.name!r} has no FacePersona albedo material; pick an object made by Build Persona, "
            "or set a persona file"
        )
    maps = scene_io.read_persona_object(source, material)
    return _Source(
        maps.vertices, maps.faces, maps.uv, maps.albedo, maps.dynamic, maps.names, repr(source.name)
    )


def _target_uv(
    target: bpy.types.Object, mesh_data: scene_io.MeshData, uv_mode: str, warnings: list[str]
) -> tuple[str | None, np.ndarray | None]:
    """The UV layer to write into and its corner UVs ``(F, 3, 2)``; corners None when a new atlas
    is to be made (checked: the mesh is manifold)."""
    from ml_backend.errors import InputError
    from ml_backend.transfer import check_existing_uv
    from ml_backend.transfer.mesh_checks import non_manifold_edge_count, require_manifold

    mesh = target.data
    layer = scene_io.active_render_uv(mesh)
    if uv_mode == "ACTIVE" and layer is None:
        raise InputError(f"{target.name!r} has no UV layer; choose UV 'New UV Atlas' (or 'Automatic')")
    if uv_mode == "NEW_ATLAS" or layer is None:
        require_manifold(mesh_data.triangles, target.name)
        return layer, None
    corners = scene_io.corner_uv(mesh, layer, mesh_data.loops)
    check_existing_uv(corners, layer)
    if len(mesh.uv_layers) > 1:
        warnings.append(
            f"{target.name!r} has {len(mesh.uv_layers)} UV layers; using the active render one, {layer!r}"
        )
    bad = non_manifold_edge_count(mesh_data.triangles)
    if bad:
        warnings.append(f"{target.name!r} has {bad} non-manifold edge(s); transferred anyway")
    return layer, corners


def _background(target: bpy.types.Object, mesh_data: scene_io.MeshData, base: Any) -> Any:
    """What the target keeps outside the face: its base-colour image (through its UVs) or colour."""
    from ml_backend.transfer import Background

    if base is None:
        return None
    if base.image is not None:
        return Background(
            image=base.image, corner_uv=scene_io.corner_uv(target.data, base.uv_layer, mesh_data.loops)
        )
    return Background(color=base.color)


@dataclass(frozen=True)
class _Outcome:
    atlas: Any
    result: Any


class FACEPERSONA_OT_transfer_albedo(BackgroundJobOperator, bpy.types.Operator):
    """Carry the persona's static and dynamic albedo onto the target rig: new maps in the target's UV space and a shape-key-driven material in a new slot"""

    bl_idname = "facepersona.transfer_albedo"
    bl_label = "Transfer Albedo"
    bl_options = {"REGISTER", "UNDO"}

    source_name: bpy.props.StringProperty(name="Source", description="Persona object built by Build Persona")  # type: ignore[valid-type]
    persona_path: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Persona File",
        description="Read the persona from this file instead of the source object",
        subtype="FILE_PATH",
    )
    target_name: bpy.props.StringProperty(name="Target", description="Rig mesh (default: the active object)")  # type: ignore[valid-type]
    preset_path: bpy.props.StringProperty(name="Mapping Preset", subtype="FILE_PATH")  # type: ignore[valid-type]
    uv_mode: bpy.props.EnumProperty(name="UV", items=UV_MODES, default="AUTO")  # type: ignore[valid-type]
    resolution: bpy.props.IntProperty(name="Texture Size", default=DEFAULT_TEXTURE_SIZE, min=64, max=4096)  # type: ignore[valid-type]
    padding: bpy.props.IntProperty(name="Atlas Padding", default=4, min=0, max=32, subtype="PIXEL")  # type: ignore[valid-type]
    replace_material: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Replace Material",
        description="Assign the new material to the face's polygons that use the mesh's main (skin) material "
        "(otherwise it is only added as a new slot)",
        default=False,
    )
    inner_m: bpy.props.FloatProperty(name="Full Within", default=0.004, min=0.0, subtype="DISTANCE")  # type: ignore[valid-type]
    outer_m: bpy.props.FloatProperty(name="Fade Out At", default=0.012, min=0.0001, subtype="DISTANCE")  # type: ignore[valid-type]
    border_m: bpy.props.FloatProperty(name="Border Fade", default=0.012, min=0.0, subtype="DISTANCE")  # type: ignore[valid-type]
    redetect: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Re-detect",
        description="Find the face's landmarks on the target again instead of reading its landmark object",
        default=False,
    )

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend import template
        from ml_backend.errors import InputError
        from ml_backend.progress import sub_progress
        from ml_backend.transfer import (
            Falloff,
            SourceSurface,
            TargetSurface,
            generate_atlas,
            transfer_textures,
        )
        from ml_backend.transfer.channels import maps_for_rig

        target = _mesh_object(context, self.target_name, "Target")
        source = _read_source(context, self.persona_path, self.source_name, target)
        falloff = Falloff(self.inner_m, self.outer_m, self.border_m)
        mesh_data = scene_io.read_mesh(target)
        warnings: list[str] = []
        layer, corners = _target_uv(target, mesh_data, self.uv_mode, warnings)
        make_atlas = corners is None
        face = template.load()
        if len(source.vertices) != len(face.neutral):
            raise InputError(
                f"the persona has {len(source.vertices)} vertices, the template {len(face.neutral)}; "
                "transfer needs a persona on the shipped template (rebuild it)"
            )
        alignment, notes, detected = head_fit.fit_alignment(
            target, mesh_data, source.vertices, source.faces, self.redetect
        )
        warnings.extend([*notes, *alignment.warnings])
        keys = scene_io.shape_key_names(target)
        rig_maps: dict[str, np.ndarray] = {}
        if keys:
            rig_maps, match = maps_for_rig(source.dynamic, source.names, keys, self.preset_path or None)
            warnings.extend(match.warnings)
        elif source.dynamic:
            warnings.append(f"{target.name!r} has no shape keys: only the static albedo is carried over")
        base = scene_io.base_color(target, mesh_data)
        background = _background(target, mesh_data, base)
        surface = SourceSurface(source.vertices, source.faces, source.uv, source.albedo, rig_maps)
        resolution, padding = int(self.resolution), int(self.padding)

        def work(progress: Callable[[float, str], None], cancel: threading.Event) -> _Outcome:
            atlas = None
            target_uv = corners
            transfer_progress = progress
            if make_atlas:
                atlas = generate_atlas(
                    mesh_data.vertices,
                    mesh_data.triangles,
                    resolution,
                    padding,
                    mesh_data.name,
                    sub_progress(progress, 0.0, 0.6),
                    cancel,
                )
                target_uv = atlas.corner_uv
                transfer_progress = sub_progress(progress, 0.6, 1.0)
            result = transfer_textures(
                surface,
                TargetSurface(mesh_data.vertices, mesh_data.triangles, target_uv),
                alignment.point_map,
                resolution,
                background,
                falloff,
                progress=transfer_progress,
                cancel=cancel,
                vertex_correspondence=alignment.correspondence,
            )
            return _Outcome(atlas, result)

        self._plan = {
            "mesh_data": mesh_data,
            "layer": layer,
            "warnings": warnings,
            "alignment": f"{alignment.method}, {alignment.num_points} points, RMS {alignment.rms_m * 1000:.2f} mm",
            "source": source.label,
            "background": base.source if base is not None else "neutral skin tone",
            "skin_slot": scene_io.main_slot(target, mesh_data),
            "detected": detected,
        }
        return ThreadJob("Transfer albedo", work, abandon_on_cancel=True)

    def finish(self, context: bpy.types.Context, outcome: _Outcome) -> list[str]:
        from ml_backend.errors import InputError

        plan = self._plan
        mesh_data: scene_io.MeshData = plan["mesh_data"]
        target = _mesh_object(context, mesh_data.name, "Target")
        mesh = target.data
        if not mesh_data.unchanged(mesh):
            raise InputError(f"{target.name!r} was edited while the transfer ran; run it again")
        warnings = list(plan["warnings"])
        if plan["detected"] is not None:
            head_fit.write_landmark_object(context, target, plan["detected"])
        layer = plan["layer"]
        if outcome.atlas is not None:
            layer, conflicts = scene_io.write_uv_layer(
                mesh, ATLAS_LAYER_NAME, mesh_data.loops, outcome.atlas.corner_uv
            )
            if conflicts:
                warnings.append(
                    f"{conflicts} n-gon corner(s) straddle UV charts; triangulate the mesh for exact UVs"
                )
        result = outcome.result
        material = dynamic_albedo.build_material(
            unique_name(bpy.data.materials, f"{target.name}_persona_skin"),
            mesh.shape_keys,
            result.albedo,
            result.dynamic,
            layer,
            image_prefix=f"{target.name}_persona",
        )
        slot = len(mesh.materials)
        mesh.materials.append(material)
        if slot and self.replace_material:
            polygon_weight = np.zeros(len(mesh.polygons), dtype=np.float32)
            np.maximum.at(polygon_weight, mesh_data.polygon, result.face_weight)
            index = np.empty(len(mesh.polygons), dtype=np.int32)
            mesh.polygons.foreach_get("material_index", index)
            index[(polygon_weight > 0) & (index == plan["skin_slot"])] = slot  # eyes, teeth... keep theirs
            mesh.polygons.foreach_set("material_index", index)
            mesh.update()
        elif slot:
            warnings.append(
                f"added material {material.name!r} in slot {slot + 1}; the mesh keeps its own material "
                "(tick Replace Material, or assign the slot in Edit Mode)"
            )
        self.report(
            {"INFO"},
            f"Transferred albedo from {plan['source']} to {target.name!r} on UV layer {layer!r}: "
            f"{len(result.dynamic)} driven dynamic maps; aligned by {plan['alignment']}; "
            f"outside the face: {plan['background']}",
        )
        return warnings


class FACEPERSONA_OT_generate_uv_atlas(BackgroundJobOperator, bpy.types.Operator):
    """Make a new non-overlapping UV layer with xatlas, charts packed for the texture size (existing layers are kept)"""

    bl_idname = "facepersona.generate_uv_atlas"
    bl_label = "New UV Atlas"
    bl_options = {"REGISTER", "UNDO"}

    target_name: bpy.props.StringProperty(name="Target", description="Mesh (default: the active object)")  # type: ignore[valid-type]
    resolution: bpy.props.IntProperty(name="Texture Size", default=ATLAS_DEFAULT_SIZE, min=64, max=8192)  # type: ignore[valid-type]
    padding: bpy.props.IntProperty(name="Padding", default=4, min=0, max=32, subtype="PIXEL")  # type: ignore[valid-type]
    layer_name: bpy.props.StringProperty(name="UV Layer", default=ATLAS_LAYER_NAME)  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.errors import InputError
        from ml_backend.transfer import generate_atlas
        from ml_backend.transfer.mesh_checks import require_manifold

        target = _mesh_object(context, self.target_name, "Target")
        if not self.layer_name.strip():
            raise InputError("the UV layer name is empty; type a name such as FacePersonaAtlas")
        mesh_data = scene_io.read_mesh(target)
        require_manifold(mesh_data.triangles, target.name)
        resolution, padding = int(self.resolution), int(self.padding)

        def work(progress: Callable[[float, str], None], cancel: threading.Event) -> Any:
            return generate_atlas(
                mesh_data.vertices, mesh_data.triangles, resolution, padding, mesh_data.name, progress, cancel
            )

        self._plan = mesh_data
        return ThreadJob("UV atlas", work, abandon_on_cancel=True)

    def finish(self, context: bpy.types.Context, atlas: Any) -> list[str]:
        from ml_backend.errors import InputError

        mesh_data: scene_io.MeshData = self._plan
        target = _mesh_object(context, mesh_data.name, "Target")
        if not mesh_data.unchanged(target.data):
            raise InputError(f"{target.name!r} was edited while xatlas ran; run it again")
        name, conflicts = scene_io.write_uv_layer(
            target.data, self.layer_name.strip(), mesh_data.loops, atlas.corner_uv
        )
        self.report(
            {"INFO"},
            f"Added UV layer {name!r} to {target.name!r}: {atlas.chart_count} charts, "
            f"{atlas.utilization * 100:.0f}% of the atlas used",
        )
        return (
            [f"{conflicts} n-gon corner(s) straddle UV charts; triangulate for exact UVs"]
            if conflicts
            else []
        )


CARRY_DESCRIPTION = "Also carry the persona's static and dynamic albedo onto the target (Transfer Albedo)"


class FacePersonaTransferPropertyGroup(bpy.types.PropertyGroup):
    """Panel settings of the albedo transfer, on ``Scene.facepersona_transfer``."""

    carry_albedo: bpy.props.BoolProperty(name="Carry Albedo", description=CARRY_DESCRIPTION, default=False)  # type: ignore[valid-type]
    uv_mode: bpy.props.EnumProperty(name="UV", items=UV_MODES, default="AUTO")  # type: ignore[valid-type]
    resolution: bpy.props.IntProperty(name="Texture Size", default=DEFAULT_TEXTURE_SIZE, min=64, max=4096)  # type: ignore[valid-type]
    replace_material: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Replace Material",
        description="Assign the new material to the face's polygons (otherwise it is only added as a new slot)",
        default=False,
    )

    @classmethod
    def register(cls) -> None:
        bpy.types.Scene.facepersona_transfer = bpy.props.PointerProperty(type=cls)

    @classmethod
    def unregister(cls) -> None:
        if hasattr(bpy.types.Scene, "facepersona_transfer"):
            del bpy.types.Scene.facepersona_transfer


CLASSES: tuple[type, ...] = (
    FacePersonaTransferPropertyGroup,
    FACEPERSONA_OT_transfer_albedo,
    FACEPERSONA_OT_generate_uv_atlas,
)
