# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator: the persona's ARKit blendshapes as new shape keys on any head mesh (deformation transfer).

The mesh is aligned to the persona (:mod:`.head_fit`: marked ``fp_`` groups, shared topology,
or landmarks detected on it), then every blendshape the mesh has no key for yet is carried onto
its own topology by ``ml_backend.transfer.shape_key_transfer``.  Keys that already exist are
skipped and listed; nothing else of the mesh changes (a Basis is added when it has no keys).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import bpy
import numpy as np

from ..blender_io.shape_keys import add_shape_keys, read_shape_keys
from ..jobs import BackgroundJobOperator, Job, ThreadJob
from . import head_fit, scene_io


@dataclass(frozen=True)
class _Shapes:
    neutral: np.ndarray
    faces: np.ndarray
    shapes: np.ndarray
    names: tuple[str, ...]
    label: str


def read_shapes(persona_path: str, source_name: str) -> _Shapes:
    """The blendshapes to carry: a persona file, a persona object (its shape keys), or the template."""
    from ml_backend import template
    from ml_backend.errors import InputError

    from ..reporting import lookup

    if persona_path:
        from ml_backend.formats import persona as persona_format

        persona = persona_format.load(bpy.path.abspath(persona_path))
        return _Shapes(
            np.asarray(persona.neutral, np.float64),
            np.asarray(persona.faces, np.int64),
            np.asarray(persona.blendshapes, np.float64),
            tuple(persona.blendshape_names),
            f"persona file {bpy.path.basename(persona_path)!r}",
        )
    face = template.load()
    if source_name:
        source = lookup(bpy.data.objects, source_name, "Source object")
        names, positions = read_shape_keys(source)
        if source.type != "MESH" or len(source.data.vertices) != face.num_vertices or not names:
            raise InputError(
                f"{source.name!r} is not a persona object (a mesh on the {face.num_vertices}-vertex template with "
                "shape keys); pick an object made by Build Persona, a persona file, or neither for the template"
            )
        data = scene_io.read_mesh(source)
        return _Shapes(
            data.vertices, data.triangles, positions.astype(np.float64), tuple(names), repr(source.name)
        )
    return _Shapes(
        np.asarray(face.neutral, np.float64),
        np.asarray(face.faces, np.int64),
        np.asarray(face.blendshapes, np.float64),
        tuple(face.names),
        "the template",
    )


@dataclass(frozen=True)
class _Plan:
    mesh_data: scene_io.MeshData
    compute: Callable[[], Any]
    notes: list[str]
    alignment: str
    source: str
    detected: Any | None


def plan_keys(target: bpy.types.Object, shapes: _Shapes, redetect: bool) -> _Plan:
    """Check the inputs and align ``target`` (detecting its landmarks if needed; :func:`write_keys`
    shows them); the plan's ``compute`` makes the keys without touching Blender data."""
    from ml_backend.errors import InputError
    from ml_backend.transfer.shape_key_transfer import generate_shape_keys

    mesh_data = scene_io.read_mesh(target)
    if len(mesh_data.triangles) == 0:
        raise InputError(f"{target.name!r} has no faces; pick the head mesh")
    alignment, notes, detected = head_fit.fit_alignment(
        target, mesh_data, shapes.neutral, shapes.faces, redetect
    )
    existing = tuple(scene_io.shape_key_names(target))

    def compute() -> Any:
        return generate_shape_keys(
            mesh_data.vertices,
            mesh_data.triangles,
            alignment,
            shapes.neutral,
            shapes.shapes,
            shapes.faces,
            shapes.names,
            existing,
        )

    label = f"{alignment.method}, {alignment.num_points} points"
    return _Plan(mesh_data, compute, [*notes, *alignment.warnings], label, shapes.label, detected)


def write_keys(
    context: bpy.types.Context, target: bpy.types.Object, plan: _Plan, generated: Any
) -> tuple[str, list[str]]:
    """Add the generated keys to ``target`` (and show the landmarks detected); returns the report
    line and the warnings."""
    from ml_backend.errors import InputError

    if not plan.mesh_data.unchanged(target.data):
        raise InputError(f"{target.name!r} was edited while the keys were made; run it again")
    warnings = [*plan.notes, *generated.notes]
    if plan.detected is not None:
        head_fit.write_landmark_object(context, target, plan.detected)
    if generated.names:
        add_shape_keys(target, generated.names, generated.positions.astype(np.float32))
    if generated.skipped:
        warnings.append(f"kept {len(generated.skipped)} existing key(s): {', '.join(generated.skipped)}")
    covered = float(np.mean(generated.region > 0)) if len(generated.region) else 0.0
    line = (
        f"added {len(generated.names)} shape keys to {target.name!r} from {plan.source} "
        f"({plan.alignment}; {100 * covered:.0f} % of its vertices on the face)"
    )
    return line, warnings


class FACEPERSONA_OT_generate_shape_keys(BackgroundJobOperator, bpy.types.Operator):
    """Give the target mesh the persona's ARKit shape keys (deformation transfer onto its own topology); existing keys are kept and skipped"""

    bl_idname = "facepersona.generate_shape_keys"
    bl_label = "Generate Shape Keys"
    bl_options = {"REGISTER", "UNDO"}

    target_name: bpy.props.StringProperty(name="Target", description="Head mesh (default: the active object)")  # type: ignore[valid-type]
    source_name: bpy.props.StringProperty(name="Source", description="Persona object built by Build Persona")  # type: ignore[valid-type]
    persona_path: bpy.props.StringProperty(name="Persona File", subtype="FILE_PATH")  # type: ignore[valid-type]
    redetect: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Re-detect",
        description="Find the landmarks again instead of reading the landmark object",
        default=False,
    )

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.errors import InputError

        from .ops import _mesh_object

        target = _mesh_object(context, self.target_name, "Target")
        if self.source_name and self.source_name == target.name:
            raise InputError("source and target are the same object; pick the head mesh to give keys to")
        plan = plan_keys(target, read_shapes(self.persona_path, self.source_name), self.redetect)
        self._plan = plan

        def work(progress: Callable[[float, str], None], cancel: threading.Event) -> Any:
            progress(0.1, "carrying the blendshapes over")
            return plan.compute()

        return ThreadJob("Generate shape keys", work, abandon_on_cancel=True)

    def finish(self, context: bpy.types.Context, generated: Any) -> list[str]:
        from .ops import _mesh_object

        target = _mesh_object(context, self._plan.mesh_data.name, "Target")
        line, warnings = write_keys(context, target, self._plan, generated)
        self.report({"INFO"}, line[0].upper() + line[1:])
        return warnings


CLASSES = (FACEPERSONA_OT_generate_shape_keys,)
