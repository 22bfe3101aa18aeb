# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: apply a motion file, retarget a persona's animation, export Live Link Face CSV."""

from __future__ import annotations

import bpy

from ..reporting import invoke_file_browser, lookup, run_operator
from . import motion_io, timeline

LIVE_LINK_BYTES_PER_FRAME = 1_000
"""Upper estimate of one Live Link Face CSV row (timecode, 52 ARKit channels, head and eyes)."""


def _target(context: bpy.types.Context, name: str) -> bpy.types.Object:
    if name:
        return lookup(bpy.data.objects, name, "Object")
    from ml_backend.errors import InputError

    if context.active_object is None:
        raise InputError("no target: select the mesh whose shape keys should move")
    return context.active_object


def _report_result(op: bpy.types.Operator, applied: motion_io.AppliedMotion) -> list[str]:
    for line in applied.report.splitlines():
        print(line)
    op.report(
        {"INFO"},
        f"Wrote action {applied.shape_action!r}: {len(applied.matched)} shape keys matched, "
        f"{len(applied.unmatched_sources)} motion channels unmatched (see the console / Info log for the list); "
        f"{applied.timeline}",
    )
    return [f"unmatched: {', '.join(applied.unmatched_sources)}"] if applied.unmatched_sources else []


def _apply(
    op: bpy.types.Operator, context: bpy.types.Context, target: bpy.types.Object, motion: object
) -> motion_io.AppliedMotion:
    """Key ``motion`` onto ``target`` with the operator's action, preset and head settings."""
    return motion_io.apply_motion(
        context,
        target,
        motion,
        op.action_name,
        op.preset_path or None,
        op.head_bone or None,
        op.use_head,
        timeline.operator_fit(op),
    )


class FACEPERSONA_OT_apply_motion(bpy.types.Operator):
    """Key a motion (.npz, or a Live Link Face .csv) onto the shape keys of the target as a new action"""

    bl_idname = "facepersona.apply_motion"
    bl_label = "Apply Motion"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Motion", subtype="FILE_PATH")  # type: ignore[valid-type]
    filter_glob: bpy.props.StringProperty(default="*.npz;*.csv", options={"HIDDEN"})  # type: ignore[valid-type]
    target_name: bpy.props.StringProperty(name="Target", description="Object (default: the active one)")  # type: ignore[valid-type]
    preset_path: bpy.props.StringProperty(name="Mapping Preset", subtype="FILE_PATH")  # type: ignore[valid-type]
    head_bone: bpy.props.StringProperty(name="Head Bone", description="Key head rotation on this bone")  # type: ignore[valid-type]
    use_head: bpy.props.BoolProperty(name="Head Rotation", default=True)  # type: ignore[valid-type]
    action_name: bpy.props.StringProperty(name="Action", default="FacePersonaMotion")  # type: ignore[valid-type]
    timeline_fit: timeline.fit_property()  # type: ignore[valid-type]

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return invoke_file_browser(self, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        def body() -> list[str]:
            motion, warnings = motion_io.load_motion(self.filepath)
            target = _target(context, self.target_name)
            applied = _apply(self, context, target, motion)
            return warnings + _report_result(self, applied)

        return run_operator(self, body)


class FACEPERSONA_OT_retarget(bpy.types.Operator):
    """Retarget the source's shape-key animation onto the target's shape keys (matched by name) as a new action"""

    bl_idname = "facepersona.retarget"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}

    source_name: bpy.props.StringProperty(name="Source", description="Animated persona object")  # type: ignore[valid-type]
    target_name: bpy.props.StringProperty(name="Target", description="Rig mesh with shape keys")  # type: ignore[valid-type]
    preset_path: bpy.props.StringProperty(name="Mapping Preset", subtype="FILE_PATH")  # type: ignore[valid-type]
    head_bone: bpy.props.StringProperty(name="Head Bone")  # type: ignore[valid-type]
    use_head: bpy.props.BoolProperty(name="Head Rotation", default=True)  # type: ignore[valid-type]
    action_name: bpy.props.StringProperty(name="Action", default="FacePersonaRetarget")  # type: ignore[valid-type]
    timeline_fit: timeline.fit_property()  # type: ignore[valid-type]

    def execute(self, context: bpy.types.Context) -> set[str]:
        def body() -> list[str]:
            from ml_backend.errors import InputError

            source = lookup(bpy.data.objects, self.source_name, "Source object")
            target = _target(context, self.target_name)
            if source == target:
                raise InputError("source and target are the same object; pick the rig to retarget onto")
            motion = motion_io.motion_from_object(source)
            applied = _apply(self, context, target, motion)
            return _report_result(self, applied)

        return run_operator(self, body)


class FACEPERSONA_OT_export_livelink(bpy.types.Operator):
    """Write the object's shape-key animation as a Live Link Face CSV (52 ARKit channels + head)"""

    bl_idname = "facepersona.export_livelink"
    bl_label = "Export Live Link Face CSV"
    bl_options = {"REGISTER"}

    filepath: bpy.props.StringProperty(name="CSV", subtype="FILE_PATH")  # type: ignore[valid-type]
    filter_glob: bpy.props.StringProperty(default="*.csv", options={"HIDDEN"})  # type: ignore[valid-type]
    source_name: bpy.props.StringProperty(name="Source")  # type: ignore[valid-type]

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return invoke_file_browser(self, context, default_name="take.csv")

    def execute(self, context: bpy.types.Context) -> set[str]:
        def body() -> list[str]:
            from ml_backend.errors import InputError
            from ml_backend.formats import livelink
            from ml_backend.outputs import check_output_file, describe_os_error

            source = _target(context, self.source_name)
            motion = motion_io.motion_from_object(source)
            path = bpy.path.abspath(self.filepath)
            check_output_file(path, motion.num_frames * LIVE_LINK_BYTES_PER_FRAME)
            try:
                dropped = livelink.write_csv(motion, path)
            except OSError as error:
                raise InputError(describe_os_error(error, "cannot write")) from None
            self.report({"INFO"}, f"Wrote {motion.num_frames} frames to {self.filepath}")
            return [f"not ARKit channels, left out: {', '.join(dropped)}"] if dropped else []

        return run_operator(self, body)


CLASSES: tuple[type, ...] = (
    FACEPERSONA_OT_apply_motion,
    FACEPERSONA_OT_retarget,
    FACEPERSONA_OT_export_livelink,
)
