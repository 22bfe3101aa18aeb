"""``personalize``: ModelNet on onnxruntime over N frames -> a :class:`~ml_backend.formats.persona.Persona`.

The paper's test phase (section 3.3): the encoder runs on each selected crop, the features
are averaged over the N frames (any N >= 1), the decoders give the UV corrections, and F
(``ml_backend.model.uvmap``) plus eq. 1 / eq. 2 (``ml_backend.model.facemodel_np``) turn them into a
personalized neutral ``S_0 + F(Delta_0^S)``, K absolute blendshapes ``S_i + F(A_i Delta_i^S)
+ F(Delta_0^S)`` (linear-rig form), a static albedo and K dynamic albedo corrections.

No torch here.  When the models folder holds no ModelNet the persona is the template prior,
and its metadata says so (``"model": "template prior"``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import FormatError, InputError, NoFaceError
from ..formats.nets_info import has_nets
from ..formats.persona import Persona, from_template
from ..geometry.fitting import refit_rigid
from ..geometry.landmark_lift import lift_identity, lift_to_uv, uv_spread_matrix
from ..geometry.lift_calibration import RECALIBRATE_HINT, LiftCalibration
from ..geometry.lift_calibration import load as load_calibration
from ..model.camera import CROP_SIZE, intrinsics
from ..model.facemodel_np import personalized_blendshapes
from ..model.uvmap import sample_uv_map
from ..progress import ProgressCallback, null_progress, sub_progress
from ..runtime.nets import DEFAULT_THREADS, MODELS_DIR, FaceNets, ModelOutput, prepare_images
from ..template import SKIN, Template
from ..template import load as load_template
from ..template.labels import MOUTH_INTERIOR
from ..texture.persona_texture import TEXTURE_SOURCES, TextureSource
from .doubts import frame_warnings, texture_warnings

LOG = logging.getLogger(__name__)

MIN_FRAMES = 1
"""ModelNet averages features, so one frame already works; more frames give a better model."""
MASK_DIVIDE_FLOOR = 1e-3
"""The decoder outputs A_i Delta_i^R; the persona stores Delta_i, recovered where A_i > this."""
TEXTURE_PROGRESS_START = 0.6
"""Share of ``personalize``'s progress bar before the texture bake starts."""
LIP_GAP_TOLERANCE_M = 0.0002
"""The neutral's inner lips may part this much more than the template's before they are closed."""


def usable_positions(analysis: Any, frames: Sequence[int] | None) -> np.ndarray:
    """Positions (in the analysis arrays) of ``frames`` (source indices; None: the selection).

    Raises :class:`InputError` for frames the analysis does not have and :class:`NoFaceError`
    when fewer than :data:`MIN_FRAMES` of them have a face.
    """
    wanted = analysis.selected if frames is None else np.asarray(list(frames), dtype=np.int64)
    if wanted.size == 0:
        wanted = analysis.frame_indices[analysis.found]
    positions = np.searchsorted(analysis.frame_indices, wanted)
    positions = np.clip(positions, 0, len(analysis.frame_indices) - 1)
    missing = wanted[analysis.frame_indices[positions] != wanted]
    if missing.size:
        raise InputError(
            f"frames {missing.tolist()[:10]} were not analyzed; pick frames from the analysis "
            f"(analyzed: {int(analysis.frame_indices[0])}..{int(analysis.frame_indices[-1])}) or re-run analyze"
        )
    positions = positions[analysis.found[positions]]
    if positions.size < MIN_FRAMES:
        raise NoFaceError(
            "none of the chosen frames has a face; choose frames where the face is visible "
            "(`facepersona analyze --select`) or use a clearer video"
        )
    return np.unique(positions)


def closed_neutral_lips(
    template: Template, neutral: np.ndarray, blendshapes: np.ndarray, mouth: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``neutral (V, 3)`` with its inner lips closed again where the identity correction parted
    them (``template.lip_seal``), the same displacement added to every ``blendshapes (K, V, 3)``.

    Frames of a speaking or expressive person show the mouth open; the landmark lift cannot tell
    that from identity and parts the neutral's lips by 0.5-1 mm (the template's gap is 0.3 mm),
    so the mouth interior shows on a neutral face.  A neutral mouth is closed.  ``mouth``: the
    skin's inner-lip loop (:func:`_opening_loops`).
    """
    from ..template.lip_seal import seal_lips
    from ..template.skin import MOUTH_INNER_LEFT, MOUTH_INNER_RIGHT, UPPER_INNER_LIP_MID, split_contour

    ids = template.landmarks468
    skin_faces = np.asarray(template.faces)[np.asarray(template.face_part) == SKIN]
    upper, lower = split_contour(
        mouth, ids[MOUTH_INNER_RIGHT], ids[MOUTH_INNER_LEFT], ids[UPPER_INNER_LIP_MID]
    )
    gap = np.linalg.norm(neutral[upper] - neutral[lower], axis=1)
    template_gap = np.linalg.norm(template.neutral[upper] - template.neutral[lower], axis=1)
    if np.all(gap <= template_gap + LIP_GAP_TOLERANCE_M):
        return neutral, blendshapes
    change = seal_lips(neutral, skin_faces, upper, lower) - neutral
    return neutral + change, blendshapes + change[None]


def _opening_loops(template: Template) -> tuple[np.ndarray, list[np.ndarray]]:
    """The skin's inner-lip loop and its two eye loops (ordered as ``template.eye_centers``)."""
    from ..template.skin import UPPER_INNER_LIP_MID
    from ..template.topology import boundary_loops

    skin_faces = np.asarray(template.faces)[np.asarray(template.face_part) == SKIN]
    loops = boundary_loops(skin_faces)
    mouth = next(loop for loop in loops if template.landmarks468[UPPER_INNER_LIP_MID] in loop)
    centres = np.asarray(template.eye_centers)
    eyes = [min(loops, key=lambda loop: np.linalg.norm(template.neutral[loop].mean(0) - c)) for c in centres]
    return mouth, eyes


def parts_follow_their_openings(
    template: Template,
    neutral: np.ndarray,
    blendshapes: np.ndarray,
    mouth: np.ndarray,
    eyes: list[np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Eyeballs and mouth interior moved rigidly with the skin around them: each part takes the
    mean identity offset (``neutral - template.neutral``) of its opening's rim (the eye's lid loop,
    the inner lips); the same shift goes into every blendshape.

    The identity corrections are UV maps made for the face skin; sampled at the parts' own UV
    islands they can push the mouth interior through closed lips (17 mm on an expressive real
    clip) or an eyeball through its lids.  ``mouth``, ``eyes``: the rims (:func:`_opening_loops`).
    """
    offset = np.asarray(neutral, np.float64) - template.neutral
    change = np.zeros_like(offset)
    interior = np.asarray(template.vertex_part) == MOUTH_INTERIOR
    change[interior] = offset[mouth].mean(axis=0) - offset[interior]
    for side, rim in enumerate(eyes):
        ball = np.asarray(template.eye_vertex_side) == side
        change[ball] = offset[rim].mean(axis=0) - offset[ball]
    return neutral + change, blendshapes + change[None]


def persona_from_output(template: Template, output: ModelOutput | None, metadata: dict[str, Any]) -> Persona:
    """Assemble a :class:`Persona` from ModelNet's UV maps (None: the template prior).

    ``output`` maps are ``(U, U, C)``; the template's masks must be U x U.
    """
    k = template.num_blendshapes
    if output is None:
        return from_template(template, metadata)
    if output.shape_blendshapes.shape[0] != k or output.shape_identity.shape[:2] != template.masks.shape[1:]:
        raise InputError(
            f"ModelNet outputs {output.shape_blendshapes.shape} do not match the template "
            f"({k} blendshapes, UV {template.masks.shape[1:]}); use nets exported for this template"
        )
    identity = sample_uv_map(output.shape_identity, template.uv)
    u = output.shape_identity.shape[0]
    stacked = output.shape_blendshapes.transpose(1, 2, 0, 3).reshape(u, u, k * 3)
    local = sample_uv_map(stacked, template.uv).reshape(-1, k, 3).transpose(1, 0, 2)
    neutral, blendshapes = personalized_blendshapes(template.neutral, template.blendshapes, identity, local)
    mouth, eyes = _opening_loops(template)
    neutral, blendshapes = closed_neutral_lips(template, neutral, blendshapes, mouth)
    neutral, blendshapes = parts_follow_their_openings(template, neutral, blendshapes, mouth, eyes)
    albedo = np.clip(output.albedo, 0.0, 1.0)
    masks = template.masks[..., None]
    safe = np.where(masks > MASK_DIVIDE_FLOOR, masks, 1.0)
    dynamic = np.where(masks > MASK_DIVIDE_FLOOR, output.albedo_dynamic / safe, 0.0)
    dynamic = np.clip(dynamic, -1.0, 1.0).astype(np.float32)
    return Persona(
        template_id=template.template_id,
        blendshape_names=template.names,
        neutral=neutral.astype(np.float32),
        blendshapes=blendshapes.astype(np.float32),
        faces=template.faces,
        uv=template.uv,
        albedo=albedo.astype(np.float32),
        albedo_dynamic=dynamic,
        masks=template.masks,
        vertex_part=template.vertex_part,
        face_part=template.face_part,
        metadata=metadata,
    )


def raw_lift_offsets(
    template: Template, nets: FaceNets, images: np.ndarray, crop_landmarks: np.ndarray
) -> np.ndarray:
    """The uncalibrated landmark lift (``ml_backend.geometry.landmark_lift``) of N frames, (468, 3) meters.

    TrackNet gives each frame's expression and starting pose; the template with that expression
    is refitted and lifted against the frames' FaceMesh landmarks, as in training
    (``ml_backend.train.lift``).

    Args:
        template: the prior; nets: the models folder's nets.
        images: (N, 3, P, P) net inputs; crop_landmarks: (N, 468, 2) the same crops' FaceMesh
            landmarks in crop pixels (``ml_backend.model.camera.CROP_SIZE``).
    """
    if crop_landmarks.shape != (len(images), len(template.landmarks468), 2):
        raise InputError(
            f"landmark lift: need ({len(images)}, {len(template.landmarks468)}, 2) crop landmarks for the "
            f"{len(images)} frames, got {crop_landmarks.shape}; re-run the analysis"
        )
    track = nets.track(images)
    idx = template.landmarks468
    points = template.neutral[idx][None] + np.einsum("fk,kvc->fvc", track.weights, template.deltas[:, idx])
    return lift_identity(
        points, track.euler_rad, track.translation_m, crop_landmarks, intrinsics(CROP_SIZE), refit_rigid
    )


def identity_lift_uv(
    template: Template,
    nets: FaceNets,
    images: np.ndarray,
    crop_landmarks: np.ndarray,
    calibration: LiftCalibration,
) -> np.ndarray:
    """:func:`raw_lift_offsets` corrected for FaceMesh (``ml_backend.geometry.lift_calibration``), as a
    (U, U, 3) UV map in meters."""
    if calibration.template_id != template.template_id:
        raise FormatError(
            f"the FaceMesh lift calibration was made for template {calibration.template_id!r}, this "
            f"FacePersona ships {template.template_id!r}; {RECALIBRATE_HINT}"
        )
    offsets = calibration.apply(raw_lift_offsets(template, nets, images, crop_landmarks), len(images))
    spread = uv_spread_matrix(template.uv[template.landmarks468], nets.info.uv_size)
    return lift_to_uv(offsets, spread).transpose(1, 2, 0)


def personalize(
    workdir: str | Path,
    frames: Sequence[int] | None = None,
    progress: ProgressCallback | None = None,
    *,
    models_dir: str | Path = MODELS_DIR,
    threads: int = DEFAULT_THREADS,
    lift_calibration: LiftCalibration | None = None,
    texture: TextureSource | str = TextureSource.FRAMES,
    texture_size: int = 512,
) -> Persona:
    """ModelNet over the chosen frames of an analysis -> a personalized :class:`Persona`.

    Args:
        workdir: an analysis work directory (``facepersona analyze``).
        frames: source frame indices to use (None: the analysis's selection).
        progress: ``(fraction, message)`` callback.
        models_dir: folder with ``facepersona_nets.json`` and the ONNX files; without them
            the persona is the template prior (said in ``metadata["model"]``).
        threads: onnxruntime intra-op threads.
        lift_calibration: the FaceMesh calibration of the landmark lift (None: the shipped
            ``ml_backend/assets/facemesh_lift.npz``), used when the nets have the lift.
        texture: :class:`TextureSource` (or its value): ``FRAMES`` (default), the static albedo
            baked from the chosen frames (``ml_backend.texture``, ``texture_size`` texels
            square); ``MODEL``, the net's albedo.
    """
    from ..texture.persona_texture import TEXTURE_SIZES

    if texture not in TEXTURE_SOURCES:
        raise InputError(f"texture must be one of {TEXTURE_SOURCES}, got {texture!r}")
    texture = TextureSource(texture)
    if texture_size not in TEXTURE_SIZES:
        raise InputError(f"texture size must be one of {TEXTURE_SIZES}, got {texture_size}")
    progress = progress or null_progress
    model_share = TEXTURE_PROGRESS_START if texture is TextureSource.FRAMES else 1.0
    persona = _personalize_model(
        workdir, frames, sub_progress(progress, 0.0, model_share), models_dir, threads, lift_calibration
    )
    if texture is TextureSource.FRAMES:
        from ..texture.persona_texture import with_texture_from_frames

        bake_progress = sub_progress(progress, model_share, 1.0)
        persona = with_texture_from_frames(workdir, persona, size=texture_size, progress=bake_progress)
        warnings = [*persona.metadata.get("warnings", []), *texture_warnings(persona.metadata["texture"])]
        persona = replace(persona, metadata={**persona.metadata, "warnings": warnings})
    for message in persona.metadata.get("warnings", []):
        LOG.warning("%s", message)
    return persona


def _personalize_model(
    workdir: str | Path,
    frames: Sequence[int] | None,
    progress: ProgressCallback | None,
    models_dir: str | Path,
    threads: int,
    lift_calibration: LiftCalibration | None,
) -> Persona:
    """:func:`personalize` up to the net's albedo (the shape, blendshapes and maps of ModelNet)."""
    from ..video import load_analysis

    progress = progress or null_progress
    analysis = load_analysis(workdir)
    positions = usable_positions(analysis, frames)
    template = load_template()
    used = [int(f) for f in analysis.frame_indices[positions]]
    metadata: dict[str, Any] = {
        "source": str(analysis.manifest.get("key", {}).get("input", analysis.workdir)),
        "frames_used": used,
        "software_version": __version__,
        "mirrored": analysis.mirrored,
        "warnings": frame_warnings(analysis, positions),
    }
    progress(0.05, f"{len(used)} frames")
    if not has_nets(models_dir):
        LOG.warning("no ModelNet in %s: the persona is the template prior", models_dir)
        metadata["model"] = "template prior (no ModelNet ONNX found)"
        progress(1.0, "template prior")
        return persona_from_output(template, None, metadata)
    nets = FaceNets(models_dir, threads)
    if nets.info.template_id != template.template_id:
        raise InputError(
            f"the nets in {models_dir} were trained on template {nets.info.template_id!r}, this FacePersona "
            f"ships {template.template_id!r}; re-export the nets for this template"
        )
    images = prepare_images(np.asarray(analysis.crops[positions]), nets.info.image_px)
    progress(0.2, "encoding frames")
    features = nets.encode_mean(images)
    progress(0.6, "decoding corrections")
    output = nets.decode(features)
    if nets.info.landmark_lift:
        progress(0.7, "lifting the landmarks")
        try:
            calibration = lift_calibration or load_calibration()
        except FormatError as error:
            LOG.warning("landmark lift skipped: %s", error)
            metadata["landmark_lift"] = f"skipped: {error}"
        else:
            lift = identity_lift_uv(
                template, nets, images, np.asarray(analysis.crop_landmarks[positions]), calibration
            )
            output = replace(output, shape_identity=output.shape_identity + lift)
            metadata["landmark_lift"] = f"{len(used)} frames, {calibration.describe(len(used))}"
    metadata["model"] = nets.info.describe()
    metadata["models_dir"] = str(nets.info.models_dir)
    persona = persona_from_output(template, output, metadata)
    progress(1.0, "persona ready")
    return persona
