"""``track``: TrackNet over a whole analysis, landmark refinement, gaze, smoothing, calibration -> Motion.

Steps per tracked frame (frames without a face hold the last tracked frame's values, and the
report lists them):

1. TrackNet (onnxruntime) on the analysis crop: weights, crop-camera pose, SH lighting.
   Without TrackNet ONNX files every frame starts from the neutral frontal face.
2. Confidence: the persona posed by TrackNet is projected and compared with FaceMesh's 468
   landmarks; where the NME (per inter-ocular distance) exceeds ``refine_nme`` (or always /
   never, ``TrackOptions.refine``), :func:`.fitting.fit_frame` refines weights + pose, warm-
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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError, InputError, NoFaceError
from ..formats.motion import Motion
from ..formats.persona import Persona
from ..formats.persona import load as load_persona
from ..progress import ProgressCallback, check_cancel, null_progress, sub_progress
from ..runtime.nets import DEFAULT_THREADS, MODELS_DIR, FaceNets, has_nets, prepare_images
from ..template import load as load_template
from . import calibration, gaze, pose, response, smoothing, solve
from . import refine as fitting

LOG = logging.getLogger(__name__)

DEFAULT_FPS = 30.0
"""Frame rate given to motions tracked from image folders (which have none)."""
REFINE_MODES = ("auto", "always", "never")
WEIGHT_PRIORS = ("tracknet", "neutral")
NEUTRAL_SH = np.concatenate([[0.8] + [0.0] * 8] * 3).astype(np.float32)
"""Ambient-only light (the renderer's AMBIENT_INIT) used when there is no TrackNet."""
TRACKNET_BATCH = 32
"""Crops per TrackNet run."""
INITIAL_TRANSLATION_M = (0.0, 0.0, 1.2)
"""Crop-camera translation of a face framed by the front end (``camera.DEFAULT_DISTANCE_M``)."""


@dataclass(frozen=True)
class TrackOptions:
    """Everything ``track`` can be told (plain data, built by the CLI or the extension)."""

    smoothing: smoothing.OneEuroSettings = field(default_factory=smoothing.OneEuroSettings)
    smooth: bool = True
    """Apply the One-Euro filter to weights, head pose and gaze."""
    neutral_frame: int | str | None = None
    """None: no calibration; "auto": the most relaxed frame; an int: that source frame."""
    calibrate_head: bool = False
    """With a neutral frame, also make its head rotation the rest pose."""
    refine: str = "always"
    """"always" (default): the landmark solve reads every frame; "auto": only frames whose
    TrackNet NME exceeds ``refine_nme``; "never": TrackNet alone.  TrackNet's weights read
    nothing on renders by another renderer (r ~ 0, ``bench expressions``), so by default it only
    gives the starting pose and the lighting."""
    refine_nme: float = 0.025
    """NME (per inter-ocular distance) above which TrackNet is not trusted: 2.5 % is about 1.7 px
    on a 224 px crop (inter-ocular ~68 px).  With 4 % the demo kept a briefly fine-tuned
    TrackNet's raw estimate on 40 of 96 sample frames, whose FaceMesh fit is ~2.5 %."""
    refine_iterations: int = fitting.MAX_ITERATIONS
    weight_prior: str = "neutral"
    """What the landmark solve pulls the weights toward: "neutral" (zero, default) or
    "tracknet" (TrackNet's estimate, which carries no expression on other renderers)."""
    prior_strength: float = fitting.WEIGHT_PRIOR
    """lambda of that pull, px^2 per unit weight^2 (:data:`.refine.WEIGHT_PRIOR`)."""
    absorb_neutral: bool = True
    """Take the landmark model's neutral from the video: the mean residual of the most relaxed
    frames (fitted rigidly, weights at zero) is added to the persona's landmark vertices, then
    every frame is solved again, so an identity mismatch or the detector's own offsets are not
    read as expressions (:func:`.refine.neutral_residual`)."""
    gaze: bool = True
    """Estimate eyeLook* channels and eye rotations from the iris."""
    photometric_blink: bool = False
    """Also read blinks from the eye's image contrast (:func:`.gaze.blink_from_contrast`).  Off
    by default: with the attention mesh's lids it fired on open eyes (blink r 0.69 / 0.97 ->
    0.28 / 0.23 with true landmarks, ``bench expressions``)."""
    response: bool = True
    """Re-read the solved weights through the detector's measured response
    (:mod:`.response`, ``ml_backend/assets/expression_response.npz``)."""
    tracknet: bool = True
    """Start from TrackNet's estimate (False: every frame starts from the neutral frontal face,
    and the landmark solve alone reads the weights)."""
    models_dir: Path = MODELS_DIR
    threads: int = DEFAULT_THREADS

    def __post_init__(self) -> None:
        if self.weight_prior not in WEIGHT_PRIORS:
            raise InputError(f"weight_prior must be one of {WEIGHT_PRIORS}, got {self.weight_prior!r}")
        if not (np.isfinite(self.prior_strength) and self.prior_strength >= 0):
            raise InputError(f"prior_strength must be >= 0, got {self.prior_strength}")
        if self.refine not in REFINE_MODES:
            raise InputError(f"refine must be one of {REFINE_MODES}, got {self.refine!r}")
        if not (np.isfinite(self.refine_nme) and self.refine_nme >= 0):
            raise InputError(f"refine_nme must be >= 0, got {self.refine_nme}")


@dataclass(frozen=True)
class TrackReport:
    """Diagnostics of one run: per tracked frame ``nme_tracknet``, ``nme_final`` (crop space,
    after refinement), ``nme_source`` (the smoothed motion, before calibration, projected into the source frames),
    ``refined`` flags; ``skipped`` source frames without a face; ``notes`` for the user."""

    frames: np.ndarray
    nme_tracknet: np.ndarray
    nme_final: np.ndarray
    nme_source: np.ndarray
    refined: np.ndarray
    skipped: list[int]
    notes: list[str]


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


def _tracknet_estimate(
    analysis: Any,
    positions: np.ndarray,
    names: tuple[str, ...],
    options: TrackOptions,
    notes: list[str],
    progress: ProgressCallback,
    cancel: threading.Event | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """TrackNet on the analysis crops at ``positions (T,)``: ``weights (T, K)``, ``euler (T, 3)``
    rad, ``translation (T, 3)`` m and ``sh (T, 27)``; the neutral frontal face without nets."""
    t = len(positions)
    weights = np.zeros((t, len(names)))
    euler = np.zeros((t, 3))
    translation = np.tile(np.asarray(INITIAL_TRANSLATION_M), (t, 1))
    sh = np.tile(NEUTRAL_SH, (t, 1)).astype(np.float64)
    if options.tracknet and has_nets(options.models_dir):
        nets = FaceNets(options.models_dir, options.threads)
        if tuple(nets.info.blendshape_names) != tuple(names):
            raise InputError(
                "TrackNet's channels differ from the persona's blendshapes; use a persona made with the "
                f"same nets ({options.models_dir})"
            )
        notes.append(f"TrackNet: {nets.info.describe()}")
        for start in range(0, t, TRACKNET_BATCH):
            check_cancel(cancel)
            chunk = positions[start : start + TRACKNET_BATCH]
            out = nets.track(prepare_images(np.asarray(analysis.crops[chunk]), nets.info.image_px))
            end = start + len(chunk)
            weights[start:end], euler[start:end] = out.weights, out.euler_rad
            translation[start:end], sh[start:end] = out.translation_m, out.sh
            progress(0.3 * end / t, f"TrackNet {end}/{t}")
    elif options.tracknet:
        notes.append(f"no TrackNet ONNX in {options.models_dir}: tracking by landmark fitting alone")
        if options.refine == "never":
            notes.append("refine='never' without TrackNet gives a static neutral face")
    return weights, euler, translation, sh


def _add_photometric_blinks(
    analysis: Any, positions: np.ndarray, targets: np.ndarray, weights: np.ndarray, names: tuple[str, ...]
) -> None:
    """Raise the eyeBlink columns of ``weights (T, K)`` to the blinks read from the eyes' image
    contrast (:func:`.gaze.blink_from_contrast`), in place."""
    crops = [np.asarray(analysis.crops[p]) for p in positions]
    contrast = np.stack([gaze.eye_contrast(c, targets[j]) for j, c in enumerate(crops)])
    sharpness = np.array([gaze.sharpness_outside_eyes(c, targets[j]) for j, c in enumerate(crops)])
    blinks = gaze.blink_from_contrast(contrast, sharpness)
    for eye, name in enumerate(("eyeBlinkLeft", "eyeBlinkRight")):
        if name in names:
            column = names.index(name)
            weights[:, column] = np.maximum(weights[:, column], blinks[:, eye])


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
    weights, euler, translation, sh = _tracknet_estimate(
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

    # 3. Gaze, the photometric blink, the detector's response.
    eye_angles = None
    if options.gaze:
        angles = np.stack([_frame_gaze(analysis, p, targets[j]) for j, p in enumerate(positions)])
        eye_angles = gaze.fill_gaps(angles)
    if options.photometric_blink and t >= 3:
        _add_photometric_blinks(analysis, positions, targets, weights, names)
    if options.response:
        weights = _apply_response(weights, names, notes)

    # 4. Smoothing in the crop camera (the crop follows FaceMesh frame by frame, so fast head
    # motion lives in the crop matrices and is not lagged), then the pose to the source camera.
    times = frames / fps
    euler = np.unwrap(euler, axis=0)
    if options.smooth and t > 1:
        settings = options.smoothing
        weights = np.clip(smoothing.smooth_weights(weights, times, settings, names), 0.0, 1.0)
        euler = smoothing.one_euro(euler, times, settings)
        translation = smoothing.one_euro(translation, times, settings)
        if eye_angles is not None:
            eye_angles = smoothing.one_euro(eye_angles.reshape(t, -1), times, settings).reshape(t, 2, 2)
    rotation, location = _source_pose(analysis, positions, model, euler, translation)

    # Tracking accuracy: the smoothed (not yet calibrated) model projected into the source frames.
    nme_source = _source_nme(
        model, weights, rotation, location, np.asarray(analysis.landmarks[positions]), analysis.source_size
    )
    weights, eye_angles, rotation = _calibrate_neutral(options, frames, weights, eye_angles, rotation, notes)

    eye_rotation = None
    if eye_angles is not None:
        for name, values in gaze.look_channels(eye_angles).items():
            if name in names:
                weights[:, names.index(name)] = values
        eye_rotation = gaze.eye_rotation(eye_angles)

    motion = Motion(
        names=names,
        weights=np.clip(weights, 0.0, 1.0).astype(np.float32),
        rotation=rotation.astype(np.float32),
        translation=location.astype(np.float32),
        sh=sh.astype(np.float32),
        fps=fps,
        frames=frames,
        eye_rotation=eye_rotation,
    )
    if skipped and not subset:
        motion = hold_missing_frames(motion, np.asarray(analysis.frame_indices, np.int64))
        notes.append(f"{len(skipped)} frames without a face hold the last tracked pose and weights")
    progress(1.0, f"{t} frames tracked")
    report = TrackReport(frames, nme[0], nme[1], nme_source, refined, skipped, notes)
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
