# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene settings -> plain engine arguments (source path, frame spec, work folder)."""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import bpy

from .. import preferences
from ..animation.markers import MARKER_PREFIX as DOUBTFUL_MARKER_PREFIX

WORKDIR_PREFIX = "facepersona_"
PERSONA_FILE = "persona.persona"
"""What the engine's personalize writes into the work folder."""
MOTION_FILE = "motion.npz"
FINETUNE_DIR = "finetune"
"""train-personalization's output folder inside the work folder (persona + the person's TrackNet)."""
MODELS_PROP = "facepersona_models_dir"
"""Custom property on persona objects: the fine-tuned nets to track this person with."""
PERSONA_PATH_PROP = "facepersona_persona_path"
"""Custom property on persona objects: the persona file they were built from."""


@dataclass(frozen=True)
class CaptureSettings:
    """What the engine needs, copied out of bpy properties (the engine never sees a bpy object)."""

    source: Path
    frames: str | list[int]
    select: int
    mirrored: bool
    workdir: Path
    threads: int


def source_path(context: bpy.types.Context) -> Path:
    from ml_backend.errors import InputError

    props = context.scene.facepersona
    if props.source_kind == "CLIP":
        if props.source_clip is None:
            raise InputError("no Movie Clip chosen: pick one in FacePersona > Source")
        raw = props.source_clip.filepath
    elif props.source_kind == "FOLDER":
        raw = props.source_folder
    else:
        raw = props.source_path
    if not raw:
        raise InputError("no source: choose a video, an image folder or a Movie Clip in FacePersona > Source")
    path = Path(bpy.path.abspath(raw))
    if not path.exists():
        raise InputError(f"source {path} does not exist; check the path in FacePersona > Source")
    return path


def frame_selection(context: bpy.types.Context) -> str | list[int]:
    """The ``frames=`` argument of ``ml_backend.video.analyze`` from the Frames setting."""
    from ml_backend.errors import InputError
    from ml_backend.video.frames import marker_frames_to_indices

    props = context.scene.facepersona
    scene = context.scene
    if props.frame_mode == "RANGE":
        if props.frame_end <= props.frame_start:
            raise InputError(
                f"frame range {props.frame_start}..{props.frame_end} is empty; set End after Start"
            )
        return f"{props.frame_start}:{props.frame_end}:{props.frame_step}"
    if props.frame_mode == "MARKERS":
        chosen = [m.frame for m in scene.timeline_markers if not m.name.startswith(DOUBTFUL_MARKER_PREFIX)]
        if not chosen:
            raise InputError("no timeline markers: add markers (M in the timeline) on the frames to use")
        scene_fps = scene.render.fps / scene.render.fps_base
        clip = props.source_clip if props.source_kind == "CLIP" else None
        video_fps = clip.fps if clip is not None and clip.fps > 0 else scene_fps
        start = clip.frame_start if clip is not None else scene.frame_start
        indices = marker_frames_to_indices(chosen, start, scene_fps, video_fps)
        if not indices:
            raise InputError("every timeline marker lies before the clip starts; move them onto the clip")
        return indices
    return "all"


def workdir_for(context: bpy.types.Context, source: Path) -> Path:
    """The analysis folder: the scene setting, the preferences' cache folder, next to the .blend, or temp."""
    props = context.scene.facepersona
    if props.workdir:
        return Path(bpy.path.abspath(props.workdir))
    stem = re.sub(r"[^\w.-]+", "_", source.stem) or "source"
    prefs = preferences.get(context)
    if prefs is not None and prefs.cache_folder:
        return Path(bpy.path.abspath(prefs.cache_folder)) / f"{WORKDIR_PREFIX}{stem}"
    if bpy.data.filepath:
        return Path(bpy.data.filepath).parent / f"{WORKDIR_PREFIX}{stem}"
    return Path(tempfile.gettempdir()) / f"{WORKDIR_PREFIX}{stem}"


def capture_settings(context: bpy.types.Context) -> CaptureSettings:
    props = context.scene.facepersona
    source = source_path(context)
    prefs = preferences.get(context)
    return CaptureSettings(
        source=source,
        frames=frame_selection(context),
        select=props.frame_count,
        mirrored=props.mirrored,
        workdir=workdir_for(context, source),
        threads=prefs.threads if prefs is not None else 0,
    )


def _content_key(fingerprint: dict) -> tuple:
    """What identifies a source's content regardless of where it lives: file names, sizes, end hashes."""
    files = tuple((name, size) for name, size, *_ in fingerprint.get("files", ()))
    return files, fingerprint.get("sha256_ends")


def existing_workdir(context: bpy.types.Context) -> Path:
    """The work folder of the current source; it must hold an analysis of this very source."""
    from ml_backend.errors import InputError
    from ml_backend.video import cache

    source = source_path(context)
    workdir = workdir_for(context, source)
    manifest = cache.read_manifest(workdir) if workdir.is_dir() else None
    if manifest is None:
        raise InputError(f"no analysis in {workdir}: run Analyze first")
    analysed = manifest.get("key", {}).get("input", {})
    if _content_key(analysed) != _content_key(cache.input_fingerprint(source)):
        raise InputError(
            f"the analysis in {workdir} was made from another or a changed source "
            f"({analysed.get('path', '?')}); run Analyze again for {source.name}"
        )
    return workdir
