# SPDX-License-Identifier: GPL-3.0-or-later
"""All scene-level FacePersona settings hang on one pointer: ``Scene.facepersona``."""

from __future__ import annotations

import bpy

from .animation import timeline


def _is_mesh(_self: bpy.types.PropertyGroup, obj: bpy.types.Object) -> bool:
    return obj.type == "MESH"


class FacePersonaScenePropertyGroup(bpy.types.PropertyGroup):
    source_kind: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="Source",
        items=(
            ("FILE", "Video / Image", "A video file or a single image"),
            ("FOLDER", "Image Folder", "A folder of images, in name order"),
            ("CLIP", "Movie Clip", "A Movie Clip already in this file"),
        ),
        default="FILE",
    )
    source_path: bpy.props.StringProperty(name="Video", subtype="FILE_PATH")  # type: ignore[valid-type]
    source_folder: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH")  # type: ignore[valid-type]
    source_clip: bpy.props.PointerProperty(name="Clip", type=bpy.types.MovieClip)  # type: ignore[valid-type]
    frame_mode: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="Frames",
        items=(
            ("AUTO", "Automatic", "N diverse frames chosen over expression and pose"),
            ("RANGE", "Range", "A frame range with a step"),
            ("MARKERS", "Markers", "The frames of the timeline markers"),
        ),
        default="AUTO",
    )
    frame_count: bpy.props.IntProperty(name="Frames", default=16, min=1, max=256)  # type: ignore[valid-type]
    frame_start: bpy.props.IntProperty(name="Start", default=0, min=0)  # type: ignore[valid-type]
    frame_end: bpy.props.IntProperty(name="End", default=300, min=0)  # type: ignore[valid-type]
    frame_step: bpy.props.IntProperty(name="Step", default=1, min=1)  # type: ignore[valid-type]
    mirrored: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Mirrored (Selfie)", description="The video is mirrored: swap Left/Right", default=False
    )
    workdir: bpy.props.StringProperty(name="Work Folder", subtype="DIR_PATH")  # type: ignore[valid-type]
    analysis_summary: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Analysis", description="What the last Analyze found: frames with a face, the views they cover"
    )
    analysis_views_narrow: bpy.props.BoolProperty(  # type: ignore[valid-type]
        name="Narrow Views", description="The analyzed frames turn too little to show the face's shape"
    )
    persona_path: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Persona", description="A persona file (.persona) to build into the scene", subtype="FILE_PATH"
    )
    motion_path: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Motion", description="A motion (.npz) or Live Link Face take (.csv)", subtype="FILE_PATH"
    )
    retarget_source: bpy.props.PointerProperty(  # type: ignore[valid-type]
        name="Source", type=bpy.types.Object, poll=_is_mesh, description="The animated persona"
    )
    retarget_target: bpy.props.PointerProperty(  # type: ignore[valid-type]
        name="Target", type=bpy.types.Object, poll=_is_mesh, description="The rig mesh to drive"
    )
    preset_path: bpy.props.StringProperty(  # type: ignore[valid-type]
        name="Mapping Preset",
        description="Optional JSON name mapping with per-channel gains",
        subtype="FILE_PATH",
    )
    head_bone: bpy.props.StringProperty(name="Head Bone", description="Key head rotation on this bone")  # type: ignore[valid-type]
    video_neutral: bpy.props.BoolProperty(
        name="Neutral From Video",
        description="Read expressions relative to the clip's most relaxed frames; turn off for a person who "
        "never relaxes the face in the clip (smiles throughout), to keep the persona's own neutral",
        default=True,
    )  # type: ignore[valid-type]
    timeline_fit: bpy.props.EnumProperty(  # type: ignore[valid-type]
        name="Timeline",
        description="How a tracked or imported take fits the timeline; the last choice made in an "
        "operator is remembered here",
        items=timeline.FIT_ITEMS,
        default=timeline.DEFAULT_FIT,
    )
