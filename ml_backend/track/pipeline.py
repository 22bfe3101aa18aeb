"""``track``: TrackNet over a whole analysis, landmark refinement, gaze, smoothing, calibration -> Motion.

Steps per tracked frame (frames without a face hold the last tracked frame's values, and the
report lists them):

1. TrackNet (onnxruntime) on the analysis crop: weights, crop-camera pose, SH lighting.
   Without TrackNet ONNX files every frame starts from the neutral frontal face.
2. Confidence: the persona posed by TrackNet is projected and compared with FaceMesh's 468
   landmarks; where the NME (per inter-ocular distance) exceeds ``refine_nme`` (or always /
   never, ``TrackOptions.refine``), :func:`..geometry.fitting.fit_frame` refines weights + pose, warm-
   started from whichever of TrackNet's estimate and the previous frame fits better.
3. Gaze from the iris in the crop (:mod:`.gaze`) -> eyeLook* channels and eye rotations;
   blinks also from the eye's image contrast (FaceMesh's lids often stay open on closed eyes).
4. One-Euro smoothing over time (:mod:`.smoothing`) of the weights, gaze and the crop-camera
   pose; the head pose to the source camera (:mod:`.pose`); optional neutral calibration
   (:mod:`.calibration`).

The Motion's channels are the persona's blendshape names; ``frames`` are source frame indices,
``fps`` the analysis's (``DEFAULT_FPS`` for image folders).
"""

from __future__ import annotations

import functools
import logging
import threading
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError, InputError, NoFaceError
from ..formats.motion import Motion
from ..formats.persona import Persona
from ..formats.persona import load as load_persona
from ..geometry import fitting
from ..progress import ProgressCallback, null_progress, sub_progress
from ..template import load as load_template
from . import blinks, calibration, frame_flags, gaze, pose, response, smoothing, solve
from .options import TrackOptions, TrackReport
from .tracknet_estimate import tracknet_estimate

__all__ = ["TrackOptions", "TrackReport", "hold_missing_frames", "track", "track_with_report"]

LOG = logging.getLogger(__name__)

DEFAULT_FPS = 30.0
"""Frame rate given to motions tracked from image folders (which have none)."""
YAW_AXIS = 2
"""The head rotation's yaw: Blender 'XYZ' Euler, the turn about the up (Z) axis."""


def _persona_for(workdir: Path, persona: Persona | None) -> Persona:
    if persona is not None:
        return persona
    from ..formats.persona import PERSONA_NAME, from_template

    path = workdir / PERSONA_NAME
    if path.exists():
        return load_persona(path)
    return from_template(load_template(), {"model": "template prior"})


def _check_topology(persona: Persona) -> np.ndarray:
    template = load_template()
    if persona.num_vertices != template.num_vertices or persona.template_id != template.template_id:
        raise InputError(
            f"the persona has {persona.num_vertices} vertices of template {persona.template_id!r}; tracking "
            f"needs the {template.template_id!r} topology ({template.num_vertices} vertices): run personalize again"
        )
    return template.landmarks468


def _frame_gaze(analysis: Any, position: int, crop_landmarks: np.ndarray) -> np.ndarray:
    """Gaze of one frame: from the iris landmarks when analyzed with them, else from the crop image."""
    from ..video.crops import transform_points

    iris = getattr(analysis, "iris", None)
    if iris is not None and np.all(np.isfinite(iris[position, :, 0])):
        centers = transform_points(
            np.asarray(iris[position, :, 0], np.float64), analysis.crop_matrices[position]
        )
        return gaze.gaze_from_iris(centers, crop_landmarks)
    return gaze.gaze_angles(np.asarray(analysis.crops[position]), crop_landmarks)


def _source_nme(
    model: fitting.FitModel,
    weights: np.ndarray,
    rotation: np.ndarray,
    location: np.ndarray,
    source_landmarks: np.ndarray,
    source_size: tuple[int, int],
) -> np.ndarray:
    """``(T,)`` NME of the tracked model projected into the source frames against the front end's
    ``source_landmarks (T, 468, 2)`` px."""
    out = np.empty(len(weights))
    for i in range(len(weights)):
        points = model.neutral + np.einsum("k,kvc->vc", weights[i], model.deltas)
        projected = pose.project_source(points, rotation[i], location[i], source_size)
        out[i] = fitting.nme(projected, np.asarray(source_landmarks[i], np.float64))
    return out


def _apply_response(weights: np.ndarray, names: tuple[str, ...], notes: list[str]) -> np.ndarray:
    """``weights`` through the shipped :class:`.response.ExpressionResponse` when it fits these
    channels (else unchanged, and the report says so)."""
    try:
        fitted = _shipped_response()
    except FormatError as error:
        notes.append(f"expression response skipped: {error}")
        return weights
    if fitted.names != tuple(names):
        notes.append("expression response skipped: fitted for other channels")
        return weights
    return fitted.apply(weights, names)


@functools.cache
def _shipped_response() -> response.ExpressionResponse:
    return response.load()


def _tracked_positions(analysis: Any, frames: Sequence[int] | None) -> tuple[np.ndarray, list[int]]:
    """Analysis positions to track (``frames``: only those source frames; None: every one) with
    a face, and the wanted source frames without one."""
    wanted = np.ones(len(analysis.found), bool)
    if frames is not None:
        wanted = np.isin(analysis.frame_indices, np.asarray(list(frames), np.int64))
    positions = np.flatnonzero(analysis.found & wanted)
    if positions.size == 0:
        raise NoFaceError("no analyzed frame has a face; re-run analyze on a video where the face is visible")
    return positions, [int(f) for f in analysis.frame_indices[~analysis.found & wanted]]


def _solve_expressions(
    model: fitting.FitModel,
    targets: np.ndarray,
    start: tuple[np.ndarray, np.ndarray, np.ndarray],
    names: tuple[str, ...],
    options: TrackOptions,
    notes: list[str],
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[fitting.FitModel, tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """Step 2: the landmark solve from TrackNet's ``start`` (weights, euler, translation) against
    ``targets (T, 468, 2)``.  Returns the model (its neutral taken from the video), the solved
    ``(weights, euler, translation)``, TrackNet's and the final NME, and which frames were solved."""
    weights, euler, translation = start
    t = len(targets)
    nme_tracknet = np.array(
        [
            fitting.nme(fitting.project_landmarks(model, weights[i], euler[i], translation[i]), targets[i])
            for i in range(t)
        ]
    )
    setup = solve.SolveSetup(
        targets=targets,
        prior=weights.copy() if options.weight_prior == "tracknet" else np.zeros_like(weights),
        strength=solve.prior_strengths(names, options.prior_strength),
        iterations=options.refine_iterations,
    )
    if options.refine == "always":
        wanted = np.ones(t, bool)
    else:
        wanted = (options.refine == "auto") & (nme_tracknet > options.refine_nme)
    if options.absorb_neutral and wanted.any():
        model, start, note = solve.absorb_neutral(
            model, setup, start, wanted, names, sub_progress(progress, 0.3, 0.45), cancel
        )
        notes.append(note)
    weights, euler, translation, nme_final = solve.refine_frames(
        model, setup, start, wanted, sub_progress(progress, 0.45, 0.85), cancel
    )
    nme_final = np.where(wanted, nme_final, nme_tracknet)
    return model, (weights, euler, translation), np.stack([nme_tracknet, nme_final]), wanted


def _source_pose(
    analysis: Any, positions: np.ndarray, model: fitting.FitModel, euler: np.ndarray, translation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Crop-camera poses ``(T, 3)`` -> the Motion's source-camera ``rotation`` and ``location``."""
    anchor = model.neutral.mean(axis=0)  # the face's landmark centroid, carried exactly
    rotation = np.zeros((len(positions), 3))
    location = np.zeros((len(positions), 3))
    for i, p in enumerate(positions):
        rotation[i], location[i] = pose.to_source(
            euler[i], translation[i], analysis.crop_matrices[p], analysis.source_size, anchor
        )
    return np.unwrap(rotation, axis=0), location


def _calibrate_neutral(
    options: TrackOptions,
    frames: np.ndarray,
    weights: np.ndarray,
    eye_angles: np.ndarray | None,
    rotation: np.ndarray,
    notes: list[str],
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """``TrackOptions.neutral_frame``: weights (and gaze, and with ``calibrate_head`` the head
    rotation) relative to the neutral frame."""
    if options.neutral_frame is None:
        return weights, eye_angles, rotation
    n = calibration.neutral_position(weights, frames, options.neutral_frame)
    notes.append(f"neutral calibration on frame {int(frames[n])}")
    weights = calibration.calibrate_weights(weights, weights[n])
    if eye_angles is not None:
        eye_angles = eye_angles - eye_angles[n][None]
    if options.calibrate_head:
        from ..formats.motion import euler_xyz_to_matrix, matrix_to_euler_xyz

        rest_inv = euler_xyz_to_matrix(rotation[n]).T
        rotation = np.unwrap(
            np.stack([matrix_to_euler_xyz(euler_xyz_to_matrix(r) @ rest_inv) for r in rotation]), axis=0
        )
    return weights, eye_angles, rotation


def _smooth(
    options: TrackOptions,
    times: np.ndarray,
    names: tuple[str, ...],
    weights: np.ndarray,
    euler: np.ndarray,
    translation: np.ndarray,
    eye_angles: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """One-Euro smoothing over ``times (T,)`` s of the weights, the crop-camera pose and the gaze
    (unless ``options.smooth`` is off).  Smoothed in the crop camera: the crop follows FaceMesh
    frame by frame, so fast head motion lives in the crop matrices and is not lagged."""
    t = len(times)
    euler = np.unwrap(euler, axis=0)
    if not options.smooth or t <= 1:
        return weights, euler, translation, eye_angles
    settings = options.smoothing
    weights = np.clip(smoothing.smooth_weights(weights, times, settings, names), 0.0, 1.0)
    euler = smoothing.one_euro(euler, times, settings)
    translation = smoothing.one_euro(translation, times, settings)
    if eye_angles is not None:
        eye_angles = smoothing.one_euro(eye_angles.reshape(t, -1), times, settings).reshape(t, 2, 2)
    return weights, euler, translation, eye_angles


def _motion_with_gaze(
    names: tuple[str, ...],
    weights: np.ndarray,
    rotation: np.ndarray,
    location: np.ndarray,
    sh: np.ndarray,
    fps: float,
    frames: np.ndarray,
    eye_angles: np.ndarray | None,
) -> Motion:
    """The Motion, its eyeLook* channels and eye rotations taken from ``eye_angles (T, 2, 2)``."""
    weights = weights.copy()
    eye_rotation = None
    if eye_angles is not None:
        for name, values in gaze.look_channels(eye_angles).items():
            if name in names:
                weights[:, names.index(name)] = values
        eye_rotation = gaze.eye_rotation(eye_angles)
    return Motion(
        names=names,
        weights=np.clip(weights, 0.0, 1.0).astype(np.float32),
        rotation=rotation.astype(np.float32),
        translation=location.astype(np.float32),
        sh=sh.astype(np.float32),
        fps=fps,
        frames=frames,
        eye_rotation=eye_rotation,
    )


def track_with_report(
    workdir: str | Path,
    persona: Persona | None = None,
    options: TrackOptions | None = None,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
    frames: Sequence[int] | None = None,
) -> tuple[Motion, TrackReport]:
    """:func:`track` plus its :class:`TrackReport`; ``frames``: only these source frames (their
    faceless ones are skipped, not held)."""
    from ..video import load_analysis

    options = options or TrackOptions()
    progress = progress or null_progress
    workdir = Path(workdir)
    analysis = load_analysis(workdir)
    persona = _persona_for(workdir, persona)
    landmark_vertices = _check_topology(persona)
    names = persona.blendshape_names
    positions, skipped = _tracked_positions(analysis, frames)
    subset = frames is not None
    frames = analysis.frame_indices[positions].astype(np.int64)
    notes: list[str] = []
    fps = analysis.fps if analysis.fps > 0 else DEFAULT_FPS
    if analysis.fps <= 0:
        notes.append(f"the input has no frame rate (image folder): using {DEFAULT_FPS} fps")
    t = len(positions)

    # 1. TrackNet: the starting pose and the light.
    weights, euler, translation, sh = tracknet_estimate(
        analysis, positions, names, options, notes, progress, cancel
    )

    # 2. The landmark solve.
    model = fitting.FitModel.from_persona(persona.neutral, persona.blendshapes, landmark_vertices, names)
    targets = np.asarray(analysis.crop_landmarks[positions], np.float64)
    model, solved, nme, refined = _solve_expressions(
        model.with_closed_lids(names),
        targets,
        (weights, euler, translation),
        names,
        options,
        notes,
        progress,
        cancel,
    )
    weights, euler, translation = solved
    progress(0.85, "gaze and head pose")

    # 3. Gaze, the photometric blink, the detector's response, both eyes blinking together.
    eye_angles = None
    if options.gaze:
        angles = np.stack([_frame_gaze(analysis, p, targets[j]) for j, p in enumerate(positions)])
        eye_angles = gaze.fill_gaps(angles)
    if options.photometric_blink and t >= 3:
        blinks.confirm_with_image(analysis, positions, targets, weights, names)
    if options.response:
        weights = _apply_response(weights, names, notes)
    if options.couple_blinks:
        weights = blinks.couple_blinks(weights, names)

    # 4. Smoothing in the crop camera, then the pose to the source camera.
    weights, euler, translation, eye_angles = _smooth(
        options, frames / fps, names, weights, euler, translation, eye_angles
    )
    rotation, location = _source_pose(analysis, positions, model, euler, translation)
    flags = frame_flags.frame_flags(analysis, positions, rotation[:, YAW_AXIS], skipped)

    # Tracking accuracy: the smoothed (not yet calibrated) model projected into the source frames.
    nme_source = _source_nme(
        model, weights, rotation, location, np.asarray(analysis.landmarks[positions]), analysis.source_size
    )
    weights, eye_angles, rotation = _calibrate_neutral(options, frames, weights, eye_angles, rotation, notes)

    motion = _motion_with_gaze(names, weights, rotation, location, sh, fps, frames, eye_angles)
    warnings = frame_flags.describe(flags)
    if skipped and not subset:
        motion = hold_missing_frames(motion, np.asarray(analysis.frame_indices, np.int64))
        warnings.insert(0, frame_flags.describe_held(frames, analysis.frame_indices))
    progress(1.0, f"{t} frames tracked")
    report = TrackReport(
        frames=frames,
        nme_tracknet=nme[0],
        nme_final=nme[1],
        nme_source=nme_source,
        refined=refined,
        skipped=skipped,
        run_notes=notes,
        flags=flags,
        frame_warnings=warnings,
    )
    return motion, report


def hold_missing_frames(motion: Motion, all_frames: np.ndarray) -> Motion:
    """``motion`` over every frame of ``all_frames (N,)`` (sorted source indices): a frame it
    lacks (no face) takes the last tracked frame's values, or the first one's before any."""
    tracked = np.asarray(motion.frames, np.int64)
    source = np.clip(np.searchsorted(tracked, all_frames, side="right") - 1, 0, len(tracked) - 1)

    def pick(values: np.ndarray | None) -> np.ndarray | None:
        return None if values is None else np.asarray(values)[source]

    return replace(
        motion,
        weights=pick(motion.weights),
        rotation=pick(motion.rotation),
        translation=pick(motion.translation),
        sh=pick(motion.sh),
        frames=np.asarray(all_frames, np.int64),
        eye_rotation=pick(motion.eye_rotation),
    )


def track(
    workdir: str | Path,
    persona: Persona | None = None,
    options: TrackOptions | None = None,
    progress: ProgressCallback | None = None,
    cancel: threading.Event | None = None,
    frames: Sequence[int] | None = None,
) -> Motion:
    """Track every analyzed frame of ``workdir`` with ``persona`` -> :class:`~ml_backend.formats.motion.Motion`.

    Args:
        workdir: an analysis work directory.
        persona: the persona to fit (None: ``WORKDIR/persona.persona`` if present, else the
            template prior).
        options: :class:`TrackOptions` (smoothing, calibration, refinement, gaze, models).
        progress: ``(fraction, message)`` callback; cancel: set to stop (raises CancelledError).
        frames: track only these source frames (None: every analyzed frame).
    """
    return track_with_report(workdir, persona, options, progress, cancel, frames)[0]
