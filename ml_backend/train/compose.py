"""Nets + template + renderer -> reconstructions and the loss terms of eq. 3 (torch).

:class:`FaceModelTensors` holds the template as (non-persistent) buffers and the training
renderer.  :func:`personalize` turns ModelNet's UV corrections into a personalized model
(eq. 1 and eq. 2 parts, attention masks applied, Table 1 ablation switches honoured);
:func:`frame_shapes` / :func:`frame_albedo` evaluate eq. 1 / eq. 2 per frame with TrackNet's
weights; :class:`JointModel` runs everything for one batch and returns the loss terms, so
DistributedDataParallel can wrap it as one module.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import nn

from ..errors import InputError
from ..geometry.lift_calibration import LiftCalibration
from ..model.facemodel import face_albedo, face_shape
from ..model.gradient_routing import scale_gradient
from ..model.uvmap import bilinear_stencil
from ..nets.config import Ablation, LossWeights, NetDims
from ..nets.modelnet import Corrections, ModelNet
from ..nets.tracknet import TrackNet, TrackParams
from ..render.pose import pose_to_camera
from ..render.renderer import FaceRenderer, RenderOutput
from ..template import Template
from ..template.mesh_ops import rest_frame_inverses
from ..template.topology import unique_edges
from .corpus import Batch
from .geometry import deformation_gradients
from .lift import LandmarkLift
from .pose_refit import refit_pose, refit_pose_response


class FaceModelTensors(nn.Module):
    """The template as torch buffers plus the training renderer (nothing here is trained).

    Buffers: neutral (V, 3) m; deltas (K, V, 3) m; masks (K, 1, U, U); edges (E, 2);
    faces (F, 3); rest_inverse (F, 3, 3) of S_0.  F of eq. 1 is a sparse (V, U*U) matrix
    built from ``ml_backend.model.uvmap.bilinear_stencil``.  For eq. 7, ``support_faces[k]`` lists the
    triangles touched by A_k (elsewhere F(A_k Delta_k) = 0, so G is unchanged there) and
    ``support_gradients[k]`` their template gradients G_{S0 -> S_k}.
    """

    def __init__(self, template: Template, dims: NetDims, device: torch.device) -> None:
        super().__init__()
        if template.num_blendshapes != dims.num_blendshapes or template.masks.shape[-1] != dims.uv_size:
            raise InputError(
                f"template ({template.num_blendshapes} blendshapes, UV {template.masks.shape[-1]}) does not "
                f"match NetDims ({dims.num_blendshapes}, {dims.uv_size}); set the dims from the template"
            )
        self.template_id = template.template_id
        self.uv_size = dims.uv_size

        def buffer(name: str, value: np.ndarray, dtype: torch.dtype = torch.float32) -> None:
            tensor = torch.as_tensor(np.array(value), dtype=dtype, device=device)
            self.register_buffer(name, tensor, persistent=False)

        buffer("neutral", template.neutral)
        buffer("deltas", template.deltas)
        buffer("masks", template.masks[:, None])
        buffer("edges", unique_edges(template.faces), torch.int64)
        buffer("faces", template.faces, torch.int64)
        index, weight = bilinear_stencil(template.uv, dims.uv_size, dims.uv_size)
        v = index.shape[0]
        rows = np.repeat(np.arange(v), index.shape[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # torch's "sparse is beta" notice
            self.uv_matrix = torch.sparse_coo_tensor(
                torch.as_tensor(np.stack([rows, index.reshape(-1)])),
                torch.as_tensor(weight.reshape(-1), dtype=torch.float32),
                (v, dims.uv_size * dims.uv_size),
                device=device,
            ).coalesce()
        buffer("rest_inverse", rest_frame_inverses(template.neutral, template.faces))
        vertex_support = (self.to_vertices(self.masks.permute(1, 0, 2, 3))[0] > 0).T  # (K, V)
        face_support = vertex_support[:, self.faces].any(-1)  # (K, F)
        self.support_faces = [torch.nonzero(row).squeeze(1) for row in face_support]
        with torch.no_grad():
            self.support_gradients = [
                deformation_gradients(self.neutral + self.deltas[k], self.faces[f], self.rest_inverse[f])
                for k, f in enumerate(self.support_faces)
            ]
        self.renderer = FaceRenderer.from_template(template, size_px=dims.image_px, device=device)
        self.lift = (
            LandmarkLift(template, self.renderer.landmarks468_idx, self.renderer.k, dims.uv_size)
            if dims.landmark_lift
            else None
        )
        """``NetDims.landmark_lift``: the identity offset triangulated from the landmarks, or None."""

    def to_vertices(self, maps: torch.Tensor) -> torch.Tensor:
        """F of eq. 1: UV maps (B, C, U, U) -> per-vertex values (B, V, C), bilinear."""
        b, c = maps.shape[:2]
        flat = maps.float().reshape(b * c, -1).T  # (U*U, B*C)
        return torch.sparse.mm(self.uv_matrix, flat).T.reshape(b, c, -1).transpose(1, 2)


@dataclass(frozen=True)
class Personalized:
    """B personalized face models (the identity parts of eq. 1 and eq. 2).

    delta0: (B, V, 3) m, F(Delta_0^S); local: (B, K, V, 3) m, F(A_i Delta_i^S);
    mean_albedo: (3, U, U) R_0^t; albedo0: (B, 3, U, U) Delta_0^R;
    dynamic: (B, K, 3, U, U) Delta_i^R before the masks (eq. 2 applies A_i);
    lift: (B, V, 3) m, the part of ``delta0`` that is the landmark lift (``NetDims.landmark_lift``),
    None without it.
    """

    delta0: torch.Tensor
    local: torch.Tensor
    mean_albedo: torch.Tensor
    albedo0: torch.Tensor
    dynamic: torch.Tensor
    lift: torch.Tensor | None = None

    def predicted_delta0(self) -> torch.Tensor:
        """(B, V, 3) m: the identity correction ModelNet's decoder predicts, without the lift."""
        return self.delta0 if self.lift is None else self.delta0 - self.lift


def personal_neutral(model: Personalized, face: FaceModelTensors) -> torch.Tensor:
    """(B, V, 3) m: the personalized neutral S_0 + F(Delta_0^S)."""
    return face.neutral.unsqueeze(0) + model.delta0


def corrected_blendshapes(model: Personalized, face: FaceModelTensors) -> torch.Tensor:
    """(B, K, V, 3) m: S_i + F(A_i Delta_i^S), the corrected blendshapes of eq. 7."""
    return (face.neutral + face.deltas).unsqueeze(0) + model.local


def personalize(
    corrections: Corrections | None,
    mean_albedo: torch.Tensor,
    face: FaceModelTensors,
    ablation: Ablation,
    batch: int,
) -> Personalized:
    """Assemble B personalized models; switched-off corrections (Table 1 rows) are zero.

    Args:
        corrections: ModelNet outputs for B identities (None: the prior, row A).
        mean_albedo: (3, U, U) trainable R_0^t.
        face: template buffers.
        ablation: which corrections are on.
        batch: B (used when ``corrections`` is None).
    """
    k, v = face.deltas.shape[:2]
    uv = mean_albedo.shape[-1]
    if corrections is not None and ablation.shape_corrections:
        delta0 = face.to_vertices(corrections.shape0)
        masked = (corrections.shape * face.masks.unsqueeze(0)).reshape(batch, k * 3, uv, uv)
        local = face.to_vertices(masked).reshape(batch, v, k, 3).transpose(1, 2)
    else:
        delta0 = face.neutral.new_zeros(batch, v, 3)
        local = face.neutral.new_zeros(batch, k, v, 3)
    if corrections is not None and ablation.albedo_corrections:
        albedo0, dynamic = corrections.albedo0, corrections.albedo
    else:
        albedo0 = mean_albedo.new_zeros(batch, 3, uv, uv)
        dynamic = mean_albedo.new_zeros(batch, k, 3, uv, uv)
    return Personalized(delta0=delta0, local=local, mean_albedo=mean_albedo, albedo0=albedo0, dynamic=dynamic)


def frame_shapes(model: Personalized, face: FaceModelTensors, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 1 per frame (``ml_backend.model.facemodel.face_shape``) for B identities of N frames.

    Args:
        model: B personalized models; face: template buffers; weights: (B, N, K) in [0, 1].

    Returns:
        (B * N, V, 3) unposed shapes in meters (Blender frame), identity-major.
    """
    shapes = [
        face_shape(face.neutral, face.deltas, weights[b], model.delta0[b], model.local[b])
        for b in range(weights.shape[0])
    ]
    return torch.cat(shapes)


def frame_albedo(model: Personalized, face: FaceModelTensors, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 2 per frame (``ml_backend.model.facemodel.face_albedo``) -> (B * N, 3, U, U)."""
    masks = face.masks[:, 0]
    albedo = [
        face_albedo(model.mean_albedo, model.albedo0[b], model.dynamic[b], masks, weights[b])
        for b in range(weights.shape[0])
    ]
    return torch.cat(albedo)


@dataclass(frozen=True)
class Reconstruction:
    """One batch's predictions: the personalized models, per-frame parameters and renders."""

    model: Personalized
    track: TrackParams
    shapes: torch.Tensor
    render: RenderOutput
    fit_pose: tuple[torch.Tensor, torch.Tensor] | None = None
    """(euler (F, 3), translation (F, 3)) each frame's pose refitted to its landmarks
    (:func:`.pose_refit.refit_pose`), when the reconstruction needed it; the landmark terms
    reuse it."""


class JointModel(nn.Module):
    """ModelNet + TrackNet + template + renderer; ``forward(batch)`` returns the eq. 3 terms."""

    def __init__(
        self,
        modelnet: ModelNet,
        tracknet: TrackNet,
        face: FaceModelTensors,
        ablation: Ablation,
        weights: LossWeights,
    ) -> None:
        super().__init__()
        if weights.parsing_at_refit_pose and weights.parsing_min_facing > 0.0:
            raise InputError(
                "LossWeights.parsing_min_facing reads the image's render, which parsing_at_refit_pose does "
                "not use for eq. 5: set one of them"
            )
        if weights.parsing_refit_follows_shape and not weights.parsing_at_refit_pose:
            raise InputError(
                "LossWeights.parsing_refit_follows_shape shapes the refitted pose of eq. 5: it needs "
                "parsing_at_refit_pose as well"
            )
        self.loss_weights = weights
        self.modelnet = modelnet
        self.tracknet = tracknet
        self.face = face
        self.ablation = ablation
        self.uses_corrections = ablation.shape_corrections or ablation.albedo_corrections
        self.fixed_lift: torch.Tensor | None = None
        """(1, 3, U, U): when set, the landmark lift of every batch (fine-tuning one person, whose
        lift comes from all their frames, not the few of a step)."""
        self.lift_calibration: LiftCalibration | None = None
        """When set, the lift's offsets are corrected with it (``ml_backend.geometry.lift_calibration``):
        for FaceMesh landmarks, as at run time; None for exact landmarks (the corpus's)."""

    def reconstruct(
        self, images: torch.Tensor, autocast: bool = False, landmarks468: torch.Tensor | None = None
    ) -> Reconstruction:
        """images (B, N, 3, P, P) in [0, 1] -> :class:`Reconstruction` (renders at P px).

        ``landmarks468`` (B, N, 468, 2) pixels: the frames' dense landmarks, needed when the
        nets use the landmark lift (``NetDims.landmark_lift``) and the row has shape corrections.
        """
        b, n = images.shape[:2]
        with torch.autocast(images.device.type, dtype=torch.bfloat16, enabled=autocast):
            corrections = (
                self.modelnet(images, albedo_feature_gradient=self.loss_weights.albedo_to_encoder)
                if self.uses_corrections
                else None
            )
            track = self.tracknet(images.reshape(b * n, *images.shape[2:]))
        if corrections is not None:
            corrections = Corrections(
                *(
                    t.float()
                    for t in (corrections.shape0, corrections.shape, corrections.albedo0, corrections.albedo)
                )
            )
        weights = track.weights.reshape(b, n, -1)
        lift = None
        if corrections is not None and self.ablation.shape_corrections and self.face.lift is not None:
            if self.fixed_lift is not None:
                lift = self.fixed_lift.expand(b, -1, -1, -1)
            elif landmarks468 is None:
                raise InputError(
                    "these nets add the landmark lift to Delta_0^S (NetDims.landmark_lift): pass the frames' "
                    "468 landmarks to reconstruct()"
                )
            else:
                lift = self.face.lift(
                    weights, track.euler_rad, track.translation_m, landmarks468, self.lift_calibration
                )
            corrections = replace(corrections, shape0=corrections.shape0 + lift)
        model = personalize(corrections, self.modelnet.mean_albedo, self.face, self.ablation, b)
        if lift is not None:
            model = replace(model, lift=self.face.to_vertices(lift))
        shapes = frame_shapes(model, self.face, weights)
        cam = pose_to_camera(shapes, track.euler_rad, track.translation_m)
        albedo_weights = scale_gradient(weights, self.loss_weights.dynamic_albedo_to_weights)
        albedo = frame_albedo(model, self.face, albedo_weights)
        prior_albedo, detail = albedo, None
        if self.ablation.albedo_corrections and self.loss_weights.albedo_correction_to_geometry != 1.0:
            # R_0^t carries the UV gradient; the corrections are sampled at the same place without it.
            prior_albedo = model.mean_albedo
            detail = albedo - prior_albedo
        at_fit = (
            self.ablation.parsing_loss and self.loss_weights.parsing_at_refit_pose and torch.is_grad_enabled()
        )
        render = self.face.renderer(
            cam,
            prior_albedo,
            track.sh,
            parsing_vertices_cam_m=None if at_fit else self._parsing_vertices(model, track, weights),
            albedo_detail_uv=detail,
            detail_uv_gradient=self.loss_weights.albedo_correction_to_geometry,
            with_facing=self.ablation.parsing_loss and self.loss_weights.parsing_min_facing > 0.0,
            with_parsing=not at_fit,
        )
        if not at_fit:
            return Reconstruction(model, track, shapes, render)
        if landmarks468 is None:
            raise InputError(
                "LossWeights.parsing_at_refit_pose refits each frame's pose to its landmarks: pass the "
                "frames' 468 landmarks to reconstruct()"
            )
        idx, k = self.face.renderer.landmarks468_idx, self.face.renderer.k
        targets = landmarks468.reshape(b * n, *landmarks468.shape[2:])
        fit_pose = refit_pose(shapes[:, idx], track.euler_rad, track.translation_m, targets, k)
        routed = self._parsing_shapes(model, weights)
        parsing_pose = fit_pose
        if self.loss_weights.parsing_refit_follows_shape:
            parsing_pose = refit_pose_response(routed[:, idx], *fit_pose, targets, k)
        parsing = self.face.renderer.parsing_map(pose_to_camera(routed, *parsing_pose))
        return Reconstruction(model, track, shapes, replace(render, parsing=parsing), fit_pose)

    def _parsing_vertices(
        self, model: Personalized, track: TrackParams, weights: torch.Tensor
    ) -> torch.Tensor | None:
        """(B * N, V, 3) camera-frame vertices for the rendered parsing map of eq. 5, or None.

        Equal in value to the rendered mesh, with the gradients :meth:`_parsing_shapes` gives
        and TrackNet's pose at full strength.  None (the parsing map shares the image's geometry)
        when the row has no parsing loss or all three ``parsing_to_*`` scales are 1.
        """
        loss = self.loss_weights
        scales = (loss.parsing_to_weights, loss.parsing_to_identity, loss.parsing_to_blendshapes)
        if not self.ablation.parsing_loss or scales == (1.0, 1.0, 1.0) or not torch.is_grad_enabled():
            return None
        return pose_to_camera(self._parsing_shapes(model, weights), track.euler_rad, track.translation_m)

    def _parsing_shapes(self, model: Personalized, weights: torch.Tensor) -> torch.Tensor:
        """(B * N, V, 3) unposed frame shapes for eq. 5: equal in value to :func:`frame_shapes`,
        with the gradients of the expression weights, the identity correction and the blendshape
        corrections scaled by ``LossWeights.parsing_to_weights``, ``parsing_to_identity`` and
        ``parsing_to_blendshapes`` (all three at 1: :func:`frame_shapes`' gradients)."""
        loss = self.loss_weights
        model = replace(
            model,
            delta0=scale_gradient(model.delta0, loss.parsing_to_identity),
            local=scale_gradient(model.local, loss.parsing_to_blendshapes),
        )
        return frame_shapes(model, self.face, scale_gradient(weights, loss.parsing_to_weights))

    def forward(
        self, batch: Batch, gradient_blendshapes: list[int] | None = None, autocast: bool = False
    ) -> dict[str, torch.Tensor]:
        """The eq. 3 terms of one batch; eq. 7 on ``gradient_blendshapes`` (None: all K)."""
        from .loss_terms import loss_terms

        rec = self.reconstruct(batch.images, autocast, batch.landmarks468)
        return loss_terms(rec, batch, self.face, self.ablation, self.loss_weights, gradient_blendshapes)
