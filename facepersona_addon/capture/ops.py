# SPDX-License-Identifier: GPL-3.0-or-later
"""Analyze, Personalize, Train Personalization and Track, as background jobs with progress and Esc to cancel."""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import bpy

from .. import preferences
from ..animation import markers, motion_io, timeline
from ..jobs import BackgroundJobOperator, Job, ProcessJob, ThreadJob, Work
from ..persona import build
from . import sources

DEFAULT_TRAIN_SECONDS = 180
BACKEND_PROBE_S = 120


def _io_reported(work: Work) -> Work:
    """``work`` with any OSError turned into a one-line InputError (path, reason, fix) for the report."""

    def guarded(progress: Any, cancel: Any) -> Any:
        from ml_backend.errors import InputError
        from ml_backend.outputs import describe_os_error

        try:
            return work(progress, cancel)
        except OSError as error:
            raise InputError(describe_os_error(error)) from None

    return guarded


def _source_frames(path: Path) -> int:
    """The source's frame count as its container states it (one frame per image of a folder)."""
    from ml_backend.video.sources import open_source

    return open_source(path).frame_count


def _select_only(context: bpy.types.Context, obj: bpy.types.Object) -> None:
    for other in context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def _build_from_file(context: bpy.types.Context, path: Path, name: str) -> bpy.types.Object:
    from ml_backend.formats import persona as persona_format

    persona = persona_format.load(path)
    obj = build.build_persona_object(context, persona, name)
    obj[sources.PERSONA_PATH_PROP] = str(path)
    _select_only(context, obj)
    return obj


class FACEPERSONA_OT_analyze(BackgroundJobOperator, bpy.types.Operator):
    """Find the face in every chosen frame: landmarks, aligned crops, parsing maps, frame choice"""

    bl_idname = "facepersona.analyze"
    bl_label = "Analyze"
    bl_options = {"REGISTER"}

    force: bpy.props.BoolProperty(name="Redo", description="Ignore a cached analysis", default=False)  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend import video
        from ml_backend.outputs import check_output_dir
        from ml_backend.video.pipeline import estimate_bytes

        settings = sources.capture_settings(context)
        check_output_dir(settings.workdir, estimate_bytes(_source_frames(settings.source)))
        force = self.force

        def work(progress: Any, cancel: Any) -> Any:
            return video.analyze(
                settings.source,
                settings.workdir,
                frames=settings.frames,
                mirrored=settings.mirrored,
                select=settings.select,
                progress=progress,
                cancel=cancel,
                force=force,
            )

        self.report({"INFO"}, f"Analyzing {settings.source.name} into {settings.workdir}")
        return ThreadJob("analyze", _io_reported(work))

    def finish(self, context: bpy.types.Context, result: Any) -> list[str]:
        from ml_backend.video.head_pose import coverage, coverage_warning

        found = int(result.found.sum())
        self.report(
            {"INFO"}, f"Face found in {found}/{len(result.found)} frames; analysis in {result.workdir}"
        )
        views = coverage(result.view_angles)
        props = context.scene.facepersona
        props.analysis_summary = f"{found}/{len(result.found)} frames with a face" + (
            f"; views: yaw {views['yaw'][0]:+.0f} to {views['yaw'][1]:+.0f}, "
            f"pitch {views['pitch'][0]:+.0f} to {views['pitch'][1]:+.0f} degrees"
            if len(views["yaw"]) == 2
            else ""
        )
        props.analysis_views_narrow = coverage_warning(views) is not None
        return list(getattr(result, "warnings", ()))


class FACEPERSONA_OT_personalize(BackgroundJobOperator, bpy.types.Operator):
    """Predict this person's face model from the analyzed frames (feed-forward ModelNet) and build it"""

    bl_idname = "facepersona.personalize"
    bl_label = "Personalize"
    bl_options = {"REGISTER", "UNDO"}

    object_name: bpy.props.StringProperty(name="Name", default="Persona")  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.formats import persona as persona_format
        from ml_backend.outputs import check_output_file, persona_estimate
        from ml_backend.personalize.feedforward import personalize
        from ml_backend.texture.persona_texture import DEFAULT_TEXTURE_SIZE

        workdir = sources.existing_workdir(context)
        check_output_file(workdir / sources.PERSONA_FILE, persona_estimate(DEFAULT_TEXTURE_SIZE))

        def work(progress: Any, cancel: Any) -> Path:
            persona = personalize(workdir, progress=progress)
            path = workdir / sources.PERSONA_FILE
            persona_format.save(persona, path)
            return path

        return ThreadJob("personalize", _io_reported(work))

    def finish(self, context: bpy.types.Context, result: Path) -> list[str]:
        obj = _build_from_file(context, result, self.object_name)
        self.report({"INFO"}, f"Built {obj.name} from {result}")
        return []


def backend_python(context: bpy.types.Context) -> str:
    """The Python that runs training: preferences, $FACEPERSONA_BACKEND_PYTHON, a project .venv."""
    from ml_backend.errors import MissingDependencyError

    prefs = preferences.get(context)
    chosen = (prefs.backend_python if prefs is not None else "") or preferences.find_backend_python()
    chosen = bpy.path.abspath(chosen) if chosen else ""
    if not chosen or not (Path(chosen).is_file() or shutil.which(chosen)):
        raise MissingDependencyError(
            "no backend Python for training: run `make setup` in the FacePersona project and set "
            "Preferences > Add-ons > FacePersona > Backend Python to its .venv/bin/python"
        )
    probe = subprocess.run(
        [chosen, "-c", "import torch, ml_backend.personalize.finetune"],
        capture_output=True,
        text=True,
        timeout=BACKEND_PROBE_S,
    )
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["no output"])[-1]
        raise MissingDependencyError(
            f"the backend Python {chosen} cannot train ({last}); it needs torch and ml_backend: run `make setup` "
            "in the FacePersona project and point Backend Python at its .venv/bin/python"
        )
    return chosen


class FACEPERSONA_OT_train_personalization(BackgroundJobOperator, bpy.types.Operator):
    """Fine-tune the personalization on the chosen frames in the backend Python (torch), then build it"""

    bl_idname = "facepersona.train_personalization"
    bl_label = "Train Personalization"
    bl_options = {"REGISTER", "UNDO"}

    max_seconds: bpy.props.IntProperty(
        name="Time Budget (s)", default=DEFAULT_TRAIN_SECONDS, min=10, max=3600
    )  # type: ignore[valid-type]
    object_name: bpy.props.StringProperty(name="Name", default="Persona")  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.formats.nets_info import MODELS_DIR
        from ml_backend.personalize.finetune_output import check_outputs

        workdir = sources.existing_workdir(context)
        check_outputs(workdir / sources.FINETUNE_DIR, MODELS_DIR)
        python = backend_python(context)
        prefs = preferences.get(context)
        command = [
            python, "-m", "ml_backend.cli", "train-personalization", str(workdir),
            "--out", str(workdir / sources.FINETUNE_DIR), "--max-seconds", str(self.max_seconds), "--progress-json",
        ]  # fmt: skip
        if prefs is not None and prefs.threads:
            command += ["--threads", str(prefs.threads)]
        env = {"OMP_NUM_THREADS": str(prefs.threads)} if prefs is not None and prefs.threads else {}
        env["PYTHONUNBUFFERED"] = "1"
        return ProcessJob("train personalization", command, env)

    def finish(self, context: bpy.types.Context, result: Any) -> list[str]:
        from ml_backend.errors import FacePersonaError

        path = Path(result["persona_path"]) if isinstance(result, dict) and "persona_path" in result else None
        if path is None or not path.is_file():
            raise FacePersonaError(f"training finished without a persona file (result: {result!r})")
        obj = _build_from_file(context, path, self.object_name)
        if result.get("models_dir"):
            obj[sources.MODELS_PROP] = str(result["models_dir"])
        before, after = result.get("before", {}), result.get("after", {})
        gain = ""
        if "landmark_nme" in before and "landmark_nme" in after:
            gain = f"; held-out landmark NME {before['landmark_nme']:.4f} -> {after['landmark_nme']:.4f}"
        self.report(
            {"INFO"}, f"Built {obj.name} from the fine-tuned {path} ({result.get('steps', '?')} steps{gain})"
        )
        return []


@dataclass(frozen=True)
class TrackedMotion:
    """What the track job hands back: the motion file and the frames it doubts."""

    path: Path
    warnings: list[str]
    flags: dict[int, tuple[str, ...]]


class FACEPERSONA_OT_track(BackgroundJobOperator, bpy.types.Operator):
    """Track the analyzed video into shape-key animation (and head rotation) on the target"""

    bl_idname = "facepersona.track"
    bl_label = "Track"
    bl_options = {"REGISTER", "UNDO"}

    target_name: bpy.props.StringProperty(
        name="Target", description="Object to animate (default: the active one)"
    )  # type: ignore[valid-type]
    head_bone: bpy.props.StringProperty(name="Head Bone")  # type: ignore[valid-type]
    action_name: bpy.props.StringProperty(name="Action", default="FacePersonaTrack")  # type: ignore[valid-type]
    video_neutral: bpy.props.BoolProperty(
        name="Neutral From Video",
        description="Read expressions relative to the clip's most relaxed frames",
        default=True,
    )  # type: ignore[valid-type]
    timeline_fit: timeline.fit_property()  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.errors import InputError
        from ml_backend.formats import motion as motion_format
        from ml_backend.formats import persona as persona_format
        from ml_backend.outputs import check_output_file, motion_bytes
        from ml_backend.template import load as load_template
        from ml_backend.track import TrackOptions, track_with_report

        workdir = sources.existing_workdir(context)
        frame_count = _source_frames(sources.source_path(context))
        estimate = motion_bytes(frame_count, load_template().num_blendshapes)
        check_output_file(workdir / sources.MOTION_FILE, estimate)
        target = bpy.data.objects.get(self.target_name) if self.target_name else context.active_object
        if target is None or not motion_io.shape_key_names(target):
            raise InputError("no target with shape keys: select the persona (or a rig) to animate")
        self.target_name = target.name
        persona_file = target.get(sources.PERSONA_PATH_PROP) or str(workdir / sources.PERSONA_FILE)
        persona = persona_format.load(persona_file) if os.path.isfile(persona_file) else None
        if persona is not None:
            from ml_backend import template as template_module

            expected = template_module.load().template_id
            if persona.template_id != expected:
                raise InputError(
                    f"{persona_file} was built on template {persona.template_id!r}, but tracking uses "
                    f"{expected!r}; personalize again with this version"
                )

        models = target.get(sources.MODELS_PROP)
        options = TrackOptions(
            models_dir=Path(models) if models and os.path.isdir(models) else TrackOptions.models_dir,
            absorb_neutral=self.video_neutral,
        )

        def work(progress: Any, cancel: Any) -> TrackedMotion:
            motion, report = track_with_report(
                workdir, persona=persona, options=options, progress=progress, cancel=cancel
            )
            path = workdir / sources.MOTION_FILE
            motion_format.save(motion, path)
            return TrackedMotion(path, report.frame_warnings, report.flags)

        return ThreadJob("track", _io_reported(work))

    def finish(self, context: bpy.types.Context, result: TrackedMotion) -> list[str]:
        from ml_backend.formats import motion as motion_format

        target = bpy.data.objects.get(self.target_name)
        if target is None:
            from ml_backend.errors import InputError

            raise InputError(
                f"{self.target_name!r} was removed while tracking; the motion is in {result.path}"
            )
        motion = motion_format.load(result.path)
        applied = motion_io.apply_motion(
            context,
            target,
            motion,
            self.action_name,
            head_bone=self.head_bone or None,
            timeline_fit=timeline.operator_fit(self),
        )
        marked = markers.mark_doubtful_frames(context.scene, result.flags, int(motion.frames[0]), motion.fps)
        self.report(
            {"INFO"},
            f"Tracked {motion.num_frames} frames into {applied.shape_action!r} ({result.path}); {applied.timeline}"
            + (f"; {marked} timeline markers show doubtful frames" if marked else ""),
        )
        unmatched = (
            [f"unmatched: {', '.join(applied.unmatched_sources)}"] if applied.unmatched_sources else []
        )
        return [*result.warnings, *unmatched]


class FACEPERSONA_OT_preview_tracking(BackgroundJobOperator, bpy.types.Operator):
    """Render the input beside the persona at the tracked pose and expression (backend Python)"""

    bl_idname = "facepersona.preview_tracking"
    bl_label = "Preview Tracking"
    bl_options = {"REGISTER"}

    step: bpy.props.IntProperty(name="Every n-th Frame", default=1, min=1, max=30)  # type: ignore[valid-type]

    def make_job(self, context: bpy.types.Context) -> Job:
        from ml_backend.cli.preview import PREVIEW_LABELS, preview_bytes
        from ml_backend.outputs import check_output_file

        workdir = sources.existing_workdir(context)
        out = workdir / PREVIEW_FILE
        frames = _source_frames(sources.source_path(context))
        check_output_file(out, preview_bytes(frames, len(PREVIEW_LABELS)))
        python = backend_python(context)
        command = [
            python, "-m", "ml_backend.cli", "preview", str(workdir), "--out", str(out),
            "--step", str(self.step), "--progress-json",
        ]  # fmt: skip
        return ProcessJob("preview tracking", command, {"PYTHONUNBUFFERED": "1"})

    def finish(self, context: bpy.types.Context, result: Any) -> list[str]:
        path = result.get("preview_path") if isinstance(result, dict) else None
        self.report({"INFO"}, f"Tracking preview: {path}" if path else f"preview finished ({result!r})")
        return []


PREVIEW_FILE = "preview.mp4"
"""The tracking preview's name in the work directory."""

CLASSES: tuple[type, ...] = (
    FACEPERSONA_OT_analyze,
    FACEPERSONA_OT_personalize,
    FACEPERSONA_OT_train_personalization,
    FACEPERSONA_OT_track,
    FACEPERSONA_OT_preview_tracking,
)
